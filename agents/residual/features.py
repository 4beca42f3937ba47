"""The agent's observation, Eq. (RL2): scaled features of the env observation and of the base
controller's state (docs/residual.md)."""

from __future__ import annotations

from typing import TYPE_CHECKING, Any

import numpy as np

from agents.classical.controller import SWITCH, UNLOAD
from dvsa_gym.observation import ObservationLayout
from dvsa_gym.params import DVSAParams

if TYPE_CHECKING:
    from agents.residual.config import ResidualConfig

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
    "previous residual action",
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


def feature_names(config: ResidualConfig) -> tuple[str, ...]:
    """The agent's observation entries for ``config`` (Eq. RL2)."""
    return (*FEATURE_NAMES, LOWPASS_FEATURE) if config.residual_highpass > 0 else FEATURE_NAMES


def features(
    obs: np.ndarray,
    base_command: np.ndarray,
    previous_action: np.ndarray,
    params: DVSAParams,
    layout: ObservationLayout,
    base: Any = None,
    lowpass: np.ndarray | None = None,
) -> np.ndarray:
    """Eq. (RL2): the agent's scaled observation (N, 25) from the env observation (N, 13) and
    the base controller's own state (its prefiltered torque target and supervisor phase); with
    ``lowpass`` (the high-pass on), m of Eq. (RL4) is a 26th entry."""
    n = obs.shape[0]
    out = np.zeros((n, len(FEATURE_NAMES) + (lowpass is not None)), dtype=np.float32)
    ref = obs[:, layout.torque_ref]
    level = np.clip(
        np.rint(obs[:, layout.stiffness_level]).astype(np.intp), 0, params.num_levels - 1
    )
    stiffness = np.asarray(params.level_stiffness)[level]
    out[:, 0] = ref / 5.0
    out[:, 1:5] = obs[:, layout.preview] - ref[:, None]
    out[:, 5] = ref - obs[:, layout.torque]
    out[:, 6] = obs[:, layout.torque] / 5.0
    out[:, 7] = stiffness * obs[:, layout.deflection_rate] / 1000.0
    out[:, 8] = obs[:, layout.motor_velocity] / 100.0
    out[:, 9] = obs[:, layout.load_velocity] / 10.0
    out[np.arange(n), 10 + np.minimum(level, 3)] = 1.0
    out[:, 14] = obs[:, layout.requested_level] != obs[:, layout.stiffness_level]
    out[:, 15] = obs[:, layout.switch_progress]
    out[:, 16] = base_command / params.motor_torque_limit
    out[:, 17] = previous_action
    if base is not None:
        out[:, 18] = base.last_target - obs[:, layout.torque]
        out[:, 19] = base.phase == UNLOAD
        out[:, 20] = base.phase == SWITCH
    out[:, 21:25] = out[:, 10:14] * out[:, 16:17]
    if lowpass is not None:
        out[:, 25] = lowpass
    np.clip(out, -10.0, 10.0, out=out)
    return out
