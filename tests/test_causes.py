"""Failures grouped into causes (properties.causes): single-linkage groups in the normalised
box against scipy's own clustering and a hand-made layout, unit invariance, safe envelopes by
bisection against a closed-form boundary, and the groups in a fuzz run's JSON and figure."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from scipy.sparse.csgraph import connected_components
from scipy.spatial.distance import pdist, squareform

import avo_verify.cli as core_cli
from properties.causes import group_failures, safe_envelope
from properties.falsify import Evaluator
from properties.families import get_family
from properties.strategies import PERFECT, Case, corner_tags

FAM = get_family("crossing-clear")


def _case(fam, u) -> Case:
    x = fam.from_unit(u)
    sc = fam.scenario(x)
    return Case(sc, PERFECT, 0, corner_tags(sc, PERFECT), fam.name, tuple(float(v) for v in x))


def test_two_separate_blobs_are_two_groups_with_their_worst_member() -> None:
    rng = np.random.default_rng(3)
    a = 0.2 + 0.01 * rng.standard_normal((6, 4))
    b = 0.8 + 0.01 * rng.standard_normal((4, 4))
    fails = [(_case(FAM, u), -0.1 * (i + 1)) for i, u in enumerate(np.vstack([a, b]))]
    groups = group_failures(FAM, fails, radius=0.1)
    assert [g.size for g in groups] == [6, 4]
    assert groups[0].worst_robustness == pytest.approx(-0.6)
    assert groups[1].worst_robustness == pytest.approx(-1.0)
    assert groups[1].representative is fails[-1][0]
    # a repeated point counts once, with its worst robustness
    again = group_failures(FAM, [*fails, (fails[0][0], -5.0)], radius=0.1)
    assert again[0].size == 6 and again[0].worst_robustness == -5.0


@settings(max_examples=40, deadline=None)
@given(
    st.lists(st.lists(st.floats(0, 1), min_size=4, max_size=4), min_size=1, max_size=25),
    st.floats(0.01, 0.8),
)
def test_groups_are_the_components_of_the_radius_graph(points, radius) -> None:
    """Single linkage cut at r == connected components of 'distance <= r' (a differential
    check against scipy.sparse.csgraph on the unit-cube points)."""
    u = np.unique(np.array(points), axis=0)
    fails = [(_case(FAM, p), -1.0) for p in u]
    groups = group_failures(FAM, fails, radius=radius)
    x = FAM.to_unit(np.array([c.params for c, _ in fails]))
    d = squareform(pdist(x)) if len(x) > 1 else np.zeros((1, 1))
    n, labels = connected_components(d <= radius, directed=False)
    keys = {tuple(c.params) for c, _ in fails}
    if len(keys) == len(fails):  # no two unit points map to one family point
        assert sorted(g.size for g in groups) == sorted(np.bincount(labels).tolist())
        assert len(groups) == n


def test_grouping_does_not_depend_on_the_parameters_units() -> None:
    """A family with the timing in another range (a shifted box) groups the same points the
    same way: the clustering is in the normalised box."""
    shifted = get_family("crossing-clear-shifted")
    rng = np.random.default_rng(5)
    u = np.vstack([0.3 + 0.02 * rng.random((5, 4)), 0.7 + 0.02 * rng.random((5, 4))])
    a = group_failures(FAM, [(_case(FAM, p), -1.0) for p in u])
    b = group_failures(shifted, [(_case(shifted, p), -1.0) for p in u])
    assert [g.size for g in a] == [g.size for g in b] == [5, 5]
    np.testing.assert_allclose([g.centre for g in a], [g.centre for g in b], atol=1e-12)


def test_the_envelope_brackets_the_flip_of_a_closed_form_boundary() -> None:
    """``straight`` on a crossing: along ``timing`` the miss distance of the straight courses
    is known in closed form; the envelope's brackets must straddle where it crosses C_s."""
    ev = Evaluator("straight", "min_separation")
    x0 = np.array([90.0, 0.3, 20.0, 0.0])  # timing 0: a collision course
    sc = FAM.scenario(x0)
    rep = Case(sc, PERFECT, 0, corner_tags(sc, PERFECT), FAM.name, tuple(x0))
    assert ev.robustness([rep])[0] < 0
    env = safe_envelope(FAM, ev, rep, tol=1e-4)
    t = next(e for e in env if e.name == "timing")
    assert t.flip_below is not None and t.flip_above is not None
    for fail, ok in ((t.fails_below, t.flip_below), (t.fails_above, t.flip_above)):
        rob = ev.robustness([_case(FAM, FAM.to_unit([90.0, 0.3, 20.0, v])) for v in (fail, ok)])
        assert rob[0] < 0.0 <= rob[1]
        assert abs(fail - ok) <= 1e-4 * 3000.0 + 1e-9
    # the closed form: perpendicular crossing at 90 deg, rover speed vr, obstacle vo; the
    # obstacle is late by T s; the relative motion's closest distance is
    # vo T vr / hypot(vr, vo) (the relative velocity is (vr, -vo), offset (0, -vo T))
    vr, vo = FAM.setup.rover_speed, 0.3 * FAM.setup.rover_speed
    flip = FAM.setup.safety * np.hypot(vr, vo) / (vo * vr)
    assert t.flip_above == pytest.approx(flip, abs=1.0)  # the rover only runs straight
    assert t.flip_below == pytest.approx(-flip, abs=1.0)


@pytest.mark.slow
def test_fuzz_json_and_figure_have_the_groups_and_envelopes(tmp_path) -> None:
    out = tmp_path / "fz"
    code = core_cli.main(
        ["fuzz", "--method", "straight", "--family", "crossing-clear", "--budget", "128",
         "--seed", "2", "--strategy", "random", "--envelope-budget", "200",
         "--out", str(out)]
    )  # fmt: skip
    assert code == 1
    doc = json.loads((out / "fuzz.json").read_text())
    c = doc["causes"]
    assert "single-linkage" in c["algorithm"] and c["radius"] == 0.1
    assert c["n_groups"] == len(c["groups"]) >= 1
    assert sum(g["size"] for g in c["groups"]) == c["failures"] >= 1
    g = c["groups"][0]
    assert g["representative_replays"] and g["worst_robustness"] < 0
    assert set(g["worst_params"]) == set(FAM.names)
    assert [e["name"] for e in g["envelope"]] == list(FAM.names)
    assert (out / "causes.png").stat().st_size > 10_000
    # the representative replays to its recorded robustness
    rp = tmp_path / "rp"
    assert core_cli.main(["replay", str(out / g["file"]), "--out", str(rp)]) == 1
    metrics = json.loads((rp / "metrics.json").read_text())
    assert metrics["replay"]["reproduced"] is True
    assert metrics["replay"]["robustness"] == g["representative_replay_robustness"]
    assert doc["simulations"] == (
        doc["corpus_simulations"] + doc["search_simulations"] + doc["shrink_simulations"]
        + doc["cause_simulations"]
    )  # fmt: skip


def test_bad_group_radius_exits_2(tmp_path, capsys) -> None:
    code = core_cli.main(
        ["fuzz", "--method", "straight", "--family", "crossing-clear", "--budget", "4",
         "--group-radius", "0", "--out", str(tmp_path / "x")]
    )  # fmt: skip
    assert code == 2
    assert "group radius" in capsys.readouterr().err
