"""The README's test command on a fresh machine: nothing is installed from inside the tests.

The browser tests find a Chromium on ``PATH`` or skip with the command that installs one;
``.ci/run`` installs Chromium itself and sets ``AVO_VERIFY_REQUIRE_BROWSER=1``, under which a
missing browser fails instead (``tests/browser.py``).
"""

from __future__ import annotations

import re
import subprocess
import sys
from pathlib import Path

from browser import INSTALL_HINT, REQUIRE_ENV, browser_or_reason

TESTS = Path(__file__).resolve().parent
ROOT = TESTS.parent


def _fake_browser(bindir: Path) -> Path:
    bindir.mkdir(exist_ok=True)
    exe = bindir / "fakebrowser"
    exe.write_text("#!/bin/sh\n")
    exe.chmod(0o755)
    return exe


def test_a_present_browser_is_found(tmp_path: Path) -> None:
    exe = _fake_browser(tmp_path / "bin")
    found, required, reason = browser_or_reason(("fakebrowser",), path=str(exe.parent), environ={})
    assert (found, required, reason) == (str(exe), False, "")


def test_a_missing_browser_gives_the_install_hint_and_is_not_required(tmp_path: Path) -> None:
    found, required, reason = browser_or_reason(("fakebrowser",), path=str(tmp_path), environ={})
    assert found is None and not required
    assert "fakebrowser" in reason and INSTALL_HINT in reason


def test_the_ci_variable_makes_a_missing_browser_required(tmp_path: Path) -> None:
    env = {REQUIRE_ENV: "1"}
    found, required, _ = browser_or_reason(("fakebrowser",), path=str(tmp_path), environ=env)
    assert found is None and required
    assert not browser_or_reason(("x",), path=str(tmp_path), environ={REQUIRE_ENV: "0"})[1]


def _run_browser_test(tmp_path: Path, env_extra: dict[str, str]) -> subprocess.CompletedProcess:
    """A pytest run of one tiny test using the real ``chromium`` fixture, PATH without any
    browser."""
    test = tmp_path / "test_uses_browser.py"
    test.write_text("def test_it(chromium):\n    assert chromium\n")
    (tmp_path / "conftest.py").write_text((TESTS / "conftest.py").read_text())
    env = {"PATH": str(tmp_path / "empty"), "PYTHONPATH": str(TESTS), **env_extra}
    return subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-rs", "-p", "no:cacheprovider", str(test)],
        cwd=tmp_path,
        env=env,
        capture_output=True,
        text=True,
        check=False,
    )


def test_the_fixture_skips_without_a_browser_and_fails_when_required(tmp_path: Path) -> None:
    skipped = _run_browser_test(tmp_path, {})
    assert skipped.returncode == 0 and "1 skipped" in skipped.stdout, skipped.stdout
    assert INSTALL_HINT in skipped.stdout
    failed = _run_browser_test(tmp_path, {REQUIRE_ENV: "1"})
    assert failed.returncode == 1 and "1 error" in failed.stdout, failed.stdout


def test_the_ci_script_runs_exactly_the_readme_test_command() -> None:
    ci = (ROOT / ".ci" / "run").read_text(encoding="utf-8")
    readme = (ROOT / "README.md").read_text(encoding="utf-8")
    command = "pip install -e '.[test]' && python -m pytest -n 2"
    assert f"\n{command}\n" in readme
    lines = [ln.strip() for ln in ci.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    assert command in lines
    assert f"export {REQUIRE_ENV}=1" in lines  # CI makes a missing browser an error


def test_no_test_installs_anything() -> None:
    """No test runs a package manager: an argv like ``["apt-get", "install", ...]`` (or
    ``"-m", "pip", "install"``) appears in no test module."""
    installer = re.compile(r"""["'](apt""" r"""-get|apt|dpkg|pip|npm)["']\s*,\s*["']install["']""")
    offenders = [
        p.name
        for p in sorted(TESTS.glob("*.py"))
        if p.name != Path(__file__).name and installer.search(p.read_text(encoding="utf-8"))
    ]
    assert offenders == []
