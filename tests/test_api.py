"""The public Python API: its contract names, and each CLI verb writes what the API writes.

The CLI is a thin layer over :mod:`avo_verify.api`: for the same arguments, the files a verb
writes equal the API's (wall-clock figures and timestamps aside), and the API's tables hold the
numbers of those files.
"""

from __future__ import annotations

import json
import math
import subprocess
import sys
from pathlib import Path
from typing import Any

import pandas as pd
import pytest

import avo_verify as av
from avo_verify.cli import main
from avo_verify.study.table import study_columns

ROOT = Path(__file__).resolve().parents[1]


def _timeless(doc: Any) -> Any:
    """``doc`` without wall-clock figures, timestamps and output paths (they differ per run)."""
    if isinstance(doc, dict):
        return {
            k: _timeless(v)
            for k, v in doc.items()
            if not (
                k.endswith("_wall")
                or k in ("wall_s", "wall_time_s", "started_at", "finished_at", "created_at")
                or k in ("out", "versions")
            )
        }
    if isinstance(doc, list):
        return [_timeless(v) for v in doc]
    return doc


def test_every_public_name_resolves_and_is_documented() -> None:
    assert "simulate" in av.__all__ and "compare" in av.__all__
    for name in av.__all__:
        obj = getattr(av, name)
        if name != "__version__":
            assert (obj.__doc__ or "").strip(), f"{name} has no docstring"
    assert set(av.__all__) <= set(dir(av))
    with pytest.raises(AttributeError):
        av.no_such_name  # noqa: B018


def test_import_is_cheap_and_loads_no_solver() -> None:
    code = (
        "import sys, avo_verify as av; av.__version__; "
        "print(sorted(m for m in ('casadi', 'cvxpy', 'pandas', 'numba', 'matplotlib') "
        "if m in sys.modules))"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "[]"


def test_scenarios_and_methods_are_the_cli_lists(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["methods"]) == 0
    assert av.methods() == capsys.readouterr().out.split()
    assert main(["scenarios"]) == 0
    listed = [line.split()[0] for line in capsys.readouterr().out.splitlines()]
    assert av.scenarios() == listed
    assert "paper" in listed and all(isinstance(s, str) for s in av.scenarios())


def test_load_scenario_by_name_and_path() -> None:
    by_name = av.load_scenario("paper")
    by_path = av.load_scenario(ROOT / "examples" / "paper.toml")
    assert by_name.obstacles == by_path.obstacles and by_name.rover == by_path.rover
    with pytest.raises(av.InputError):
        av.load_scenario("no-such-scenario")


@pytest.mark.parametrize("noise_sigma", [0.0, 0.5])
def test_run_writes_what_simulate_holds(tmp_path: Path, noise_sigma: float) -> None:
    out = tmp_path / "cli"
    argv = ["run", "head-on", "--method", "avo", "--out", str(out), "--no-figures"]
    code = main([*argv, "--noise-sigma", str(noise_sigma), "--seed", "7"])
    run = av.simulate("head-on", "avo", noise_sigma=noise_sigma, seed=7)
    assert code == (0 if run.holds else 1)
    written = json.loads((out / "metrics.json").read_text(encoding="utf-8"))
    assert _timeless(written) == _timeless(run.metrics)
    csv = pd.read_csv(out / "trajectory.csv")
    pd.testing.assert_frame_equal(csv, run.trajectory, check_dtype=False)
    assert ("sensing" in written) == (noise_sigma > 0)
    # the API's own writer gives the same files
    api_out = run.write(tmp_path / "api", figures=False)
    assert (api_out / "trajectory.csv").read_bytes() == (out / "trajectory.csv").read_bytes()


@pytest.mark.slow
def test_a_noisy_run_is_that_episode_of_a_campaign(tmp_path: Path) -> None:
    spec = tmp_path / "c.toml"
    spec.write_text(
        '[campaign]\nseed = 11\nepisodes = 3\nscenario = "head-on"\nmethods = ["avo"]\n'
        "[noise]\nposition_sigma = 0.5\n",
        encoding="utf-8",
    )
    camp = av.run_campaign(spec)
    assert list(camp.table["method"]) == ["avo"]
    for i in range(3):
        run = av.simulate("head-on", "avo", noise_sigma=0.5, seed=11, episode=i)
        row = camp.episodes[camp.episodes["episode"] == i].iloc[0]
        assert row["min_separation"] == run.metrics["min_separation"]
        assert row["time_to_goal"] == run.metrics["time_to_goal"]
    assert av.simulate("head-on", "avo", noise_sigma=0.5, seed=12).metrics != run.metrics


@pytest.mark.slow
def test_compare_contract_and_the_cli_writes_the_same(tmp_path: Path) -> None:
    opts = {"methods": ["straight", "avo"], "episodes": 3, "noise_sigma": 0.5, "seed": 0}
    cmp = av.compare("head-on", **opts, out=tmp_path / "api")
    table = cmp.table
    assert list(table["method"]) == ["straight", "avo"]  # the given order
    assert list(table.columns) == [c for c in study_columns([]) if c != "scenario"]
    s = cmp.summary["methods"]
    for _, row in table.iterrows():
        m = s[row["method"]]
        assert row["episodes"] == 3 and row["violations"] == m["violations"]
        assert row["violation_ci_high"] == m["violation_ci"][1]
    assert set(cmp.paired["method"]) == {"avo"} and set(cmp.paired["reference"]) == {"straight"}
    assert {"test", "pvalue", "pvalue_holm", "significant"} <= set(cmp.paired.columns)
    mc = cmp.summary["pairs"][0]["mcnemar_violations"]
    row = cmp.paired[cmp.paired["test"] == "mcnemar_violations"].iloc[0]
    assert row["pvalue_holm"] == mc["pvalue_holm"] and row["b01"] == mc["b01"]
    assert len(cmp.episodes) == 6 and set(cmp.episodes["method"]) == {"straight", "avo"}
    html = cmp.write_report(tmp_path / "elsewhere")
    assert html == tmp_path / "elsewhere" / "report.html" and html.is_file()
    assert (html.parent / "report.md").is_file() and (html.parent / "summary.json").is_file()
    assert "<table" in cmp._repr_html_()

    argv = ["compare", "head-on", "--methods", "straight,avo", "--episodes", "3"]
    assert main([*argv, "--noise-sigma", "0.5", "--seed", "0", "--out", str(tmp_path / "cli")]) == 0
    api_doc = json.loads((tmp_path / "api" / "summary.json").read_text(encoding="utf-8"))
    cli_doc = json.loads((tmp_path / "cli" / "summary.json").read_text(encoding="utf-8"))
    assert _timeless(api_doc) == _timeless(cli_doc)
    api_eps = pd.read_csv(tmp_path / "api" / "episodes.csv")
    cli_eps = pd.read_csv(tmp_path / "cli" / "episodes.csv")
    keep = [c for c in api_eps.columns if not c.endswith("_wall")]
    pd.testing.assert_frame_equal(api_eps[keep], cli_eps[keep])


@pytest.mark.slow
def test_results_without_out_live_in_a_temporary_folder() -> None:
    cmp = av.compare("head-on", methods=["straight"], episodes=1, noise_sigma=0.0)
    folder = cmp.out
    assert (folder / "summary.json").is_file()
    del cmp
    import gc

    gc.collect()
    assert not folder.exists()


@pytest.mark.slow
def test_fuzz_and_replay_agree_with_the_cli(tmp_path: Path) -> None:
    opts = ["--method", "avo-blind", "--family", "crossing-clear", "--budget", "40"]
    code = main(["fuzz", *opts, "--seed", "1", "--out", str(tmp_path / "cli")])
    result = av.fuzz("avo-blind", "crossing-clear", budget=40, seed=1, out=tmp_path / "api")
    assert code == (1 if result.found else 0)
    api_doc = json.loads((tmp_path / "api" / "fuzz.json").read_text(encoding="utf-8"))
    cli_doc = json.loads((tmp_path / "cli" / "fuzz.json").read_text(encoding="utf-8"))
    assert _timeless(api_doc) == _timeless(cli_doc)
    assert len(result.table) == len(result.counterexamples)
    for path in result.counterexamples[:1]:
        rep = av.replay(path, out=tmp_path / "replay")
        assert rep.reproduced and not rep.holds
        assert math.isclose(rep.robustness, float(result.table["robustness"].iloc[0]))


def test_the_api_applies_the_output_rule(tmp_path: Path) -> None:
    out = tmp_path / "run"
    av.run("head-on", "straight", out=out, figures=False)
    with pytest.raises(av.InputError, match="already exists and holds a run"):
        av.run("head-on", "straight", out=out, figures=False)
    (out / "stale.txt").write_text("from an earlier run")
    av.run("head-on", "straight", out=out, figures=False, force=True)
    assert not (out / "stale.txt").exists() and (out / "metrics.json").is_file()
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    with pytest.raises(av.InputError, match="holds no compare"):
        av.compare("head-on", methods=["straight"], episodes=1, out=other, force=True)
    assert (other / "notes.txt").read_text() == "mine"


@pytest.mark.slow
@pytest.mark.parametrize("guarded", [False, True])
def test_a_script_runs_as_written_with_or_without_the_main_guard(
    tmp_path: Path, guarded: bool
) -> None:
    """Spawned workers import the script again: an unguarded script runs in this process
    (with a warning that says why) instead of failing in every worker."""
    body = (
        'cmp = av.compare("head-on", methods=["straight", "cbf"], episodes=2, seed=0)\n'
        'print("rows", len(cmp.table))\n'
    )
    if guarded:
        body = 'if __name__ == "__main__":\n' + "".join(f"    {ln}\n" for ln in body.splitlines())
    script = tmp_path / "script.py"
    script.write_text("import avo_verify as av\n" + body, encoding="utf-8")
    env = {"PYTHONPATH": str(ROOT), "PATH": "/usr/bin:/bin"}
    r = subprocess.run(
        [sys.executable, str(script)], cwd=tmp_path, env=env, capture_output=True, text=True
    )
    assert r.returncode == 0, r.stderr
    assert "rows 2" in r.stdout
    assert ("has no `if __name__" in r.stderr) == (not guarded)


def test_certify_writes_what_the_cli_writes(tmp_path: Path) -> None:
    spec = ROOT / "examples" / "certify" / "straight-parallel.toml"
    cert = av.certify(spec, out=tmp_path / "api", max_cells=64)
    code = main(["certify", str(spec), "--out", str(tmp_path / "cli"), "--max-cells", "64"])
    assert code == cert.exit_code and cert.verdict in ("certified", "counterexample", "undecided")
    api_doc = json.loads((tmp_path / "api" / "certificate.json").read_text(encoding="utf-8"))
    cli_doc = json.loads((tmp_path / "cli" / "certificate.json").read_text(encoding="utf-8"))
    assert _timeless({**api_doc, "counterexamples": None}) == _timeless(
        {**cli_doc, "counterexamples": None}
    )
    cells = cert.cells
    assert len(cells) == api_doc["cells"] and {"status", "bound"} <= set(cells.columns)
    assert cert.figure is not None and cert.figure.is_file()
    assert cert.table["verdict"].iloc[0] == cert.verdict
