"""No traceback for any scenario the schema accepts: whole scenario files drawn from the schema
(its edges included) through ``run``, ``campaign``, ``compare``, ``gate``, ``fuzz`` and
``replay`` of the real CLI.

Each command must end with exit 0 or 1 and write its files, or with exit 2 and a named error
(``avo-verify CMD: error: ...``) on stderr; never a traceback. The edges are pinned with
``@example``: no obstacle at all, a static obstacle, an obstacle faster than the rover, a start
inside the goal region, a step so coarse that one step's closing motion exceeds the safety
distance (the CLI warns on stderr) and the longest ``t_max`` the schema accepts
(:data:`avo_verify.scenario.MAX_STEPS` steps).
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest
import tomli_w
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

from avo_verify.cli import main
from avo_verify.scenario import MAX_STEPS, ScenarioError, parse_scenario

CHEAP = ("avo", "straight", "vo", "avo-paper", "vo-single", "orca")
COSTLY = ("mpc", "cbf")  # one real solver run each, on the pinned edges only

finite = st.floats(-60.0, 60.0, allow_nan=False, allow_infinity=False)


@st.composite
def obstacle(draw, rover_speed: float) -> dict[str, Any]:
    kind = draw(st.sampled_from(["static", "slow", "fast"]))
    speed = {
        "static": 0.0,
        "slow": draw(st.floats(0.0, rover_speed)),
        "fast": draw(st.floats(rover_speed * 1.01, rover_speed * 5.0)),
    }[kind]
    return {
        "position": [draw(finite), draw(finite)],
        "heading_deg": draw(st.floats(-720.0, 720.0)),
        "speed": speed,
        "radius": draw(st.floats(0.0, 3.0)),
    }


@st.composite
def scenario_doc(draw) -> dict[str, Any]:
    """A scenario document the schema accepts (drawn, then validated by the real parser)."""
    speed = draw(st.floats(0.01, 2.0))
    rover: dict[str, Any] = {
        "position": [draw(finite), draw(finite)],
        "heading_deg": draw(st.floats(-720.0, 720.0)),
        "speed": speed,
        "c": draw(st.floats(0.01, 5.0)),
        "radius": draw(st.floats(0.0, 2.0)),
    }
    if draw(st.booleans()):
        rover["omega_max"] = draw(st.floats(0.01, 2.0))
    dt = draw(st.floats(0.1, 30.0))
    steps = draw(st.integers(1, 300))
    doc = {
        "rover": rover,
        "goal": {"position": [draw(finite), draw(finite)], "radius": draw(st.floats(0.1, 5.0))},
        "safety": {"min_separation": draw(st.floats(0.0, 8.0))},
        "sim": {"dt": dt, "t_max": dt * steps},
        "obstacles": draw(st.lists(obstacle(speed), max_size=3)),
    }
    try:
        parse_scenario(doc)
    except ScenarioError:
        # an obstacle drawn on top of the rover: move it out to exactly touching + 1 m
        for o in doc["obstacles"]:
            d = math.dist(o["position"], rover["position"])
            need = o["radius"] + rover["radius"] + 1.0
            if d < need:
                o["position"] = [rover["position"][0] + need, rover["position"][1]]
        parse_scenario(doc)
    return doc


BASE: dict[str, Any] = {
    "rover": {"position": [0.0, 0.0], "heading_deg": 0.0, "speed": 0.5, "c": 0.5, "radius": 1.0},
    "goal": {"position": [30.0, 0.0], "radius": 1.0},
    "safety": {"min_separation": 3.0},
    "sim": {"dt": 1.0, "t_max": 150.0},
}


def _with(**tables: Any) -> dict[str, Any]:
    doc = json.loads(json.dumps(BASE))
    for k, v in tables.items():
        doc[k] = {**doc[k], **v} if isinstance(v, dict) else v
    return doc


def _obs(x: float, y: float, heading: float, speed: float) -> dict[str, Any]:
    return {"position": [x, y], "heading_deg": heading, "speed": speed, "radius": 1.0}


NO_OBSTACLE = _with()
STATIC = _with(obstacles=[_obs(15.0, 0.5, 0.0, 0.0)])
FASTER = _with(obstacles=[_obs(40.0, 0.0, 180.0, 2.0)])
IN_GOAL = _with(goal={"position": [0.3, 0.0]}, obstacles=[_obs(15.0, 0.5, 0.0, 0.0)])
IN_GOAL_ALONE = _with(goal={"position": [0.3, 0.0]})
COARSE = _with(sim={"dt": 10.0, "t_max": 150.0}, obstacles=[_obs(30.0, 0.0, 180.0, 0.5)])
LONGEST = _with(
    goal={"position": [10.0, 0.0]},
    sim={"dt": 1.0, "t_max": float(MAX_STEPS)},
    obstacles=[_obs(5.0, 8.0, -90.0, 0.1)],
)


def _cli(argv: list[str], capsys) -> tuple[int, str, str]:
    code = main(argv)
    out, err = capsys.readouterr()
    assert "Traceback" not in err, err
    assert code in (0, 1, 2), (argv, code, err)
    if code == 2:
        assert f"avo-verify {argv[0]}: error: " in err, (argv, err)
    return code, out, err


def _run_everything(doc: dict[str, Any], d: Path, capsys, methods: tuple[str, ...]) -> None:
    d.mkdir(parents=True)
    sc_path = d / "scenario.toml"
    sc_path.write_text(tomli_w.dumps(doc))
    scenario = parse_scenario(doc)
    ms = list(methods)

    # run: every method given, its files
    for m in ms:
        code, out, _ = _cli(
            ["run", str(sc_path), "--method", m, "--out", str(d / f"run-{m}")], capsys
        )
        assert code in (0, 1)
        metrics = json.loads((d / f"run-{m}" / "metrics.json").read_text())
        assert (d / f"run-{m}" / "trajectory.csv").is_file()
        assert (d / f"run-{m}" / "fig4_paths.png").is_file()
        if not scenario.obstacles:
            assert metrics["min_separation"] is None  # +inf, written as null ...
            assert "min_separation" in metrics["notes"][0]  # ... and said so
        assert out.strip().splitlines()[-1].startswith("  wrote ")

    # campaign: noisy episodes of every method, its files
    spec = {
        "campaign": {"seed": 3, "episodes": 3, "methods": ms, "scenario": str(sc_path)},
        "noise": {"position_sigma": 0.3, "detection_probability": 0.8},
        "perturb": {"obstacle_position_sigma": 0.5, "rover_heading_sigma_deg": 2.0},
    }
    (d / "campaign.toml").write_text(tomli_w.dumps(spec))
    argv = ["campaign", str(d / "campaign.toml"), "--executor", "serial", "--out", str(d / "c")]
    code, _, _ = _cli(argv, capsys)
    assert code == 0
    for f in ("campaign.sqlite", "episodes.csv", "summary.json"):
        assert (d / "c" / f).is_file()
    json.loads((d / "c" / "summary.json").read_text())

    # compare: the report of the same
    argv = ["compare", str(sc_path), "--methods", ",".join(ms), "--episodes", "2"]
    code, out, _ = _cli([*argv, "--executor", "serial", "--out", str(d / "cmp")], capsys)
    assert code == 0
    for f in ("report.html", "report.md", "summary.json"):
        assert (d / "cmp" / f).is_file()
    if not scenario.obstacles:  # every reader states the +inf separation
        summary = json.loads((d / "cmp" / "summary.json").read_text())
        assert all(s["min_separation"]["no_obstacle"] == 2 for s in summary["methods"].values())
        assert "+inf (no obstacle)" in (d / "cmp" / "report.md").read_text()
    assert out.strip().splitlines()[-1] == f"wrote {d / 'cmp' / 'report.html'}"

    # gate: every kind of requirement on this scenario
    gate = {
        "gate": {
            "controller": ms[0],
            "seed": 1,
            "confidence": 0.9,
            "executor": "serial",
            "scenario": [{"scenario": str(sc_path), "episodes": 3}],
        },
        "noise": {"position_sigma": 0.2},
        "requirement": [
            {"property": "min_separation", "max_violation_rate": 0.9},
            {"property": "no_collision", "max_violation_rate": 0.9},
            {"min_success_rate": 0.1},
            {"min_separation_at_least": 1.0},
            {"max_solver_failure_rate": 0.9},
            {"max_step_us_p99": 1e9},
        ],
    }
    (d / "gate.toml").write_text(tomli_w.dumps(gate))
    argv = ["gate", str(d / "gate.toml"), "--json", str(d / "gate.json")]
    code, _, _ = _cli([*argv, "--junit", str(d / "gate.xml")], capsys)
    assert code in (0, 1)
    verdict = json.loads((d / "gate.json").read_text())
    assert verdict and (d / "gate.xml").is_file()

    # fuzz: the scenario as a corpus file, replayed first; then replay it alone
    corpus = d / "corpus"
    corpus.mkdir()
    cx = {**doc, "replay": {"method": ms[0], "property": "min_separation", "robustness": -1.0}}
    (corpus / "drawn.toml").write_text(tomli_w.dumps(cx))
    argv = [
        "fuzz",
        "--method",
        ms[0],
        "--family",
        "head-on",
        "--budget",
        "4",
        "--strategy",
        "random",
        "--corpus",
    ]
    code, _, _ = _cli([*argv, str(corpus), "--out", str(d / "fz"), "--shrink-budget", "8"], capsys)
    assert code in (0, 1)
    assert (d / "fz" / "fuzz.json").is_file()
    code, _, _ = _cli(["replay", str(corpus / "drawn.toml"), "--out", str(d / "rp")], capsys)
    assert code in (0, 1)
    assert (d / "rp" / "metrics.json").is_file()


@settings(
    max_examples=4,
    deadline=None,
    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
)
@pytest.mark.slow
@example(doc=NO_OBSTACLE)
@example(doc=STATIC)
@example(doc=FASTER)
@example(doc=IN_GOAL)
@example(doc=IN_GOAL_ALONE)
@example(doc=COARSE)
@example(doc=LONGEST)
@given(doc=scenario_doc())
def test_every_command_on_any_accepted_scenario(doc, tmp_path_factory, capsys):
    d = tmp_path_factory.mktemp("schema") / "case"
    _run_everything(doc, d, capsys, ("avo", "straight"))


@pytest.mark.slow
def test_the_solver_methods_on_the_edges(tmp_path, capsys):
    # one real MPC / CBF-QP / ORCA / VO run on each pinned edge (the costly methods once)
    for i, doc in enumerate((NO_OBSTACLE, STATIC, FASTER, IN_GOAL, COARSE)):
        sc = tmp_path / f"s{i}.toml"
        sc.write_text(tomli_w.dumps(doc))
        for m in (*COSTLY, *CHEAP[2:]):
            code, _, _ = _cli(
                ["run", str(sc), "--method", m, "--out", str(tmp_path / f"{i}{m}")], capsys
            )
            assert code in (0, 1)
    spec = {
        "campaign": {
            "seed": 0,
            "episodes": 2,
            "methods": list(COSTLY),
            "scenario": str(tmp_path / "s0.toml"),
        },
        "noise": {"position_sigma": 0.3},
    }
    (tmp_path / "c.toml").write_text(tomli_w.dumps(spec))
    code, _, _ = _cli(
        [
            "compare",
            str(tmp_path / "c.toml"),
            "--executor",
            "serial",
            "--out",
            str(tmp_path / "cmp"),
        ],
        capsys,
    )
    assert code == 0


def test_a_coarse_step_is_warned_about_on_stderr(tmp_path, capsys):
    sc = tmp_path / "coarse.toml"
    sc.write_text(tomli_w.dumps(COARSE))
    code, _, err = _cli(
        ["run", str(sc), "--method", "straight", "--out", str(tmp_path / "o")], capsys
    )
    assert code in (0, 1)
    assert f"avo-verify run: warning: {sc}: sim.dt: " in err
    assert "more than safety.min_separation" in err
    fine = tmp_path / "fine.toml"
    fine.write_text(tomli_w.dumps(STATIC))
    _, _, err = _cli(
        ["run", str(fine), "--method", "straight", "--out", str(tmp_path / "p")], capsys
    )
    assert "warning" not in err


def test_more_steps_than_the_schema_limit_is_a_named_error(tmp_path, capsys):
    sc = tmp_path / "long.toml"
    sc.write_text(tomli_w.dumps(_with(sim={"dt": 1.0, "t_max": float(MAX_STEPS) + 1.0})))
    code, _, err = _cli(["run", str(sc), "--out", str(tmp_path / "o")], capsys)
    assert code == 2
    assert f"{sc}: sim.t_max: " in err and f"{MAX_STEPS}" in err


@pytest.mark.slow
def test_no_traceback_in_real_processes(tmp_path):
    # the console script itself, in fresh processes, on the edges that once raised
    for name, doc in (("none", NO_OBSTACLE), ("alone", IN_GOAL_ALONE), ("long", LONGEST)):
        sc = tmp_path / f"{name}.toml"
        sc.write_text(tomli_w.dumps(doc))
        for argv in (
            ["run", str(sc), "--method", "avo", "--out", str(tmp_path / f"r-{name}")],
            ["compare", str(sc), "--methods", "avo,straight", "--episodes", "2",
             "--executor", "serial", "--out", str(tmp_path / f"c-{name}")],
        ):  # fmt: skip
            r = subprocess.run(
                [sys.executable, "-m", "avo_verify.cli", *argv],
                capture_output=True,
                text=True,
                timeout=600,
                check=False,
            )
            assert "Traceback" not in r.stderr, r.stderr
            assert r.returncode in (0, 1), (argv, r.returncode, r.stderr)
