"""Conformance check for batched controllers, in the spirit of Gymnasium's ``check_env``.

:func:`check_controller` drives a controller through a short closed loop of its own commands
and raises :class:`ConformanceError` with a message that names the rule it broke:

1. interface: ``name`` (a str), callable ``reset(n_episodes, seed)``, ``act(obs)`` and
   ``describe() -> dict``;
2. output: a :class:`~avo_verify.controller.ControlOutput` whose ``tau`` converts to float
   with shape ``(B,)`` and is finite for every active episode, whose ``mode`` has shape ``(B,)``
   and integer values, and whose ``info`` values are arrays of shape ``(B,)``;
3. purity of the input: the observation is handed over as *writeable* copies and compared
   afterwards (the simulator passes read-only arrays, which would hide an in-place edit);
4. determinism: a fresh run (a new instance from a factory, or the same instance after
   ``reset``) with the same seed on the same observations gives the same ``tau`` to the bit;
5. batch consistency: episode ``b`` of a batch gives the same ``tau`` as the episode alone in a
   batch of one, to 1e-12 rad. The batch holds ``n_episodes`` *different* episodes (small
   perturbations of the scenario), which also catches one episode's data leaking into
   another's; :func:`check_controller` with ``identical=True`` repeats one episode instead.

A scenario whose rover can brake (``rover.model = "unicycle"``, :mod:`avo_verify.unicycle`)
adds a rule: the observation carries the current speed and the bounds ``max_speed`` and
``accel_max``; an optional speed command (:attr:`~avo_verify.controller.ControlOutput.speed`)
must convert to float with shape ``(B,)``, be finite for every active episode and repeat to
the bit in check 4; the closed loop steps the braking rover exactly. Without a speed command
the rover keeps its speed.

Checks 4 and 5 replay the recorded observations of the first run (open loop), so a difference
cannot come from trajectories drifting apart. Along the run one obstacle loses its estimate on
every third step and its row is NaN, as the :class:`~avo_verify.controller.Observation`
contract allows: a controller must ignore rows that are not visible.
"""

from __future__ import annotations

from collections.abc import Callable, Mapping
from dataclasses import replace
from typing import Any

import numpy as np

from .controller import ControlOutput, Observation
from .model import step_obstacles, step_rover
from .scenario import Obstacle, Scenario, resolve_scenario
from .simulator import Batch
from .unicycle import unicycle_step_xy

__all__ = ["ConformanceError", "braking_scenario", "check_controller", "default_scenario"]

BATCH_TOLERANCE = 1e-12
"""Largest ``|tau_batch - tau_alone|`` accepted by the batch-consistency check (rad)."""


class ConformanceError(AssertionError):
    """A controller broke the Controller protocol; the message says which rule and where."""


def default_scenario() -> Scenario:
    """The paper rover with three obstacles close enough to act on in a few steps.

    One crosses ahead, 0.5 m outside the safety distance, one approaches head-on from 8 m and one
    crosses further away (it is the one that loses its estimate now and then).
    """
    base = resolve_scenario("paper")
    return base.with_obstacles(
        (
            Obstacle(position=(4.5, -3.2), heading_deg=90.0, speed=0.0278, radius=1.0),
            Obstacle(position=(8.5, 0.4), heading_deg=180.0, speed=0.0278, radius=1.0),
            Obstacle(position=(14.0, 6.0), heading_deg=-100.0, speed=0.02, radius=1.0),
        )
    )


def _perturbed(scenario: Scenario, n: int, seed: int, identical: bool) -> Batch:
    """``n`` episodes of the scenario, each but the first perturbed (up to 0.5 m, 0.3 rad)."""
    rep = Batch.repeat(scenario, n)
    if identical or n == 1:
        return rep
    rng = np.random.default_rng(seed)
    rover = rep.rover0.copy()
    obst = rep.obstacles0.copy()
    rover[1:, :2] += rng.uniform(-0.5, 0.5, size=(n - 1, 2))
    rover[1:, 2] += rng.uniform(-0.3, 0.3, size=n - 1)
    obst[1:, :, :2] += rng.uniform(-0.5, 0.5, size=(n - 1, obst.shape[1], 2))
    return replace(rep, rover0=rover, obstacles0=obst)


def _make(controller_or_factory: Any) -> tuple[Any, Callable[[], Any] | None]:
    """The controller and, when a factory was given, the factory for fresh instances."""
    obj = controller_or_factory
    if isinstance(obj, type) or (callable(obj) and not hasattr(obj, "act")):
        try:
            made = obj()
        except Exception as exc:
            raise ConformanceError(f"the factory {obj!r} failed: {exc!r}") from exc
        return made, obj
    return obj, None


def _check_interface(ctrl: Any) -> str:
    name = getattr(ctrl, "name", None)
    if name is None:
        raise ConformanceError(f"{type(ctrl).__name__} has no attribute 'name' (a str for reports)")
    if not isinstance(name, str):
        raise ConformanceError(f"'name' must be a str, got {type(name).__name__}")
    for method in ("reset", "act", "describe"):
        if not callable(getattr(ctrl, method, None)):
            raise ConformanceError(f"controller {name!r} has no callable '{method}' method")
    try:
        desc = ctrl.describe()
    except Exception as exc:
        raise ConformanceError(f"controller {name!r}: describe() raised {exc!r}") from exc
    if not isinstance(desc, Mapping):
        raise ConformanceError(
            f"controller {name!r}: describe() must return a dict, got {type(desc).__name__}"
        )
    return name


def _observation(
    batch: Batch,
    t: float,
    state: np.ndarray,
    obstacles: np.ndarray,
    visible: np.ndarray,
    active: np.ndarray,
    speed: np.ndarray | None = None,
) -> Observation:
    B, M = batch.size, batch.n_obstacles
    braking: dict[str, Any] = {}
    if batch.unicycle:  # a rover that can brake: its bounds (avo_verify.unicycle)
        assert batch.max_speed is not None and batch.accel_max is not None
        braking = {"max_speed": batch.max_speed.copy(), "accel_max": batch.accel_max.copy()}
    est = np.where(visible[..., None], obstacles, np.nan)
    return Observation(
        t=t,
        dt=batch.dt,
        rover=state.copy(),
        goal=batch.goal.copy(),
        goal_radius=batch.goal_radius.copy(),
        obstacles=est,
        covariances=np.zeros((B, M, 4, 4)),
        visible=visible.copy(),
        obstacle_radii=batch.obstacle_radii.copy(),
        rover_radius=batch.rover_radius.copy(),
        speed=(batch.speed if speed is None else speed).copy(),
        c=batch.c.copy(),
        omega_max=batch.omega_max.copy(),
        safety_distance=batch.safety_distance.copy(),
        active=active.copy(),
        **braking,
    )


def _copy(obs: Observation) -> Observation:
    """Fresh writeable copies of every array of an observation."""
    return Observation(
        **{  # type: ignore[arg-type]  # each field gets back a value of its own type
            k: (np.array(v, copy=True) if isinstance(v, np.ndarray) else v)
            for k, v in obs.__dict__.items()
        }
    )


def _slice(obs: Observation, b: int) -> Observation:
    return Observation(
        **{  # type: ignore[arg-type]  # each field gets back a value of its own type
            k: (np.array(v[b : b + 1], copy=True) if isinstance(v, np.ndarray) else v)
            for k, v in obs.__dict__.items()
        }
    )


def _call(ctrl: Any, name: str, obs: Observation, k: int, what: str) -> np.ndarray:
    """One checked ``act``; returns tau as float64 (B,)."""
    return _call_full(ctrl, name, obs, k, what)[0]


def _speed(out: ControlOutput, name: str, obs: Observation, k: int) -> np.ndarray | None:
    """The checked optional speed command (m/s, float64 (B,)), or None."""
    if out.speed is None:
        return None
    B = obs.n_episodes
    try:
        u = np.asarray(out.speed, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ConformanceError(
            f"controller {name!r}: speed is not convertible to float ({exc!r})"
        ) from exc
    if u.shape != (B,):
        raise ConformanceError(
            f"controller {name!r}: speed has shape {u.shape}, expected ({B},) at step {k}"
        )
    bad = obs.active & ~np.isfinite(u)
    if bad.any():
        raise ConformanceError(
            f"controller {name!r}: non-finite speed for active episode "
            f"{int(np.flatnonzero(bad)[0])} at step {k}"
        )
    return u


def _call_full(
    ctrl: Any, name: str, obs: Observation, k: int, what: str
) -> tuple[np.ndarray, np.ndarray | None]:
    """One checked ``act``: tau and the optional speed command as float64 (B,)."""
    B = obs.n_episodes
    before = _copy(obs)
    try:
        out = ctrl.act(obs)
    except Exception as exc:
        raise ConformanceError(
            f"controller {name!r} raised in act at step {k} ({what}): {exc!r}"
        ) from exc
    for field, ref in before.__dict__.items():
        now = getattr(obs, field)
        if isinstance(ref, np.ndarray):
            same = ref.shape == np.shape(now) and np.array_equal(ref, now, equal_nan=True)
        else:
            same = ref == now
        if not same:
            raise ConformanceError(
                f"controller {name!r} mutated the observation: obs.{field} changed in act at "
                f"step {k} ({what}); controllers must not modify their input"
            )
    if not isinstance(out, ControlOutput):
        raise ConformanceError(
            f"controller {name!r} returned {type(out).__name__} from act, not ControlOutput"
        )
    try:
        tau = np.asarray(out.tau, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ConformanceError(
            f"controller {name!r}: tau is not convertible to float ({exc!r})"
        ) from exc
    if tau.shape != (B,):
        raise ConformanceError(
            f"controller {name!r}: tau has shape {tau.shape}, expected ({B},) at step {k}"
        )
    bad = obs.active & ~np.isfinite(tau)
    if bad.any():
        raise ConformanceError(
            f"controller {name!r}: non-finite tau (NaN or inf) for active episode "
            f"{int(np.flatnonzero(bad)[0])} at step {k} ({what})"
        )
    try:
        mode = np.asarray(out.mode)
    except Exception as exc:  # pragma: no cover - exotic objects
        raise ConformanceError(f"controller {name!r}: mode is not an array ({exc!r})") from exc
    if mode.shape != (B,):
        raise ConformanceError(
            f"controller {name!r}: mode has shape {mode.shape}, expected ({B},) at step {k}"
        )
    if not (
        np.issubdtype(mode.dtype, np.integer)
        or np.issubdtype(mode.dtype, np.bool_)
        or (np.issubdtype(mode.dtype, np.floating) and np.all(mode == np.round(mode)))
    ):
        raise ConformanceError(
            f"controller {name!r}: mode must hold integer codes, got dtype {mode.dtype}"
        )
    if not isinstance(out.info, Mapping):
        raise ConformanceError(
            f"controller {name!r}: info must be a mapping, got {type(out.info).__name__}"
        )
    for key, value in out.info.items():
        if not isinstance(value, np.ndarray) or value.shape != (B,):
            shape = getattr(value, "shape", None)
            raise ConformanceError(
                f"controller {name!r}: info[{key!r}] must be an ndarray of shape ({B},), got "
                f"{type(value).__name__}" + (f" of shape {shape}" if shape is not None else "")
            )
    return tau, _speed(out, name, obs, k)


def _unicycle_step(
    batch: Batch, state: np.ndarray, speed: np.ndarray, tau: np.ndarray, u: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """The braking rover's exact step (:func:`avo_verify.unicycle.unicycle_step_xy`)."""
    assert batch.max_speed is not None and batch.accel_max is not None
    new, v = state.copy(), speed.copy()
    for b in range(batch.size):
        x0, y0, p0 = (float(w) for w in state[b])
        x, y, p, v[b], _, _ = unicycle_step_xy(
            x0, y0, p0, float(tau[b]), float(speed[b]), float(u[b]),
            float(batch.accel_max[b]), float(batch.max_speed[b]), float(batch.c[b]),
            float(batch.omega_max[b]), batch.dt,
        )  # fmt: skip
        new[b] = (x, y, p)
    return new, v


def _reset(ctrl: Any, name: str, n: int, seed: int) -> None:
    try:
        ctrl.reset(n, seed)
    except Exception as exc:
        raise ConformanceError(
            f"controller {name!r} raised in reset({n}, {seed}): {exc!r}"
        ) from exc


def check_controller(
    controller_or_factory: Any,
    scenario: Scenario | str | None = None,
    *,
    n_episodes: int = 3,
    steps: int = 20,
    seed: int = 0,
    identical: bool = False,
) -> None:
    """Check that a controller honours the batched Controller protocol.

    Parameters
    ----------
    controller_or_factory : Controller or callable
        An instance, or a class / zero-argument factory (then every run gets a fresh
        instance; an instance is reused after ``reset``).
    scenario : Scenario or str, optional
        Scenario (or built-in name / file) to run; default :func:`default_scenario`, which has
        obstacles near enough to make avoiding controllers act within a few steps, run twice:
        with the paper's constant-speed rover and with a rover that can brake
        (:func:`braking_scenario`), so both rover models are covered.
    n_episodes : int
        Batch size ``B`` of the closed-loop run (>= 1).
    steps : int
        Control steps per run (s of simulated time = ``steps * dt``).
    seed : int
        Seed handed to ``reset`` and used for the episode perturbations.
    identical : bool
        Use ``n_episodes`` identical episodes for the batch-consistency check instead of
        perturbed ones.

    Raises
    ------
    ConformanceError
        On the first rule broken (see the module docstring).
    """
    if n_episodes < 1 or steps < 1:
        raise ValueError("n_episodes and steps must be >= 1")
    if scenario is None:
        base = default_scenario()
        scenarios = [base, braking_scenario(base)]
    else:
        scenarios = [resolve_scenario(scenario) if isinstance(scenario, str) else scenario]
    for sc in scenarios:
        _check_on(controller_or_factory, sc, n_episodes, steps, seed, identical)


def braking_scenario(base: Scenario) -> Scenario:
    """``base`` with a rover that can brake (:mod:`avo_verify.unicycle`): top speed 1.25 times
    its speed, ``accel_max = 0.002 m/s^2``."""
    rover = replace(
        base.rover, model="unicycle", max_speed=1.25 * base.rover.speed, accel_max=0.002
    )
    return replace(base, rover=rover)


def _check_on(
    controller_or_factory: Any,
    scenario: Scenario,
    n_episodes: int,
    steps: int,
    seed: int,
    identical: bool,
) -> None:
    """:func:`check_controller` on one scenario."""
    ctrl, factory = _make(controller_or_factory)
    name = _check_interface(ctrl)
    batch = _perturbed(scenario, n_episodes, seed, identical)
    B, M = batch.size, batch.n_obstacles

    # run 1: closed loop on the controller's own commands, recording the observations
    _reset(ctrl, name, B, seed)
    state = batch.rover0.copy()
    obstacles = batch.obstacles0.copy()
    active = np.ones(B, dtype=bool)
    observations: list[Observation] = []
    taus: list[np.ndarray] = []
    speeds: list[np.ndarray | None] = []
    speed = batch.speed.copy()
    for k in range(steps):
        visible = np.ones((B, M), dtype=bool)
        if M and k % 3 == 2:
            visible[:, M - 1] = False  # a dropout: that row is NaN
        obs = _observation(batch, k * batch.dt, state, obstacles, visible, active, speed)
        observations.append(_copy(obs))
        tau, u = _call_full(ctrl, name, obs, k, "closed-loop run")
        taus.append(tau)
        speeds.append(u)
        tau = np.where(active, tau, state[:, 2])
        if batch.unicycle:  # the braking rover: the simulator's exact step
            state, speed = _unicycle_step(batch, state, speed, tau, speed if u is None else u)
        else:
            state = step_rover(
                state, tau, speed=batch.speed, c=batch.c, omega_max=batch.omega_max, dt=batch.dt
            ).state
        obstacles = step_obstacles(obstacles, batch.dt)

    # run 2: a fresh run on the same observations must repeat every tau to the bit
    ctrl2 = factory() if factory is not None else ctrl
    _reset(ctrl2, name, B, seed)
    for k, obs in enumerate(observations):
        tau, u = _call_full(ctrl2, name, _copy(obs), k, "repeat run")
        first_u = speeds[k]
        if (u is None) != (first_u is None) or (
            u is not None
            and first_u is not None
            and np.where(obs.active, u, 0.0).tobytes()
            != np.where(obs.active, first_u, 0.0).tobytes()
        ):
            raise ConformanceError(
                f"controller {name!r} is non-deterministic: two fresh runs with seed {seed} "
                f"gave different speed commands at step {k}"
            )
        a = np.where(obs.active, taus[k], 0.0)
        b = np.where(obs.active, tau, 0.0)
        if a.tobytes() != b.tobytes():
            e = int(np.flatnonzero(a != b)[0]) if np.any(a != b) else 0
            raise ConformanceError(
                f"controller {name!r} is non-deterministic: two fresh runs with seed {seed} "
                f"gave tau {taus[k][e]!r} and {tau[e]!r} for episode {e} at step {k} (global "
                "random state? derive randomness from the seed given to reset)"
            )

    # run 3: every episode alone must match its row of the batch
    if B > 1:
        for e in range(B):
            ctrl3 = factory() if factory is not None else ctrl
            _reset(ctrl3, name, 1, seed)
            for k, obs in enumerate(observations):
                tau = _call(ctrl3, name, _slice(obs, e), k, f"episode {e} alone")
                diff = abs(float(tau[0]) - float(taus[k][e]))
                if not diff <= BATCH_TOLERANCE:
                    raise ConformanceError(
                        f"controller {name!r} is not batch-consistent: episode {e} alone gave "
                        f"tau {float(tau[0])!r}, in a batch of {B} {float(taus[k][e])!r} at step "
                        f"{k} (difference {diff:.3g} rad > {BATCH_TOLERANCE:g}); episodes must "
                        "not influence each other"
                    )
