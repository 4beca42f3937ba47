"""Score policies on ``DVSA-Torque-v0``: episodes on the native vector env, metrics, tables, plots.

Any object with SB3's ``predict(obs, state, episode_start, deterministic) -> (action, state)``
(and optionally ``reset(num_envs)``) is a policy: the classical controllers of
:func:`agents.make_controller` and the learned policies of ``agents.residual.load_policy`` go
through the same code. A policy sees only the env's observation (N, 13), never ``info``; the
metrics are computed from ``info``'s physical truth (true joint torque, not the measurement).

One :class:`agents.suites.EvalCase` runs in one :class:`dvsa_gym.vector_env.DVSATorqueVectorEnv`
whose rows are (policy, seed) pairs: every policy gets a block of rows, and the block's rows are
reset with the case's seeds, so each policy meets the same noise and the same parameter draws
(common random numbers) and all of them advance in one NumPy call per period. A row is scored up
to its first termination or truncation; what the env does after its autoreset is ignored.

Every metric is defined in ``docs/metrics.md``; the equation numbers (E1)... below refer to it.
"""

from __future__ import annotations

import csv
import io
import json
import math
import os
import pickle
import tempfile
import time
import zipfile
from collections.abc import Callable, Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import numpy as np

from agents.suites import (
    APPLICATION_SCENARIO,
    NOMINAL,
    STEP_SCENARIOS,
    EvalCase,
    family_of,
)
from dvsa_gym.params import DVSAParams
from dvsa_gym.scenarios import Scenario, load_scenario
from dvsa_gym.vector_env import DVSATorqueVectorEnv

CLASSICAL_POLICIES = ("pid", "gs", "drc", "drc-i", "arc")
"""Names of the classical controllers (:data:`agents.CONTROLLER_NAMES`)."""
RESIDUAL_POLICY = "residual"
"""Name of the learned residual policy, loaded from :data:`DEFAULT_MODEL`."""
ALL_POLICIES = "all"
"""Every classical controller, plus the residual policy when its model exists."""
POLICY_NAMES = (*CLASSICAL_POLICIES, RESIDUAL_POLICY, ALL_POLICIES)
"""Names ``--policy`` accepts besides a model path."""
DEFAULT_MODEL = Path("models/residual")
"""Where ``python train.py`` saves the residual policy (SB3 may add ``.zip``)."""
GENERIC_MODEL_NAMES = ("model", "final", "checkpoint")
"""File names train.py gives every model; such a policy is labelled by its folder instead."""
CONTROL_PERIOD = 1e-4
"""Default control period T [s]: the env's 10 kHz (docs/model.md, D6)."""

RISE_LOW, RISE_HIGH = 0.1, 0.9
"""Rise time runs from 10 % to 90 % of the step (E6)."""
SETTLING_BAND = 0.02
"""Settling band, a fraction of the step size (E7)."""
STEADY_STATE_TAIL = 0.1
"""Steady-state error: mean |e| over the last 10 % of a segment (E9)."""
SATURATION_FRACTION = 0.999
"""|u| >= 0.999 tau_max counts as saturated (E5)."""

STEP_KINDS = ("step",)
"""Segment kinds that get rise time, settling time and overshoot."""
CONSTANT_KINDS = ("step", "hold")
"""Segment kinds with a constant reference, which get a steady-state error."""


class Policy(Protocol):
    """What the evaluator needs of a policy (SB3's ``predict``)."""

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[dict[str, np.ndarray], Any]: ...


# ======================================================================== policies
def model_exists(path: str | os.PathLike) -> bool:
    """True if ``path`` or ``path`` + ``.zip`` (SB3's suffix) exists."""
    path = Path(path)
    return path.exists() or Path(f"{path}.zip").exists()


def resolve_policies(
    requested: Sequence[str], model_path: str | os.PathLike = DEFAULT_MODEL
) -> tuple[list[tuple[str, str]], list[str]]:
    """Expand ``--policy`` values into (label, source) pairs, in order and without repeats.

    ``source`` is a classical controller's name, or a model path. ``"all"`` is the classical
    controllers plus ``"residual"`` when ``model_path`` exists. Returns (pairs, notes), where
    the notes say what was skipped and why.

    Raises:
        ValueError: a value that is neither a policy name nor the path of an existing file,
            listing the choices.
        FileNotFoundError: ``"residual"`` without a model at ``model_path``.
    """
    pairs: dict[str, str] = {}
    notes: list[str] = []
    for value in requested:
        if value == ALL_POLICIES:
            for name in CLASSICAL_POLICIES:
                pairs.setdefault(name, name)
            if model_exists(model_path):
                pairs.setdefault(RESIDUAL_POLICY, str(model_path))
            else:
                notes.append(
                    f"skipped {RESIDUAL_POLICY!r}: no model at {model_path} (train one with "
                    "`python train.py`)"
                )
        elif value in CLASSICAL_POLICIES:
            pairs.setdefault(value, value)
        elif value == RESIDUAL_POLICY:
            if not model_exists(model_path):
                raise FileNotFoundError(
                    f"policy 'residual': no model at {model_path} (nor {model_path}.zip); train "
                    "one with `python train.py` or pass the path of a model file"
                )
            pairs.setdefault(RESIDUAL_POLICY, str(model_path))
        else:
            looks_like_path = any(c in value for c in "/\\.") or Path(value).exists()
            if not looks_like_path:
                raise ValueError(
                    f"unknown policy {value!r}; choose one of {list(POLICY_NAMES)} or give the "
                    "path of a trained model"
                )
            if not model_exists(value):
                raise FileNotFoundError(f"model file {value!r} does not exist")
            path = Path(value)
            label = path.name.removesuffix(".zip") or value
            if label in GENERIC_MODEL_NAMES and path.parent.name:
                label = path.parent.name  # models/run3/model.zip -> "run3"
            while label in pairs and pairs[label] != value:
                label += "'"
            pairs.setdefault(label, value)
    return list(pairs.items()), notes


def load_model(
    path: str | os.PathLike, params: DVSAParams = NOMINAL, control_period: float = CONTROL_PERIOD
) -> Policy:
    """A learned policy from ``agents.residual.load_policy`` (imported only when needed).

    Raises ValueError naming the file when it cannot be loaded: missing loader, corrupt file,
    or trained for another env configuration (the loader's own ValueError).
    """
    if not model_exists(path):
        raise FileNotFoundError(f"model file {os.fspath(path)!r} does not exist")
    try:
        from agents.residual import load_policy
    except ImportError as error:
        raise ValueError(
            f"cannot load model {os.fspath(path)!r}: agents.residual.load_policy is not "
            f"available ({error})"
        ) from None
    try:
        return load_policy(os.fspath(path), params=params, control_period=control_period)
    except (zipfile.BadZipFile, EOFError, pickle.UnpicklingError, KeyError) as error:
        raise ValueError(
            f"model file {os.fspath(path)!r} is corrupt or not a model: "
            f"{type(error).__name__}: {error}"
        ) from None


def load_policies(
    pairs: Sequence[tuple[str, str]],
    params: DVSAParams = NOMINAL,
    control_period: float = CONTROL_PERIOD,
    gains_path: str | os.PathLike | None = None,
) -> dict[str, Policy]:
    """Build each (label, source) of :func:`resolve_policies` with the nominal ``params``."""
    from agents import make_controller

    policies: dict[str, Policy] = {}
    for label, source in pairs:
        if source in CLASSICAL_POLICIES:
            policies[label] = make_controller(
                source, params=params, control_period=control_period, gains_path=gains_path
            )
        else:
            policies[label] = load_model(source, params=params, control_period=control_period)
    return policies


# ======================================================================== cases
def resolve_scenario(case: EvalCase) -> Scenario:
    """The case's :class:`Scenario` (loaded by name or from its file), levels checked.

    Raises ValueError listing the scenario choices, or FileNotFoundError for a missing file.
    """
    scenario = load_scenario(case.scenario)
    scenario.validate_levels(case.plant.num_levels)
    return scenario


def scenario_case(name_or_path: str, nonidealities: str = "realistic", seeds=(0,)) -> EvalCase:
    """An :class:`EvalCase` for one ``--scenario`` value on the nominal plant."""
    scenario = load_scenario(name_or_path)
    is_file = name_or_path != scenario.name
    return EvalCase(
        name=name_or_path if not is_file else f"{scenario.name} ({name_or_path})",
        scenario=scenario if is_file else name_or_path,
        family="custom" if is_file else family_of(name_or_path),
        nonidealities=nonidealities,
        seeds=tuple(seeds),
    )


# ======================================================================== rollout
@dataclass
class Episode:
    """The recorded truth of one scored episode, samples k = 0 ... K at t_k = k T (sample 0 is
    the state at reset); SI units. Arrays are views into the case's buffers."""

    time: np.ndarray
    """t_k [s]."""
    torque: np.ndarray
    """True joint torque tau_k = K z_1 [Nm] (``info["torque"]``)."""
    torque_ref: np.ndarray
    """Reference r_k [Nm] at the instant the torque is measured (``info["torque_ref"]``)."""
    motor_torque: np.ndarray
    """Motor torque u_k as applied during period k [Nm] (``info["motor_torque"]``; u_0 = 0)."""
    stiffness_level: np.ndarray
    """Level of the flexure (the one being left during a switch)."""
    switch_blocked: np.ndarray
    """True where a stiffness request was refused under load."""
    terminated: bool
    """The episode ended on a limit violation (deflection beyond the limit, non-finite state)."""
    unloads: int | None
    """Times the policy unloaded the joint before a switch (its ``unload_events``), or None
    when the policy does not report it."""


@dataclass
class CaseResult:
    """Episodes of one case: ``episodes[label][i]`` is policy ``label`` with ``case.seeds[i]``."""

    case: EvalCase
    scenario: Scenario
    episodes: dict[str, list[Episode]]
    wall_s: float
    """Seconds the rollout took (all policies together)."""


def run_case(
    case: EvalCase,
    policies: Mapping[str, Policy],
    control_period: float = CONTROL_PERIOD,
    progress: Callable[[float], None] | None = None,
) -> CaseResult:
    """Run every policy on ``case`` for each of its seeds, in one vector env.

    Rows ``p S ... p S + S - 1`` belong to policy p and are reset with ``case.seeds``. Each row
    is recorded until its first termination or truncation.

    Args:
        case: what to run.
        policies: label -> policy; each is ``reset(S)`` first if it has ``reset``.
        control_period: T [s] (the env's step and the policies' period).
        progress: called with the number of episodes completed since the last call (fractions
            while an episode runs).
    """
    scenario = resolve_scenario(case)
    labels = list(policies)
    seeds = list(case.seeds)
    S, P = len(seeds), len(labels)
    if P == 0:
        raise ValueError("run_case needs at least one policy")
    n = P * S
    env = DVSATorqueVectorEnv(
        num_envs=n,
        scenario=scenario,
        params=case.plant,
        nonidealities=case.nonidealities,
        control_period=control_period,
    )
    start = time.perf_counter()
    obs, info = env.reset(seed=seeds * P)
    first_obs = obs.copy()
    blocks = [slice(p * S, (p + 1) * S) for p in range(P)]
    for label in labels:
        if hasattr(policies[label], "reset"):
            policies[label].reset(S)
    states: list[Any] = [None] * P

    steps = max(1, round(scenario.duration / control_period))
    size = steps + 1
    buffers = {
        "time_s": np.empty((size, n)),
        "torque": np.empty((size, n)),
        "torque_ref": np.empty((size, n)),
        "motor_torque": np.empty((size, n), dtype=np.float32),
        "stiffness_level": np.empty((size, n), dtype=np.int8),
        "switch_blocked": np.empty((size, n), dtype=bool),
    }
    for key, buffer in buffers.items():
        buffer[0] = info[key]
    end = np.full(n, -1, dtype=np.int64)
    terminated_rows = np.zeros(n, dtype=bool)
    done = np.zeros(n, dtype=bool)
    unloads: list[np.ndarray | None] = [None] * P
    unload_at_end = np.zeros(n, dtype=np.int64)
    episode_start = np.ones(S, dtype=bool)
    not_started = np.zeros(S, dtype=bool)
    motor = np.zeros((n, 1), dtype=np.float32)
    stiffness = np.zeros(n, dtype=np.int64)
    action = {"motor": motor, "stiffness": stiffness}
    report_every = max(1, steps // 200)
    reported = 0.0

    for k in range(1, size):
        for p, label in enumerate(labels):
            block = blocks[p]
            a, states[p] = policies[label].predict(
                obs[block], states[p], episode_start if k == 1 else not_started, True
            )
            motor[block] = np.asarray(a["motor"], dtype=np.float32).reshape(S, 1)
            stiffness[block] = np.asarray(a["stiffness"]).reshape(S)
        obs, _, terminated, truncated, info = env.step(action)
        for key, buffer in buffers.items():
            buffer[k] = info[key]
        ended = (terminated | truncated) & ~done
        if ended.any():
            end[ended] = k
            terminated_rows |= ended & terminated
            done |= ended
            for p, label in enumerate(labels):
                counts = getattr(policies[label], "unload_events", None)
                if counts is not None:
                    rows = np.flatnonzero(ended[blocks[p]])
                    unload_at_end[blocks[p].start + rows] = np.asarray(counts)[rows]
                    unloads[p] = unload_at_end[blocks[p]]
            if done.all():
                break
        if progress is not None and k % report_every == 0:
            completed = np.count_nonzero(done) + np.count_nonzero(~done) * k / steps
            progress(float(completed) - reported)
            reported = float(completed)
        if done.any():
            # Rows whose episode is over keep getting a valid observation (their first one);
            # their actions are discarded and nothing after their end is scored.
            obs = np.where(done[:, None], first_obs, obs)
    if not done.all():
        raise RuntimeError(
            f"case {case.name!r}: the env did not end the episodes after {steps} steps "
            f"({scenario.duration} s at T = {control_period} s)"
        )
    if progress is not None:
        progress(n - reported)
    env.close()
    wall = time.perf_counter() - start

    episodes: dict[str, list[Episode]] = {}
    for p, label in enumerate(labels):
        rows = []
        for i in range(S):
            row = p * S + i
            views = {key: buffer[: end[row] + 1, row] for key, buffer in buffers.items()}
            rows.append(
                Episode(
                    time=views["time_s"],
                    torque=views["torque"],
                    torque_ref=views["torque_ref"],
                    motor_torque=views["motor_torque"],
                    stiffness_level=views["stiffness_level"],
                    switch_blocked=views["switch_blocked"],
                    terminated=bool(terminated_rows[row]),
                    unloads=None if unloads[p] is None else int(unloads[p][i]),
                )
            )
        episodes[label] = rows
    return CaseResult(case=case, scenario=scenario, episodes=episodes, wall_s=wall)


# ======================================================================== metrics
def trapezoid(t: np.ndarray, y: np.ndarray) -> float:
    """Integral of samples y over times t by the trapezoidal rule (0 for fewer than 2 samples)."""
    if t.size < 2:
        return 0.0
    return float(np.sum(np.diff(t) * (y[1:] + y[:-1])) * 0.5)


def _first_crossing(t: np.ndarray, y: np.ndarray, level: float, start: int = 0) -> float | None:
    """First time y reaches ``level`` from below at or after index ``start``, linearly
    interpolated between the samples around the crossing; None if it never does."""
    above = np.flatnonzero(y[start:] >= level)
    if above.size == 0:
        return None
    j = start + int(above[0])
    if j == 0 or y[j - 1] >= level:
        return float(t[j])
    fraction = (level - y[j - 1]) / (y[j] - y[j - 1])
    return float(t[j - 1] + fraction * (t[j] - t[j - 1]))


def step_response(
    t: np.ndarray,
    torque: np.ndarray,
    r_before: float,
    r_after: float,
    band: float = SETTLING_BAND,
) -> dict[str, float | bool | None]:
    """Rise time, settling time and overshoot of one step, Eqs. (E6)-(E8).

    Args:
        t: sample times [s] from the step on (``t[0]`` is the step's instant).
        torque: tau at those times [Nm].
        r_before, r_after: the reference just before and after the step [Nm].
        band: settling band as a fraction of the step size.

    Returns:
        ``rise_time_s`` (None if the response never reaches 90 %), ``settling_time_s`` (None if
        the last sample is outside the band), ``settled``, ``overshoot_pct``; times are measured
        from ``t[0]``.
    """
    step = r_after - r_before
    size = abs(step)
    if size == 0.0:
        raise ValueError("step_response needs r_after != r_before")
    y = (torque - r_before) / step  # normalized response, 0 -> 1
    t10 = _first_crossing(t, y, RISE_LOW)
    t90 = None
    if t10 is not None:
        start = int(np.searchsorted(t, t10, side="left"))
        t90 = _first_crossing(t, y, RISE_HIGH, max(start - 1, 0))
    rise = None if (t10 is None or t90 is None) else t90 - t10

    error = np.abs(torque - r_after)
    limit = band * size
    outside = np.flatnonzero(error > limit)
    if outside.size == 0:
        settled, settling = True, 0.0
    elif outside[-1] == error.size - 1:
        settled, settling = False, None
    else:
        j = int(outside[-1])  # last exit: the band is crossed between j and j + 1
        fraction = (error[j] - limit) / (error[j] - error[j + 1])
        settled = True
        settling = float(t[j] + fraction * (t[j + 1] - t[j]) - t[0])
    overshoot = max(0.0, float(np.max(np.sign(step) * (torque - r_after)))) / size * 100.0
    return {
        "rise_time_s": rise,
        "settling_time_s": settling,
        "settled": settled,
        "overshoot_pct": overshoot,
    }


def steady_state_error(torque: np.ndarray, torque_ref: np.ndarray) -> float:
    """Mean |tau - r| [Nm] over the last 10 % of the samples (at least one), Eq. (E9)."""
    count = max(1, math.ceil(STEADY_STATE_TAIL * torque.size))
    return float(np.mean(np.abs(torque[-count:] - torque_ref[-count:])))


@dataclass(frozen=True)
class Breakpoint:
    """Where a piece of the reference starts: its time [s] and kind (step, ramp, sine, chirp, or
    hold for the constant tail of a ramp or chirp and the zero reference before the first
    segment)."""

    t: float
    kind: str


def reference_breakpoints(scenario: Scenario) -> list[Breakpoint]:
    """The starts of the scenario's reference pieces (docs/scenarios.md, Eq. S5), in order."""
    points: list[Breakpoint] = []
    segments = scenario.reference
    if not segments or segments[0].t > 0.0:
        points.append(Breakpoint(0.0, "hold"))
    for i, segment in enumerate(segments):
        points.append(Breakpoint(segment.t, segment.kind))
        next_start = segments[i + 1].t if i + 1 < len(segments) else scenario.duration
        if segment.kind in ("ramp", "chirp"):
            tail = segment.t + segment.duration
            if tail < next_start:
                points.append(Breakpoint(tail, "hold"))
    return points


def _index_at(t: float, dt: float) -> int:
    """First sample index k with t_k = k dt >= t (to a millionth of a period)."""
    return max(0, math.ceil(t / dt - 1e-6))


def split_segments(
    episode_time: np.ndarray,
    torque_ref: np.ndarray,
    stiffness_level: np.ndarray,
    scenario: Scenario,
) -> list[dict[str, Any]]:
    """Cut an episode at every reference breakpoint and every change of stiffness level (E10).

    Returns one dict per segment with ``start``/``stop`` (sample indices, stop exclusive),
    ``t_start``, ``t_end``, ``kind``, ``cause`` (``"reference"`` or ``"switch"``), ``level``
    and, for steps, ``r_before``/``r_after``. A reference piece of kind step whose reference does
    not jump (the same value as before) is a ``hold``; a segment cut from a piece by a level
    change has the piece's kind, with step becoming hold.
    """
    n = episode_time.size
    if n == 0:
        return []
    dt = float(episode_time[1] - episode_time[0]) if n > 1 else 1.0
    cuts: dict[int, tuple[str, str]] = {}
    for point in reference_breakpoints(scenario):
        k = _index_at(point.t, dt)
        if k < n:
            cuts[k] = (point.kind, "reference")
    pieces = sorted(cuts)
    for k in (np.flatnonzero(np.diff(stiffness_level.astype(np.int64))) + 1).tolist():
        if k not in cuts:
            piece = pieces[max(0, int(np.searchsorted(pieces, k, side="right")) - 1)]
            kind = cuts[piece][0] if pieces else "hold"
            cuts[k] = ("hold" if kind == "step" else kind, "switch")
    if 0 not in cuts:
        cuts[0] = ("hold", "reference")
    starts = sorted(cuts)
    segments = []
    for i, k in enumerate(starts):
        stop = starts[i + 1] if i + 1 < len(starts) else n
        kind, cause = cuts[k]
        r_before = float(torque_ref[k - 1]) if k > 0 else 0.0
        r_after = float(torque_ref[k])
        if kind == "step" and abs(r_after - r_before) <= 1e-9 * max(1.0, abs(r_after)):
            kind = "hold"
        t_end = float(episode_time[stop]) if stop < n else float(episode_time[-1])
        segment = {
            "start": k,
            "stop": stop,
            "t_start": float(episode_time[k]),
            "t_end": t_end,
            "kind": kind,
            "cause": cause,
            "level": int(stiffness_level[k]),
        }
        if kind == "step":
            segment["r_before"], segment["r_after"] = r_before, r_after
        segments.append(segment)
    return segments


SEGMENT_KEYS = (
    "t_start",
    "t_end",
    "kind",
    "cause",
    "level",
    "step_size_nm",
    "rise_time_s",
    "settling_time_s",
    "settled",
    "overshoot_pct",
    "steady_state_error",
    "iae_nms",
    "max_abs_error_nm",
)
"""Keys of each entry of ``metrics["segments"]`` (docs/metrics.md, "Per segment")."""

EPISODE_KEYS = (
    "rise_time_s",
    "settling_time_s",
    "settled",
    "overshoot_pct",
    "steady_state_error",
    "iae_nms",
    "rmse_nm",
    "max_abs_error_nm",
    "motor_torque_rms_nm",
    "motor_torque_peak_nm",
    "saturated_fraction",
    "refused_switch_steps",
    "refused_switch",
    "limit_violation",
    "terminated_at_s",
    "unloads",
    "switches",
    "duration_s",
    "steps",
    "step_segments",
    "limit_cycle_nm",
    "limit_cycle",
)
"""Scalar keys of ``metrics`` (docs/metrics.md, "Per episode"), in table order."""

LIMIT_CYCLE_THRESHOLD = 0.1
"""a_lc [Nm] above which ``limit_cycle`` is flagged (Eq. E12): 10 % of the paper's 1 Nm step,
about twice the noise-driven error oscillation of the classical controllers on the nominal
realistic plant (at most 0.05 Nm for ``gs``, ``drc-i``, ``arc`` in the benchmark)."""
LIMIT_CYCLE_MIN_SEGMENT = 0.05
"""Shortest constant-reference segment [s] that Eq. (E12) looks at (its second half, 25 ms,
holds at least one period of the slowest loop oscillation of interest, 48 Hz)."""


def limit_cycle_amplitude(t: np.ndarray, error: np.ndarray, segments: Sequence[dict]) -> float:
    """Eq. (E12): the largest sqrt(2) x RMS of the error about its least-squares line over the
    second half of a step or hold segment of at least LIMIT_CYCLE_MIN_SEGMENT [Nm]; 0 without
    one. The line removes an offset and a slow drift (a slow convergence is not a cycle)."""
    amplitude = 0.0
    for s in segments:
        lo, hi = s["start"], s["stop"]
        if (
            s["kind"] not in CONSTANT_KINDS
            or hi - lo < 4
            or t[hi - 1] - t[lo] < LIMIT_CYCLE_MIN_SEGMENT
        ):
            continue
        mid = (lo + hi) // 2
        x = t[mid:hi] - t[mid]
        e = error[mid:hi]
        slope, offset = np.polyfit(x, e, 1)
        residual = e - (offset + slope * x)
        amplitude = max(amplitude, math.sqrt(2.0) * float(np.sqrt(np.mean(residual**2))))
    return amplitude


def episode_metrics(
    episode: Episode, scenario: Scenario, motor_torque_limit: float
) -> dict[str, Any]:
    """Every metric of docs/metrics.md for one episode; JSON-ready (floats, ints, None)."""
    t = episode.time
    tau = episode.torque
    r = episode.torque_ref
    error = tau - r
    abs_error = np.abs(error)
    duration = float(t[-1] - t[0]) if t.size > 1 else 0.0
    u = episode.motor_torque[1:].astype(np.float64)  # u_1 ... u_K, the applied torques

    segments = []
    pieces = split_segments(t, r, episode.stiffness_level, scenario)
    for s in pieces:
        lo, hi = s["start"], s["stop"]
        entry: dict[str, Any] = {key: s.get(key) for key in SEGMENT_KEYS}
        entry.update(
            {
                "step_size_nm": None,
                "rise_time_s": None,
                "settling_time_s": None,
                "settled": None,
                "overshoot_pct": None,
                "steady_state_error": None,
            }
        )
        if s["kind"] in STEP_KINDS:
            entry["step_size_nm"] = abs(s["r_after"] - s["r_before"])
            entry.update(step_response(t[lo:hi], tau[lo:hi], s["r_before"], s["r_after"]))
        if s["kind"] in CONSTANT_KINDS:
            entry["steady_state_error"] = steady_state_error(tau[lo:hi], r[lo:hi])
        hi_incl = min(hi + 1, t.size)  # integrate up to the next segment's first sample
        entry["iae_nms"] = trapezoid(t[lo:hi_incl], abs_error[lo:hi_incl])
        entry["max_abs_error_nm"] = float(abs_error[lo:hi].max())
        segments.append(entry)

    steps = [s for s in segments if s["kind"] in STEP_KINDS]

    def worst(key: str) -> float | None:
        values = [s[key] for s in segments if s[key] is not None]
        return max(values) if values else None

    settled = all(s["settled"] for s in steps) if steps else None
    cycle = limit_cycle_amplitude(t, error, pieces)
    metrics = {
        "rise_time_s": worst("rise_time_s"),
        "settling_time_s": worst("settling_time_s") if settled else None,
        "settled": settled,
        "overshoot_pct": worst("overshoot_pct"),
        "steady_state_error": worst("steady_state_error"),
        "iae_nms": trapezoid(t, abs_error),
        "rmse_nm": math.sqrt(trapezoid(t, error**2) / duration) if duration > 0 else None,
        "max_abs_error_nm": float(abs_error.max()),
        "motor_torque_rms_nm": float(np.sqrt(np.mean(u**2))) if u.size else 0.0,
        "motor_torque_peak_nm": float(np.abs(u).max()) if u.size else 0.0,
        "saturated_fraction": (
            float(np.mean(np.abs(u) >= SATURATION_FRACTION * motor_torque_limit)) if u.size else 0.0
        ),
        "refused_switch_steps": int(np.count_nonzero(episode.switch_blocked[1:])),
        "refused_switch": bool(np.any(episode.switch_blocked[1:])),
        "limit_violation": episode.terminated,
        "terminated_at_s": float(t[-1]) if episode.terminated else None,
        "unloads": episode.unloads,
        "switches": int(np.count_nonzero(np.diff(episode.stiffness_level.astype(np.int64)))),
        "duration_s": duration,
        "steps": int(t.size - 1),
        "step_segments": len(steps),
        "limit_cycle_nm": cycle,
        "limit_cycle": cycle > LIMIT_CYCLE_THRESHOLD,
        "segments": segments,
    }
    return metrics


def records_of(result: CaseResult) -> list[dict[str, Any]]:
    """One record per (policy, seed) of a case: ``{"policy", "scenario", "seed", "family",
    "case", "plant", "nonidealities", "metrics"}``."""
    case = result.case
    limit = case.plant.motor_torque_limit
    records = []
    for label, episodes in result.episodes.items():
        for seed, episode in zip(case.seeds, episodes, strict=True):
            records.append(
                {
                    "policy": label,
                    "scenario": result.scenario.name,
                    "seed": seed,
                    "family": case.family,
                    "case": case.name,
                    "plant": case.plant_label,
                    "nonidealities": case.nonidealities_label,
                    "metrics": episode_metrics(episode, result.scenario, limit),
                }
            )
    return records


# ======================================================================== the whole run
@dataclass
class Trace:
    """What the figures draw of one episode (copies, so the case's buffers can go)."""

    time: np.ndarray
    torque: np.ndarray
    torque_ref: np.ndarray
    motor_torque: np.ndarray
    stiffness_level: np.ndarray

    @classmethod
    def of(cls, episode: Episode) -> Trace:
        return cls(
            episode.time.copy(),
            episode.torque.copy(),
            episode.torque_ref.copy(),
            episode.motor_torque.copy(),
            episode.stiffness_level.copy(),
        )


def figure_cases(cases: Sequence[EvalCase]) -> dict[str, str]:
    """Scenario name -> the case whose first episode the figures draw: for ``step-0`` ...
    ``step-3`` (Fig. 7) and ``paper-application`` (Fig. 8), the first case on the nominal plant,
    preferring ideal non-idealities (the paper's setting)."""
    chosen: dict[str, EvalCase] = {}
    for case in cases:
        name = case.scenario_name
        if name not in (*STEP_SCENARIOS, APPLICATION_SCENARIO) or case.plant != NOMINAL:
            continue
        if case.nonidealities_label == "training":
            continue
        best = chosen.get(name)
        if best is None or (
            best.nonidealities_label != "ideal" and case.nonidealities_label == "ideal"
        ):
            chosen[name] = case
    return {name: case.name for name, case in chosen.items()}


def evaluate(
    policies: Mapping[str, Policy],
    cases: Sequence[EvalCase],
    control_period: float = CONTROL_PERIOD,
    show_progress: bool | None = None,
    keep: Mapping[str, str] | None = None,
) -> tuple[list[dict[str, Any]], dict[str, dict[str, Trace]], list[float]]:
    """Run every case with every policy.

    Args:
        policies: label -> policy.
        cases: the cases; their names must be unique.
        control_period: T [s].
        show_progress: a tqdm bar over episodes (None: only on a terminal).
        keep: scenario name -> case name of the episodes to keep for the figures
            (default :func:`figure_cases`).

    Returns:
        (records, traces, wall times per case [s]); ``traces[scenario][policy]`` is the first
        seed's :class:`Trace` of the kept cases.
    """
    names = [case.name for case in cases]
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise ValueError(f"case names must be unique, repeated: {repeated}")
    for case in cases:
        resolve_scenario(case)  # fail before any work on a bad scenario
    keep = figure_cases(cases) if keep is None else keep
    kept_case = {case_name: scenario for scenario, case_name in keep.items()}
    from tqdm.auto import tqdm

    total = sum(len(case.seeds) for case in cases) * len(policies)
    bar = tqdm(
        total=total,
        unit="ep",
        disable=(not show_progress) if show_progress is not None else None,
        bar_format="{l_bar}{bar}| {n:.1f}/{total_fmt} episodes [{elapsed}<{remaining}]{postfix}",
    )
    records: list[dict[str, Any]] = []
    traces: dict[str, dict[str, Trace]] = {}
    walls = []
    try:
        for case in cases:
            bar.set_postfix_str(case.name)
            result = run_case(case, policies, control_period, progress=bar.update)
            walls.append(result.wall_s)
            records += records_of(result)
            if case.name in kept_case:
                traces[kept_case[case.name]] = {
                    label: Trace.of(episodes[0]) for label, episodes in result.episodes.items()
                }
    finally:
        bar.close()
    return records, traces, walls


# ======================================================================== summaries
SUMMARY_METRICS = (
    ("rise_time_s", "rise [ms]", 1e3),
    ("settling_time_s", "settle [ms]", 1e3),
    ("overshoot_pct", "OS [%]", 1.0),
    ("steady_state_error", "e_ss [mNm]", 1e3),
    ("iae_nms", "IAE [mNm s]", 1e3),
    ("rmse_nm", "RMSE [mNm]", 1e3),
    ("max_abs_error_nm", "e_max [Nm]", 1.0),
    ("motor_torque_peak_nm", "u_peak [Nm]", 1.0),
    ("saturated_fraction", "sat [%]", 100.0),
)
"""(metric, column title, scale) of the summary tables; each cell is mean / worst."""


def _fmt(value: float | None) -> str:
    if value is None:
        return "–"
    if value == 0.0:
        return "0"
    magnitude = abs(value)
    if magnitude >= 100:
        return f"{value:.0f}"
    if magnitude >= 10:
        return f"{value:.1f}"
    if magnitude >= 0.01:
        return f"{value:.2f}"
    return f"{value:.1e}"


def summarize(
    records: Sequence[Mapping[str, Any]], by: Sequence[str] = ("family", "nonidealities")
) -> list[dict[str, Any]]:
    """Group records by ``by`` + policy; per group, per metric of :data:`SUMMARY_METRICS` the
    mean and worst (largest) value over the episodes that have it (E11), plus counts:
    ``episodes``, ``unsettled`` (step episodes that did not settle), ``refused`` (episodes with
    a refused switch), ``violations`` (limit violations) and mean ``unloads``."""
    groups: dict[tuple, list[Mapping[str, Any]]] = {}
    for record in records:
        key = (*(record[k] for k in by), record["policy"])
        groups.setdefault(key, []).append(record)
    rows = []
    for key, members in groups.items():
        row: dict[str, Any] = dict(zip((*by, "policy"), key, strict=True))
        row["episodes"] = len(members)
        for metric, _, _ in SUMMARY_METRICS:
            values = [m["metrics"][metric] for m in members if m["metrics"][metric] is not None]
            row[metric] = (
                (float(np.mean(values)), float(np.max(values))) if values else (None, None)
            )
        row["unsettled"] = sum(1 for m in members if m["metrics"]["settled"] is False)
        row["refused"] = sum(1 for m in members if m["metrics"]["refused_switch"])
        row["violations"] = sum(1 for m in members if m["metrics"]["limit_violation"])
        row["cycles"] = sum(1 for m in members if m["metrics"].get("limit_cycle"))
        unloads = [m["metrics"]["unloads"] for m in members if m["metrics"]["unloads"] is not None]
        row["unloads"] = float(np.mean(unloads)) if unloads else None
        rows.append(row)
    return rows


def _table(
    records: Sequence[Mapping[str, Any]], by: Sequence[str], separator: str = " / "
) -> tuple[list, list]:
    header = [*by, "policy", "n"]
    header += [title for _, title, _ in SUMMARY_METRICS]
    header += ["unsettled", "refused", "violations", "cycles", "unloads"]
    body = []
    for row in summarize(records, by):
        cells = [str(row[k]) for k in by] + [row["policy"], str(row["episodes"])]
        for metric, _, scale in SUMMARY_METRICS:
            mean, worst = row[metric]
            if mean is None:
                cells.append("–")
            else:
                text = f"{_fmt(mean * scale)}{separator}{_fmt(worst * scale)}"
                if metric == "settling_time_s" and row["unsettled"]:
                    text += " *"
                cells.append(text)
        cells += [str(row["unsettled"]), str(row["refused"]), str(row["violations"])]
        cells.append(str(row["cycles"]))
        cells.append(_fmt(row["unloads"]))
        body.append(cells)
    return header, body


def markdown_table(
    records: Sequence[Mapping[str, Any]], by: Sequence[str] = ("family", "nonidealities")
) -> str:
    """The per-family table (mean / worst of each metric) as Markdown."""
    header, body = _table(records, by)
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(cells) + " |" for cells in body]
    note = (
        "\nEach cell is mean / worst over the group's episodes (docs/metrics.md, E11); "
        "settling time over the episodes that settled, `*` where some did not (`unsettled`)."
    )
    return "\n".join(lines) + "\n" + note + "\n"


def write_markdown_table(
    records: Sequence[Mapping[str, Any]],
    path: str | os.PathLike,
    by: Sequence[str] = ("family", "nonidealities"),
) -> str:
    """Write :func:`markdown_table` to ``path`` atomically; returns the text."""
    text = markdown_table(records, by)
    atomic_write_text(path, text)
    return text


def print_table(
    records: Sequence[Mapping[str, Any]],
    by: Sequence[str] = ("family", "nonidealities"),
    title: str | None = None,
    console: Any = None,
) -> None:
    """Print the summary table with rich: each metric cell is the mean over the worst."""
    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    console = console or Console()
    if not console.is_terminal:
        console.width = max(console.width, 200)
    header, body = _table(records, by, separator="\n")
    table = Table(title=title, caption="cells: mean (top) and worst (bottom)")
    for i, name in enumerate(header):
        table.add_column(escape(name), justify="left" if i <= len(by) else "right")
    previous = None
    for cells in body:
        group = tuple(cells[: len(by)])
        if previous is not None and group != previous:
            table.add_section()
        previous = group
        table.add_row(*(escape(cell) for cell in cells))
    console.print(table)


# ======================================================================== files
def atomic_write(path: str | os.PathLike, write: Callable[[str], None]) -> None:
    """Call ``write(temporary_path)``, then move the temporary file onto ``path`` in one step
    (os.replace, same folder), so that an interrupted run never leaves half a file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    descriptor, temporary = tempfile.mkstemp(
        dir=path.parent, prefix=f".{path.stem}.", suffix=path.suffix or ".tmp"
    )
    os.close(descriptor)
    try:
        write(temporary)
        os.chmod(temporary, 0o644)  # mkstemp creates 0600; results and models are for sharing
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    def write(temporary: str) -> None:
        with open(temporary, "w", encoding="utf-8", newline="") as file:
            file.write(text)
            file.flush()
            os.fsync(file.fileno())

    atomic_write(path, write)


def write_json(path: str | os.PathLike, data: Any) -> None:
    """JSON (no NaN or inf: a missing value is null) written atomically."""
    atomic_write_text(path, json.dumps(data, indent=1, allow_nan=False) + "\n")


def csv_text(records: Sequence[Mapping[str, Any]]) -> str:
    """The records as CSV: one row each, the scalar metrics as columns, ``segments`` as JSON."""
    fields = ["policy", "scenario", "seed", "family", "case", "plant", "nonidealities"]
    columns = [*fields, *EPISODE_KEYS, "segments"]
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(columns)
    for record in records:
        metrics = record["metrics"]
        row = [record[k] for k in fields]
        row += ["" if metrics[k] is None else metrics[k] for k in EPISODE_KEYS]
        row.append(json.dumps(metrics["segments"], allow_nan=False))
        writer.writerow(row)
    return buffer.getvalue()


def write_records(records: Sequence[Mapping[str, Any]], json_path: str | os.PathLike) -> Path:
    """Write the records as JSON at ``json_path`` and as CSV beside it; returns the CSV path."""
    json_path = Path(json_path)
    csv_path = json_path.with_suffix(".csv")
    write_json(json_path, list(records))
    atomic_write_text(csv_path, csv_text(records))
    return csv_path


# ======================================================================== figures
def _save_figure(figure: Any, path: str | os.PathLike) -> None:
    atomic_write(path, lambda temporary: figure.savefig(temporary, dpi=130))


def _colors(labels: Iterable[str]) -> dict[str, Any]:
    import matplotlib

    palette = matplotlib.colormaps["tab10"]
    return {label: palette(i % 10) for i, label in enumerate(labels)}


def plot_step_responses(
    traces: Mapping[str, Mapping[str, Trace]], path: str | os.PathLike, zoom_s: float = 0.1
) -> bool:
    """Fig. 7: the 1 Nm step at each level, every policy overlaid. Top row: torque and
    reference over the first ``zoom_s`` seconds; bottom row: the error tau - r over the whole
    episode, with the 2 % settling band dotted. Returns False if no step trace exists."""
    levels = [name for name in STEP_SCENARIOS if name in traces]
    if not levels:
        return False
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = list(dict.fromkeys(label for name in levels for label in traces[name]))
    colors = _colors(labels)
    figure, axes = plt.subplots(
        2, len(levels), figsize=(3.6 * len(levels), 6.0), squeeze=False, sharey="row"
    )
    for column, name in enumerate(levels):
        first = next(iter(traces[name].values()))
        top, bottom = axes[0, column], axes[1, column]
        top.plot(first.time, first.torque_ref, "k--", lw=1.0, label="reference")
        step = float(np.max(np.abs(first.torque_ref))) or 1.0
        for offset in (-SETTLING_BAND * step, SETTLING_BAND * step):
            bottom.axhline(offset, color="k", ls=":", lw=0.8)
        for label, trace in traces[name].items():
            top.plot(trace.time, trace.torque, color=colors[label], lw=1.2, label=label)
            bottom.plot(trace.time, trace.torque - trace.torque_ref, color=colors[label], lw=1.0)
        top.set_xlim(0.0, min(zoom_s, first.time[-1]))
        bottom.set_xlim(0.0, first.time[-1])
        bottom.set_ylim(-5 * SETTLING_BAND * step, 5 * SETTLING_BAND * step)
        top.set_title(f"{name} (level {name.rsplit('-', 1)[1]})")
        for ax in (top, bottom):
            ax.grid(alpha=0.3)
            ax.set_xlabel("time [s]")
    axes[0, 0].set_ylabel(f"joint torque [Nm], first {zoom_s:g} s")
    axes[1, 0].set_ylabel("error tau - r [Nm], whole episode")
    axes[0, 0].legend(fontsize=8, loc="lower right")
    figure.suptitle("1 Nm step response at each stiffness level (cf. paper Fig. 7)")
    figure.tight_layout()
    _save_figure(figure, path)
    plt.close(figure)
    return True


def plot_application(
    traces: Mapping[str, Mapping[str, Trace]],
    path: str | os.PathLike,
    zoom_s: tuple[float, float] = (6.99, 7.04),
) -> bool:
    """Fig. 8: ``paper-application``, one column per policy; rows: torque and reference,
    stiffness level, motor torque on a shared time axis, and the torque over ``zoom_s`` (the
    5 Nm step at the stiffest level, just after the switch). False if there is no trace."""
    if APPLICATION_SCENARIO not in traces:
        return False
    import matplotlib
    import matplotlib.ticker

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    policy_traces = traces[APPLICATION_SCENARIO]
    labels = list(policy_traces)
    colors = _colors(labels)
    figure, axes = plt.subplots(
        4,
        len(labels),
        figsize=(3.8 * len(labels), 9.0),
        squeeze=False,
        sharey="row",
        gridspec_kw={"height_ratios": (3, 1, 2, 2.5)},
    )
    for column, label in enumerate(labels):
        trace = policy_traces[label]
        ax = axes[0, column]
        ax.plot(trace.time, trace.torque_ref, "k--", lw=1.0, label="reference")
        ax.plot(trace.time, trace.torque, color=colors[label], lw=1.0, label="torque")
        ax.set_title(label)
        ax.legend(fontsize=8, loc="upper left")
        axes[1, column].step(trace.time, trace.stiffness_level, where="post", color="0.3")
        axes[2, column].plot(trace.time, trace.motor_torque, color=colors[label], lw=0.8)
        axes[2, column].set_xlabel("time [s]")
        for row in (1, 2):
            axes[row, column].sharex(axes[0, column])
        zoom = axes[3, column]
        inside = (trace.time >= zoom_s[0]) & (trace.time <= zoom_s[1])
        zoom.plot(trace.time[inside], trace.torque_ref[inside], "k--", lw=1.0)
        zoom.plot(trace.time[inside], trace.torque[inside], color=colors[label], lw=1.0)
        zoom.set_xlim(*zoom_s)
        zoom.xaxis.set_major_locator(matplotlib.ticker.MaxNLocator(4))
        zoom.set_xlabel("time [s]")
        for ax in axes[:, column]:
            ax.grid(alpha=0.3)
    axes[0, 0].set_ylabel("joint torque [Nm]")
    axes[1, 0].set_ylabel("level")
    axes[2, 0].set_ylabel("motor torque [Nm]")
    axes[3, 0].set_ylabel(f"joint torque [Nm],\n{zoom_s[0]:g}-{zoom_s[1]:g} s")
    figure.suptitle("paper-application: steps, ramp and a stiffness switch (cf. paper Fig. 8)")
    figure.tight_layout()
    _save_figure(figure, path)
    plt.close(figure)
    return True


# ======================================================================== configuration record
def case_record(case: EvalCase) -> dict[str, Any]:
    """A JSON-ready description of a case (saved in the run's config)."""
    from dataclasses import asdict

    nonidealities = case.nonidealities
    return {
        "name": case.name,
        "scenario": case.scenario.to_dict()
        if isinstance(case.scenario, Scenario)
        else case.scenario,
        "family": case.family,
        "plant": case.plant_label,
        "plant_params": json.loads(json.dumps(asdict(case.plant))),
        "nonidealities": nonidealities if isinstance(nonidealities, str) else asdict(nonidealities),
        "seeds": list(case.seeds),
    }


__all__ = [
    "CaseResult",
    "Episode",
    "EPISODE_KEYS",
    "POLICY_NAMES",
    "SEGMENT_KEYS",
    "episode_metrics",
    "evaluate",
    "load_model",
    "load_policies",
    "markdown_table",
    "print_table",
    "reference_breakpoints",
    "resolve_policies",
    "run_case",
    "split_segments",
    "step_response",
    "steady_state_error",
    "summarize",
    "trapezoid",
    "write_markdown_table",
    "write_records",
]
