"""``compare``: the fair default, the verdict first, severity in every output, the player."""

from __future__ import annotations

import csv
import json
import math
import re
import shutil
import subprocess
import tempfile
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from markupsafe import escape

from avo_verify.cli import main
from avo_verify.registry import available, load_controller
from reports.compare import (
    NOISY_METHODS,
    PERFECT_METHODS,
    build_compare_spec,
    compute_compare,
    default_methods,
    render_compare,
)
from reports.verdict import median_interval, verdict_rows

SEVERITY = ("violation_depth", "time_inside_cs", "cpa_relative_speed", "ttc_min")
METHODS = "avo,avo-ua,straight"


@pytest.fixture(scope="module")
def compared(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("cmp22") / "out"
    code = main(
        ["compare", "crossing", "--methods", METHODS, "--episodes", "8", "--seed", "3",
         "--executor", "serial", "--out", str(out)]
    )  # fmt: skip
    assert code == 0
    return out


def test_the_default_set_follows_the_sensing():
    doc, _ = build_compare_spec("paper")
    assert doc["campaign"]["methods"] == list(NOISY_METHODS)
    assert doc["campaign"]["episodes"] >= 30
    # no position noise, but dropouts and a range limit: still noisy sensing
    doc0, _ = build_compare_spec("paper", noise_sigma=0.0)
    assert doc0["campaign"]["methods"] == list(NOISY_METHODS)
    assert default_methods({})[0] == PERFECT_METHODS
    assert "Perfect sensing" in default_methods({})[1]
    # every family once, in the form for its sensing; the nominal ones stay available
    assert {"vo-ua", "cbf-cc", "mpc-cc"} <= set(NOISY_METHODS)
    assert not {"vo", "cbf", "mpc"} & set(NOISY_METHODS)
    assert {"vo", "cbf", "mpc"} <= set(PERFECT_METHODS) and {"vo", "cbf", "mpc"} <= set(available())
    for m in NOISY_METHODS:
        assert load_controller(m).describe()["sensing"] in (
            "uncertainty-aware",
            "nominal",
        ) or m == ("straight")


@pytest.mark.parametrize("name", sorted(available()))
def test_every_method_describes_itself(name):
    d = load_controller(name).describe()
    assert isinstance(d["description"], str) and len(d["description"]) > 30
    assert d["sensing"]


def test_the_mpc_description_names_the_solver_that_runs():
    assert "SQP" in load_controller("mpc").describe()["description"]
    assert "IPOPT" in load_controller("mpc-ipopt").describe()["description"]
    assert "IPOPT" not in load_controller("mpc").describe()["description"]


@pytest.mark.slow
def test_the_report_opens_with_the_verdict_and_the_figure(compared):
    page = (compared / "report.html").read_text()
    verdict, figure, player, details = (
        page.index('id="verdict"'),
        page.index('id="safety-efficiency"'),
        page.index('id="player"'),
        page.index('id="summary"'),
    )
    assert verdict < figure < details and player < details
    assert page[figure:details].count("<svg") >= 1
    # the only scripts: the player's data and its code, nothing fetched
    scripts = re.findall(r"<script[^>]*>", page)
    assert scripts == ['<script type="application/json" id="player-data">', "<script>"]
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", page)
    # the method texts come from each method's own description
    for m in METHODS.split(","):
        assert str(escape(load_controller(m).describe()["description"])) in page
    assert "IPOPT" not in page


def _verdict_cells(page: str) -> dict[str, list[str]]:
    table = page[page.index('id="verdict-table"') : page.index("</table>", page.index("verdict"))]
    out = {}
    for row in re.findall(r"<tr>(.*?)</tr>", table, re.S)[1:]:
        cells = [
            re.sub(r"<[^>]+>", "", c).strip() for c in re.findall(r"<td[^>]*>(.*?)</td>", row, re.S)
        ]
        out[cells[1]] = cells
    return out


@pytest.mark.slow
def test_the_verdict_shows_the_summary_numbers(compared):
    summary = json.loads((compared / "summary.json").read_text())
    cells = _verdict_cells((compared / "report.html").read_text())
    md = (compared / "report.md").read_text()
    assert set(cells) == set(METHODS.split(","))
    ranks = []
    for m, c in cells.items():
        s = summary["methods"][m]
        n = s["episodes"]
        assert c[2].startswith(f"{s['violations']}/{n} = ")
        assert c[3].startswith(f"{s['collisions']}/{n} = ")
        assert c[8].startswith(f"{s['reached']}/{n} = ")
        mean, mx = (float(v) for v in c[4].split(" / "))
        assert mean == pytest.approx(s["violation_depth"]["mean"], rel=2e-3, abs=1e-12)  # 3 digits
        assert mx == pytest.approx(s["violation_depth"]["max"], rel=2e-3, abs=1e-12)  # 3 digits
        ranks.append((int(c[0]), s["collision_rate"], s["violation_rate"]))
        assert f"| {c[0]} | {m} |" in md
    ranks.sort()
    assert [r[1:] for r in ranks] == sorted(r[1:] for r in ranks)  # safety first
    # straight collides on crossing in every episode: last
    assert max(ranks)[0] == int(cells["straight"][0])


@pytest.mark.slow
def test_severity_columns_everywhere(compared):
    with (compared / "episodes.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert all(k in rows[0] for k in SEVERITY)
    straight = [r for r in rows if r["method"] == "straight"]
    # straight drives through the crossing obstacle: deep, long inside, on a collision course
    assert all(float(r["violation_depth"]) > 0 for r in straight)
    assert all(float(r["time_inside_cs"]) > 0 for r in straight)
    assert all(r["ttc_min"] != "" and float(r["ttc_min"]) >= 0 for r in straight)
    for r in rows:
        depth = float(r["violation_depth"])
        assert depth >= 0 and (depth > 0) == (r["violated"] in ("1", "True", "true"))
    summary = json.loads((compared / "summary.json").read_text())
    for s in summary["methods"].values():
        assert {"violation_depth", "time_inside_cs", "cpa_relative_speed", "ttc_min"} <= set(s)
        assert "never" in s["ttc_min"]
    for p in summary["pairs"]:
        assert {"mcnemar_reached_goal", "wilcoxon_time_to_goal"} <= set(p)


def test_metrics_json_carries_the_severity(tmp_path):
    argv = ["run", "crossing", "--method", "straight", "--out", str(tmp_path / "r"), "--no-figures"]
    assert main(argv) == 1  # straight violates its properties: exit 1
    doc = json.loads((tmp_path / "r" / "metrics.json").read_text())
    metrics = doc.get("metrics", doc)
    assert all(k in metrics for k in SEVERITY), sorted(metrics)
    assert metrics["violation_depth"] > 0 and metrics["ttc_min"] is not None


@pytest.mark.slow
def test_compute_then_render_elsewhere(tmp_path):
    outcome = compute_compare(
        "crossing", tmp_path / "c", methods=["avo", "straight"], episodes=4, seed=1,
        executor="serial", progress=False,
    )  # fmt: skip
    assert outcome.methods == ["avo", "straight"]
    assert [r["method"] for r in outcome.table] == ["avo", "straight"]
    assert {"violation_rate", "violation_depth_mean", "ttc_min_min"} <= set(outcome.table[0])
    tests = {(r["method"], r["test"]) for r in outcome.paired}
    assert ("straight", "mcnemar_violations") in tests and (
        "straight",
        "mcnemar_reached_goal",
    ) in tests
    assert all(isinstance(r["significant"], bool) for r in outcome.paired)
    assert set(outcome.episodes["avo"]) >= set(SEVERITY)
    for m in outcome.methods:
        h = outcome.highlights[m]
        worst = outcome.episodes[m]["episode"][np.argmin(outcome.episodes[m]["min_separation"])]
        assert h["worst"] == worst
    assert outcome.forms[0]["description"] == load_controller("avo").describe()["description"]
    paths = render_compare(outcome, tmp_path / "elsewhere")
    assert paths["html"].is_file() and paths["markdown"].is_file()
    assert json.loads(paths["summary"].read_text()) == outcome.summary
    assert "The methods given (--methods)" in paths["html"].read_text()


@pytest.mark.slow
def test_budget_records_the_episode_count(tmp_path):
    out = tmp_path / "b"
    code = main(["compare", "crossing", "--methods", "avo,straight", "--budget", "1",
                 "--executor", "serial", "--out", str(out)])  # fmt: skip
    assert code == 0
    doc = json.loads((out / "compare.json").read_text())
    n = json.loads((out / "summary.json").read_text())["methods"]["avo"]["episodes"]
    assert doc["budget"]["episodes"] == n >= 2  # a 1 s budget: the floor of 2
    assert doc["budget"]["budget_s"] == 1.0
    assert "--budget 1 s" in (out / "report.html").read_text()
    assert not (tmp_path / "b.pilot").exists()


@settings(max_examples=80, deadline=None)
@given(n=st.integers(1, 80), conf=st.sampled_from([0.8, 0.9, 0.95, 0.99]))
def test_median_interval_is_the_widest_exact_order_statistic_interval(n, conf):
    x = np.arange(n, dtype=float) * 1.5
    lo, hi, cover = median_interval(x, conf)

    def coverage(k: int) -> Fraction:  # P(k <= Binomial(n, 1/2) <= n - k), exact
        return Fraction(sum(math.comb(n, j) for j in range(k, n - k + 1)), 2**n)

    ks = [k for k in range(1, n // 2 + 1) if coverage(k) >= Fraction(conf).limit_denominator()]
    if not ks:
        assert math.isnan(lo) and math.isnan(hi)
        return
    k = max(ks)
    assert (lo, hi) == (x[k - 1], x[n - k])
    assert cover == pytest.approx(float(coverage(k)), abs=1e-12) and cover >= conf - 1e-12


def test_the_verdict_ranks_safety_before_speed():
    def method(v, c, reached, depth):
        return {"episodes": 10, "violations": v, "collisions": c, "reached": reached,
                "violation_rate": v / 10, "collision_rate": c / 10, "success_rate": reached / 10,
                "violation_ci": [0, 1], "collision_ci": [0, 1], "success_ci": [0, 1],
                "violation_depth": {"mean": depth, "max": depth}}  # fmt: skip

    summary = {
        "confidence": 0.95,
        "methods": {"fast": method(3, 0, 10, 0.2), "safe": method(0, 0, 10, 0.0),
                    "hits": method(3, 1, 10, 0.1)},
        "pairs": [],
    }  # fmt: skip
    eps = {
        m: {"reached_goal": np.ones(10, bool), "time_to_goal": np.full(10, t)}
        for m, t in (("fast", 100.0), ("safe", 900.0), ("hits", 50.0))
    }
    rows = verdict_rows(summary, ["fast", "safe", "hits"], eps)
    assert [r["method"] for r in rows] == ["safe", "fast", "hits"]


def _dump_dom(browser: str, url: str) -> str:
    profile = tempfile.mkdtemp()
    try:
        r = subprocess.run(
            [browser, "--headless", "--no-sandbox", "--disable-gpu", "--no-first-run",
             "--disable-background-networking", "--disable-component-update", "--disable-sync",
             f"--user-data-dir={profile}", "--virtual-time-budget=5000", "--dump-dom", url],
            capture_output=True, text=True, timeout=120, check=False,
        )  # fmt: skip
    finally:
        shutil.rmtree(profile, ignore_errors=True)
    return r.stdout


@pytest.mark.slow
@pytest.mark.browser
def test_the_encounters_play_in_a_real_browser(compared, chromium):
    url = (compared / "report.html").as_uri()
    dom = _dump_dom(chromium, url + "#selftest")
    m = re.search(r'id="player"[^>]*data-selftest="([^"]*)"', dom)
    assert m, dom[-2000:]
    # played (the frame moved), paused (it held), the slider seeks, the list switches
    assert m.group(1).startswith("ok "), m.group(1)
    options = re.findall(r"<option [^>]*>([^<]*)</option>", dom)
    assert len(options) == 2 * len(METHODS.split(","))
    assert any("worst" in o for o in options) and any("representative" in o for o in options)
    # without the hash nothing runs the check: the attribute is the script's own doing
    assert not re.search(r'id="player"[^>]*data-selftest=', _dump_dom(chromium, url))
