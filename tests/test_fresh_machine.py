"""The README's test command on a fresh machine: the browser the report tests need.

``tests/browser.py`` installs Debian's Chromium when it is missing (root only), once, with
xdist workers waiting on a file lock. The install commands are a parameter, so these tests
drive the real code path (real processes, a real ``flock``, real subprocesses) with an
"installer" that creates a command in a temporary directory; this machine's Chromium is left
alone. The real apt path runs whenever the suite starts on a machine without a browser
(``.ci/run`` in a fresh container).
"""

from __future__ import annotations

import os
import subprocess
import sys
import time
from pathlib import Path

import pytest
from browser import BrowserUnavailable, ensure_command

TESTS = Path(__file__).resolve().parent

# an "installer": logs its pid, waits until the test opens the gate (a FIFO) when one is
# given, then creates an executable `fakebrowser` in BIN
INSTALLER = """
import os, sys
log, gate, bindir = sys.argv[1:4]
with open(log, "a") as fh:
    fh.write(f"{os.getppid()}\\n")
if gate != "-":
    with open(gate) as g:
        g.read()
target = os.path.join(bindir, "fakebrowser")
with open(target, "w") as fh:
    fh.write("#!/bin/sh\\n")
os.chmod(target, 0o755)
"""


def _installer(log: Path, gate: Path | str, bindir: Path) -> list[list[str]]:
    return [[sys.executable, "-c", INSTALLER, str(log), str(gate), str(bindir)]]


def _ensure_in_subprocess(install, lock: Path, bindir: Path) -> subprocess.Popen:
    code = (
        "import sys; sys.path.insert(0, sys.argv[1]); from browser import ensure_command; "
        "print(ensure_command(('fakebrowser',), eval(sys.argv[2]), lock_path=sys.argv[3], "
        "path=sys.argv[4], is_root=True))"
    )
    return subprocess.Popen(
        [sys.executable, "-c", code, str(TESTS), repr(install), str(lock), str(bindir)],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )


def _flock_lines(lock: Path) -> list[str]:
    ino = os.stat(lock).st_ino
    return [ln for ln in Path("/proc/locks").read_text().splitlines() if f":{ino} " in ln]


def _wait_for(condition, what: str, timeout: float = 60.0) -> None:
    # waits for an observable state of other processes (it cannot make a test pass)
    end = time.monotonic() + timeout
    while not condition():
        if time.monotonic() > end:
            raise AssertionError(f"timed out waiting for {what}")
        time.sleep(0.01)


def test_a_present_browser_is_used_and_nothing_is_installed(tmp_path):
    (tmp_path / "fakebrowser").write_text("#!/bin/sh\n")
    (tmp_path / "fakebrowser").chmod(0o755)
    fail = [[sys.executable, "-c", "raise SystemExit('the installer must not run')"]]
    got = ensure_command(("fakebrowser",), fail, lock_path=tmp_path / "l", path=str(tmp_path))
    assert got == str(tmp_path / "fakebrowser")


def test_missing_browser_is_installed_once_while_other_processes_wait(tmp_path):
    bindir, log, gate, lock = tmp_path / "bin", tmp_path / "log", tmp_path / "gate", tmp_path / "l"
    bindir.mkdir()
    lock.touch()
    os.mkfifo(gate)
    first = _ensure_in_subprocess(_installer(log, gate, bindir), lock, bindir)
    # the first process holds the lock and is inside its (blocked) install ...
    _wait_for(lambda: log.is_file() and log.read_text().strip() == str(first.pid), "install")
    second = _ensure_in_subprocess(_installer(log, "-", bindir), lock, bindir)
    # ... the second finds no browser and blocks on the lock (a "->" waiter in /proc/locks)

    def second_waits() -> bool:
        assert len(log.read_text().split()) == 1, "a second install started during the first"
        return any("->" in ln and f" {second.pid} " in ln for ln in _flock_lines(lock))

    _wait_for(second_waits, "the second process to wait on the lock")
    assert second.poll() is None
    with open(gate, "w") as g:  # let the first install finish
        g.write("go")
    out1, err1 = first.communicate(timeout=60)
    out2, err2 = second.communicate(timeout=60)
    assert first.returncode == 0, err1
    assert second.returncode == 0, err2
    assert out1.strip() == out2.strip() == str(bindir / "fakebrowser")
    assert log.read_text().split() == [str(first.pid)]  # one install, by the first


def test_a_failing_install_says_which_command_and_why(tmp_path):
    boom = [[sys.executable, "-c", "import sys; sys.stderr.write('E: no chromium'); sys.exit(100)"]]
    with pytest.raises(BrowserUnavailable, match=r"exited with 100: E: no chromium"):
        ensure_command(
            ("fakebrowser",), boom, lock_path=tmp_path / "l", path=str(tmp_path), is_root=True
        )


def test_an_install_that_does_not_provide_the_command_is_an_error(tmp_path):
    noop = [[sys.executable, "-c", "pass"]]
    with pytest.raises(BrowserUnavailable, match="succeeded but there is still no fakebrowser"):
        ensure_command(
            ("fakebrowser",), noop, lock_path=tmp_path / "l", path=str(tmp_path), is_root=True
        )


def test_without_root_the_error_names_the_apt_commands(tmp_path):
    with pytest.raises(BrowserUnavailable, match="not root: run `apt-get update -qq && apt-get"):
        ensure_command(
            ("fakebrowser",), lock_path=tmp_path / "l", path=str(tmp_path), is_root=False
        )


def test_the_ci_script_runs_exactly_the_readme_test_command():
    ci = (TESTS.parent / ".ci" / "run").read_text()
    commands = [ln for ln in ci.splitlines() if ln.strip() and not ln.lstrip().startswith("#")]
    assert commands[-1] == "pip install -e '.[test]' && python -m pytest -n 2"
    assert "apt-get" not in ci  # the tests install what they need themselves
