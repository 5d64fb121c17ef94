"""Reports: compare and report commands, self-contained escaped HTML, equal numbers, a browser."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import tempfile
from pathlib import Path

import numpy as np
import pytest

from avo_verify.cli import main
from avo_verify.scenario import resolve_scenario, save_scenario

METHODS = "avo,vo,straight"


@pytest.fixture(scope="module")
def campaign(tmp_path_factory) -> Path:
    """A small comparison on a scenario whose name would be a script if not escaped."""
    d = tmp_path_factory.mktemp("cmp")
    s = resolve_scenario("crossing")
    from dataclasses import replace

    evil = replace(s, name="<script>alert(1)</script>", description="x | y <b>bold</b>")
    save_scenario(evil, d / "evil.toml")
    out = d / "out"
    code = main(
        [
            "compare",
            str(d / "evil.toml"),
            "--methods",
            METHODS,
            "--episodes",
            "6",
            "--noise-sigma",
            "0.3",
            "--seed",
            "5",
            "--executor",
            "serial",
            "--out",
            str(out),
        ]
    )
    assert code == 0
    return out


@pytest.mark.slow
def test_compare_writes_the_three_files(campaign):
    for name in ("report.html", "report.md", "summary.json", "compare-spec.toml"):
        assert (campaign / name).is_file()
    summary = json.loads((campaign / "summary.json").read_text())
    assert list(summary["methods"]) == METHODS.split(",")


@pytest.mark.slow
def test_html_is_self_contained_and_escaped(campaign):
    html = (campaign / "report.html").read_text()
    # the only scripts are the encounter player's inline data and code
    scripts = re.findall(r"<script[^>]*>", html.replace("&lt;script&gt;", ""), re.I)
    assert scripts == ['<script type="application/json" id="player-data">', "<script>"]
    assert "alert(1)</script>" not in html.split('id="player-data">')[0]
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in html
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", html)
    assert "<link" not in html
    assert html.count("<svg") >= 4 + 3 * 3  # summary figures + Figs. 4-6 per method
    md = (campaign / "report.md").read_text()
    assert "<script>" not in md and "&lt;script&gt;" in md


def _cells(text: str, method: str, html: bool) -> list[str]:
    text = text[text.index('id="summary"') :] if html else text[text.index("## Details") :]
    if html:
        m = re.search(rf'<td class="name">{re.escape(method)}</td>(.*?)</tr>', text, re.S)
        return [
            re.sub(r"<[^>]+>", "", c).strip()
            for c in re.findall(r"<td[^>]*>(.*?)</td>", m.group(1), re.S)
        ]
    m = re.search(rf"^\| {re.escape(method)} \|(.*)\|$", text, re.M)
    return [c.strip() for c in m.group(1).split(" | ")]


def test_html_markdown_and_json_show_the_same_numbers(campaign):
    summary = json.loads((campaign / "summary.json").read_text())
    html = (campaign / "report.html").read_text()
    md = (campaign / "report.md").read_text()
    for method, s in summary["methods"].items():
        h, m = _cells(html, method, True), _cells(md, method, False)
        assert h == m, method
        n = s["episodes"]
        assert h[0] == str(n)
        assert h[2].startswith(f"{s['violations']}/{n} = ")
        assert h[3].startswith(f"{s['collisions']}/{n} = ")
        lo, hi = s["violation_ci"]
        assert f"[{100 * lo:.3g} %, {100 * hi:.3g} %]" in h[2]
        mins = [float(v) for v in h[4].split(" / ")]
        ms = s["min_separation"]
        np.testing.assert_allclose(mins, [ms["min"], ms["p05"], ms["median"]], rtol=1e-3)


def test_representative_replay_matches_the_stored_episode(campaign):
    html = (campaign / "report.html").read_text()
    assert "reproduced the stored minimum separation exactly" in html
    assert "did NOT reproduce" not in html


@pytest.mark.slow
def test_report_renders_again_from_the_stored_campaign(campaign, tmp_path):
    before = (campaign / "report.md").read_text()
    assert main(["report", str(campaign), "--out", str(tmp_path)]) == 0
    after = (tmp_path / "report.md").read_text()
    # same campaign, same numbers (the provenance lines name the output directory)
    strip = lambda t: re.sub(r"\| campaign directory \|.*\|", "", t)  # noqa: E731
    assert strip(after) == strip(before)


def test_report_of_a_non_campaign_exits_2(tmp_path, capsys):
    assert main(["report", str(tmp_path)]) == 2
    assert "not a finished campaign" in capsys.readouterr().err


def test_compare_bad_target_exits_2(tmp_path, capsys):
    assert main(["compare", "nowhere", "--out", str(tmp_path / "o")]) == 2
    assert "neither a campaign spec" in capsys.readouterr().err


def _render(browser: str, url: str, png: Path) -> str:
    profile = tempfile.mkdtemp()
    try:
        r = subprocess.run(
            [
                browser,
                "--headless",
                "--no-sandbox",
                "--disable-gpu",
                "--disable-quic",
                "--no-first-run",
                "--disable-background-networking",
                "--disable-component-update",
                "--disable-sync",
                f"--user-data-dir={profile}",
                "--enable-logging=stderr",
                "--v=0",
                "--window-size=1200,2000",
                f"--screenshot={png}",
                url,
            ],
            capture_output=True,
            text=True,
            timeout=120,
            check=False,
        )
    finally:
        shutil.rmtree(profile, ignore_errors=True)
    assert png.is_file(), r.stderr[-2000:]
    return r.stderr


def _not_blank(png: Path) -> float:
    import matplotlib.image as mpimg

    img = mpimg.imread(png)[..., :3]
    return float(img.std())


@pytest.mark.slow
def test_report_in_a_real_browser(campaign, tmp_path, chromium):
    png = tmp_path / "report.png"
    log = _render(chromium, (campaign / "report.html").as_uri(), png)
    console = [line for line in log.splitlines() if ":CONSOLE" in line]
    assert console == [], console
    assert _not_blank(png) > 0.05


@pytest.mark.slow
def test_the_browser_check_catches_errors_and_blank_pages(tmp_path, chromium):
    # negative controls: a page with a script error, and an empty page
    bad = tmp_path / "bad.html"
    bad.write_text("<html><body><script>undefinedFunction();</script></body></html>")
    log = _render(chromium, bad.as_uri(), tmp_path / "bad.png")
    assert any(":CONSOLE" in line and "undefinedFunction" in line for line in log.splitlines())
    blank = tmp_path / "blank.html"
    blank.write_text("<html><body></body></html>")
    _render(chromium, blank.as_uri(), tmp_path / "blank.png")
    assert _not_blank(tmp_path / "blank.png") < 0.01
