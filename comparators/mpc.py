"""Nonlinear MPC (CasADi: SQP with qpOASES by default, or IPOPT) for the constant-speed
rover, batched over episodes.

Prediction model
----------------
Over a horizon of ``N`` steps of length ``h`` (``step``, default the control step ``dt``) the
heading commands ``tau_0 .. tau_{N-1}`` are held piecewise constant, exactly as the simulator
applies them. The heading is discretised exactly, ``psi_{k+1} = tau_k + (psi_k - tau_k)
e^{-c h}``; the position with RK4, which for ``p' = v e(psi(t))`` (no dependence on ``p``)
is Simpson's rule on the exact heading profile: ``p_{k+1} = p_k + v h (e(psi_k) +
4 e(psi_{k+1/2}) + e(psi_{k+1})) / 6`` with ``psi_{k+1/2} = tau_k + (psi_k - tau_k)
e^{-c h / 2}``. Against the simulator's exact step, for the paper's rover (0.044 m/s, c = 0.5
1/s, h = 1 s), the error per step is 1e-6 m for ``|tau - psi| = 0.5`` rad and 6e-5 m for pi.
The turn-rate bound of the plant (a saturation of ``psi'``) is not modelled; instead
``|psi_{k+1} - psi_k| <= omega_max h`` is a constraint when ``omega_max`` is finite.
Obstacles are predicted at constant velocity from their estimates, ``p_o(t_k) = p_o + v_o k h``.

Problem (per episode and step)::

    minimise   sum_k sqrt(|p_k - g|^2 + eps^2)                      goal tracking (m)
               + rate_weight sum_k (tau_k - tau_{k-1})^2            (tau_{-1} = psi_0)
               + slack_weight sum_k s_k                             exact L1 penalty
    subject to |p_k - p_oi(t_k)|^2 >= (C_s + t_ki)^2 + l_i^2 / 4 - s_k,   k = 1..N, visible i
               s_k >= 0
               |psi_k - psi_{k-1}| <= omega_max h                   (finite omega_max)
               psi_0 - tau_range <= tau_k <= psi_0 + tau_range

The separation is imposed at the prediction instants, but the metrics measure the continuous
minimum, not only at the samples. Between two instants the relative position moves along a chord of
length at most ``l_i = (v + |v_oi|) h``; if both ends lie outside the circle of radius
``sqrt(C_s^2 + l_i^2 / 4)``, the whole chord lies outside ``C_s``. That margin (0.13 mm of
radius for the paper's bodies) is on by default (``intersample_margin``); without it the MPC
rides the ``C_s`` circle about 0.1 mm inside between samples, and every run "violates".
One slack per prediction step, shared by the obstacles (m^2). The L1 penalty is exact: with
``slack_weight`` above the constraint multipliers (about ``N / (2 C_s)`` for this cost), the
slack is zero whenever the separation can be kept.

``t_ki`` is 0 for ``mpc`` and ``mpc-naive``; ``mpc-cc`` sets it to the chance-constraint
tightening ``kappa sqrt(n^T P_k n)`` (``kappa = Phi^-1(1 - risk_level)``) with the track's
position covariance propagated by the constant-velocity model, ``P_k = P_pp + t_k (P_pv +
P_vp) + t_k^2 P_vv`` (no process noise: the controller does not know the tracker's), and ``n``
the unit vector from the rover's position predicted at ``t_k`` (the last plan shifted, or the
straight LOS course at first) to the obstacle's predicted mean. Every variant runs the same
NLP, so with zero covariance ``mpc-cc`` is ``mpc`` bit for bit.

Single shooting, not multiple shooting: the states are an explicit, cheap function of the
commands (the heading recursion is exponentially stable, so a rollout over 20 steps is well
conditioned), and eliminating them leaves IPOPT ``2 N`` variables instead of ``5 N`` plus
``3 N`` equality constraints; the Jacobians stay small and dense at this horizon.

Solvers
-------
One NLP per number of obstacles ``M`` (with ``N`` and the settings fixed by the instance),
built once and cached on the instance, with every scenario number a parameter ``p``: rover
state, goal, obstacle estimates and visibility, ``C_s``, speed, ``c``, ``h``. The turn-rate
bound enters as the bounds ``lbg``/``ubg`` of the heading increments (``inf`` when absent).
Two solver objects share the NLP: a cold one for the first solve of an episode (from the LOS
guess) and for the multi-start, and a warm one started from the last solution shifted by one
step, primal and multipliers. With the SQP every episode has its own pair (copies made on its
first solve, :meth:`MPC.nlp`): qpOASES hot-starts each QP from its object's last one, so shared
objects made an episode's numbers depend on the batch it ran in.

``solver="sqp"`` (default: ``mpc``, ``mpc-cc``): CasADi's ``sqpmethod``, a line-search SQP
(L1 merit), with the exact Hessian of the Lagrangian, its eigenvalues clipped to be positive
semi-definite (``convexify_strategy="eigen-clip"``: the separation constraints make it
indefinite), and qpOASES, a dense active-set QP solver, for its subproblems. Single shooting
leaves a dense QP of 2 N = 40 variables and N (1 + M) constraints: the condensed form for
which dense active-set solvers are the standard choice at this size (a banded solver such as
HPIPM or FATROP pays for the multiple-shooting structure that single shooting does not have;
DAQP needs a strictly convex QP, and the slacks have no curvature). It runs to convergence
(KKT residuals below ``sqp_tol`` = 1e-6), not a fixed number of iterations: warm-started from
the shifted plan it converges in 0 or 1 iteration on most steps (median 0, 99th percentile 3
on the ``paper`` scenario), which is the real-time iteration's cost without its truncation
error; a warm solve still unconverged after ``warm_max_iter`` (20) iterations is a failure.
Measured (``avo-verify bench mpc``, N = 20, 3 obstacles, same run): see the README. Other
plugins tried here: qrqp and OSQP fail or crawl on this QP; proxqp is as slow as IPOPT.

Slack steps go to IPOPT (``slack_ipopt``, default on): when the SQP's plan needs slack, the
step is solved as ``mpc-ipopt`` solves it, IPOPT from the same start, and the multi-start
below with cold IPOPT. Without that rule the SQP was as safe as IPOPT on every built-in (no
slack step there) but not under noise, where the slack is used on about 20 % of the steps:
paper, 0.5 m position noise, 14 paired episodes (``avo-verify compare paper --methods
mpc-sqp,mpc --episodes 20 --noise-sigma 0.5 --seed 0``, stopped at 14, when the SQP was
``mpc-sqp`` and ``mpc`` IPOPT): the SQP collided in
10 / 14 (95 % CI [0.42, 0.92]), IPOPT in 0 / 14 ([0, 0.23]), worst separations 0.30 m
against 4.38 m. The likely mechanism (not isolated): with the slack in use the L1-penalised
problem is non-smooth, and the active-set SQP, from the shifted plan, stops at the nearest
stationary point, one that drives on with slack, while IPOPT's barrier path from the interior
finds the avoiding plan; the multi-start only switches to slack-free plans, which noisy
estimates inside ``C_s`` do not allow. That was measured before the branch fix below (a
flipped turn near an obstacle may have been part of it); not re-measured without the rule
since.

The multi-start is skipped where no plan can be slack-free: when, for some prediction step
and visible obstacle, the constraint forces a slack whatever the commands (the rover is never
more than ``k v h`` from its start after ``k`` steps;
:func:`comparators.mpc_nlp.slack_unavoidable`). Its two cold IPOPT solves could only return
plans it discards, and IPOPT keeps no state between calls, so every number is the same
(``tests/test_mpc_unavoidable.py``), at about a quarter less CPU per noisy ``mpc-cc``
episode on the paper scenario.

``solver="ipopt"`` (``mpc-ipopt``, ``mpc-cc-ipopt``, ``mpc-naive``): IPOPT, cold with its
defaults, warm with ``warm_start_init_point`` and a small ``mu_init``: the reference the SQP
is measured against (``avo-verify bench mpc``). Before the branch fix below, the SQP reached
the goal in 15 of 20 episodes of the paired noisy campaign where IPOPT reached it in 20
(``avo-verify compare paper --methods mpc-sqp,mpc --episodes 20 --noise-sigma 0.5 --seed
0``), and IPOPT was the default; after it, both reach it in 20 of 20 on the same episodes
with the same minimum separations (median paired difference 1.7e-8 m, Wilcoxon p = 0.65),
and the SQP became the default.

The stall, and the branch of the applied command
------------------------------------------------
The commands are bounded to ``psi_0 +/- tau_range`` (pi), and a plan that turns the rover
around puts its first command on a bound (the exponential heading law turns fastest with the
largest ``|tau - psi|``). The command used to be passed through ``unwrap_near(tau, psi)``,
which wraps ``tau - psi`` into ``[-pi, pi)``: a command on the lower bound, ``psi - pi``
rounded 1 ulp below (``psi`` of tens of rad after the encounters' turns), became ``psi + pi``,
the opposite turn. The rover turned 1.24 rad left where its plan turned right; the next plan,
from the new heading, turned right by pi on the other bound; and so on, every other step:
the heading swung between two values 70.8 deg apart and the rover drove on at their mean, away
from the goal, for the rest of the episode (measured in the four stalled episodes of the batch
of 20: ``tau - psi`` alternating +pi / -pi for 3,000 s, ``|psi|`` wound to about 35 rad). The
active-set SQP lands exactly on the bound; IPOPT's interior point ends 1e-8 to 3e-7 inside or
outside it, so it flipped too but more rarely. Replayed on the recorded observations, the two
solvers returned the same plan (first command -pi, costs within 2e-4) from the same start: the
NLP and its local minima were not the difference, the applied command was. Now a plan's
command is applied on its own branch (``unwrap_near`` still rounds, and still places the LOS
heading; it is not allowed to move a planned command by 2 pi). In free space with a wound
heading and the goal behind (16 cases), the old code stalled with IPOPT in 9 and with the SQP
in 3; the new one reaches the goal in all, in 215-217 s (``tests/test_mpc.py``). Of the
built-ins only ``converging`` changed, for both solvers: its turn at t = 405 s is no longer
reversed, the goal is reached 32 to 81 s sooner, and the hard turn's arc dips 0.9 um (IPOPT)
and 9 um (SQP) inside ``C_s`` between samples, where the flip had left 2 to 7 um outside (the
chord margin does not cover a turn's sagitta, up to 6.9 mm for a full step's turn).

Failures are never swallowed: a solve whose ``stats()['success']`` is False (or returns
non-finite numbers, or whose QP failed: ``sqpmethod`` then leaves no status) is a failure. By
default (``cold_retry``) a failed solve is retried: IPOPT retries a failed warm solve cold from
the LOS guess; the SQP retries with IPOPT, warm from the same guess (if the failed solve was
warm), then cold from the LOS guess; an interior-point method does not depend on the
active-set guess that an SQP failure most often comes from. Measured on ``converging`` (warm
SQP solves at their iteration limit on about 10 steps): retried with the cold SQP, 5 steps
failed and the separation dipped to 4.986 m; retried with cold IPOPT only, 11 failed; with
warm IPOPT first, none. ``info["cold_retry"]`` marks the steps that were
retried. Only if every retry fails too is the step counted in ``solver_failed`` and the
command the shifted last successful plan if it still covers this step, else the LOS heading
(``fallback`` True either way), and the episode goes on.

The symmetric stationary point, and the remedy
----------------------------------------------
The NLP is non-convex and both solvers return a local minimum. In an exactly aligned encounter
(``head-on``, ``overtaking``: obstacle dead ahead on the LOS) the symmetric plan, straight on
with slack, is a stationary point: the separation's gradient in the lateral direction is zero
on the line, and a solver started on the line stays there. ``mpc-naive`` (``multistart=False``,
``cold_retry=False``, IPOPT) runs into the obstacle in both built-ins. It stays on IPOPT: the
SQP without the remedies did not stay on the line there (one warm solve at its iteration
limit, then the fallback's command broke the symmetry; 5.0 m kept), so an SQP pair would not
show the pitfall, by accident rather than by a remedy. ``mpc`` (and ``mpc-ipopt``) multi-start
when the solution uses slack: two more cold solves from the constant plans
``psi_LOS +/- start_offset`` (default 0.5 rad, the two avoidance sides), and the first of them
that needs no slack and costs less replaces the plan (a standard globalisation of local NMPC
solvers; the warm start then keeps the chosen side). Requiring a slack-free alternative is
hysteresis: taking whichever start was cheapest flipped the side from step to step under
sensing noise, where the slack is used on many steps, and drove the rover into the obstacle
(perturbed ``head-on``, 0.5 m noise: 2 / 2 collisions, against none for ``mpc-naive``). It
keeps ``C_s`` in both aligned built-ins (docs/uncertainty-study.md). It costs two
extra solves on slack steps only.

Another weakness (not tuned away): at the default horizon (20 steps of 1 s, i.e. 0.9 m of
travel for the paper's rover) the MPC sees an obstacle only shortly before the safety distance
binds, so it avoids late and slides along the ``C_s`` circle.
"""

from __future__ import annotations

import math
import time
from collections.abc import Mapping
from typing import Any

import numpy as np

from avo_verify.controller import MODE_AVOID, MODE_TARGET, ControlOutput, Observation
from avo_verify.geometry import unwrap_near, wrap_angle
from avo_verify.guidance import los_heading
from avo_verify.risk import quantile

from .mpc_nlp import NLP, Plan, Warm, quiet_stdout, rollout, slack_unavoidable

__all__ = [
    "MPC",
    "Plan",
    "chance_constrained",
    "chance_constrained_ipopt",
    "ipopt",
    "naive",
    "rollout",
]


class MPC:
    """Nonlinear MPC with soft separation constraints (see the module docstring).

    Parameters
    ----------
    horizon : int
        Prediction steps ``N`` (default 20).
    step : float, optional
        Prediction step length (s); default the observation's ``dt``.
    slack_weight : float
        Exact (L1) penalty per m^2 of separation slack (default 1e3).
    rate_weight : float
        Weight of ``(tau_k - tau_{k-1})^2`` (m per rad^2; default 0.01).
    goal_eps : float
        Smoothing of the goal distance ``sqrt(d^2 + eps^2)`` (m; default 0.01).
    tau_range : float
        Commands stay within this of the current heading (rad; default pi).
    max_iter : int
        Iteration limit of a cold solve (SQP or IPOPT; default 100). 0 (SQP) or 1 (IPOPT)
        forces failures, for tests; the SQP's IPOPT retry keeps IPOPT's default 100.
    tol : float
        IPOPT's convergence tolerance (default 1e-8).
    warm_start : bool
        Warm-start IPOPT from the shifted last solution, primal and dual (default True).
    intersample_margin : bool
        Inflate ``C_s^2`` by ``l_i^2 / 4`` so that the sampled constraint keeps the
        continuous separation (default True; see the module docstring).
    slack_tol : float
        A slack above this (m^2) counts as used (default 1e-5).
    mode_tol : float
        ``|tau - psi_LOS|`` above this (rad) counts as a deviation from the LOS law (mode 1).
    multistart : bool
        When the solution uses slack, also solve cold from ``psi_LOS +/- start_offset`` and
        keep the cheapest (default True; False for ``mpc-naive``).
    start_offset : float
        Lateral offset of the extra initial guesses (rad; default 0.5).
    cold_retry : bool
        Retry a failed warm solve once cold from the LOS guess (default True).
    risk_level : float, optional
        ``delta`` of the chance-constraint tightening (``mpc-cc``); None: no tightening.
    solver : {"sqp", "ipopt"}
        CasADi ``sqpmethod`` with a dense QP (default) or IPOPT (see the module docstring).
    qpsol : str
        The SQP's QP plugin (default ``"qpoases"``).
    qpsol_options : mapping, optional
        Extra options of the QP plugin (e.g. ``{"nWSR": 1}`` makes qpOASES fail, for tests).
    sqp_tol : float
        The SQP's primal and dual KKT tolerances ``tol_pr``, ``tol_du`` (default 1e-6).
    warm_max_iter : int
        Iteration limit of a warm SQP solve (default 20; the 99th percentile is 3 on
        ``paper``): past it the step goes to the retry.
    rescue_mu_strategy : {"adaptive", "monotone"}
        IPOPT's barrier update in the SQP's IPOPT rescue (slack steps and the multi-start).
        ``"adaptive"`` (default) takes about a sixth less CPU per noisy ``mpc-cc`` episode
        than IPOPT's default ``"monotone"``, with the same minimum separations to 1e-10 m and
        times to goal to 1e-6 s on the episodes compared (``mpc_cc_rescue_barrier`` in
        ``benchmarks/results/compare-cost.json``); ``mpc-ipopt`` keeps IPOPT's defaults.
    slack_ipopt : bool
        SQP only: a step whose SQP plan uses slack is re-solved by IPOPT from the same start,
        and its multi-start uses cold IPOPT (default True; see the module docstring).
    name : str
        Name for reports.
    """

    def __init__(
        self,
        horizon: int = 20,
        step: float | None = None,
        slack_weight: float = 1e3,
        rate_weight: float = 0.01,
        goal_eps: float = 0.01,
        tau_range: float = math.pi,
        max_iter: int = 100,
        tol: float = 1e-8,
        warm_start: bool = True,
        intersample_margin: bool = True,
        slack_tol: float = 1e-5,
        mode_tol: float = 1e-3,
        multistart: bool = True,
        start_offset: float = 0.5,
        cold_retry: bool = True,
        risk_level: float | None = None,
        solver: str = "sqp",
        qpsol: str = "qpoases",
        qpsol_options: Mapping[str, Any] | None = None,
        sqp_tol: float = 1e-6,
        warm_max_iter: int = 20,
        slack_ipopt: bool = True,
        rescue_mu_strategy: str = "adaptive",
        name: str = "mpc",
    ) -> None:
        if horizon < 1 or max_iter < 0 or warm_max_iter < 0:
            raise ValueError("horizon must be >= 1, max_iter and warm_max_iter >= 0")
        if solver not in ("sqp", "ipopt"):
            raise ValueError(f"solver must be 'sqp' or 'ipopt', got {solver!r}")
        if step is not None and step <= 0:
            raise ValueError("step must be > 0 s")
        if slack_weight <= 0 or rate_weight < 0 or goal_eps <= 0 or tau_range <= 0:
            raise ValueError("weights, goal_eps and tau_range must be positive")
        self.horizon = int(horizon)
        self.step = None if step is None else float(step)
        self.settings: dict[str, Any] = {
            "slack_weight": float(slack_weight),
            "rate_weight": float(rate_weight),
            "goal_eps": float(goal_eps),
            "max_iter": int(max_iter),
            "tol": float(tol),
            "warm_start": bool(warm_start),
            "intersample_margin": bool(intersample_margin),
            "solver": solver,
            "qpsol": str(qpsol),
            "qpsol_options": dict(qpsol_options or {}),
            "sqp_tol": float(sqp_tol),
            "warm_max_iter": int(warm_max_iter),
            # the IPOPT rescue of the SQP keeps IPOPT's default limit
            "ipopt_max_iter": int(max_iter) if solver == "ipopt" else 100,
            "rescue_mu_strategy": str(rescue_mu_strategy),
        }
        self.tau_range = float(tau_range)
        self.slack_tol = float(slack_tol)
        self.mode_tol = float(mode_tol)
        self.multistart = bool(multistart)
        self.start_offset = float(start_offset)
        self.cold_retry = bool(cold_retry)
        self.slack_ipopt = bool(slack_ipopt)
        self.risk_level = risk_level
        self._kappa = None if risk_level is None else quantile(risk_level)
        self.name = name
        self._nlps: dict[int, NLP] = {}
        self._episode_nlps: list[dict[int, NLP]] = []
        self._best: list[Warm | None] = []
        self._age: list[int] = []
        self._plans: list[Plan | None] = []

    @property
    def max_iter(self) -> int:
        """IPOPT's iteration limit."""
        return int(self.settings["max_iter"])

    def describe(self) -> dict[str, Any]:
        """Every parameter that changes behaviour (reports print it)."""
        solver = (
            f"CasADi's SQP (sqpmethod, {self.settings['qpsol']} QPs, exact Hessian "
            "eigen-clipped), a local solver"
            if self.settings["solver"] == "sqp"
            else "IPOPT through CasADi, a local solver"
        )
        return {
            "sensing": "nominal" if self.risk_level is None else "uncertainty-aware",
            "description": (
                f"nonlinear MPC over {self.horizon} steps, single shooting, solved by {solver} "
                f"(at most {self.settings['max_iter']} iterations, warm-started); separation "
                + (
                    "C_s on the estimates as if exact"
                    if self.risk_level is None
                    else "C_s plus a chance-constraint margin at risk level "
                    f"{self.risk_level:g} from the covariance propagated at constant velocity"
                )
                + " kept through one slack per step; failed solves fall back to the shifted "
                "plan, else the LOS law"
            ),
            "method": "mpc",
            "horizon_steps": self.horizon,
            "step_s": "dt" if self.step is None else self.step,
            "heading_model": "exact exponential step",
            "position_model": "RK4 (Simpson) on the exact heading",
            "cost": "sum of goal distances + rate_weight * tau increments^2 + L1 slack",
            "slack": "one per prediction step, shared by the obstacles (m^2)",
            **self.settings,
            "solver": (
                f"casadi nlpsol sqpmethod ({self.settings['qpsol']} dense QP, eigen-clipped "
                "exact Hessian), single shooting"
                if self.settings["solver"] == "sqp"
                else "casadi nlpsol ipopt, single shooting"
            ),
            "tau_range_rad": self.tau_range,
            "slack_tol_m2": self.slack_tol,
            "mode_tol_rad": self.mode_tol,
            "fallback": "shifted last successful plan, else the LOS heading",
            "multistart": self.multistart,
            "start_offset_rad": self.start_offset,
            "cold_retry": self.cold_retry,
            "slack_ipopt": self.slack_ipopt,
            **(
                {}
                if self.risk_level is None
                else {
                    "risk_level": self.risk_level,
                    "tightening": "C_s + Phi^-1(1 - risk_level) sqrt(n^T P_k n), CV-propagated",
                }
            ),
        }

    def reset(self, n_episodes: int, seed: int | np.ndarray | None = None) -> None:
        """Forget all per-episode state (warm starts, solvers) for ``n_episodes`` episodes."""
        self._best = [None] * n_episodes
        self._age = [0] * n_episodes
        self._plans = [None] * n_episodes
        self._episode_nlps = [{} for _ in range(n_episodes)]

    def nlp(self, m: int, episode: int | None = None) -> NLP:
        """The cached NLP and solvers for ``m`` obstacles; with ``episode``, that episode's
        own SQP solver objects (:meth:`NLP.for_episode`), made on its first solve after a
        ``reset``."""
        if m not in self._nlps:
            self._nlps[m] = NLP(m, self.horizon, self.settings)
        if episode is None:
            return self._nlps[m]
        own = self._episode_nlps[episode]
        if m not in own:
            own[m] = self._nlps[m].for_episode()
        return own[m]

    def last_plan(self, b: int) -> Plan | None:
        """The plan of episode ``b``'s last successful solve (None before the first)."""
        return self._plans[b] if b < len(self._plans) else None

    def _shift(self, w: Warm, by: int, m: int) -> Warm:
        n = self.horizon

        def sh(v: np.ndarray) -> np.ndarray:
            if by <= 0:
                return v.copy()
            return np.concatenate([v[by:], np.repeat(v[-1:], min(by, n))])

        x = np.concatenate([sh(w.x[:n]), sh(w.x[n:])])
        lx = np.concatenate([sh(w.lam_x[:n]), sh(w.lam_x[n:])])
        lg_rate = sh(w.lam_g[:n])
        lg_sep = w.lam_g[n:].reshape(n, m) if m else np.zeros((n, 0))
        if by > 0 and m:
            lg_sep = np.concatenate([lg_sep[by:], np.repeat(lg_sep[-1:], min(by, n), axis=0)])
        return Warm(x, lx, np.concatenate([lg_rate, lg_sep.ravel()]))

    def act(self, obs: Observation) -> ControlOutput:
        """Heading commands (rad) for every active episode; see the class docstring."""
        B, M = obs.n_episodes, obs.n_obstacles
        if len(self._best) != B:
            self.reset(B)
        n = self.horizon
        h = float(obs.dt if self.step is None else self.step)
        shift = round(obs.dt / h)
        if shift < 1 or abs(shift * h - obs.dt) > 1e-9 * obs.dt:
            shift = 0  # the step does not tile dt: warm start without shifting
        psi = obs.rover[:, 2]
        los = unwrap_near(los_heading(obs.rover, obs.goal), psi)
        tau = los.copy()
        failed = np.zeros(B, dtype=bool)
        fallback = np.zeros(B, dtype=bool)
        slack_used = np.zeros(B, dtype=bool)
        solve_us = np.zeros(B)
        iters = np.zeros(B, dtype=np.int64)
        retried = np.zeros(B, dtype=bool)
        planned = np.zeros(B, dtype=bool)  # tau[b] is a plan's command (not the LOS heading)
        for b in np.flatnonzero(obs.active):
            b = int(b)
            nlp = self.nlp(M, b)
            vis = np.asarray(obs.visible[b], dtype=bool)
            est = np.where(vis[:, None], obs.obstacles[b], 0.0)
            bounds = self.problem(obs, b, los[b], h, shift)
            best = self._best[b]
            age = self._age[b] + 1
            usable = best is not None and shift > 0 and age * shift < n
            if usable:
                assert best is not None
                w = self._shift(best, age * shift, M)
                solver = nlp.warm
                kw = {"x0": w.x, "lam_x0": w.lam_x, "lam_g0": w.lam_g}
            elif best is not None and shift == 0:
                solver = nlp.warm
                kw = {"x0": best.x, "lam_x0": best.lam_x, "lam_g0": best.lam_g}
            else:
                solver = nlp.cold
                kw = {"x0": np.concatenate([np.full(n, los[b]), np.zeros(n)])}
            t0 = time.perf_counter()
            ok, sol, x, stats = self._solve(solver, bounds, kw, nlp.sqp)
            iters[b] = int(stats.get("iter_count", -1))
            if not ok and self.cold_retry:
                for retry, warm_kw in nlp.retries(solver):
                    guess = kw if warm_kw else self._guess(los[b], 0.0)
                    ok, sol, x, stats = self._solve(retry, bounds, guess, nlp.sqp)
                    iters[b] += int(stats.get("iter_count", -1))
                    retried[b] = True
                    if ok:
                        break
            cold = nlp.cold
            if ok and nlp.sqp and self.slack_ipopt and float(x[n:].max()) > self.slack_tol:
                # a step whose SQP plan needs slack is solved as mpc (IPOPT) solves it: the
                # same start with IPOPT, and IPOPT's cold multi-start (see the docstring)
                ip_warm, cold = nlp.ipopt()
                ip = ip_warm if solver is nlp.warm else cold
                ok_i, sol_i, x_i, stats_i = self._solve(ip, bounds, kw, True)
                iters[b] += int(stats_i.get("iter_count", -1))
                if ok_i:
                    sol, x, stats = sol_i, x_i, stats_i
            if (
                ok
                and self.multistart
                and float(x[n:].max()) > self.slack_tol
                # the multi-start keeps only slack-free plans: none exists when the slack is
                # forced whatever the commands (the same result, without the two solves; only
                # with IPOPT's cold solver, which keeps no state between calls, unlike qpOASES)
                and not (
                    (cold is not nlp.cold or not nlp.sqp)
                    and slack_unavoidable(
                        bounds["p"], M, n, self.settings["intersample_margin"], self.slack_tol
                    )
                )
            ):
                for side in (1.0, -1.0):
                    guess = self._guess(los[b], side * self.start_offset)
                    ok2, sol2, x2, stats2 = self._solve(cold, bounds, guess, nlp.sqp)
                    iters[b] += int(stats2.get("iter_count", -1))
                    # switch only to a plan that needs no slack: under noise the slack is
                    # used on many steps, and taking whichever start is cheaper flips the
                    # side from step to step (measured: collisions in head-on at 0.5 m)
                    feasible = ok2 and float(x2[n:].max()) <= self.slack_tol
                    if feasible and float(sol2["f"]) < float(sol["f"]):
                        sol, x, stats = sol2, x2, stats2
                        break
            solve_us[b] = (time.perf_counter() - t0) * 1e6
            if ok:
                self._best[b] = Warm(
                    x,
                    np.asarray(sol["lam_x"], dtype=float).ravel(),
                    np.asarray(sol["lam_g"], dtype=float).ravel(),
                )
                self._age[b] = 0
                self._plans[b] = self._make_plan(obs, b, x, h, est, vis, stats)
                tau[b] = x[0]
                planned[b] = True
                slack_used[b] = float(x[n:].max()) > self.slack_tol
                continue
            failed[b] = fallback[b] = True
            self._age[b] = age
            plan = self._plans[b]
            k = age * shift
            if plan is not None and shift > 0 and k < n:
                tau[b] = plan.tau[k]  # the shifted last successful plan
                planned[b] = True
            # else: the LOS heading (already in tau)
        # a plan's command is applied on the branch its plan turned towards: the commands lie
        # in psi +/- tau_range (pi), and a full turn sits on a bound, where unwrap_near (which
        # maps a difference of -pi - 1 ulp to +pi) would reverse it; that flip, every other
        # step, is the stall of the module docstring. Elsewhere unwrap_near only rounds.
        near = unwrap_near(tau, psi)
        tau = np.where(planned & (np.abs(near - tau) > math.pi), tau, near)
        mode = np.where(np.abs(wrap_angle(tau - los)) > self.mode_tol, MODE_AVOID, MODE_TARGET)
        return ControlOutput(
            tau=tau,
            mode=mode.astype(np.int8),
            info={
                "solver_failed": failed,
                "fallback": fallback,
                "slack_used": slack_used,
                "solve_us": solve_us,
                "iterations": iters,
                "cold_retry": retried,
            },
        )

    def problem(
        self, obs: Observation, b: int, los: float, h: float, shift: int = 0
    ) -> dict[str, np.ndarray]:
        """The NLP's numbers for episode ``b``: parameter vector ``p`` and the bounds
        ``lbx``, ``ubx``, ``lbg``, ``ubg`` (keyword arguments of the cached solvers).

        Parameters
        ----------
        obs : Observation
            The observation.
        b : int
            Episode.
        los : float
            LOS heading (rad), for the chance-constraint tightening's first prediction.
        h : float
            Prediction step (s).
        shift : int
            Prediction steps per control step (0: do not shift the last plan).
        """
        n, M = self.horizon, obs.n_obstacles
        psi = float(obs.rover[b, 2])
        vis = np.asarray(obs.visible[b], dtype=bool)
        est = np.where(vis[:, None], obs.obstacles[b], 0.0)
        p = np.concatenate(
            [
                obs.rover[b],
                obs.goal[b],
                [obs.safety_distance[b], obs.speed[b], obs.c[b], h],
                est.ravel(),  # row-major (M, 4) = column-major (4, M)
                vis.astype(float),
                self._tightening(obs, b, est, vis, los, h, shift).ravel(),  # (N, M)
            ]
        )
        lbx = np.concatenate([np.full(n, psi - self.tau_range), np.zeros(n)])
        ubx = np.concatenate([np.full(n, psi + self.tau_range), np.full(n, np.inf)])
        rate = obs.omega_max[b] * h if np.isfinite(obs.omega_max[b]) else np.inf
        lbg = np.concatenate([np.full(n, -rate), np.zeros(n * M)])
        ubg = np.concatenate([np.full(n, rate), np.full(n * M, np.inf)])
        return {"p": p, "lbx": lbx, "ubx": ubx, "lbg": lbg, "ubg": ubg}

    def _guess(self, los: float, offset: float) -> dict[str, np.ndarray]:
        """A cold initial guess: the constant plan ``los + offset`` (rad), no slack."""
        n = self.horizon
        return {"x0": np.concatenate([np.full(n, los + offset), np.zeros(n)])}

    @staticmethod
    def _solve(
        solver: Any, bounds: dict[str, np.ndarray], kw: dict[str, np.ndarray], quiet: bool
    ) -> tuple[bool, Any, np.ndarray, dict[str, Any]]:
        if quiet:
            with quiet_stdout():
                sol = solver(**bounds, **kw)
        else:
            sol = solver(**bounds, **kw)
        try:
            stats = solver.stats()
        except RuntimeError:
            # sqpmethod after a failed QP returns without a status string, and stats() raises
            # (CasADi 3.8: "basic_string: construction from null"); a failure like any other
            stats = {"success": False, "return_status": "QP_failed"}
        x = np.asarray(sol["x"], dtype=float).ravel()
        ok = bool(stats.get("success", False)) and bool(np.all(np.isfinite(x)))
        return ok, sol, x, stats

    def _tightening(
        self,
        obs: Observation,
        b: int,
        est: np.ndarray,
        vis: np.ndarray,
        los: float,
        h: float,
        shift: int,
    ) -> np.ndarray:
        """``t_ki`` (m), shape (N, M): 0 without ``risk_level`` or with zero covariance."""
        n, M = self.horizon, obs.n_obstacles
        if self._kappa is None or not M:
            return np.zeros((n, M))
        P = np.where(vis[:, None, None], obs.covariances[b], 0.0)
        if not np.any(P):
            return np.zeros((n, M))
        t = (np.arange(1, n + 1) * h)[:, None, None, None]
        Pk = (
            P[None, :, :2, :2]
            + t * (P[None, :, :2, 2:] + P[None, :, 2:, :2])
            + t * t * P[None, :, 2:, 2:]
        )  # (N, M, 2, 2)
        plan = self._plans[b]
        k0 = (self._age[b] + 1) * shift
        if plan is not None and shift > 0 and k0 < n:
            idx = np.minimum(np.arange(1, n + 1) + k0, n)
            rover = plan.positions[idx]  # the last plan, shifted (held at its end)
        else:
            v = float(obs.speed[b])
            k = np.arange(1, n + 1)[:, None] * h
            rover = obs.rover[b, :2] + v * k * np.array([math.cos(los), math.sin(los)])
        tt = t[:, :, 0, 0]
        mean = est[None, :, :2] + tt[..., None] * est[None, :, 2:4]  # (N, M, 2)
        d = mean - rover[:, None, :]
        r = np.hypot(d[..., 0], d[..., 1])
        with np.errstate(invalid="ignore", divide="ignore"):
            u = np.where(r[..., None] > 0.0, d / r[..., None], np.array([1.0, 0.0]))
        var = np.einsum("kmi,kmij,kmj->km", u, Pk, u)
        return np.where(vis[None, :], self._kappa * np.sqrt(np.maximum(var, 0.0)), 0.0)

    def _make_plan(
        self,
        obs: Observation,
        b: int,
        x: np.ndarray,
        h: float,
        est: np.ndarray,
        vis: np.ndarray,
        stats: dict[str, Any],
    ) -> Plan:
        n = self.horizon
        pos, headings = rollout(obs.rover[b], x[:n], float(obs.speed[b]), float(obs.c[b]), h)
        t = np.arange(n + 1) * h
        ob = est[None, :, :2] + t[:, None, None] * est[None, :, 2:4]
        return Plan(
            t=t,
            positions=pos,
            headings=headings,
            tau=x[:n].copy(),
            slack=x[n:].copy(),
            obstacles=ob,
            visible=vis.copy(),
            safety_distance=float(obs.safety_distance[b]),
            margins=float(self.settings["intersample_margin"])
            * ((float(obs.speed[b]) + np.hypot(est[:, 2], est[:, 3])) * h) ** 2
            / 4,
            omega_max=float(obs.omega_max[b]),
            step=h,
            status=str(stats.get("return_status", "")),
        )


def naive() -> MPC:
    """``mpc-naive``: IPOPT, no multi-start, no cold retry (stays in the symmetric stationary
    point; the SQP without the remedies does not show the pitfall in the built-ins, see the
    module docstring)."""
    return MPC(multistart=False, cold_retry=False, solver="ipopt", name="mpc-naive")


def ipopt() -> MPC:
    """``mpc-ipopt``: the same NLP and remedies solved by IPOPT (the reference of ``mpc``)."""
    return MPC(solver="ipopt", name="mpc-ipopt")


def chance_constrained(risk_level: float = 0.01) -> MPC:
    """``mpc-cc``: the separation tightened by the CV-propagated track covariance (SQP)."""
    return MPC(risk_level=risk_level, name="mpc-cc")


def chance_constrained_ipopt(risk_level: float = 0.01) -> MPC:
    """``mpc-cc-ipopt``: ``mpc-cc`` solved by IPOPT."""
    return MPC(risk_level=risk_level, solver="ipopt", name="mpc-cc-ipopt")
