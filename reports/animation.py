"""The encounter player of the HTML report: replayed episodes, drawn on a canvas.

For each method the report replays two episodes from their seeds (:mod:`reports.report`): the
representative one (the same episode for every method) and the method's worst (its smallest
minimum separation). :func:`episode_frames` turns a recorded trajectory into at most
:data:`MAX_FRAMES` frames of true positions (the rover, every obstacle); :func:`player_html`
returns the player: a canvas with the paths so far, the obstacles with their ``C_s`` circles
(the rover's centre inside one is a violation), a time slider, play and pause, and a list of
the episodes. The data are inline JSON and the script is inline: no file or network is
fetched, so the page plays from disk.

``report.html#selftest`` runs the player's own check on load (play, pause, the frame moved
and then held) and writes the outcome into ``data-selftest`` of the player element: the
browser test reads it from the DOM.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

__all__ = ["MAX_FRAMES", "episode_frames", "player_html"]

MAX_FRAMES = 240
"""Frames per episode at most (the samples are thinned evenly; the last one is kept)."""


def episode_frames(
    trajectory: Any,
    scenario: Any,
    *,
    method: str,
    kind: str,
    episode: int,
    metrics: Mapping[str, Any],
) -> dict[str, Any]:
    """One episode of the player, JSON-ready (metres, seconds, 2 decimals).

    Parameters
    ----------
    trajectory : avo_verify.simulator.Trajectory
        A one-episode recording.
    scenario : avo_verify.scenario.Scenario
        The episode's scenario (radii, ``C_s``, goal).
    method, kind : str
        The method and ``"representative"`` or ``"worst"``.
    episode : int
        The episode index.
    metrics : mapping
        :meth:`SimResult.episode_metrics` of the replay (shown beside the player).
    """
    active = np.flatnonzero(trajectory.active[0])
    last = int(active[-1]) if active.size else 0
    stride = max(1, math.ceil((last + 1) / MAX_FRAMES))
    idx = np.unique(np.r_[np.arange(0, last + 1, stride), last])
    rover = np.round(trajectory.rover[0, idx, :2], 2)
    obs = np.round(trajectory.obstacles[0, idx, :, :2], 2)
    return {
        "method": method,
        "kind": kind,
        "episode": int(episode),
        "t": np.round(trajectory.t[idx], 2).tolist(),
        "rover": rover.tolist(),
        "obstacles": np.where(np.isfinite(obs), obs, np.array(None)).tolist(),
        "rover_radius": float(scenario.rover.radius),
        "radii": [float(o.radius) for o in (*scenario.obstacles, *scenario.tracks)],
        "cs": float(scenario.safety.min_separation),
        "goal": [float(v) for v in scenario.goal.position],
        "goal_radius": float(scenario.goal.radius),
        "label": (
            f"{method}: {kind} (episode {episode}); min separation "
            f"{_g(metrics.get('min_separation'))} m at t = "
            f"{_g(metrics.get('min_separation_time'))} s, violation depth "
            f"{_g(metrics.get('violation_depth'))} m, time inside C_s "
            f"{_g(metrics.get('time_inside_cs'))} s; "
            + (
                f"reached the goal at t = {_g(metrics.get('time_to_goal'))} s"
                if metrics.get("reached_goal")
                else "did not reach the goal"
            )
        ),
    }


def _g(v: Any) -> str:
    return "n/a" if v is None else f"{float(v):.4g}"


_SCRIPT = r"""
(function () {
  var root = document.getElementById("player");
  var data = JSON.parse(document.getElementById("player-data").textContent);
  var canvas = root.querySelector("canvas"), ctx = canvas.getContext("2d");
  var select = root.querySelector("select"), slider = root.querySelector("input[type=range]");
  var button = root.querySelector("button"), clock = root.querySelector(".clock");
  var label = root.querySelector(".label");
  var ep = data[0], frame = 0, timer = null, box = null;
  data.forEach(function (d, i) {
    var o = document.createElement("option"); o.value = i;
    o.textContent = d.method + ": " + d.kind + " (episode " + d.episode + ")";
    select.appendChild(o);
  });
  function bounds(d) {
    var xs = [d.goal[0]], ys = [d.goal[1]];
    d.rover.forEach(function (p) { xs.push(p[0]); ys.push(p[1]); });
    d.obstacles.forEach(function (f) { f.forEach(function (p) {
      if (p[0] !== null) { xs.push(p[0]); ys.push(p[1]); } }); });
    var pad = d.cs + 2, x0 = Math.min.apply(null, xs) - pad, x1 = Math.max.apply(null, xs) + pad;
    var y0 = Math.min.apply(null, ys) - pad, y1 = Math.max.apply(null, ys) + pad;
    var s = Math.min(canvas.width / (x1 - x0), canvas.height / (y1 - y0));
    return {x0: x0, y1: y1, s: s};
  }
  function X(x) { return (x - box.x0) * box.s; }
  function Y(y) { return (box.y1 - y) * box.s; }
  function circle(x, y, r, fill, stroke, dash) {
    ctx.beginPath(); ctx.arc(X(x), Y(y), Math.max(r * box.s, 1.5), 0, 2 * Math.PI);
    ctx.setLineDash(dash || []);
    if (fill) { ctx.fillStyle = fill; ctx.fill(); }
    if (stroke) { ctx.strokeStyle = stroke; ctx.stroke(); }
    ctx.setLineDash([]);
  }
  function path(points, upto, color, width) {
    ctx.beginPath(); var started = false;
    for (var k = 0; k <= upto; k++) {
      var p = points[k]; if (p[0] === null) { started = false; continue; }
      if (!started) { ctx.moveTo(X(p[0]), Y(p[1])); started = true; }
      else { ctx.lineTo(X(p[0]), Y(p[1])); }
    }
    ctx.strokeStyle = color; ctx.lineWidth = width; ctx.stroke(); ctx.lineWidth = 1;
  }
  var colors = ["#1f77b4", "#ff7f0e", "#2ca02c", "#d62728", "#9467bd", "#8c564b"];
  function draw() {
    ctx.clearRect(0, 0, canvas.width, canvas.height);
    circle(ep.goal[0], ep.goal[1], ep.goal_radius, "#2a2", null);
    path(ep.rover, ep.rover.length - 1, "#ddd", 1);
    path(ep.rover, frame, "#000", 2);
    var n = ep.radii.length;
    for (var i = 0; i < n; i++) {
      var c = colors[i % colors.length];
      var track = ep.obstacles.map(function (f) { return f[i]; });
      path(track, frame, c, 1);
      var p = ep.obstacles[frame][i];
      if (p[0] === null) continue;
      circle(p[0], p[1], ep.radii[i], c, null);
      circle(p[0], p[1], ep.cs, null, c, [4, 3]);
    }
    var r = ep.rover[frame];
    circle(r[0], r[1], ep.rover_radius, "#000", null);
    clock.textContent = "t = " + ep.t[frame].toFixed(0) + " s (frame " + (frame + 1) + "/" +
      ep.t.length + ")";
    slider.value = frame; root.setAttribute("data-frame", frame);
  }
  function show(i) {
    ep = data[i]; box = bounds(ep); slider.max = ep.t.length - 1; frame = 0;
    label.textContent = ep.label; draw();
  }
  function pause() {
    if (timer !== null) { clearInterval(timer); timer = null; }
    button.textContent = "play"; root.setAttribute("data-playing", "no");
  }
  function play() {
    if (timer !== null) return;
    if (frame >= ep.t.length - 1) frame = 0;
    button.textContent = "pause"; root.setAttribute("data-playing", "yes");
    timer = setInterval(function () {
      if (frame >= ep.t.length - 1) { pause(); return; }
      frame += 1; draw();
    }, 50);
  }
  button.addEventListener("click", function () { if (timer === null) play(); else pause(); });
  slider.addEventListener("input", function () { frame = +slider.value; draw(); });
  select.addEventListener("change", function () { pause(); show(+select.value); });
  show(0);
  if (location.hash === "#selftest") {
    var start = frame;
    button.click();
    setTimeout(function () {
      button.click();
      var moved = frame, playing = root.getAttribute("data-playing");
      setTimeout(function () {
        var held = frame === moved;
        slider.value = 3; slider.dispatchEvent(new Event("input"));
        var sought = frame === 3;
        select.value = data.length - 1; select.dispatchEvent(new Event("change"));
        var switched = label.textContent === data[data.length - 1].label;
        root.setAttribute("data-selftest", (moved > start && playing === "no" && held &&
          sought && switched ? "ok" : "fail") + " start=" + start + " moved=" + moved +
          " held=" + held + " sought=" + sought + " switched=" + switched);
      }, 400);
    }, 600);
  }
})();
"""


def player_html(episodes: Sequence[Mapping[str, Any]]) -> str:
    """The player's HTML (the element, its data and its script); empty without episodes."""
    if not episodes:
        return ""
    data = json.dumps(list(episodes), separators=(",", ":"), allow_nan=False)
    data = data.replace("</", "<\\/")  # a label can never close the script element
    return (
        '<div id="player" data-frame="0" data-playing="no">'
        "<p><label>episode <select></select></label> "
        '<button type="button">play</button> '
        '<input type="range" min="0" max="0" value="0" step="1" style="width:50%"> '
        '<span class="clock"></span></p>'
        '<p class="note label"></p>'
        '<canvas width="900" height="560" style="border:1px solid #ccc;max-width:100%">'
        "</canvas></div>\n"
        f'<script type="application/json" id="player-data">{data}</script>\n'
        f"<script>{_SCRIPT}</script>\n"
    )
