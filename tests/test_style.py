"""The code base stays ruff clean (the same check a reviewer runs)."""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_ruff_clean():
    ruff = shutil.which("ruff")
    assert ruff, "ruff is part of the test extra"
    r = subprocess.run([ruff, "check", "."], cwd=ROOT, capture_output=True, text=True, check=False)
    assert r.returncode == 0, r.stdout + r.stderr


def test_ruff_format_clean():
    ruff = shutil.which("ruff")
    assert ruff, "ruff is part of the test extra"
    r = subprocess.run(
        [ruff, "format", "--check", "."], cwd=ROOT, capture_output=True, text=True, check=False
    )
    assert r.returncode == 0, r.stdout + r.stderr


def test_pyproject_is_valid():
    """The same check as the pre-commit hook (validate-pyproject, with its SPDX checks)."""
    vp = shutil.which("validate-pyproject")
    if vp is None:
        import pytest  # only for the skip

        pytest.skip("validate-pyproject is not installed (pip install validate-pyproject)")
    r = subprocess.run([vp, "pyproject.toml"], cwd=ROOT, capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr


_TRACKED_TEXT = ("*.py", "*.toml", "*.j2", "*.md", "*.yml", "*.yaml", "*.cfg", "*.txt")
_OUTSIDE = re.compile(r"DESIGN (section|§)|DESIGN\.md|\.\./shared|REFERENCES\.md")
_DATED = re.compile(r"\b\d{1,2}:\d{2}(:\d{2})? UTC\b|this session|otherwise idle|load average")


def _tracked_files() -> list[Path]:
    out = subprocess.run(
        ["git", "ls-files", *_TRACKED_TEXT], cwd=ROOT, capture_output=True, text=True
    )
    if out.returncode != 0:  # not a git checkout (an sdist): every file below the root
        return [p for pat in _TRACKED_TEXT for p in ROOT.rglob(pat) if ".git" not in p.parts]
    return [ROOT / line for line in out.stdout.splitlines() if line]


def test_nothing_cites_a_document_outside_the_tree_or_a_time_of_day():
    """Every tracked text file (code, specs, templates, docs); ``tests/test_docs.py`` holds the
    stricter check of README.md and docs/ with its own examples of what it catches."""
    checkers = {Path(__file__).resolve(), (ROOT / "tests" / "test_docs.py").resolve()}
    offenders = []
    for path in _tracked_files():
        if path.resolve() in checkers or not path.is_file():
            continue
        for n, line in enumerate(
            path.read_text(encoding="utf-8", errors="replace").splitlines(), 1
        ):
            if _OUTSIDE.search(line) or _DATED.search(line):
                offenders.append(f"{path.relative_to(ROOT)}:{n}: {line.strip()[:80]}")
    assert offenders == []
