"""The agent's observation, Eq. (RL2): scaled features of the env observation and of the base
controller's state (docs/residual.md)."""

from __future__ import annotations

import functools
from typing import TYPE_CHECKING, Any

import numpy as np
from numba import njit

from agents.classical.controller import SWITCH, UNLOAD
from dvsa_gym.observation import ObservationLayout
from dvsa_gym.params import DVSAParams

if TYPE_CHECKING:
    from agents.residual.config import ResidualConfig

PREVIOUS_ACTION = "previous residual action"
"""Entry 17 of Eq. (RL2): the agent's last action a."""
APPLIED_FEATURE = "previous applied residual"
"""Entry 17 with ``ResidualConfig.observe_applied``: a_applied of the last control period."""


FEATURE_NAMES = (
    "torque_ref / 5 Nm",
    "preview(+1 ms) - torque_ref [Nm]",
    "preview(+2 ms) - torque_ref [Nm]",
    "preview(+5 ms) - torque_ref [Nm]",
    "preview(+20 ms) - torque_ref [Nm]",
    "torque error (ref - measured) [Nm]",
    "measured torque / 5 Nm",
    "torque rate K^ z_2 / 1000 Nm/s",
    "motor velocity / 100 rad/s",
    "load velocity / 10 rad/s",
    "level 0",
    "level 1",
    "level 2",
    "level 3",
    "switch requested (0/1)",
    "switch progress",
    "base command u_base / tau_max",
    PREVIOUS_ACTION,
    "base target - measured torque [Nm]",
    "base phase: unloading (0/1)",
    "base phase: switching (0/1)",
    "u_base / tau_max at level 0 (else 0)",
    "u_base / tau_max at level 1 (else 0)",
    "u_base / tau_max at level 2 (else 0)",
    "u_base / tau_max at level 3 (else 0)",
)
"""The agent's observation (Eq. RL2), each entry clipped to [-10, 10]."""

LOWPASS_FEATURE = "residual low-pass m of Eq. (RL4)"
"""The 26th entry, present only with the high-pass on (``residual_highpass`` > 0)."""


PREVIEW_OFF = " (off: 0)"
"""Appended to the names of the preview entries when ``preview`` is off."""


def feature_names(config: ResidualConfig) -> tuple[str, ...]:
    """The agent's observation entries for ``config`` (Eq. RL2)."""
    names = FEATURE_NAMES
    if not config.preview:
        names = tuple(
            name + PREVIEW_OFF if 1 <= k <= NUM_PREVIEW else name for k, name in enumerate(names)
        )
    if config.observe_applied:
        names = tuple(APPLIED_FEATURE if name == PREVIOUS_ACTION else name for name in names)
    return (*names, LOWPASS_FEATURE) if config.residual_highpass > 0 else names


def features(
    obs: np.ndarray,
    base_command: np.ndarray,
    previous_action: np.ndarray,
    params: DVSAParams,
    layout: ObservationLayout,
    base: Any = None,
    lowpass: np.ndarray | None = None,
    level_stiffness: np.ndarray | None = None,
    preview: bool = True,
) -> np.ndarray:
    """Eq. (RL2): the agent's scaled observation (N, 25) from the env observation (N, 13) and
    the base controller's own state (its prefiltered torque target and supervisor phase); with
    ``lowpass`` (the high-pass on), m of Eq. (RL4) is a 26th entry; with ``preview`` False
    the preview entries 1-4 are 0 (``ResidualConfig.preview``). ``level_stiffness``, if
    given, is ``np.asarray(params.level_stiffness)`` computed once by the caller (it is
    rebuilt from ``params`` on every call otherwise). One compiled pass,
    :func:`fill_features`."""
    obs = np.asarray(obs, dtype=np.float64)
    n = obs.shape[0]
    out = np.zeros((n, len(FEATURE_NAMES) + (lowpass is not None)), dtype=np.float32)
    if level_stiffness is None:
        level_stiffness = np.asarray(params.level_stiffness, dtype=np.float64)
    has_base = base is not None
    fill_features(
        out,
        obs,
        _columns(layout),
        level_stiffness,
        np.asarray(base_command, dtype=np.float64).reshape(n),
        float(params.motor_torque_limit),
        np.asarray(previous_action, dtype=np.float64).reshape(n),
        has_base,
        base.last_target if has_base else _NO_FLOATS,
        base.phase if has_base else _NO_PHASES,
        _NO_FLOATS if lowpass is None else lowpass,
        bool(preview),
    )
    return out


_NO_FLOATS = np.zeros(0)
_NO_PHASES = np.zeros(0, dtype=np.int8)
"""Stand-ins for the base controller's arrays and m when there are none (one compiled
signature)."""


@functools.lru_cache(maxsize=16)
def _columns(layout: ObservationLayout) -> np.ndarray:
    """The observation columns :func:`fill_features` reads: (torque_ref, first preview, torque,
    deflection rate, motor velocity, load velocity, stiffness level, requested level, switch
    progress)."""
    if layout.num_preview != NUM_PREVIEW:
        raise ValueError(
            f"the residual observation (Eq. RL2) needs {NUM_PREVIEW} preview horizons, got "
            f"{layout.num_preview} ({layout.preview_times})"
        )
    return np.array(
        (
            layout.torque_ref,
            layout.preview.start,
            layout.torque,
            layout.deflection_rate,
            layout.motor_velocity,
            layout.load_velocity,
            layout.stiffness_level,
            layout.requested_level,
            layout.switch_progress,
        ),
        dtype=np.intp,
    )


NUM_PREVIEW = 4
"""Preview horizons in Eq. (RL2) (entries 1-4 of :data:`FEATURE_NAMES`)."""


@njit(cache=True, error_model="numpy")
def fill_features(
    out,
    obs,
    columns,
    level_stiffness,
    base_command,
    motor_torque_limit,
    previous_action,
    has_base,
    last_target,
    phase,
    lowpass,
    preview,
):
    """Eq. (RL2) for every row into ``out`` (N, 25 or 26) float32, zero on entry: the entries
    of :data:`FEATURE_NAMES` in their order (the stiffness K^ of the measured level, clipped to
    [0, L - 1], scales the deflection rate; the level one-hot and the per-level base command
    use level min(level, 3)); with ``has_base`` entries 18-20 from the base controller's
    ``last_target`` tau_d and ``phase``; m of Eq. (RL4) from ``lowpass`` as entry 25 when
    ``out`` has 26 columns; the preview entries 1-4 only with ``preview`` (else they stay 0);
    then every entry clipped to [-10, 10]."""
    ref_col, preview_col, torque_col, rate_col = columns[0], columns[1], columns[2], columns[3]
    motor_col, load_col, level_col, requested_col = columns[4], columns[5], columns[6], columns[7]
    progress_col = columns[8]
    top = level_stiffness.shape[0] - 1
    size = out.shape[1]
    for i in range(out.shape[0]):
        ref = obs[i, ref_col]
        torque = obs[i, torque_col]
        level = min(max(int(np.rint(obs[i, level_col])), 0), top)
        out[i, 0] = ref / 5.0
        if preview:
            for k in range(NUM_PREVIEW):
                out[i, 1 + k] = obs[i, preview_col + k] - ref
        out[i, 5] = ref - torque
        out[i, 6] = torque / 5.0
        out[i, 7] = level_stiffness[level] * obs[i, rate_col] / 1000.0
        out[i, 8] = obs[i, motor_col] / 100.0
        out[i, 9] = obs[i, load_col] / 10.0
        out[i, 10 + min(level, 3)] = 1.0
        out[i, 14] = obs[i, requested_col] != obs[i, level_col]
        out[i, 15] = obs[i, progress_col]
        out[i, 16] = base_command[i] / motor_torque_limit
        out[i, 17] = previous_action[i]
        if has_base:
            out[i, 18] = last_target[i] - torque
            out[i, 19] = phase[i] == UNLOAD
            out[i, 20] = phase[i] == SWITCH
        for k in range(4):
            out[i, 21 + k] = out[i, 10 + k] * out[i, 16]
        if size > len(FEATURE_NAMES):
            out[i, 25] = lowpass[i]
        for k in range(size):
            value = out[i, k]
            if value < -10.0:
                out[i, k] = -10.0
            elif value > 10.0:
                out[i, k] = 10.0
