"""End to end: the ``avo-verify`` command line."""

from __future__ import annotations

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest

from avo_verify.cli import main
from avo_verify.scenario import BUILTIN_SCENARIOS, load_scenario

CORE_METHODS = ["avo", "avo-paper", "vo", "vo-single", "straight"]
ROOT = Path(__file__).resolve().parents[1]


def run_cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "avo_verify.cli", *args],
        capture_output=True,
        text=True,
        cwd=ROOT,
        check=False,
    )


@pytest.mark.slow
@pytest.mark.parametrize("scenario", BUILTIN_SCENARIOS)
@pytest.mark.parametrize("method", CORE_METHODS)
def test_run_every_builtin_and_method(tmp_path, scenario, method):
    out = tmp_path / "out"
    code = main(["run", scenario, "--method", method, "--out", str(out), "--no-figures"])
    metrics = json.loads((out / "metrics.json").read_text())
    for key in (
        "min_separation",
        "min_separation_time",
        "collided",
        "violated",
        "reached_goal",
        "time_to_goal",
        "path_length",
        "mode_switches",
    ):
        assert key in metrics
    props = metrics["properties"]
    assert code == (0 if all(p["holds"] for p in props.values()) else 1)
    assert props["min_separation"]["holds"] == (not metrics["violated"])
    with (out / "trajectory.csv").open() as fh:
        rows = list(csv.DictReader(fh))
    n_obs = len(metrics["scenario"].get("obstacles", []))
    for col in ["t", "x", "y", "psi", "tau"] + [f"obs{i}_{a}" for i in range(n_obs) for a in "xy"]:
        assert col in rows[0]
    # the CSV is the trajectory the metrics came from: its sampled distances bound the minimum
    if n_obs:
        sampled = min(float(r[f"obs{i}_dist"]) for r in rows for i in range(n_obs))
        assert metrics["min_separation"] <= sampled + 1e-9
    assert float(rows[0]["t"]) == 0.0


@pytest.mark.slow
def test_run_writes_the_three_figures(tmp_path):
    code = main(["run", "paper", "--method", "avo", "--out", str(tmp_path)])
    assert code == 0
    for name in ("fig4_paths.png", "fig5_distances.png", "fig6_heading.png"):
        data = (tmp_path / name).read_bytes()
        assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 10_000


def test_run_exit_code_1_when_a_property_is_violated(tmp_path):
    assert (
        main(["run", "paper", "--method", "straight", "--out", str(tmp_path), "--no-figures"]) == 1
    )
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["collided"] and m["properties"]["no_collision"]["robustness"] < 0


def test_run_accepts_a_file(tmp_path):
    out = tmp_path / "o"
    assert (
        main(["run", str(ROOT / "examples" / "paper.toml"), "--out", str(out), "--no-figures"]) == 0
    )
    m = json.loads((out / "metrics.json").read_text())
    assert load_scenario(ROOT / "examples" / "paper.toml").name == m["scenario"]["name"]


BAD = {
    "unknown key": (
        "[rover]\nposition=[0.0,0.0]\nheading_deg=0.0\nspeed=1.0\nc=1.0\nradius=1.0\nfoo=1\n",
        "rover.foo",
    ),
    "not toml": ("[rover\n", "not valid TOML"),
    "missing table": ("name = 'x'\n", "[rover]"),
}


@pytest.mark.parametrize("kind", sorted(BAD))
def test_bad_file_exits_2_without_traceback(tmp_path, kind):
    text, needle = BAD[kind]
    p = tmp_path / "bad.toml"
    p.write_text(text)
    r = run_cli("run", str(p), "--out", str(tmp_path / "o"))
    assert r.returncode == 2
    assert str(p) in r.stderr and needle in r.stderr
    assert "Traceback" not in r.stderr + r.stdout


def test_every_bad_value_kind_exits_2(tmp_path):
    good = (ROOT / "examples" / "paper.toml").read_text()
    cases = {
        "speed = 0.044444444444444446": "speed = -1.0",
        "min_separation = 5.0": "min_separation = nan",
        "dt = 1.0": "dt = 0.0",
        "position = [18.0, 11.25]": "position = [0.5, 0.5]",
        "radius = 1.5": "radius = 'big'",
    }
    for old, new in cases.items():
        p = tmp_path / "bad.toml"
        p.write_text(good.replace(old, new, 1))
        assert main(["run", str(p), "--out", str(tmp_path / "o"), "--no-figures"]) == 2, new


def test_unknown_method_and_scenario_exit_2(tmp_path, capsys):
    assert main(["run", "paper", "--method", "nope", "--out", str(tmp_path)]) == 2
    assert "unknown method 'nope'" in capsys.readouterr().err
    assert main(["run", "nowhere", "--out", str(tmp_path)]) == 2
    assert "not a built-in scenario" in capsys.readouterr().err


def test_usage_errors_exit_2():
    r = run_cli("run")
    assert r.returncode == 2
    r = run_cli()
    assert r.returncode == 2


def test_help_imports_no_solver_and_no_compiler():
    code = (
        "import sys\n"
        "from avo_verify.cli import main\n"
        "try:\n    main(['--help'])\nexcept SystemExit:\n    pass\n"
        "heavy = ('casadi', 'cvxpy', 'numba', 'pyrvo', 'matplotlib', 'scipy')\n"
        "print([m for m in heavy if m in sys.modules])\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert r.stdout.strip().splitlines()[-1] == "[]"


def test_scenarios_and_methods_lists(capsys):
    assert main(["scenarios"]) == 0
    out = capsys.readouterr().out
    for name in BUILTIN_SCENARIOS:
        assert name in out
    assert main(["methods"]) == 0
    assert "avo-paper" in capsys.readouterr().out


EXAMPLES = ROOT / "examples"


@pytest.mark.slow
@pytest.mark.parametrize("attr", ["keep_right", "KeepRight", "BatchedKeepRight"])
def test_example_user_controller_runs_from_the_cli(tmp_path, attr, monkeypatch):
    monkeypatch.syspath_prepend(str(EXAMPLES))
    code = main(
        [
            "run",
            "crossing",
            "--method",
            f"user_controller:{attr}",
            "--out",
            str(tmp_path),
            "--no-figures",
        ]
    )
    m = json.loads((tmp_path / "metrics.json").read_text())
    assert m["reached_goal"]
    assert code in (0, 1)


def test_the_three_forms_of_the_example_agree(tmp_path, monkeypatch):
    monkeypatch.syspath_prepend(str(EXAMPLES))
    seps = []
    for attr in ("keep_right", "KeepRight", "BatchedKeepRight"):
        main(
            [
                "run",
                "crossing",
                "--method",
                f"user_controller:{attr}",
                "--out",
                str(tmp_path / attr),
                "--no-figures",
            ]
        )
        seps.append(json.loads((tmp_path / attr / "metrics.json").read_text())["min_separation"])
    assert seps[0] == pytest.approx(seps[1]) == pytest.approx(seps[2])


@pytest.mark.slow
@pytest.mark.parametrize(
    ("body", "needle"),
    [
        ("def f(obs):\n    return float('nan')\n", "non-finite"),
        ("def f(obs):\n    return [1.0, 2.0]\n", "expected one float"),
        ("def f(obs):\n    raise RuntimeError('boom')\n", "boom"),
        ("import no_such_dependency_xyz\ndef f(obs):\n    return 0.0\n", "cannot import"),
    ],
)
def test_broken_plugins_exit_2_naming_the_plugin(tmp_path, body, needle):
    (tmp_path / "broken_plugin.py").write_text(body)
    r = subprocess.run(
        [
            sys.executable,
            "-m",
            "avo_verify.cli",
            "run",
            "crossing",
            "--method",
            "broken_plugin:f",
            "--out",
            str(tmp_path / "o"),
            "--no-figures",
        ],
        capture_output=True,
        text=True,
        cwd=tmp_path,
        check=False,
        env={**__import__("os").environ, "PYTHONPATH": str(tmp_path)},
    )
    assert r.returncode == 2, r.stderr
    assert "broken_plugin:f" in r.stderr and needle in r.stderr
    assert "Traceback" not in r.stderr
