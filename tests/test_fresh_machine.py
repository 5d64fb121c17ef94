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
    """No test runs a package manager: no test module holds an argv that names one (apt, dpkg,
    pip, npm) followed by ``"install"``."""
    installer = re.compile(r"""["'](apt""" r"""-get|apt|dpkg|pip|npm)["']\s*,\s*["']install["']""")
    offenders = [
        p.name
        for p in sorted(TESTS.glob("*.py"))
        if p.name != Path(__file__).name and installer.search(p.read_text(encoding="utf-8"))
    ]
    assert offenders == []


def _requirements() -> dict[str, str]:
    """``name -> lower bound`` of every dependency and test extra in pyproject.toml."""
    import tomllib

    doc = tomllib.loads((ROOT / "pyproject.toml").read_text(encoding="utf-8"))
    reqs = [*doc["project"]["dependencies"], *doc["project"]["optional-dependencies"]["test"]]
    out: dict[str, str] = {}
    for r in reqs:
        m = re.fullmatch(r"([A-Za-z0-9_.-]+)(?:\[[^\]]*\])?>=([0-9][0-9A-Za-z.]*)", r.strip())
        assert m, f"{r!r}: every requirement is NAME>=VERSION (a version the tests passed with)"
        out[m.group(1).lower().replace("_", "-")] = m.group(2)
    return out


def _version_key(v: str) -> tuple[int, ...]:
    return tuple(int(x) for x in re.findall(r"\d+", v)[:4])


def test_the_lock_pins_every_requirement_at_or_above_its_lower_bound() -> None:
    """``requirements/lock.txt`` is the last green set: every requirement is pinned there,
    and each lower bound in pyproject.toml is a version no newer than the green one."""
    lock: dict[str, str] = {}
    for line in (ROOT / "requirements" / "lock.txt").read_text(encoding="utf-8").splitlines():
        line = line.split("#")[0].strip()
        if line:
            name, _, version = line.partition("==")
            assert version, f"{line!r}: the lock pins exact versions"
            lock[name.lower().replace("_", "-")] = version
    for name, low in _requirements().items():
        assert name in lock, f"{name} is not pinned in requirements/lock.txt"
        assert _version_key(low) <= _version_key(lock[name]), (name, low, lock[name])
