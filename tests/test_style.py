"""The code base stays ruff clean (the same check a reviewer runs)."""

from __future__ import annotations

import shutil
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_ruff_clean():
    ruff = shutil.which("ruff")
    assert ruff, "ruff is part of the test extra"
    r = subprocess.run([ruff, "check", "."], cwd=ROOT, capture_output=True, text=True, check=False)
    assert r.returncode == 0, r.stdout + r.stderr


def test_dependency_direction():
    """DESIGN section 1: only the CLI module of avo_verify imports the other packages."""
    import ast

    outer = {"comparators", "properties", "reports"}
    offenders = []
    for path in sorted((ROOT / "avo_verify").glob("*.py")):
        if path.name == "cli.py":
            continue
        for node in ast.walk(ast.parse(path.read_text(encoding="utf-8"))):
            names = []
            if isinstance(node, ast.Import):
                names = [a.name for a in node.names]
            elif isinstance(node, ast.ImportFrom) and node.level == 0 and node.module:
                names = [node.module]
            offenders += [f"{path.name}: {n}" for n in names if n.split(".")[0] in outer]
    assert offenders == []
    # and the check is live: the CLI does import them
    cli = (ROOT / "avo_verify" / "cli.py").read_text(encoding="utf-8")
    assert "from properties" in cli and "from comparators" in cli and "from reports" in cli
