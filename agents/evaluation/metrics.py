"""Control metrics of one episode: step response, steady-state error, segments, IAE.

Every metric is defined in ``docs/metrics.md``; the equation numbers (E1)... below refer to it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np

from dvsa_gym.scenarios import Scenario

if TYPE_CHECKING:
    from agents.evaluation.runner import Episode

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
