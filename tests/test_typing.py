"""The four packages type-check: ``mypy`` with no arguments (its configuration, ``[tool.mypy]``
in ``pyproject.toml``, names the packages) reports no error, and every ``# type: ignore`` in
them names its error code."""

from __future__ import annotations

import importlib.util
import re
import subprocess
import sys
import tomllib
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("avo_verify", "comparators", "properties", "reports")


def _config() -> dict:
    return tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))["tool"]["mypy"]


@pytest.mark.slow
def test_mypy_reports_no_error(tmp_path: Path) -> None:
    if importlib.util.find_spec("mypy") is None:
        pytest.skip("mypy is not installed (pip install mypy)")
    r = subprocess.run(
        [sys.executable, "-m", "mypy", "--cache-dir", str(tmp_path / "cache")],
        cwd=ROOT,
        capture_output=True,
        text=True,
        check=False,
    )
    assert r.returncode == 0, r.stdout + r.stderr
    assert "Success: no issues found" in r.stdout


def test_the_configuration_checks_the_four_packages_strictly_enough() -> None:
    cfg = _config()
    assert sorted(cfg["packages"]) == sorted(PACKAGES)
    assert cfg["python_version"] == "3.11"
    for flag in ("warn_unused_ignores", "warn_redundant_casts", "check_untyped_defs"):
        assert cfg[flag] is True, flag
    assert "ignore_missing_imports" not in cfg  # only per untyped third-party module
    assert "exclude" not in cfg
    for override in cfg.get("overrides", []):
        for module in override["module"]:
            assert module.split(".")[0] not in PACKAGES, f"{module}: our own code is checked"


def test_every_module_ignored_as_untyped_ships_no_types() -> None:
    """An override is only for a library without inline types: one that starts shipping a
    ``py.typed`` marker must be checked against them (remove it from the override)."""
    for override in _config().get("overrides", []):
        if not override.get("ignore_missing_imports"):
            continue
        for module in override["module"]:
            top = module.removesuffix(".*")
            spec = importlib.util.find_spec(top)
            if spec is None or not spec.submodule_search_locations:
                continue  # not installed, or a plain module (no marker possible)
            for folder in spec.submodule_search_locations:
                assert not (Path(folder) / "py.typed").exists(), f"{top} ships types now"


def test_every_type_ignore_names_its_error_code() -> None:
    bare = re.compile(r"#\s*type:\s*ignore(?!\[[a-z-]+(,\s*[a-z-]+)*\])")
    found = [
        f"{path.relative_to(ROOT)}:{n}"
        for package in PACKAGES
        for path in sorted((ROOT / package).rglob("*.py"))
        for n, line in enumerate(path.read_text(encoding="utf-8").splitlines(), 1)
        if bare.search(line)
    ]
    assert not found, found
