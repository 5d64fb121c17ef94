"""Per-step costs of the comparators, measured in closed loop (merged into ``avo-verify bench``).

:func:`run_comparator_bench` runs each controller in the simulator on a window of the
``crossing`` (M = 1) and ``paper`` (M = 3) scenarios that contains the encounters, and times
every controller call (``act``, one episode, so the figures are per rover-step). The window
starts from the straight-line state at ``t0`` (rover and obstacles moved along their initial
velocities), so warm starts, active sets and slack use are those of a real run, not of one
repeated problem. Figures are medians and 99th percentiles over the steps of both scenarios.

References, each run on the same closed loop:

- ``cbf_qp_naive_cvxpy_median_us``: the same QP built as a new ``cvxpy.Problem`` and solved
  with Clarabel at every step (what one writes without DPP); ``cbf_qp_cvxpy_param_median_us``:
  the parametric problem solved through ``problem.solve`` (DPP, cvxpy's own path);
- ``mpc_ipopt_median_ms`` / ``mpc_ipopt_p99_ms``: ``mpc-ipopt``, the same NLP and remedies
  solved by IPOPT, on the same windows as ``mpc`` (the default: the SQP, sqpmethod + qpOASES,
  ``mpc_median_ms`` / ``mpc_p99_ms``), the two runs alternated (twice each outside
  ``--quick``) so that the machine's load falls on both; ``mpc_paper_*`` and
  ``mpc_ipopt_paper_*`` are the ``paper`` window alone (N = 20, 3 obstacles) and
  ``mpc_ipopt_over_mpc_paper_median`` / ``_p99`` / ``_cpu_median`` their ratios
  (``avo-verify bench mpc`` runs these alone); ``*_cpu_*`` are the same calls in process CPU
  time (``time.process_time``), which a machine shared with other jobs inflates far less than
  wall time;
- ``mpc_naive_opti_median_ms``: the same NLP written as a ``casadi.Opti`` and solved with IPOPT
  at every step (primal warm start from the shifted solution, IPOPT defaults), on a shorter
  window inside the encounter; ``mpc_window_median_ms`` is the cached IPOPT solver
  (``mpc-ipopt``: the same solver, so the ratio is the caching's) on that window, and
  ``mpc_speedup_vs_naive`` compares the two.

The chance-constrained variants are timed beside their nominal methods under the same noisy
tracked sensing (0.5 m position noise, seed 0, so the tracks carry covariances and ``cbf-cc``
solves its SOCP): ``cbf_cc_median_us`` beside ``cbf_qp_noisy_median_us`` on both windows, and
``mpc_cc_median_ms`` beside ``mpc_noisy_median_ms`` on the ``crossing`` window.

Nothing is printed; the CLI prints and merges the dict.
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import replace
from typing import Any

import numpy as np

from avo_verify.controller import ControlOutput, Observation
from avo_verify.scenario import Scenario, resolve_scenario
from avo_verify.sensing import NoiseConfig, NoisySensor
from avo_verify.simulator import simulate
from comparators.cbf import CBFQP, QPData
from comparators.cbf_cc import ChanceConstrainedCBF
from comparators.mpc import MPC
from comparators.mpc_nlp import formulate
from comparators.orca import ORCA

__all__ = [
    "NaiveCvxpyCBF",
    "NaiveOptiMPC",
    "ParamCvxpyCBF",
    "resume",
    "run_comparator_bench",
    "run_mpc_bench",
    "window",
]


def window(scenario: Scenario, t0: float, steps: int) -> Scenario:
    """The scenario started at ``t0`` from the straight-line state, for ``steps`` steps.

    Parameters
    ----------
    scenario : Scenario
        The original scenario.
    t0 : float
        Start time (s): the rover and the obstacles are moved along their initial velocities.
    steps : int
        Control steps of the window (``t_max = steps * dt``).
    """
    r = scenario.rover
    h = r.heading
    rover = replace(
        r,
        position=(
            r.position[0] + r.speed * t0 * math.cos(h),
            r.position[1] + r.speed * t0 * math.sin(h),
        ),
    )
    obs = tuple(
        replace(
            o, position=(o.position[0] + o.velocity[0] * t0, o.position[1] + o.velocity[1] * t0)
        )
        for o in scenario.obstacles
    )
    sim = replace(scenario.sim, t_max=steps * scenario.sim.dt)
    return replace(scenario, rover=rover, sim=sim).with_obstacles(obs)


def resume(scenario: Scenario, trajectory: Any, k: int, steps: int) -> Scenario:
    """The scenario restarted from sample ``k`` of a recorded run, for ``steps`` steps.

    The rover's state and the true obstacle states at ``t[k]`` become the initial state, so a
    window can start in the middle of a controller's own avoidance manoeuvre.
    """
    x, y, psi = (float(u) for u in trajectory.rover[0, k])
    rover = replace(scenario.rover, position=(x, y), heading_deg=math.degrees(psi))
    obs = tuple(
        replace(
            o,
            position=(float(s[0]), float(s[1])),
            heading_deg=math.degrees(math.atan2(s[3], s[2])),
            speed=float(math.hypot(s[2], s[3])),
        )
        for o, s in zip(scenario.obstacles, trajectory.obstacles[0, k], strict=True)
    )
    sim = replace(scenario.sim, t_max=steps * scenario.sim.dt)
    return replace(scenario, rover=rover, sim=sim).with_obstacles(obs)


class _Timed:
    """Wraps a controller and records the wall time of every ``act`` call (us)."""

    def __init__(self, inner: Any) -> None:
        self.inner = inner
        self.name = inner.name
        self.call_us: list[float] = []
        self.cpu_us: list[float] = []
        self.solve_us: list[float] = []
        self.iterations: list[int] = []
        self.retries: list[int] = []

    def reset(self, n_episodes: int, seed: int | np.ndarray | None = None) -> None:
        self.inner.reset(n_episodes, seed)

    def describe(self) -> dict[str, Any]:
        return self.inner.describe()

    def act(self, obs: Observation) -> ControlOutput:
        t0, c0 = time.perf_counter(), time.process_time()
        out = self.inner.act(obs)
        self.call_us.append((time.perf_counter() - t0) * 1e6)
        self.cpu_us.append((time.process_time() - c0) * 1e6)
        if "solve_us" in out.info:
            self.solve_us.append(float(np.sum(out.info["solve_us"])))
        if "iterations" in out.info:
            self.iterations.append(int(np.sum(out.info["iterations"])))
        if "cold_retry" in out.info:
            self.retries.append(int(np.sum(out.info["cold_retry"])))
        return out


class ParamCvxpyCBF(CBFQP):
    """:class:`CBFQP` solved through cvxpy's own parametric path (``problem.solve``)."""

    def solve_fast(self, d: QPData, b: int | None = None) -> tuple[float, np.ndarray, str]:
        tau, slack, status = self.solve_reference(d)
        return tau, slack, "Solved" if status in ("optimal", "optimal_inaccurate") else status


class NaiveCvxpyCBF(CBFQP):
    """:class:`CBFQP` with the QP rebuilt as a new ``cvxpy.Problem`` every step (a reference)."""

    def solve_fast(self, d: QPData, b: int | None = None) -> tuple[float, np.ndarray, str]:
        import cvxpy as cp  # slow import: cvxpy

        m = len(d.A)
        tau = cp.Variable()
        s = cp.Variable(m)
        problem = cp.Problem(
            cp.Minimize(cp.square(tau - d.nominal) + self.slack_weight * cp.sum(s)),
            [cp.multiply(d.A, tau) + d.B + s >= 0, s >= 0, tau >= d.lo, tau <= d.hi],
        )
        problem.solve(solver=cp.CLARABEL, max_iter=self.max_iter)
        if tau.value is None:
            return float("nan"), np.full(m, np.nan), str(problem.status)
        ok = problem.status in ("optimal", "optimal_inaccurate")
        return float(tau.value), np.asarray(s.value), "Solved" if ok else str(problem.status)


class _OptiSolver:
    """Quacks like a cached ``nlpsol``, but builds a ``casadi.Opti`` on every call."""

    def __init__(self, m: int, n: int, settings: dict[str, Any]) -> None:
        self.m, self.n, self.settings = m, n, settings
        self._stats: dict[str, Any] = {}

    def stats(self) -> dict[str, Any]:
        return self._stats

    def __call__(self, *, p, lbx, ubx, lbg, ubg, x0, **_ignored: Any) -> dict[str, Any]:
        import casadi as ca  # slow import: casadi

        n, m = self.n, self.m
        opti = ca.Opti()
        tau = opti.variable(n)
        slack = opti.variable(n)
        cost, g = formulate(tau, slack, ca.DM(p), m, n, self.settings)
        opti.minimize(cost)
        opti.subject_to(opti.bounded(lbx[:n], tau, ubx[:n]))
        opti.subject_to(slack >= 0)
        if np.isfinite(ubg[0]):
            opti.subject_to(opti.bounded(lbg[:n], g[:n], ubg[:n]))
        if m:
            opti.subject_to(g[n:] >= 0)
        opti.set_initial(tau, x0[:n])
        opti.set_initial(slack, x0[n:])
        opti.solver(
            "ipopt",
            {"print_time": False},
            {
                "print_level": 0,
                "sb": "yes",
                "max_iter": int(self.settings["max_iter"]),
                "tol": float(self.settings["tol"]),
            },
        )
        try:
            sol = opti.solve()
            x = np.concatenate([np.atleast_1d(sol.value(tau)), np.atleast_1d(sol.value(slack))])
        except RuntimeError:
            x = np.concatenate(
                [np.atleast_1d(opti.debug.value(tau)), np.atleast_1d(opti.debug.value(slack))]
            )
        self._stats = dict(opti.stats())
        return {"x": x, "lam_x": np.zeros(2 * n), "lam_g": np.zeros(n + n * m)}


class _OptiNLP:
    def __init__(self, m: int, n: int, settings: dict[str, Any]) -> None:
        self.cold = self.warm = _OptiSolver(m, n, settings)
        self.sqp = False

    def retries(self, solver: Any) -> list[tuple[Any, bool]]:
        return []  # one solver object: nothing colder to retry with


class NaiveOptiMPC(MPC):
    """:class:`MPC` with the NLP rebuilt as a ``casadi.Opti`` and solved at every step."""

    def __init__(self) -> None:
        super().__init__(solver="ipopt", name="mpc-naive-opti")

    def nlp(self, m: int, episode: int | None = None) -> Any:
        """The Opti NLP for ``m`` obstacles (IPOPT: shared by the episodes)."""
        if m not in self._nlps:
            # the Opti NLP stands in for MPC's NLP (the same solve interface, another class)
            self._nlps[m] = _OptiNLP(m, self.horizon, self.settings)  # type: ignore[assignment]
        return self._nlps[m]


def _run(
    scenario: Scenario, controller: Any, record: bool = False, sensor: Any = None
) -> tuple[_Timed, dict[str, Any], Any]:
    timed = _Timed(controller)
    res = simulate(scenario, timed, record=record, sensor=sensor)
    return timed, res.episode_metrics(0), res.trajectory


def _noisy() -> Any:
    """A fresh noisy tracked sensor (0.5 m position noise, seed 0)."""
    return NoisySensor(NoiseConfig(position_sigma=0.5, accel_sigma=0.001), seed=0)


def _stat(values: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(values, dtype=float), q)) if values else float("nan")


class _Pool:
    """Per-call samples and counts, pooled over the windows of a benchmark."""

    def __init__(self) -> None:
        self.pooled: dict[str, list[float]] = {}
        self.counts: dict[str, int] = {}

    def add(self, key: str, values: list[float]) -> None:
        self.pooled.setdefault(key, []).extend(values)

    def count(self, key: str, value: int) -> None:
        self.counts[key] = self.counts.get(key, 0) + int(value)


def _mpc_pair(
    scen: Scenario,
    name: str,
    add: Callable[[str, list[float]], None],
    count: Callable[[str, int], None],
    info: dict[str, Any],
    repeats: int,
) -> Any:
    """``mpc`` (the SQP) and ``mpc-ipopt`` on the same window, alternated ``repeats`` times so
    that a change in the machine's load falls on both; returns the first ``mpc`` trajectory."""
    traj = None
    for r in range(repeats):
        for key, ctrl in (("mpc", MPC()), ("mpc_ipopt", MPC(solver="ipopt", name="mpc-ipopt"))):
            timed, m, tr = _run(scen, ctrl, record=traj is None)
            traj = tr if traj is None else traj
            for k in ("", f"_{name}"):
                add(f"{key}_call{k}", [u / 1e3 for u in timed.call_us])
                add(f"{key}_cpu{k}", [u / 1e3 for u in timed.cpu_us])
                add(f"{key}_iter{k}", [float(i) for i in timed.iterations])
            add(f"{key}_solve", [u / 1e3 for u in timed.solve_us])
            if r == 0:  # the runs are deterministic: count each window once
                count(f"{key}_solver_failures", m["solver_failures"])
                count(f"{key}_fallback_steps", m["fallback_steps"])
                count(f"{key}_slack_steps", m["slack_steps"])
                count(f"{key}_cold_retries", sum(timed.retries))
                info[f"{key}_min_separation_m"] = m["min_separation"]
    return traj


def _mpc_figures(pooled: dict[str, list[float]]) -> dict[str, float]:
    """The MPC figures: ``mpc`` (the SQP) beside ``mpc-ipopt``, pooled and on the ``paper`` window
    (N = 20, M = 3)."""
    out: dict[str, float] = {}
    for key in ("mpc", "mpc_ipopt"):
        out[f"{key}_median_ms"] = _stat(pooled[f"{key}_call"], 50)
        out[f"{key}_p99_ms"] = _stat(pooled[f"{key}_call"], 99)
        out[f"{key}_solve_median_ms"] = _stat(pooled[f"{key}_solve"], 50)
        out[f"{key}_iterations_median"] = _stat(pooled[f"{key}_iter"], 50)
        if f"{key}_call_paper" in pooled:
            out[f"{key}_paper_median_ms"] = _stat(pooled[f"{key}_call_paper"], 50)
            out[f"{key}_paper_p99_ms"] = _stat(pooled[f"{key}_call_paper"], 99)
            out[f"{key}_paper_cpu_median_ms"] = _stat(pooled[f"{key}_cpu_paper"], 50)
            out[f"{key}_paper_cpu_p99_ms"] = _stat(pooled[f"{key}_cpu_paper"], 99)
            out[f"{key}_paper_iterations_p99"] = _stat(pooled[f"{key}_iter_paper"], 99)
    for fig in ("paper_median_ms", "paper_p99_ms", "paper_cpu_median_ms", "median_ms"):
        if f"mpc_{fig}" in out:
            ratio = out[f"mpc_ipopt_{fig}"] / out[f"mpc_{fig}"]
            out[f"mpc_ipopt_over_mpc_{fig.removesuffix('_ms')}"] = ratio
    return out


def run_mpc_bench(quick: bool = False) -> dict[str, Any]:
    """``mpc`` (the SQP) against ``mpc-ipopt`` alone (``avo-verify bench mpc``): the windows of
    :func:`run_comparator_bench`, the same keys as its MPC figures.

    Parameters
    ----------
    quick : bool
        400-step windows, one run each (else 900 steps, two alternated runs each).

    Returns
    -------
    dict
        ``mpc_*`` medians and 99th percentiles per controller call (ms), their ratios, the
        failure, fallback, slack and cold-retry counts, and ``"mpc_windows"`` details.
    """
    steps = 400 if quick else 900
    pool = _Pool()
    add, count, pooled, counts = pool.add, pool.count, pool.pooled, pool.counts
    details: dict[str, Any] = {}

    for name, t0 in (("crossing", 300.0), ("paper", 250.0)):
        base = resolve_scenario(name)
        info: dict[str, Any] = {"n_obstacles": base.n_obstacles, "t0_s": t0, "steps": steps}
        _mpc_pair(window(base, t0, steps), name, add, count, info, repeats=1 if quick else 2)
        details[name] = info
    return {**_mpc_figures(pooled), **counts, "mpc_bench_quick": quick, "mpc_windows": details}


def run_comparator_bench(quick: bool = False) -> dict[str, Any]:
    """Measure the comparators' per-step costs in closed loop (see the module docstring).

    Parameters
    ----------
    quick : bool
        Shorter windows (well under a minute in all).

    Returns
    -------
    dict
        Medians and 99th percentiles (``*_us`` microseconds, ``*_ms`` milliseconds) per
        controller call, failure and fallback counts, the naive references and the speed-ups,
        and per-scenario details under ``"comparator_windows"``.
    """
    steps = 400 if quick else 900
    naive_steps = 15 if quick else 100
    naive_cbf_steps = 150 if quick else steps
    plan = {
        # name: (window start t0 (s), naive MPC window start (s)); encounters lie inside
        "crossing": (300.0, 470.0),
        "paper": (250.0, 390.0),
    }
    pool = _Pool()
    add, count, pooled, counts = pool.add, pool.count, pool.pooled, pool.counts
    details: dict[str, Any] = {}

    for name, (t0, t_naive) in plan.items():
        base = resolve_scenario(name)
        scen = window(base, t0, steps)
        cbf_short = window(base, t0, naive_cbf_steps)
        info: dict[str, Any] = {"n_obstacles": base.n_obstacles, "t0_s": t0, "steps": steps}

        cbf, m, _ = _run(scen, CBFQP())
        add("cbf_call", cbf.call_us)
        add("cbf_solve", cbf.solve_us)
        count("cbf_solver_failures", m["solver_failures"])
        count("cbf_fallback_steps", m["fallback_steps"])
        count("cbf_slack_steps", m["slack_steps"])
        info["cbf_min_separation_m"] = m["min_separation"]

        naive, m, _ = _run(cbf_short, NaiveCvxpyCBF())
        add("cbf_naive", naive.call_us)
        count("cbf_naive_solver_failures", m["solver_failures"])
        param, m, _ = _run(cbf_short, ParamCvxpyCBF())
        add("cbf_param", param.call_us)
        count("cbf_param_solver_failures", m["solver_failures"])

        traj = _mpc_pair(scen, name, add, count, info, repeats=1 if quick else 2)

        # the naive reference restarts from the MPC's own state inside the encounter
        short = resume(scen, traj, round((t_naive - t0) / base.sim.dt), naive_steps)
        fast_w, m, _ = _run(short, MPC(solver="ipopt", name="mpc-ipopt"))
        add("mpc_window", [u / 1e3 for u in fast_w.call_us])
        add("mpc_window_iter", [float(i) for i in fast_w.iterations])
        count("mpc_window_solver_failures", m["solver_failures"])
        naive_w, m, _ = _run(short, NaiveOptiMPC())
        add("mpc_naive", [u / 1e3 for u in naive_w.call_us])
        add("mpc_naive_iter", [float(i) for i in naive_w.iterations])
        count("mpc_naive_solver_failures", m["solver_failures"])
        info["mpc_naive_window"] = {"t0_s": t_naive, "steps": naive_steps}

        # the chance-constrained variants beside their nominal methods, same noisy tracks
        cbf_n, _, _ = _run(scen, CBFQP(), sensor=_noisy())
        add("cbf_noisy", cbf_n.call_us)
        cbf_cc, m, _ = _run(scen, ChanceConstrainedCBF(), sensor=_noisy())
        add("cbf_cc", cbf_cc.call_us)
        count("cbf_cc_solver_failures", m["solver_failures"])
        if name == "crossing":
            mpc_n, _, _ = _run(scen, MPC(), sensor=_noisy())
            add("mpc_noisy", [u / 1e3 for u in mpc_n.call_us])
            mpc_cc, m, _ = _run(scen, MPC(risk_level=0.01, name="mpc-cc"), sensor=_noisy())
            add("mpc_cc", [u / 1e3 for u in mpc_cc.call_us])
            count("mpc_cc_solver_failures", m["solver_failures"])

        orca, m, _ = _run(scen, ORCA())
        add("orca_call", orca.call_us)
        count("orca_fallback_steps", m["fallback_steps"])
        info["orca_min_separation_m"] = m["min_separation"]
        details[name] = info

    out: dict[str, Any] = {
        "cbf_qp_median_us": _stat(pooled["cbf_call"], 50),
        "cbf_qp_p99_us": _stat(pooled["cbf_call"], 99),
        "cbf_qp_solve_median_us": _stat(pooled["cbf_solve"], 50),
        "cbf_qp_naive_cvxpy_median_us": _stat(pooled["cbf_naive"], 50),
        "cbf_qp_cvxpy_param_median_us": _stat(pooled["cbf_param"], 50),
        **_mpc_figures(pooled),
        "mpc_window_median_ms": _stat(pooled["mpc_window"], 50),
        "mpc_window_iterations_median": _stat(pooled["mpc_window_iter"], 50),
        "mpc_naive_opti_median_ms": _stat(pooled["mpc_naive"], 50),
        "mpc_naive_opti_iterations_median": _stat(pooled["mpc_naive_iter"], 50),
        "cbf_qp_noisy_median_us": _stat(pooled["cbf_noisy"], 50),
        "cbf_cc_median_us": _stat(pooled["cbf_cc"], 50),
        "cbf_cc_p99_us": _stat(pooled["cbf_cc"], 99),
        "mpc_noisy_median_ms": _stat(pooled["mpc_noisy"], 50),
        "mpc_cc_median_ms": _stat(pooled["mpc_cc"], 50),
        "orca_median_us": _stat(pooled["orca_call"], 50),
        "orca_p99_us": _stat(pooled["orca_call"], 99),
        **counts,
    }
    out["cbf_speedup_vs_naive"] = out["cbf_qp_naive_cvxpy_median_us"] / out["cbf_qp_median_us"]
    out["cbf_speedup_vs_cvxpy_param"] = (
        out["cbf_qp_cvxpy_param_median_us"] / out["cbf_qp_median_us"]
    )
    out["mpc_speedup_vs_naive"] = out["mpc_naive_opti_median_ms"] / out["mpc_window_median_ms"]
    out["comparator_bench_quick"] = quick
    out["comparator_windows"] = details
    return out
