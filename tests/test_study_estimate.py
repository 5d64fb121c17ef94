"""``study --estimate``: per grid point, the rare violation probability beside the crude count.

The grid is the analytic lateral-offset case (``avo_verify.estimate.analytic``): the straight
rover passes a static obstacle whose lateral position is perturbed by ``sigma``, so the
violation probability of every grid point is known in closed form. 20 episodes see no
violation at either point; the estimates must agree with the closed form.
"""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path

import pytest

from avo_verify.cli import main
from avo_verify.estimate.analytic import lateral_probability

ROOT = Path(__file__).resolve().parents[1]
SIGMAS = (4.0, 5.0)

SPEC = """\
[study]
seed = 3
episodes = 20
methods = ["straight"]
scenario = "lateral.toml"
confidence = 0.95

[noise]

[perturb]
obstacle_position_sigma = 4.0

[[sweep]]
key = "perturb.obstacle_position_sigma"
values = [4.0, 5.0]
"""


@pytest.mark.slow
def test_study_estimate_agrees_with_the_closed_form_at_every_grid_point(tmp_path, capsys):
    shutil.copy(ROOT / "examples" / "estimate" / "lateral-offset.toml", tmp_path / "lateral.toml")
    (tmp_path / "study.toml").write_text(SPEC, encoding="utf-8")
    out = tmp_path / "out"
    argv = ["study", str(tmp_path / "study.toml"), "--out", str(out), "--executor", "serial"]
    assert main([*argv, "--estimate", "4000"]) == 0
    assert f"wrote {out / 'estimates.json'}" in capsys.readouterr().out
    doc = json.loads((out / "estimates.json").read_text(encoding="utf-8"))
    assert [p["point"] for p in doc["points"]] == [0, 1]
    for point, sigma in zip(doc["points"], SIGMAS, strict=True):
        assert point["grid"]["perturb.obstacle_position_sigma"] == sigma
        e = point["estimates"]["straight"]
        assert e["label"] == "estimate" and e["crude_violations"] == 0
        truth = lateral_probability(sigma)
        spread = math.sqrt(math.log1p(e["relative_error"] ** 2))
        assert abs(math.log(e["probability"] / truth)) <= 4.0 * spread, (e, truth)
        assert e["ci_low"] < e["probability"] < e["ci_high"]
        assert e["simulations"] <= 4000
    # the report shows them, labelled as estimates, beside the crude count
    md = (out / "report.md").read_text(encoding="utf-8")
    assert "Estimated violation probability (an estimate, not a bound)" in md
    for point in doc["points"]:
        p = point["estimates"]["straight"]["probability"]
        assert f"| {p:.3g} |" in md
    assert "0/20" in md
    html = (out / "report.html").read_text(encoding="utf-8")
    assert 'id="estimates"' in html


def test_a_study_without_estimate_writes_no_estimates(tmp_path):
    shutil.copy(ROOT / "examples" / "estimate" / "lateral-offset.toml", tmp_path / "lateral.toml")
    (tmp_path / "study.toml").write_text(SPEC, encoding="utf-8")
    out = tmp_path / "out"
    assert main(["study", str(tmp_path / "study.toml"), "--out", str(out), "--executor",
                 "serial"]) == 0  # fmt: skip
    assert not (out / "estimates.json").exists()
    assert "Estimated violation probability" not in (out / "report.md").read_text("utf-8")
