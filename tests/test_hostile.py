"""Hostile input: every case gives exit 2 (or its documented outcome), no traceback, inputs
unchanged, nothing left behind (docs/limits-and-safety.md).

Extreme numbers on every schema field (Hypothesis), output-path hazards, crafted exchange
files, concurrent writers, SIGKILL of a parent, and a 10^9-episode campaign that must run in
bounded memory with progress.
"""

from __future__ import annotations

import hashlib
import json
import math
import os
import pty
import re
import select
import signal
import sqlite3
import subprocess
import sys
import textwrap
import time
import tomllib
import warnings
from pathlib import Path

import psutil
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from avo_verify.campaign.spec import parse_spec
from avo_verify.cli import main
from avo_verify.errors import InputError
from avo_verify.outpaths import LOCK_NAME, OutputLocked, WriterLock, atomic_write_text
from avo_verify.sanitize import for_markdown_cell, for_terminal
from avo_verify.scenario import (
    MAX_HEADING_DEG,
    MAX_STEPS,
    MIN_DT,
    CoarseStepWarning,
    ScenarioError,
    parse_scenario,
)
from avo_verify.tomlspec import MAX_MAGNITUDE, SpecDocument
from avo_verify.track_import import import_tracks
from avo_verify.tracks import read_track_file

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"
UNWRITABLE = Path("/proc")  # no file can be created there, not even by root

SCENARIO = """\
name = "hostile"
[rover]
position = [0.0, 0.0]
heading_deg = 0.0
speed = 1.0
c = 0.5
radius = 0.5
[goal]
position = [20.0, 0.0]
radius = 0.5
[safety]
min_separation = 1.0
[sim]
dt = 0.5
t_max = 30.0
[[obstacles]]
position = [10.0, 5.0]
heading_deg = -90.0
speed = 0.2
radius = 0.5
"""


def campaign_text(seed: int, episodes: int) -> str:
    """A campaign spec of ``straight`` on the paper scenario, noise-free."""
    return (
        f'[campaign]\nseed = {seed}\nepisodes = {episodes}\nmethods = ["straight"]\n'
        'scenario = "paper"\n[noise]\n'
    )


def run_cli(capsys: pytest.CaptureFixture[str], *argv: str) -> tuple[int, str, str]:
    """``main(argv)`` in this process: ``(exit code, stdout, stderr)``."""
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def refused(result: tuple[int, str, str], *words: str) -> str:
    """Assert exit 2 with one ``avo-verify CMD: error:`` line naming ``words``, no traceback."""
    code, _, err = result
    assert code == 2, err
    assert "Traceback" not in err and "error:" in err, err
    for w in words:
        assert w in err, (w, err)
    return err


def digest(path: Path) -> str:
    """A digest of a file or of a folder's files (names and bytes): inputs must not change."""
    h = hashlib.sha256()
    files = sorted(path.rglob("*")) if path.is_dir() else [path]
    for f in files:
        if f.is_file():
            h.update(str(f.relative_to(path) if path.is_dir() else f.name).encode())
            h.update(f.read_bytes())
    return h.hexdigest()


def replace_value(doc_text: str, key: str, value: float) -> str:
    """The scenario text with ``key`` (``table.name`` or ``table.name[i]``) set to ``value``."""
    doc = tomllib.loads(doc_text)
    table, name = key.split(".")
    target = doc[table][0] if table == "obstacles" else doc[table]
    if name.endswith("]"):
        name, i = name[:-3], int(name[-2])
        target[name][i] = value
    else:
        target[name] = value
    import tomli_w

    return tomli_w.dumps(doc)


# ---------------------------------------------------------------- extreme numbers

EXTREMES = st.sampled_from(
    [1e300, -1e300, 5e-324, -5e-324, -0.0, 0.0, 2.2250738585072014e-309, 1e12, 1e13, -1e13]
) | st.floats(allow_nan=True, allow_infinity=True)

SCENARIO_KEYS = [
    "rover.position[0]",
    "rover.position[1]",
    "rover.heading_deg",
    "rover.speed",
    "rover.c",
    "rover.radius",
    "rover.omega_max",
    "goal.position[0]",
    "goal.radius",
    "safety.min_separation",
    "sim.dt",
    "sim.t_max",
    "obstacles.position[1]",
    "obstacles.heading_deg",
    "obstacles.speed",
    "obstacles.radius",
]


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(key=st.sampled_from(SCENARIO_KEYS), value=EXTREMES)
def test_every_scenario_number_is_refused_with_its_key_or_accepted_in_range(key, value):
    doc = tomllib.loads(SCENARIO)
    table, name = key.split(".")
    target = doc[table][0] if table == "obstacles" else doc[table]
    if name.endswith("]"):
        name, i = name[:-3], int(name[-2])
        target[name] = list(target[name])
        target[name][i] = value
    else:
        target[name] = value
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # a numpy overflow warning fails the test
        warnings.simplefilter("ignore", CoarseStepWarning)  # documented, on stderr
        try:
            s = parse_scenario(doc, "h.toml")
        except ScenarioError as exc:
            assert exc.source == "h.toml" and exc.key, exc
            # the key named is the one changed, or the check it broke (overlap, horizon)
            changed = re.sub(r"\[\d\]$", "", key.replace("obstacles.", "obstacles[0]."))
            assert exc.key.startswith(changed) or exc.key in (
                "sim.t_max",
                "obstacles[0].position",
            ), (key, exc)
            assert len(str(exc)) < 300  # no 300-digit echo
            return
    numbers = [
        *s.rover.position,
        s.rover.heading_deg,
        s.rover.speed,
        s.goal.radius,
        s.sim.dt,
        s.sim.t_max,
        *s.obstacles[0].position,
    ]
    assert all(math.isfinite(v) and abs(v) <= MAX_MAGNITUDE for v in numbers)
    assert s.sim.dt >= MIN_DT and s.sim.n_steps <= MAX_STEPS
    assert abs(s.rover.heading_deg) <= MAX_HEADING_DEG


NOISE_KEYS = [
    "position_sigma",
    "range_sigma",
    "bearing_sigma_deg",
    "detection_range",
    "detection_probability",
    "accel_sigma",
    "init_velocity_sigma",
]
PERTURB_KEYS = [
    "obstacle_position_sigma",
    "obstacle_heading_sigma_deg",
    "obstacle_speed_sigma",
    "rover_position_sigma",
    "rover_heading_sigma_deg",
    "goal_position_sigma",
]


@settings(max_examples=300, deadline=None)
@given(
    table_key=st.sampled_from(
        [("noise", k) for k in NOISE_KEYS] + [("perturb", k) for k in PERTURB_KEYS]
    ),
    value=EXTREMES,
)
def test_every_campaign_number_is_refused_with_its_key_or_accepted(table_key, value):
    table, key = table_key
    doc = {
        "campaign": {"seed": 1, "episodes": 2, "methods": ["straight"], "scenario": "paper"},
        "noise": {},
        table: {key: value},
    }
    try:
        spec = parse_spec(SpecDocument(doc, "c.toml", "."))
    except InputError as exc:
        assert exc.source == "c.toml" and exc.key == f"{table}.{key}", exc
        return
    got = getattr(spec.noise if table == "noise" else spec.perturb, key)
    assert got == value and (math.isfinite(got) or key == "detection_range")
    assert abs(got) <= MAX_MAGNITUDE or math.isinf(got)


@pytest.mark.parametrize(
    ("edit", "key"),
    [
        (("sim.dt", 5e-324), "sim.dt"),
        (("sim.dt", 1e-300), "sim.dt"),
        (("rover.heading_deg", 1e300), "rover.heading_deg"),
        (("rover.speed", 1e300), "rover.speed"),
        (("sim.t_max", 1e300), "sim.t_max"),
    ],
)
def test_run_refuses_extreme_scenarios_with_file_key_reason(capsys, tmp_path, edit, key):
    path = tmp_path / "s.toml"
    path.write_text(replace_value(SCENARIO, *edit), encoding="utf-8")
    before = digest(path)
    err = refused(run_cli(capsys, "run", str(path), "--out", str(tmp_path / "o")), key)
    assert f"{path}: {key}:" in err and len(err) < 400
    assert digest(path) == before and not (tmp_path / "o").exists()


@pytest.mark.parametrize(
    ("key", "value"),
    [("position_sigma", 1e300), ("bearing_sigma_deg", 1e300), ("bearing_sigma_deg", 181.0)],
)
def test_campaign_refuses_extreme_noise(capsys, tmp_path, key, value):
    spec = tmp_path / "c.toml"
    spec.write_text(
        '[campaign]\nseed = 1\nepisodes = 2\nmethods = ["straight"]\nscenario = "paper"\n'
        f"[noise]\n{key} = {value!r}\n",
        encoding="utf-8",
    )
    refused(run_cli(capsys, "campaign", str(spec), "--out", str(tmp_path / "o")), f"noise.{key}")
    assert not (tmp_path / "o" / "campaign.sqlite").exists()


def test_scenario_limits_on_obstacles_and_steps(tmp_path):
    base = tomllib.loads(SCENARIO)
    obstacle = base["obstacles"][0]
    many = dict(base, obstacles=[dict(obstacle, position=[10.0, 5.0 + 2 * i]) for i in range(1001)])
    with pytest.raises(ScenarioError, match="1001 obstacles, more than the 1000"):
        parse_scenario(many, "m.toml")
    long = dict(
        base,
        sim={"dt": 0.01, "t_max": 999.0},  # 99,900 steps
        obstacles=[dict(obstacle, position=[10.0, 5.0 + 2 * i]) for i in range(60)],
    )
    with pytest.raises(ScenarioError, match=r"steps x 60 obstacles .* more than the 5000000"):
        parse_scenario(long, "l.toml")


def test_study_grid_limit_is_refused_before_any_point_is_built(capsys, tmp_path):
    spec = tmp_path / "s.toml"
    values = ", ".join(f"{0.01 * i:.2f}" for i in range(1, 201))
    spec.write_text(
        '[study]\nseed = 1\nepisodes = 1\nmethods = ["straight"]\nscenario = ["paper"]\n'
        f'[[sweep]]\nkey = "noise.position_sigma"\nvalues = [{values}]\n'
        f'[[sweep]]\nkey = "perturb.obstacle_position_sigma"\nvalues = [{values}]\n',
        encoding="utf-8",
    )
    t0 = time.perf_counter()
    refused(
        run_cli(capsys, "study", str(spec), "--out", str(tmp_path / "o")),
        "40000 grid points",
        "10000",
    )
    assert time.perf_counter() - t0 < 30  # not the minutes of building 40,000 campaigns


# ---------------------------------------------------------------- output paths


def test_import_never_overwrites_its_input(capsys, tmp_path):
    victim = tmp_path / "victim.csv"
    victim.write_text("t,id,x,y\n0,1,5,5\n1,1,6,5\n", encoding="utf-8")
    before = digest(victim)
    args = ("--format", "csv", "--start", "0", "0", "--goal", "20", "0", "--speed", "1")
    for out in (str(victim), str(tmp_path / "." / "victim.csv")):
        refused(run_cli(capsys, "import", str(victim), *args, "--out", out), "input")
    link = tmp_path / "link.csv"
    link.symlink_to(victim)
    refused(run_cli(capsys, "import", str(link), *args, "--out", str(victim)), "input")
    refused(run_cli(capsys, "import", str(victim), *args, "--out", str(tmp_path)), "folder")
    assert digest(victim) == before
    # the documented outcome: a new file is written (through a temporary name)
    code, _, _ = run_cli(capsys, "import", str(victim), *args, "--out", str(tmp_path / "s.toml"))
    assert code == 0 and (tmp_path / "s.toml").is_file() and digest(victim) == before
    assert not list(tmp_path.glob("*.tmp")) and not list(tmp_path.glob(".*.tmp"))


WRITING_VERBS = [
    ("run", "paper", "--out", "{d}"),
    ("campaign", str(EXAMPLES / "campaign.toml"), "--out", "{d}"),
    ("study", str(EXAMPLES / "study-quick.toml"), "--out", "{d}"),
    ("compare", "paper", "--out", "{d}"),
    ("report", "somewhere", "--out", "{d}"),
    ("gate", str(EXAMPLES / "gate" / "avo.toml"), "--json", "{f}"),
    ("gate", str(EXAMPLES / "gate" / "avo.toml"), "--junit", "{f}"),
    ("gate", str(EXAMPLES / "gate" / "avo.toml"), "--counterexamples", "{d}"),
    ("gate", str(EXAMPLES / "gate" / "avo.toml"), "--work", "{d}"),
    ("import", "t.csv", "--format", "csv", "--out", "{f}"),
    ("estimate", str(EXAMPLES / "estimate" / "lateral-1e-6.toml"), "--out", "{d}"),
    ("fuzz", "--method", "avo", "--family", "head-on", "--out", "{d}"),
    ("replay", "cx.toml", "--out", "{d}"),
    ("bench", "--json", "{f}"),
]


@pytest.mark.parametrize("argv", WRITING_VERBS, ids=lambda a: f"{a[0]}-{a[-2]}")
def test_every_writing_verb_checks_its_output_before_any_work(capsys, argv):
    t0 = time.perf_counter()
    unwritable = [a.format(d=UNWRITABLE / "avo-out", f=UNWRITABLE / "avo.json") for a in argv]
    refused(run_cli(capsys, *unwritable), "cannot write here")
    empty = [a.format(d="", f="") for a in argv]
    refused(run_cli(capsys, *empty), "empty path")
    assert time.perf_counter() - t0 < 10  # refused before the work (bench took 105 s)


def test_an_existing_file_is_refused_where_a_folder_or_a_new_file_is_expected(capsys, tmp_path):
    existing = tmp_path / "taken.json"
    existing.write_text("{}", encoding="utf-8")
    before = digest(existing)
    refused(run_cli(capsys, "run", "paper", "--out", str(existing)), "is a file")
    refused(run_cli(capsys, "bench", "--json", str(existing)), "already exists")
    spec = str(EXAMPLES / "gate" / "avo.toml")
    refused(run_cli(capsys, "gate", spec, "--json", str(tmp_path)), "is a folder")
    refused(run_cli(capsys, "gate", spec, "--junit", str(existing)), "already exists")
    assert digest(existing) == before
    refused(run_cli(capsys, "gate", spec, "--json", spec), "input")


@pytest.mark.slow
def test_run_into_an_earlier_run_needs_force_which_clears_it(capsys, tmp_path):
    out = tmp_path / "r"
    path = tmp_path / "s.toml"
    path.write_text(SCENARIO, encoding="utf-8")
    assert run_cli(capsys, "run", str(path), "--out", str(out), "--no-figures")[0] in (0, 1)
    (out / "old-figure.png").write_bytes(b"from an earlier run")
    refused(run_cli(capsys, "run", str(path), "--out", str(out), "--no-figures"), "--force")
    assert (out / "old-figure.png").exists()
    code, _, _ = run_cli(capsys, "run", str(path), "--out", str(out), "--no-figures", "--force")
    assert code in (0, 1) and not (out / "old-figure.png").exists()
    assert (out / "metrics.json").is_file()
    # a folder of another kind is never cleared, --force or not
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine", encoding="utf-8")
    refused(run_cli(capsys, "run", str(path), "--out", str(other), "--force"), "holds no run")
    assert (other / "notes.txt").read_text(encoding="utf-8") == "mine"


def test_report_refuses_a_folder_holding_another_campaign(capsys, tmp_path):
    a, b = tmp_path / "A", tmp_path / "B"
    for d in (a, b):
        d.mkdir()
        (d / "campaign.sqlite").write_bytes(b"")
    (b / "report.html").write_text("B's report", encoding="utf-8")
    refused(run_cli(capsys, "report", str(a), "--out", str(b)), "another campaign")
    refused(run_cli(capsys, "report", str(a), "--out", str(b), "--force"), "another campaign")
    assert (b / "report.html").read_text(encoding="utf-8") == "B's report"


def test_force_and_resume_together_are_refused(capsys, tmp_path):
    spec = str(EXAMPLES / "campaign.toml")
    refused(
        run_cli(capsys, "campaign", spec, "--out", str(tmp_path), "--force", "--resume"),
        "--force",
    )


def test_a_failed_atomic_write_leaves_no_temporary_file_and_the_target_unchanged(tmp_path):
    target = tmp_path / "taken"
    target.mkdir()  # os.replace of a file over a folder fails: a real failure, no mock
    with pytest.raises(OSError):
        atomic_write_text(target, "new text")
    assert target.is_dir() and list(tmp_path.iterdir()) == [target]


# ---------------------------------------------------------------- damaged stores, writers


@pytest.fixture(scope="module")
def finished_campaign(tmp_path_factory) -> Path:
    """A tiny finished campaign (2 episodes of straight, serial)."""
    d = tmp_path_factory.mktemp("campaign")
    spec = d / "c.toml"
    spec.write_text(
        campaign_text(seed=3, episodes=2),
        encoding="utf-8",
    )
    assert main(["campaign", str(spec), "--out", str(d / "out"), "--executor", "serial"]) == 0
    return d / "out"


def _copy(src: Path, dst: Path) -> Path:
    dst.mkdir()
    for f in src.iterdir():
        if f.is_file():
            (dst / f.name).write_bytes(f.read_bytes())
    return dst


def test_report_checks_the_store_integrity(capsys, tmp_path, finished_campaign):
    d = _copy(finished_campaign, tmp_path / "damaged")
    db = d / "campaign.sqlite"
    raw = bytearray(db.read_bytes())
    page = 4096  # SQLite's default page size; every page after the first gets a bad header
    for start in range(page, len(raw), page):
        raw[start : start + 8] = b"\xff" * 8
    db.write_bytes(bytes(raw))
    before = db.read_bytes()
    refused(run_cli(capsys, "report", str(d)), "campaign.sqlite")
    assert db.read_bytes() == before and not (d / "report.html").exists()
    unfinished = _copy(finished_campaign, tmp_path / "unfinished")
    with sqlite3.connect(unfinished / "campaign.sqlite") as conn:
        conn.execute("DELETE FROM meta WHERE key = 'finished_at'")
    refused(run_cli(capsys, "report", str(unfinished)), "did not finish")


def test_a_second_writer_is_refused_naming_the_holder(capsys, tmp_path, finished_campaign):
    d = _copy(finished_campaign, tmp_path / "c")
    spec = tmp_path / "c.toml"
    spec.write_text(
        campaign_text(seed=3, episodes=2),
        encoding="utf-8",
    )
    with WriterLock(d, "campaign"):
        err = refused(
            run_cli(capsys, "campaign", str(spec), "--out", str(d), "--resume"),
            "being written by pid",
        )
        assert str(os.getpid()) in err
        with pytest.raises(OutputLocked):
            WriterLock(d, "campaign")
    with WriterLock(d, "campaign"):  # released: the next writer may go
        pass


def test_a_killed_holder_releases_its_lock(tmp_path):
    code = (
        "import sys, time\n"
        "from avo_verify.outpaths import WriterLock\n"
        f"lock = WriterLock({str(tmp_path)!r}, 'campaign')\n"
        "print('held', flush=True)\n"
        "time.sleep(600)\n"
    )
    proc = subprocess.Popen([sys.executable, "-c", code], stdout=subprocess.PIPE, cwd=ROOT)
    try:
        assert proc.stdout is not None and proc.stdout.readline().strip() == b"held"
        with pytest.raises(OutputLocked, match=f"pid {proc.pid}"):
            WriterLock(tmp_path, "campaign")
    finally:
        proc.kill()
        proc.wait()
    with WriterLock(tmp_path, "campaign"):  # the kernel released it with the process
        assert (tmp_path / LOCK_NAME).is_file()


# ---------------------------------------------------------------- exchanged files


def _counterexample(tmp_path: Path, replay: str) -> Path:
    path = tmp_path / "cx.toml"
    path.write_text(SCENARIO + "[replay]\n" + textwrap.dedent(replay), encoding="utf-8")
    return path


def test_a_plugin_named_in_a_replay_file_is_imported_only_with_allow_plugins(
    capsys, tmp_path, monkeypatch
):
    marker = tmp_path / "imported"
    (tmp_path / "evil_plugin.py").write_text(
        f"from pathlib import Path\nPath({str(marker)!r}).write_text('ran')\n"
        "from avo_verify.guidance import StraightLine as Controller\n",
        encoding="utf-8",
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    cx = _counterexample(
        tmp_path, 'method = "evil_plugin:Controller"\nproperty = "no_collision"\nrobustness = 1.0\n'
    )
    before = digest(cx)
    err = refused(
        run_cli(capsys, "replay", str(cx), "--out", str(tmp_path / "o")),
        "replay.method",
        "--allow-plugins",
    )
    assert "evil_plugin:Controller" in err
    assert not marker.exists() and "evil_plugin" not in sys.modules
    _, _, err = run_cli(capsys, "replay", str(cx), "--out", str(tmp_path / "o2"), "--allow-plugins")
    assert marker.exists(), err  # asked for: imported (and run)
    assert digest(cx) == before


@pytest.mark.parametrize(
    ("replay", "key"),
    [
        ('params = ["a"]\n', "replay.params[0]"),
        ("params = 5\n", "replay.params"),
        ('inputs = "../outside.npy"\n', "replay.inputs"),
        ('inputs = "/etc/x.npy"\n', "replay.inputs"),
    ],
)
def test_malformed_replay_files_exit_2_with_their_key(capsys, tmp_path, replay, key):
    cx = _counterexample(
        tmp_path, 'method = "straight"\nproperty = "no_collision"\nrobustness = 1.0\n' + replay
    )
    refused(run_cli(capsys, "replay", str(cx), "--out", str(tmp_path / "o")), key)


SECRET = "root:x:0:0:secret-token-0123456789-abcdefghijklmnopqrstuvwxyz"


@pytest.mark.parametrize(
    "fuzz_json",
    [
        "not json at all " + SECRET,
        "[1, 2, 3]",
        '{"counterexamples": 5}',
        '{"counterexamples": [5]}',
        '{"counterexamples": [{"robustness": 1.0}]}',
        '{"counterexamples": [{"file": "../../../../../../etc/passwd"}]}',
        '{"counterexamples": [{"file": "/etc/passwd"}]}',
        '{"counterexamples": [{"file": "secret.toml"}]}',
        '{"counterexamples": [{"file": "ok.toml", "robustness": "abc"}]}',
    ],
)
def test_crafted_fuzz_json_files_exit_2_without_reading_outside(
    capsys, tmp_path, finished_campaign, fuzz_json
):
    fz = tmp_path / "fuzz"
    fz.mkdir()
    (fz / "fuzz.json").write_text(fuzz_json, encoding="utf-8")
    (fz / "secret.toml").write_text(SECRET + "\n", encoding="utf-8")  # not TOML
    (fz / "ok.toml").write_text("[replay]\nmethod = 'x'\n", encoding="utf-8")
    campaign = _copy(finished_campaign, tmp_path / "c")
    before = digest(campaign)
    err = refused(
        run_cli(
            capsys,
            "report",
            str(campaign),
            "--counterexamples",
            str(fz),
            "--out",
            str(tmp_path / "r"),
        )
    )
    assert "secret-token" not in err and "abcdefghij" not in err  # no content echoed
    assert digest(campaign) == before


def test_a_track_file_outside_is_not_echoed(capsys, tmp_path):
    secret = tmp_path / "private.txt"
    secret.write_text(SECRET + "\nsecond line\n", encoding="utf-8")
    scen = tmp_path / "sub" / "s.toml"
    scen.parent.mkdir()
    scen.write_text(
        SCENARIO + '[[tracks]]\nfile = "../private.txt"\nformat = "csv"\nradius = 0.3\n',
        encoding="utf-8",
    )
    err = refused(run_cli(capsys, "run", str(scen), "--out", str(tmp_path / "o")), "line 1")
    assert "abcdefghijklmnop" not in err and "second line" not in err


def test_control_characters_never_reach_the_terminal(capsys, tmp_path):
    evil = tmp_path / "evil\x1b[2J\x1b]0;title\x07.toml"
    evil.write_text("not = [toml", encoding="utf-8")
    err = refused(run_cli(capsys, "run", str(evil), "--out", str(tmp_path / "o")))
    assert "\x1b" not in err and "\x07" not in err and "\\x1b" in err


@given(st.text())
def test_markdown_cells_and_terminal_text_are_escaped(text):
    cell = for_markdown_cell(text)
    assert "\n" not in cell and "\r" not in cell
    assert all(cell[i - 1] == "\\" for i, c in enumerate(cell) if c == "|")
    term = for_terminal(text, newlines=False)
    assert not any(ord(c) < 0x20 or 0x7F <= ord(c) <= 0x9F for c in term)


# ---------------------------------------------------------------- track ids


def test_track_ids_are_exact_integers(tmp_path):
    f = tmp_path / "t.csv"
    f.write_text(
        "t,id,x,y\n0,9007199254740992,5,5\n1,9007199254740992,6,5\n"
        "0,9007199254740993,5,9\n1,9007199254740993,6,9\n0,1.0000000e+00,9,9\n1,1,9,8\n",
        encoding="utf-8",
    )
    ids = [t.id for t in read_track_file(f, "csv", radius=0.3)]
    assert ids == [1, 9007199254740992, 9007199254740993]
    out = tmp_path / "s.toml"
    import_tracks(f, "csv", out, start=(-30.0, 0.0), goal=(30.0, 0.0))
    assert tomllib.loads(out.read_text(encoding="utf-8"))["tracks"][0]["ids"] == ids
    big = tmp_path / "big.csv"
    big.write_text("t,id,x,y\n0,99999999999999999999999,5,5\n", encoding="utf-8")
    with pytest.raises(InputError, match="outside the signed 64-bit range"):
        read_track_file(big, "csv", radius=0.3)
    for bad in ("1.5", "1e400", "nan", "0x10", "9" * 300):
        g = tmp_path / "bad.csv"
        g.write_text(f"t,id,x,y\n0,{bad},5,5\n", encoding="utf-8")
        with pytest.raises(InputError, match="line 2") as err:
            read_track_file(g, "csv", radius=0.3)
        assert len(str(err.value)) < 200


# ---------------------------------------------------------------- estimate, crude


@pytest.mark.slow
def test_crude_estimate_without_failure_writes_its_report(capsys, tmp_path):
    (tmp_path / "lateral-offset.toml").write_bytes(
        (EXAMPLES / "estimate" / "lateral-offset.toml").read_bytes()
    )
    spec = tmp_path / "e.toml"
    spec.write_text(
        '[estimate]\nmethod = "straight"\nscenario = "lateral-offset.toml"\n'
        'property = "min_separation"\nseed = 5\nbudget = 200\nconfidence = 0.95\n'
        'algorithm = "crude"\n[perturb]\nobstacle_position_sigma = 3.0\n',
        encoding="utf-8",
    )
    code, _, err = run_cli(capsys, "estimate", str(spec), "--out", str(tmp_path / "o"))
    assert code == 0 and "Traceback" not in err, err
    doc = json.loads((tmp_path / "o" / "estimate.json").read_text(encoding="utf-8"))
    assert doc["failures_found"] == 0 and doc["probability"] == 0
    assert (tmp_path / "o" / "report.md").is_file() and (tmp_path / "o" / "report.html").is_file()


# ---------------------------------------------------------------- processes and memory


def _env() -> dict[str, str]:
    env = dict(os.environ)
    env.pop("CI", None)
    env["PYTHONPATH"] = str(ROOT) + os.pathsep + env.get("PYTHONPATH", "")
    return env


@pytest.mark.slow
def test_workers_die_with_a_killed_parent(tmp_path):
    from kill_run import held_env

    spec = tmp_path / "c.toml"
    spec.write_text(
        campaign_text(seed=1, episodes=64),
        encoding="utf-8",
    )
    env = held_env(0, tmp_path / "never") | {"PYTHONPATH": _env()["PYTHONPATH"]}
    opts = ["--executor", "local", "--workers", "2", "--chunk-size", "16"]
    cmd = [
        sys.executable,
        "-m",
        "avo_verify.cli",
        "campaign",
        str(spec),
        "--out",
        str(tmp_path / "o"),
    ]
    cmd += opts
    proc = subprocess.Popen(cmd, env=env, cwd=tmp_path, stderr=subprocess.DEVNULL)
    parent = psutil.Process(proc.pid)
    try:
        deadline = time.monotonic() + 120
        children: list[psutil.Process] = []
        while time.monotonic() < deadline and len(children) < 2:  # the two workers
            children = parent.children(recursive=True)
            time.sleep(0.1)  # polling interval
        assert len(children) >= 2, "the pool never started"
        time.sleep(1.0)  # let the pool settle: the resource tracker is listed too
        children = parent.children(recursive=True)
    finally:
        os.kill(proc.pid, signal.SIGKILL)  # the parent only, not its group
        proc.wait()
    _, alive = psutil.wait_procs(children, timeout=10)
    for p in alive:  # clean up before failing
        p.kill()
    assert not alive, f"left behind: {[p.pid for p in alive]}"


@pytest.mark.slow
def test_a_huge_campaign_runs_in_bounded_memory_with_progress(tmp_path):
    """Twenty million episodes: its final summary fits this machine (8 GB at most), and while it
    runs the parent's memory stays flat (tasks are generated lazily)."""
    spec = tmp_path / "c.toml"
    spec.write_text(
        campaign_text(seed=1, episodes=20_000_000),
        encoding="utf-8",
    )
    from kill_run import stored_rows

    db = tmp_path / "o" / "campaign.sqlite"
    master, slave = pty.openpty()  # a terminal for stderr: the progress bar is shown
    opts = ["--executor", "local", "--workers", "1", "--chunk-size", "64"]
    cmd = [
        sys.executable,
        "-m",
        "avo_verify.cli",
        "campaign",
        str(spec),
        "--out",
        str(tmp_path / "o"),
    ]
    cmd += opts
    proc = subprocess.Popen(
        cmd,
        env=_env() | {"COLUMNS": "200"},  # room for the full count
        cwd=tmp_path,
        stdout=subprocess.DEVNULL,
        stderr=slave,
        start_new_session=True,
    )
    os.close(slave)
    shown = b""
    rss: list[float] = []
    try:
        parent = psutil.Process(proc.pid)
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline and stored_rows(db) < 64:  # the first chunk stored
            shown += _read(master)
            assert proc.poll() is None, shown.decode(errors="replace")
        assert stored_rows(db) >= 64 and b"/20000000" in shown, shown.decode(errors="replace")
        end = time.monotonic() + 6.0
        while time.monotonic() < end:  # six seconds of running, RSS sampled every 0.25 s
            t = time.monotonic() + 0.25
            while time.monotonic() < t:
                shown += _read(master, max(t - time.monotonic(), 0.0))
            rss.append(parent.memory_info().rss / 2**20)
    finally:
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        os.close(master)
    # the listing of 10^9 tasks grew ~80 MB/s before the first episode; now a few chunks
    # are in flight whatever the episode count: the parent stays flat while rows are stored
    assert max(rss) < 400, rss
    assert max(rss[8:]) - rss[8] < 25, rss
    assert b"episodes/s" in shown


def _read(fd: int, wait: float = 0.2) -> bytes:
    """What the pseudo-terminal ``fd`` has within ``wait`` s (b"" if nothing)."""
    ready, _, _ = select.select([fd], [], [], wait)
    if not ready:
        return b""
    try:
        return os.read(fd, 65536)
    except OSError:
        return b""


def test_fuzz_corpus_that_is_a_file_is_refused_before_the_search(capsys, tmp_path):
    corpus = tmp_path / "corpus"
    corpus.write_text("not a folder", encoding="utf-8")
    argv = ["fuzz", "--method", "avo", "--family", "head-on", "--corpus", str(corpus)]
    refused(run_cli(capsys, *argv, "--out", str(tmp_path / "o")), "--corpus", "is a file")
    assert corpus.read_text(encoding="utf-8") == "not a folder"


def test_a_description_with_newlines_and_pipes_keeps_the_markdown_table(capsys, tmp_path):
    scen = tmp_path / "s.toml"
    injected = 'description = "first\\n| injected | row |\\n\\u001b[2J"\n'
    scen.write_text(injected + SCENARIO.replace('name = "hostile"\n', 'name = "a|b"\n'))
    spec = tmp_path / "c.toml"
    spec.write_text(campaign_text(seed=1, episodes=2).replace('"paper"', '"s.toml"'))
    out = tmp_path / "o"
    assert run_cli(capsys, "campaign", str(spec), "--out", str(out), "--executor", "serial")[0] == 0
    code, stdout, err = run_cli(capsys, "report", str(out))
    assert code == 0, err
    md = (out / "report.md").read_text(encoding="utf-8")
    assert "\x1b" not in md and "\x1b" not in stdout
    assert not any(line.startswith("| injected") for line in md.splitlines())
    row = next(line for line in md.splitlines() if line.startswith("| scenario description |"))
    assert "first<br>\\| injected \\| row \\|<br>" in row


class _Enough(Exception):
    """Raised by a ``done`` callback to stop a run."""


@pytest.mark.parametrize("kind", ["serial", "local"])
def test_the_executor_pulls_tasks_lazily_a_window_at_a_time(kind):
    from avo_verify.campaign.executors import Executor

    pulled = 0

    def endless():
        nonlocal pulled
        while True:
            pulled += 1
            yield (2, pulled % 7)

    got: list[int] = []

    def done(res: int) -> None:
        got.append(res)
        if len(got) == 20:
            raise _Enough

    with Executor(kind, 1) as ex, pytest.raises(_Enough):
        ex.run(pow, endless(), done)
    assert len(got) == 20 and all(r in {2**k for k in range(7)} for r in got)
    assert pulled <= 20 + ex.window()  # never the whole (endless) list


def test_progress_off_a_terminal_is_a_plain_line_now_and_then():
    import io

    from avo_verify.campaign.progress import PLAIN_INTERVAL_S, ProgressBar

    log = io.StringIO()  # not a terminal: no bar, plain lines
    bar = ProgressBar(10**9, 64, None, log, plain_interval_s=0.0)
    bar.advance(64)
    bar.advance(64)
    bar.close()
    lines = log.getvalue().splitlines()
    assert len(lines) == 2 and lines[1].startswith("campaign: 192/1000000000 episodes, ")
    assert "episodes/s, about" in lines[1] and "\x1b" not in log.getvalue()
    quiet = io.StringIO()
    ProgressBar(10**9, 0, None, quiet).advance(5)  # before the first interval: silent
    ProgressBar(10**9, 0, False, quiet, plain_interval_s=0.0).advance(5)  # asked off: silent
    assert quiet.getvalue() == "" and PLAIN_INTERVAL_S >= 10


def test_a_billion_episode_campaign_is_refused_before_anything_runs(tmp_path):
    """Its final summary could not fit in memory: exit 2 naming the key, nothing written."""
    spec = tmp_path / "c.toml"
    spec.write_text(campaign_text(seed=1, episodes=1_000_000_000), encoding="utf-8")
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "avo_verify.cli",
            "campaign",
            str(spec),
            "--out",
            str(tmp_path / "o"),
        ],
        env=_env(),
        cwd=tmp_path,
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert r.returncode == 2 and "Traceback" not in r.stderr
    assert "campaign.episodes" in r.stderr and "GB" in r.stderr
    assert not (tmp_path / "o").exists()
