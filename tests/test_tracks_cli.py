"""End to end with recorded tracks: ``import``, then ``run``, ``campaign``, ``compare``,
``gate``, ``fuzz``; bad track files exit 2 naming the file and the line."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from avo_verify.cli import main
from avo_verify.scenario import load_scenario, resolve_scenario


def _walkers_csv(path: Path) -> Path:
    """The built-in crowd's walkers as a CSV track file (with a radius column)."""
    rows = ["t,id,x,y,radius"]
    for tr in resolve_scenario("crowd").tracks:
        rows += [f"{t!r},{tr.id},{x!r},{y!r},0.25" for t, (x, y) in zip(tr.t, tr.xy, strict=True)]
    path.write_text("\n".join(rows) + "\n", encoding="utf-8")
    return path


def _import(src: Path, out: Path, *extra: str, goal: tuple[str, str] = ("12", "0")) -> int:
    """``avo-verify import SRC --format csv --start 0 0 --goal X Y [extra] --out OUT``."""
    args = ["import", str(src), "--format", "csv", "--start", "0", "0", "--goal", *goal]
    return main([*args, *extra, "--out", str(out)])


@pytest.fixture
def imported(tmp_path) -> Path:
    src = _walkers_csv(tmp_path / "walkers.csv")
    out = tmp_path / "sc.toml"
    code = _import(src, out, "--speed", "0.8")
    assert code == 0
    return out


def test_import_csv_writes_a_scenario_that_references_the_file(imported, capsys) -> None:
    sc = load_scenario(imported)
    assert len(sc.tracks) == 5 and all(t.radius == 0.25 for t in sc.tracks)  # the column wins
    assert 'file = "walkers.csv"' in imported.read_text()
    assert sc.sim.dt == 0.4 and sc.rover.heading_deg == 0.0 and sc.goal.position == (12.0, 0.0)


def test_import_eth_ucy_with_the_rover_from_a_track(tmp_path) -> None:
    src = Path(__file__).resolve().parents[1] / "avo_verify/data/tracks/crowd-synthetic.txt"
    out = tmp_path / "sub" / "sc.toml"
    out.parent.mkdir()
    args = ["import", str(src), "--format", "eth-ucy", "--frame-dt", "0.04", "--rover-from", "1"]
    assert main([*args, "--out", str(out)]) == 0
    sc = load_scenario(out)
    assert [t.id for t in sc.tracks] == [2, 3, 4, 5]  # the rover's id is not an obstacle
    assert sc.rover.position == (14.0, 0.4) and sc.rover.heading_deg == 180.0
    assert sc.rover.speed == pytest.approx(1.2)  # walker 1's mean speed
    assert sc.goal.position == resolve_scenario("crowd").tracks[0].xy[-1]


@pytest.mark.slow
def test_run_campaign_compare_on_an_imported_scenario(imported, tmp_path) -> None:
    assert main(["run", str(imported), "--method", "avo", "--out", str(tmp_path / "run")]) in (0, 1)
    m = json.loads((tmp_path / "run" / "metrics.json").read_text())
    assert len(m["scenario"]["tracks"]) == 5 and (tmp_path / "run" / "fig4_paths.png").is_file()
    spec = tmp_path / "camp.toml"
    spec.write_text(
        '[campaign]\nseed = 3\nepisodes = 12\nmethods = ["avo", "straight"]\nscenario = "sc.toml"\n'
        "[noise]\nposition_sigma = 0.05\n"
        "[perturb]\nobstacle_position_sigma = 0.3\nobstacle_heading_sigma_deg = 5.0\n"
        "obstacle_speed_sigma = 0.1\n",
        encoding="utf-8",
    )
    camp = tmp_path / "camp"
    assert main(["campaign", str(spec), "--out", str(camp), "--executor", "serial"]) == 0
    summary = json.loads((camp / "summary.json").read_text())
    assert summary["methods"]["avo"]["episodes"] == 12
    rows = (camp / "episodes.csv").read_text().splitlines()
    assert len(rows) == 1 + 2 * 12 and "obs4_min_separation" in rows[0]
    cmp_ = tmp_path / "cmp"
    code = main(
        [
            "compare",
            str(imported),
            "--methods",
            "avo,straight",
            "--episodes",
            "6",
            "--workers",
            "1",
            "--out",
            str(cmp_),
        ]
    )
    assert code == 0 and (cmp_ / "report.md").is_file() and (cmp_ / "figures" / "scenario.png")


@pytest.mark.slow
def test_gate_and_fuzz_with_tracks(imported, tmp_path) -> None:
    spec = tmp_path / "gate.toml"
    spec.write_text(
        '[gate]\ncontroller = "avo"\nseed = 0\nexecutor = "serial"\n'
        '[[gate.scenario]]\nscenario = "sc.toml"\nepisodes = 10\n'
        '[[gate.scenario]]\nfamily = "recorded-track"\nepisodes = 6\n'
        '[fuzz]\nfamily = "recorded-track"\nbudget = 6\nproperty = "min_separation"\n'
        'strategy = "random"\n'
        "[[requirement]]\nmin_separation_at_least = 0.01\n",
        encoding="utf-8",
    )
    out = tmp_path / "gate.json"
    assert main(["gate", str(spec), "--json", str(out)]) in (0, 1)
    verdict = json.loads(out.read_text())
    scenarios = {c.get("scenario") for c in verdict["checks"]}
    assert {"sc", "family:recorded-track", "fuzz:recorded-track"} <= scenarios, scenarios
    fz = tmp_path / "fz"
    code = main(
        [
            "fuzz",
            "--method",
            "straight",
            "--family",
            "recorded-track",
            "--property",
            "min_separation",
            "--budget",
            "12",
            "--out",
            str(fz),
        ]
    )
    assert code == 1  # the straight rover meets the turning track head-on somewhere in the box
    (cx,) = (fz / "counterexamples").glob("*.toml")
    assert "[[tracks]]" in cx.read_text()
    assert main(["replay", str(cx), "--out", str(tmp_path / "rp")]) in (0, 1)


@pytest.mark.parametrize(
    ("text", "line", "reason"),
    [
        ("t,id,x\n0,1,5\n", "line 1", "missing columns y"),
        ("t,id,x,y\n0,1,5,5\n1,1,x,5\n", "line 3", "not a number"),
        ("t,id,x,y\n0,1,5,5\n0,1,6,5\n", "line 3", "duplicate (t, id)"),
        ("t,id,x,y\n1,1,5,5\n0,1,6,5\n", "line 3", "does not increase"),
        ("t,id,x,y\n0,1,5,nan\n", "line 2", "finite"),
        ("t,id,x,y\n0,1,0.1,0\n1,1,6,5\n", "line 2", "overlaps the rover"),
    ],
)
def test_bad_track_files_exit_2_naming_file_and_line(tmp_path, capsys, text, line, reason):
    bad = tmp_path / "bad.csv"
    bad.write_text(text, encoding="utf-8")
    sc = tmp_path / "s.toml"
    sc.write_text(
        "[rover]\nposition = [0.0, 0.0]\nheading_deg = 0.0\n"
        "speed = 1.0\nc = 1.0\nradius = 0.3\n[goal]\nposition = [10.0, 0.0]\nradius = 0.5\n"
        "[safety]\nmin_separation = 1.0\n[sim]\ndt = 0.5\nt_max = 10.0\n"
        '[[tracks]]\nfile = "bad.csv"\nradius = 0.3\n',
        encoding="utf-8",
    )
    assert main(["run", str(sc), "--out", str(tmp_path / "o"), "--no-figures"]) == 2
    err = capsys.readouterr().err
    assert f"{bad}: {line}: " in err and reason in err and "Traceback" not in err, err
    code = _import(bad, tmp_path / "i.toml", goal=("9", "0"))
    assert code == 2 and not (tmp_path / "i.toml").exists()
    err = capsys.readouterr().err
    assert f"{bad}: {line}: " in err and reason in err, err


def test_import_usage_errors_exit_2(tmp_path, capsys) -> None:
    src = _walkers_csv(tmp_path / "w.csv")
    assert main(["import", str(src), "--format", "csv", "--out", str(tmp_path / "a.toml")]) == 2
    assert "--rover-from" in capsys.readouterr().err
    args = ["import", str(src), "--format", "csv", "--rover-from", "99"]
    assert main([*args, "--out", str(tmp_path / "b.toml")]) == 2
    assert "id 99 is not in the file" in capsys.readouterr().err
