"""Run a controller on the bare model (no Gymnasium) and score step responses.

:func:`simulate` closes the loop between a :class:`agents.classical.controller.Controller` and a
:class:`dvsa_gym.simulator.Simulator` exactly as the env does (the observation is built by
:func:`dvsa_gym.observation.observe` from the sensor readings, the reference and its preview, the
levels and the switch progress), for N rows at once. :func:`step_metrics` measures overshoot,
2 % settling time, motor effort and final error of a step response.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, fields

import numpy as np

from agents.classical.controller import Controller
from dvsa_gym.observation import observe
from dvsa_gym.simulator import Measurement, Simulator

Signal = float | np.ndarray | Callable[[np.ndarray], np.ndarray]
"""A per-row signal: a constant, an (N,) array, or a function of time t (N,) [s] -> (N,)."""


@dataclass
class Trajectory:
    """Closed-loop samples, arrays of shape (steps, N) unless noted; SI units.

    Sample k is taken at the end of control period k (time ``time[k]``), after the command
    ``motor_command[k]`` computed from the observation at the start of the period. Time is
    counted from the first period of the rollout (the simulators' clocks at its start).
    """

    time: np.ndarray
    """(steps,) [s]."""
    torque: np.ndarray
    """True joint torque K z_1 [Nm]."""
    measured_torque: np.ndarray
    """Sensor torque K^ z_1^ [Nm] (what the controller sees)."""
    reference: np.ndarray
    """Raw torque reference [Nm]."""
    target: np.ndarray
    """Controller's prefiltered target tau_d during the period [Nm]."""
    motor_command: np.ndarray
    """Commanded motor torque u [Nm]."""
    level: np.ndarray
    """Stiffness level (the level being left during a switch)."""
    level_request: np.ndarray
    """Level the controller sent."""
    switch_blocked: np.ndarray
    """True where a request was refused under load."""
    deflection: np.ndarray
    """True z_1 [rad]."""


def _evaluate(signal: Signal, t: np.ndarray, n: int) -> np.ndarray:
    value = signal(t) if callable(signal) else signal
    return np.broadcast_to(np.asarray(value, dtype=float), (n,))


def row_generators(rng: np.random.Generator | Sequence[np.random.Generator] | None, n: int):
    """One Generator per row: spawned from ``rng`` (seed 0 if None), or ``rng`` itself if it is
    already a sequence of N generators."""
    if rng is None:
        rng = np.random.default_rng(0)
    if isinstance(rng, np.random.Generator):
        return rng.spawn(n)
    rngs = list(rng)
    if len(rngs) != n:
        raise ValueError(f"need one Generator per row ({n}), got {len(rngs)}")
    return rngs


def simulate(
    controller: Controller,
    sim: Simulator | Sequence[Simulator],
    reference: Signal,
    steps: int,
    *,
    rng: np.random.Generator | Sequence[np.random.Generator] | None = None,
    initial_level: int | np.ndarray = 0,
    requested_level: Signal | None = None,
    motor_disturbance: Signal = 0.0,
    load_disturbance: Signal = 0.0,
    contact: Signal | None = None,
    reset: bool = True,
) -> Trajectory:
    """Close the loop for ``steps`` control periods on all N rows.

    Args:
        controller: any :class:`Controller` (reset to N rows when ``reset``).
        sim: the simulator, or several (e.g. plants with different true parameters) whose rows
            are stacked in order into N rows; every ``control_period`` must equal the
            controller's.
        reference: torque reference [Nm]; the preview is sampled at t + preview_times.
        steps: number of control periods.
        rng: noise and parameter draws (one Generator per row is spawned from it).
        initial_level: starting level of each row (used when ``reset``).
        requested_level: the scenario's stiffness request (default: the starting level).
        motor_disturbance: d_m [Nm]; load_disturbance: d_l [Nm].
        contact: environment contact (bool signal); None keeps the simulators' state.
        reset: reset the simulators (at rest, ``initial_level``) and ``controller`` first.

    Returns:
        The :class:`Trajectory` of all N rows.
    """
    sims = [sim] if isinstance(sim, Simulator) else list(sim)
    sizes = [s.num_envs for s in sims]
    n = sum(sizes)
    bounds = np.cumsum([0, *sizes])
    parts = [slice(bounds[i], bounds[i + 1]) for i in range(len(sims))]
    for s in sims:
        if not np.isclose(controller.control_period, s.control_period, rtol=1e-9):
            raise ValueError(
                f"controller.control_period {controller.control_period} s != simulator's "
                f"{s.control_period} s"
            )
    rngs = row_generators(rng, n)
    if reset:
        start = np.broadcast_to(np.asarray(initial_level, dtype=np.intp), (n,))
        for s, part in zip(sims, parts, strict=True):
            s.reset(rngs[part], initial_level=start[part])
        controller.reset(n)

    def stacked(name: str) -> np.ndarray:
        """The simulators' (N,) attribute ``name`` (a view for one simulator: read it at once)."""
        if len(sims) == 1:
            return np.asarray(getattr(sims[0], name))
        return np.concatenate([np.asarray(getattr(s, name)) for s in sims])

    if requested_level is None:
        requested_level = stacked("level").copy()
    horizons = np.array((0.0, *controller.layout.preview_times))
    dt = sims[0].control_period
    start_time = stacked("time").copy()

    def constant(signal: Signal | None) -> np.ndarray | None:
        return None if signal is None or callable(signal) else _evaluate(signal, start_time, n)

    fixed_requested = constant(requested_level)
    fixed_motor = constant(motor_disturbance)
    fixed_load = constant(load_disturbance)
    fixed_reference = constant(reference)
    names = (
        "torque",
        "measured_torque",
        "reference",
        "target",
        "motor_command",
        "level",
        "level_request",
        "switch_blocked",
        "deflection",
    )
    out = {name: np.empty((steps, n)) for name in names}
    time = np.empty(steps)
    for k in range(steps):
        t = start_time + k * dt
        if fixed_reference is None:
            ref = np.stack([_evaluate(reference, t + h, n) for h in horizons], axis=1)
        else:
            ref = np.broadcast_to(fixed_reference[:, None], (n, horizons.size))
        readings = [s.measure(rngs[part]) for s, part in zip(sims, parts, strict=True)]
        if len(readings) == 1:
            measurement = readings[0]
        else:
            measurement = Measurement(
                **{
                    f.name: np.concatenate([getattr(m, f.name) for m in readings])
                    for f in fields(Measurement)
                }
            )
        requested = _evaluate(requested_level, t, n) if fixed_requested is None else fixed_requested
        obs = observe(
            controller.layout,
            ref,
            measurement,
            stacked("level"),
            requested,
            stacked("switch_progress"),
        )
        motor, level_request = controller.act(obs)
        out["target"][k] = controller.last_target
        d_m = _evaluate(motor_disturbance, t, n) if fixed_motor is None else fixed_motor
        d_l = _evaluate(load_disturbance, t, n) if fixed_load is None else fixed_load
        touching = None if contact is None else _evaluate(contact, t, n) > 0.5
        for s, part in zip(sims, parts, strict=True):
            s.step(
                motor[part],
                level_request[part],
                d_m[part],
                d_l[part],
                None if touching is None else touching[part],
            )
        t_next = start_time + (k + 1) * dt
        time[k] = t_next[0]
        out["torque"][k] = stacked("torque")
        out["measured_torque"][k] = measurement.torque
        out["reference"][k] = (
            _evaluate(reference, t_next, n) if fixed_reference is None else fixed_reference
        )
        out["motor_command"][k] = motor
        out["level"][k] = stacked("level")
        out["level_request"][k] = level_request
        out["switch_blocked"][k] = stacked("switch_blocked")
        out["deflection"][k] = stacked("deflection")
    return Trajectory(time=time, **out)


@dataclass
class StepMetrics:
    """Step-response figures of merit, arrays of shape (N,)."""

    overshoot: np.ndarray
    """max(tau - r) / |r - tau_0| over the record, >= 0 (fraction of the step)."""
    settling_time: np.ndarray
    """Time after the step from which |tau - r| stays within band * |step| [s]; inf if the
    record ends outside the band."""
    peak_motor_torque: np.ndarray
    """max |u| [Nm]."""
    final_error: np.ndarray
    """|tau - r| / |step| at the last sample (fraction)."""
    tail_error: np.ndarray
    """max |tau - r| / |step| over the last ``tail`` fraction of the record (catches a
    response that still oscillates or slowly diverges)."""
    tail_rms: np.ndarray
    """RMS of (tau - r) / |step| over the last ``tail`` fraction of the record."""
    iae: np.ndarray
    """Integral of |tau - r| / |step| over the record [s]."""


def step_metrics(
    traj: Trajectory,
    step: float | np.ndarray = 1.0,
    band: float = 0.02,
    start: float = 0.0,
    tail: float = 0.2,
) -> StepMetrics:
    """Metrics of a step of height ``step`` [Nm] applied at time ``start`` from 0 Nm."""
    keep = traj.time > start + 1e-12
    t = traj.time[keep] - start
    tau = traj.torque[keep]
    r = traj.reference[keep]
    step = np.broadcast_to(np.asarray(step, dtype=float), tau.shape[1:])
    height = np.abs(step)
    sign = np.where(step < 0, -1.0, 1.0)
    error = (tau - r) / height
    overshoot = np.maximum((sign * error).max(axis=0), 0.0)
    outside = np.abs(error) > band
    any_outside = outside.any(axis=0)
    last = outside.shape[0] - 1 - np.argmax(outside[::-1], axis=0)
    settling = np.where(any_outside, t[np.minimum(last + 1, t.size - 1)], 0.0)
    settling = np.where(outside[-1], np.inf, settling)
    dt = np.diff(np.concatenate([[0.0], t]))
    return StepMetrics(
        overshoot=overshoot,
        settling_time=settling,
        peak_motor_torque=np.abs(traj.motor_command[keep]).max(axis=0),
        final_error=np.abs(error[-1]),
        tail_error=np.abs(error[-max(1, round(tail * t.size)) :]).max(axis=0),
        tail_rms=np.sqrt(np.mean(error[-max(1, round(tail * t.size)) :] ** 2, axis=0)),
        iae=(np.abs(error) * dt[:, None]).sum(axis=0),
    )
