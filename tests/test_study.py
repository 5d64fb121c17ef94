"""Studies end to end: a grid point is the plain campaign, kill and resume, intervals, bad sweeps,
executors, the report's numbers and its browser rendering, and the computed statements."""

from __future__ import annotations

import json
import math
import re
import sqlite3
import sys
from dataclasses import replace
from html import unescape
from pathlib import Path

import numpy as np
import pytest
from cli_help import FakeTTY, help_and_imports
from hypothesis import given
from hypothesis import strategies as st
from kill_run import held_env, run_and_kill
from scenario_text import Edit, edit, scenario_toml, write_spec_dir
from scipy.stats import binomtest

from avo_verify.campaign import deterministic_columns, load_spec, read_episodes_csv, run_campaign
from avo_verify.cli import main
from avo_verify.scenario import load_scenario, save_scenario
from avo_verify.study import (
    STUDY_DB_NAME,
    apply_sweep,
    compute_statements,
    load_study,
    read_study_csv,
    read_study_episodes_csv,
    run_study,
    study_columns,
)
from avo_verify.study.sweep import SweepValueError

ROOT = Path(__file__).resolve().parents[1]
EPISODES = 9
METHODS = ["avo", "straight"]

OBSTACLES = [(14.0, 8.0, -90.0, 0.3), (24.0, -10.0, 90.0, 0.25)]
SCENARIO = scenario_toml("pair", goal=(36.0, 0.0), t_max=120.0, obstacles=OBSTACLES)

STUDY = """\
[study]
seed = 7
episodes = {episodes}
methods = {methods}
scenario = "pair.toml"
confidence = 0.9

[noise]
position_sigma = 0.3
detection_probability = 0.9
accel_sigma = 0.01

[perturb]
obstacle_position_sigma = 1.0
obstacle_heading_sigma_deg = 5.0

[[sweep]]
key = "noise.position_sigma"
values = [0.0, 0.8]

[[sweep]]
key = "scale.obstacle_speed"
values = [1.0, 1.5]
"""


def write_study(d: Path, text: str | None = None) -> Path:
    text = (
        text if text is not None else STUDY.format(episodes=EPISODES, methods=json.dumps(METHODS))
    )
    return write_spec_dir(d, "pair.toml", SCENARIO, "study.toml", text)


@pytest.fixture(scope="module")
def spec_path(tmp_path_factory) -> Path:
    return write_study(tmp_path_factory.mktemp("study")).resolve()


@pytest.fixture(scope="module")
def reference(spec_path, tmp_path_factory) -> Path:
    """An uninterrupted study through the command line, in this process."""
    out = tmp_path_factory.mktemp("ref") / "out"
    assert main(["study", str(spec_path), "--out", str(out), "--executor", "serial"]) == 0
    return out


def deterministic_study_csv(path: Path) -> list[dict]:
    header, rows = read_study_csv(path)
    keep = [c for c in header if not c.endswith("_wall")]
    return [{c: r[c] for c in keep} for r in rows]


def same(a, b) -> bool:
    return a == b or (isinstance(a, float) and isinstance(b, float) and np.isnan(a) and np.isnan(b))


def assert_same_study_csv(a: Path, b: Path) -> None:
    x, y = deterministic_study_csv(a / "study.csv"), deterministic_study_csv(b / "study.csv")
    assert len(x) == len(y) == 4 * len(METHODS)
    for r, s in zip(x, y, strict=True):
        assert r.keys() == s.keys()
        assert all(same(r[c], s[c]) for c in r), (r, s)


def stored_triples(out: Path) -> list[tuple[int, str, int]]:
    with sqlite3.connect(out / STUDY_DB_NAME) as conn:
        return [tuple(r) for r in conn.execute("SELECT point, method, episode FROM episodes")]


# --------------------------------------------------------------------------- outputs


@pytest.mark.slow
def test_study_writes_its_files_with_the_contract_columns(reference):
    for name in ("study.sqlite", "study.csv", "episodes.csv", "summary.json", "report.html",
                 "report.md"):  # fmt: skip
        assert (reference / name).is_file(), name
    header, rows = read_study_csv(reference / "study.csv")
    keys = ["noise.position_sigma", "scale.obstacle_speed"]
    assert header == study_columns(keys)
    assert header[:4] == ["method", *keys, "scenario"]
    assert [c for c in header if c.endswith("_wall")] == header[-2:]
    # grid order: the last sweep varies fastest; methods in spec order within a point
    grid = [(r["noise.position_sigma"], r["scale.obstacle_speed"], r["method"]) for r in rows]
    want = [(s, k, m) for s in (0.0, 0.8) for k in (1.0, 1.5) for m in METHODS]
    assert grid == want
    assert {r["scenario"] for r in rows} == {"pair.toml"}
    triples = stored_triples(reference)
    assert len(triples) == len(set(triples)) == 4 * len(METHODS) * EPISODES
    with sqlite3.connect(reference / STUDY_DB_NAME) as conn:
        meta = dict(conn.execute("SELECT key, value FROM meta"))
    assert meta["spec_text"] == Path(meta["spec_path"]).read_text()
    assert set(json.loads(meta["versions"])) >= {"python", "numpy", "scipy", "avo-verify"}


@pytest.mark.slow
def test_intervals_equal_scipys_exact_binomial_interval(reference):
    _, rows = read_study_csv(reference / "study.csv")
    assert any(0 < r["violations"] < r["episodes"] for r in rows)  # not only the trivial ends
    for r in rows:
        for kind in ("violation", "collision"):
            k = r[f"{kind}s"]
            ci = binomtest(k, r["episodes"]).proportion_ci(confidence_level=0.9, method="exact")
            assert r[f"{kind}_rate"] == k / r["episodes"]
            assert r[f"{kind}_ci_low"] == pytest.approx(ci.low, abs=1e-12)
            assert r[f"{kind}_ci_high"] == pytest.approx(ci.high, abs=1e-12)


def test_a_grid_point_equals_the_plain_campaign_with_the_same_settings(reference, tmp_path):
    # the point (position_sigma 0.8, obstacle speeds x 1.5) as a campaign written by hand
    spec_dir = Path(json.loads((reference / "summary.json").read_text())["study"]["spec"]).parent
    sc = load_scenario(spec_dir / "pair.toml")
    fast = sc.with_obstacles(tuple(replace(o, speed=o.speed * 1.5) for o in sc.obstacles))
    save_scenario(fast, tmp_path / "fast.toml")
    text = (spec_dir / "study.toml").read_text()
    text = text[: text.index("[[sweep]]")].replace("[study]", "[campaign]")
    text = text.replace('"pair.toml"', '"fast.toml"').replace(
        "position_sigma = 0.3", "position_sigma = 0.8"
    )
    (tmp_path / "campaign.toml").write_text(text)
    camp = tmp_path / "camp"
    run_campaign(tmp_path / "campaign.toml", camp, executor="serial", progress=False)
    c = read_episodes_csv(camp / "episodes.csv")
    s = read_study_episodes_csv(reference / "episodes.csv")
    for m in METHODS:
        sel = (s[m]["noise.position_sigma"] == 0.8) & (s[m]["scale.obstacle_speed"] == 1.5)
        assert sel.sum() == EPISODES
        cols = deterministic_columns(c[m])
        assert len(cols) > 20
        for col in cols:
            assert np.array_equal(
                c[m][col], s[m][col][sel], equal_nan=c[m][col].dtype.kind == "f"
            ), (
                m,
                col,
            )
    # and its summary is the campaign's summary, number for number
    camp_sum = json.loads((camp / "summary.json").read_text())
    pt = next(
        p
        for p in json.loads((reference / "summary.json").read_text())["points"]
        if p["values"] == {"noise.position_sigma": 0.8, "scale.obstacle_speed": 1.5}
    )
    strip = lambda d: {k: v for k, v in d.items() if not k.endswith("_wall")}  # noqa: E731
    for m in METHODS:
        assert strip(pt["summary"]["methods"][m]) == strip(camp_sum["methods"][m])
    assert pt["summary"]["pairs"] == camp_sum["pairs"]


def test_neighbouring_points_share_their_episodes_random_numbers(reference):
    # common random numbers: the zero-noise points differ only by the obstacle speed, and
    # the perturbed start positions (drawn from SeedSequence([seed, i])) are the same
    spec = load_study(Path(json.loads((reference / "summary.json").read_text())["study"]["spec"]))
    from avo_verify.campaign import episode_scenario

    a, b = spec.points[0].spec, spec.points[1].spec
    assert a.noise == b.noise and a.scenario != b.scenario
    for e in range(EPISODES):
        sa, sb = episode_scenario(a, e), episode_scenario(b, e)
        assert [o.position for o in sa.obstacles] == [o.position for o in sb.obstacles]
        assert [o.speed for o in sb.obstacles] != [o.speed for o in sa.obstacles]


# --------------------------------------------------------------------------- resume, executors


@pytest.mark.slow
def test_kill_9_then_resume_gives_the_identical_study_csv(reference, spec_path, tmp_path):
    out = tmp_path / "out"
    # the worker holds on the chunk with episode 6 (until a file that never appears): the kill
    # comes mid-run, after point 0's chunks with episodes 0-5 are stored
    env = held_env(6, tmp_path / "never")
    cmd = [sys.executable, "-m", "avo_verify.cli", "study", str(spec_path), "--out", str(out),
           "--workers", "1", "--chunk-size", "3"]  # fmt: skip
    want = 6 * len(METHODS)
    run_and_kill(cmd, ROOT, env, out / STUDY_DB_NAME, want, timeout=180.0)
    before = stored_triples(out)
    assert want <= len(before) < 4 * len(METHODS) * EPISODES
    assert not (out / "study.csv").exists()
    assert main(["study", str(spec_path), "--out", str(out), "--resume", "--executor", "serial",
                 "--chunk-size", "4"]) == 0  # fmt: skip
    after = stored_triples(out)
    assert len(after) == len(set(after)) == 4 * len(METHODS) * EPISODES
    assert set(before) <= set(after)
    assert_same_study_csv(reference, out)


def test_resume_needs_the_same_spec_and_a_fresh_directory_otherwise(reference, spec_path, capsys):
    assert main(["study", str(spec_path), "--out", str(reference)]) == 2
    assert "--resume" in capsys.readouterr().err
    other = write_study(spec_path.parent / "other", STUDY.format(episodes=3, methods='["avo"]'))
    assert main(["study", str(other), "--out", str(reference), "--resume"]) == 2
    assert "differs" in capsys.readouterr().err


@pytest.mark.slow
@pytest.mark.parametrize(("executor", "workers", "chunk"), [("local", 2, 4), ("dask", 2, 5)])
def test_every_executor_gives_the_same_numbers(reference, spec_path, tmp_path, executor, workers,
                                               chunk):  # fmt: skip
    out = tmp_path / "out"
    run_study(spec_path, out, executor=executor, workers=workers, chunk_size=chunk, progress=False)
    assert_same_study_csv(reference, out)
    x = read_study_episodes_csv(reference / "episodes.csv")
    y = read_study_episodes_csv(out / "episodes.csv")
    for m in METHODS:
        for c in deterministic_columns(x[m]):
            assert np.array_equal(x[m][c], y[m][c], equal_nan=x[m][c].dtype.kind == "f"), (m, c)
    assert x[m]["scenario"].tolist() == ["pair.toml"] * 4 * EPISODES


def test_one_progress_bar_for_the_whole_study_with_its_rate(spec_path, tmp_path, monkeypatch):
    monkeypatch.delenv("CI", raising=False)
    text = STUDY.format(episodes=2, methods='["straight"]')
    spec = write_study(tmp_path / "s", text)
    stream = FakeTTY()
    run_study(spec, tmp_path / "o", executor="serial", progress=None, stream=stream)
    out = stream.getvalue()
    assert "8/8" in out  # 4 points x 1 method x 2 episodes, on one bar
    assert "episodes/s" in out


# --------------------------------------------------------------------------- bad input

GOOD = STUDY.format(episodes=2, methods='["avo"]')
SWEEPS = (("noise.position_sigma", "[0.0, 0.8]"), ("scale.obstacle_speed", "[1.0, 1.5]"))
"""Key and values of each ``[[sweep]]`` of :data:`STUDY`."""


def _sweep(index: int, key: str | None = None, values: str | None = None) -> Edit:
    """The edit of :data:`STUDY` giving sweep ``index`` the ``key`` and/or the ``values``."""
    old_key, old_values = SWEEPS[index]
    pairs = [] if key is None else [(f'"{old_key}"', f'"{key}"')]
    return Edit((*pairs, *([] if values is None else [(old_values, values)])))


@pytest.mark.parametrize(
    ("edit", "key", "value"),
    [
        (_sweep(1, key="rover.colour"), "sweep[1].key", "rover.colour"),
        (_sweep(1, key="noise.gain"), "sweep[1].key", "noise.gain"),
        (_sweep(0, values="[0.0, -0.8]"), "sweep[0].values[1]", "-0.8"),
        (_sweep(0, "noise.detection_probability", "[1.0, 1.5]"), "sweep[0].values[1]", "1.5"),
        (_sweep(1, "sim.dt", "[1.0, 0.0]"), "sweep[1].values[1]", "sim.dt = 0.0"),
        (_sweep(1, "safety.min_separation", "[4.0, -1.0]"), "sweep[1].values[1]", "-1.0"),
        (_sweep(1, "rover.radius", "[1.0, 20.0]"), "sweep[1].values[1]", "rover.radius = 20.0"),
        (_sweep(1, "obstacles[5].speed"), "sweep[1].values[0]", "no obstacle 5"),
        (_sweep(1, values='[1.0, "fast"]'), "sweep[1].values[1]", "'fast'"),
        (_sweep(1, values="[1.0, 1.0]"), "sweep[1].values[1]", "listed twice"),
        (_sweep(1, values="[]"), "sweep[1].values", "non-empty"),
        (_sweep(1, key="noise.position_sigma"), "sweep[1].key", "swept twice"),
        (_sweep(1, values="[1.0, -2.0]"), "sweep[1].values[1]", "-2.0"),
        (edit("[study]", "[study]\nsweeps = 1"), "study.sweeps", "unknown key"),
        (edit('["avo"]', '["avo", "nope"]'), "study.methods[1]", "nope"),
        (edit('"pair.toml"', '"missing.toml"'), "study.scenario", "missing.toml"),
        (
            edit('scenario = "pair.toml"', 'family = "no-such-family"'),
            "study.family",
            "no-such-family",
        ),
        (
            edit('scenario = "pair.toml"', 'family = "head-on"'),
            "study.family",
            "scale.obstacle_speed",
        ),
        (
            lambda s: s.replace("[[sweep]]\nkey", "[[sweep]]\nkeys = 1\nkey", 1),
            "sweep[0].keys",
            "unknown key",
        ),
    ],
)
def test_bad_sweep_keys_and_values_exit_2_naming_them(tmp_path, capsys, edit, key, value):
    spec = write_study(tmp_path, edit(GOOD))
    assert main(["study", str(spec), "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert str(spec) in err and key in err and value in err, err
    assert "Traceback" not in err
    assert not (tmp_path / "out").exists()  # refused before anything ran


@given(st.floats(min_value=-5.0, max_value=5.0, allow_nan=False))
def test_apply_sweep_sets_exactly_the_key_or_refuses(value):
    base = load_study_spec_for_properties()
    if value >= 0.0:
        got = apply_sweep(base, "noise.position_sigma", value)
        assert got.noise.position_sigma == value
        assert replace(got.noise, position_sigma=base.noise.position_sigma) == base.noise
        assert got.scenario == base.scenario and got.perturb == base.perturb
        scaled = apply_sweep(base, "scale.obstacle_speed", value)
        assert [o.speed for o in scaled.scenario.obstacles] == [
            o.speed * value for o in base.scenario.obstacles
        ]
        assert [o.position for o in scaled.scenario.obstacles] == [
            o.position for o in base.scenario.obstacles
        ]
    else:
        with pytest.raises(SweepValueError):
            apply_sweep(base, "noise.position_sigma", value)
        with pytest.raises(SweepValueError):
            apply_sweep(base, "obstacles.speed", value)


_BASE: list = []


def load_study_spec_for_properties():
    if not _BASE:
        import tempfile

        d = Path(tempfile.mkdtemp())
        (d / "pair.toml").write_text(SCENARIO)
        (d / "c.toml").write_text(GOOD[: GOOD.index("[[sweep]]")].replace("[study]", "[campaign]"))
        _BASE.append(load_spec(d / "c.toml"))
    return _BASE[0]


def test_obstacle_keys_set_every_obstacle_or_one():
    base = load_study_spec_for_properties()
    every = apply_sweep(base, "obstacles.radius", 0.5)
    assert [o.radius for o in every.scenario.obstacles] == [0.5, 0.5]
    one = apply_sweep(base, "obstacles[1].heading_deg", 45.0)
    assert [o.heading_deg for o in one.scenario.obstacles] == [-90.0, 45.0]
    assert (
        apply_sweep(base, "perturb.obstacle_speed_sigma", 0.01).perturb.obstacle_speed_sigma == 0.01
    )
    assert base.scenario.obstacles[0].radius == 1.0  # the input is unchanged


# --------------------------------------------------------------------------- statements


def _point(sigma, rows, pairs):
    return {"grid": {"x": sigma, "scenario": "s"}, "rows": rows, "pairs": pairs}


def _row(k, n):
    from avo_verify.stats import clopper_pearson

    lo, hi = clopper_pearson(k, n, 0.95)
    return {"violations": k, "episodes": n, "violation_rate": k / n, "violation_ci_low": lo,
            "violation_ci_high": hi}  # fmt: skip


def test_statements_name_the_first_value_and_the_test():
    # b worse than a from x = 1 on (b01 > b10, Holm p < 0.05); at x = 0 not significant
    xs = [0.0, 0.5, 1.0, 2.0]
    worse = [False, True, True, True]
    sig_p = [0.5, 0.2, 0.01, 0.001]
    pts = []
    for x, w, p in zip(xs, worse, sig_p, strict=True):
        pairs = [{"method": "b", "mcnemar_violations": {"b01": 9 if w else 1, "b10": 1,
                                                        "pvalue_holm": p}}]  # fmt: skip
        rows = {"a": _row(0, 100), "b": _row(int(20 * x), 100)}
        pts.append(_point(x, rows, pairs))
    out = compute_statements(pts, ["x"], ["x", "scenario"], ["a", "b"], 0.95, 0.05)
    worse_st = [s for s in out if s["kind"] == "worse"]
    assert len(worse_st) == 1 and worse_st[0]["value"] == 1.0
    assert "`b` is worse than `a` from `x = 1` on" in worse_st[0]["text"]
    assert "McNemar" in worse_st[0]["text"] and "Holm" in worse_st[0]["text"]
    exceeds = [s for s in out if s["kind"] == "exceeds"]
    assert [s["method"] for s in exceeds] == ["b"]
    assert exceeds[0]["value"] == 0.5  # 10/100 > 5 % first at x = 0.5
    assert "first exceeds 5 % at `x = 0.5`" in exceeds[0]["text"]
    lo2 = _row(20, 100)["violation_ci_low"]
    assert lo2 > 0.05 and "lies above 5 % from `x = 1` on" in exceeds[0]["text"]
    bounded = [s for s in out if s["kind"] == "bounded"]
    assert [s["method"] for s in bounded] == ["a"] and "not a proof of safety" in bounded[0]["text"]
    assert not [s for s in out if s["kind"] == "better"]


# --------------------------------------------------------------------------- report


def _html_rows(html: str) -> list[list[str]]:
    table = html[html.index('<table id="study-table">') :]
    table = table[: table.index("</table>")]
    rows = re.findall(r'<tr class="row">(.*?)</tr>', table, re.S)
    return [[re.sub(r"<[^>]+>", "", c).strip() for c in re.findall(r"<td[^>]*>(.*?)</td>", r, re.S)]
            for r in rows]  # fmt: skip


def _md_rows(md: str, n: int) -> list[list[str]]:
    sec = md[md.index("## Every grid point") :]
    lines = [ln for ln in sec.splitlines() if ln.startswith("| ") and not ln.startswith("| method")]
    return [[c.strip() for c in ln.strip("|").split(" | ")] for ln in lines[:n]]


def _num(text: str) -> float:
    return math.nan if text == "n/a" else float(text)


@pytest.mark.slow
def test_the_reports_numbers_equal_the_csvs(reference):
    _, rows = read_study_csv(reference / "study.csv")
    html = (reference / "report.html").read_text()
    md = (reference / "report.md").read_text()
    h, m = _html_rows(html), _md_rows(md, len(rows))
    assert h == m and len(h) == len(rows)
    for cells, r in zip(h, rows, strict=True):
        assert cells[0] == r["method"]
        assert _num(cells[1]) == r["noise.position_sigma"]
        assert _num(cells[2]) == r["scale.obstacle_speed"]
        assert cells[3] == r["scenario"] and int(cells[4]) == r["episodes"]
        k, rest = cells[5].split("/", 1)
        assert int(k) == r["violations"]
        rate, lo, hi = (float(v) for v in re.findall(r"[-+0-9.e]+", rest.split("=", 1)[1]))
        np.testing.assert_allclose([rate, lo, hi], [r["violation_rate"], r["violation_ci_low"],
                                                    r["violation_ci_high"]], rtol=5e-4)  # fmt: skip
        assert int(cells[6].split("/")[0]) == r["collisions"]
        np.testing.assert_allclose(_num(cells[7]), r["success_rate"], rtol=5e-4)
        seps = [_num(v) for v in cells[8].split(" / ")]
        want = [r["min_separation_min"], r["min_separation_p05"], r["min_separation_median"]]
        np.testing.assert_allclose(seps, want, rtol=5e-4)
        np.testing.assert_allclose(_num(cells[9]), r["time_to_goal_median"], rtol=5e-4)
    summary = json.loads((reference / "summary.json").read_text())
    text = unescape(re.sub(r"<[^>]+>", "", html))
    assert summary["statements"]
    for s in summary["statements"]:
        assert s["text"] in text
    # per swept key: three rate figures and the separation figure; the 2-D grid's heatmap
    assert html.count("<svg") == 2 * 4 + 1
    assert "<script" not in html.lower()
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", html)


@pytest.mark.slow
def test_the_study_report_renders_in_a_real_browser(chromium, reference, tmp_path):
    from test_report import _not_blank, _render

    png = tmp_path / "study.png"
    log = _render(chromium, (reference / "report.html").as_uri(), png)
    assert [line for line in log.splitlines() if ":CONSOLE" in line] == []
    assert _not_blank(png) > 0.05


def test_study_help_imports_nothing_heavy():
    text, loaded = help_and_imports("study", ("casadi", "cvxpy", "matplotlib"))
    assert "--resume" in text
    assert loaded == []


def test_the_built_in_study_parses_and_its_page_names_every_key():
    from avo_verify.study.spec import _STUDY_KEYS, _SWEEP_KEYS
    from avo_verify.study.sweep import SCALE_KEYS, SCENARIO_KEYS
    from properties.study_families import study_families

    spec = load_study(ROOT / "examples" / "study.toml", study_families())
    assert len(spec.scenarios) == 7 and len(spec.methods) == 8
    assert spec.keys == ("noise.position_sigma", "noise.detection_probability")
    assert len(spec.points) == 7 * 5 * 2
    quick = load_study(ROOT / "examples" / "study-quick.toml")
    same_grid = lambda s: [(p.spec.scenario, p.spec.noise, p.spec.perturb) for p in s.points]  # noqa: E731
    assert same_grid(quick) == same_grid(spec) and quick.seed == spec.seed
    page = (ROOT / "docs" / "study-spec.md").read_text()
    for k in (*_STUDY_KEYS, *_SWEEP_KEYS, *SCENARIO_KEYS, *SCALE_KEYS):
        assert f"`{k}`" in page, k
