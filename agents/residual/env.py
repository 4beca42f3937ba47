"""``DVSA-TorqueResidual-v0``: the residual task as a Gymnasium env, and its spaces."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from agents.residual.config import ResidualConfig
from agents.residual.engine import ResidualEngine
from agents.residual.features import feature_names


def observation_space(config: ResidualConfig) -> spaces.Box:
    return spaces.Box(-10.0, 10.0, shape=(len(feature_names(config)),), dtype=np.float32)


def action_space() -> spaces.Box:
    return spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)


class DVSATorqueResidualEnv(gym.Env):
    r"""Residual torque control of the DVSA: the agent corrects a classical controller.

    ## Description
    ``DVSA-Torque-v0``'s task, with a base controller (``drc-i`` by default) running at the
    control rate (10 kHz). Every ``decision_period`` (0.1 ms by default) the agent adds a
    residual to its motor command, Eq. (RL1): u = u_base + s tau_max a. The stiffness follows
    the scenario's requests through the base controller's supervisor (which unloads the joint
    first). Two optional shapers of the applied residual, both off by default:
    ``switch_gate`` freezes it while the supervisor switches the stiffness, and
    ``residual_highpass`` > 0 high-passes it (Eq. RL4).

    ## Action Space
    ``Box(-1, 1, (1,), float32)``: a, clipped to [-1, 1]; NaN/inf raise ``ValueError``.

    ## Observation Space
    ``Box(-10, 10, (25,), float32)``, Eq. (RL2): see :data:`FEATURE_NAMES` (scaled reference
    and preview, torque error, torque and its rate, velocities, level one-hot, switch state,
    base command, alone and per level, the previous action, and the base controller's target
    and supervisor phase); ``(26,)`` with the high-pass on (its state m, :data:`LOWPASS_FEATURE`).

    ## Rewards
    The mean of ``DVSA-Torque-v0``'s per-step reward (Eq. R1) over the decision period, in
    [-1.11, 0], minus ``residual_penalty`` a^2 (Eq. RL3, 0 by default); a limit violation adds
    Eq. (R2)'s charge for the steps left.

    ## Starting State
    As ``DVSA-Torque-v0`` (a new seeded random scenario and, with the default ``training``
    non-idealities, new ±30 % parameters every episode).

    ## Episode End
    As ``DVSA-Torque-v0``: terminated at the deflection limit, truncated at the scenario's end
    (2 s = 20,000 decisions for the default ``"random"`` scenario and decision period); the
    registration's ``max_episode_steps`` (100,000 decisions, the 10 s ``paper-application`` at
    the default 0.1 ms) adds Gymnasium's ``TimeLimit``, which never ends a registered scenario
    early at the default decision period.

    ## Info
    Empty while an episode runs; at its end, ``info["control_metrics"]`` holds the episode's
    ``return``, ``iae`` [Nm s], ``max_abs_error`` [Nm], ``refused_switches`` and ``steps``
    (control periods). The env writes none of the keys that Gymnasium's and SB3's wrappers own
    (``episode``, ``_episode``, ``final_obs``, ``final_info``, ``TimeLimit.truncated``).

    ## Arguments
    The fields of :class:`ResidualConfig`: ``base``, ``residual_scale``, ``residual_penalty``,
    ``switch_gate``, ``residual_highpass``, ``decision_period``, ``scenario``, ``nonidealities``,
    ``control_period``, ``random_duration``.

    ## Version History
    * v0: initial release.
    * v0 (dvsa-gym 0.2): registered by ``agents.residual`` (was ``dvsa_gym``); same task.
    * v0 (dvsa-gym 0.2): the per-episode metrics moved from ``info["episode_metrics"]`` to
      ``info["control_metrics"]``, and the env no longer writes ``episode`` or
      ``TimeLimit.truncated`` (they broke ``RecordEpisodeStatistics``); it no longer resets
      itself at an episode end (the last observation is the one returned); registered with
      ``max_episode_steps`` and a vector entry point
      (:class:`agents.residual.vector_env.DVSATorqueResidualVectorEnv`); same task and reward.
    """

    metadata = {"render_modes": []}

    def __init__(self, **kwargs: Any) -> None:
        self.config = ResidualConfig(**kwargs)
        self.engine = ResidualEngine(self.config, 1)
        self.params = self.engine.params
        self.observation_space = observation_space(self.config)
        self.action_space = action_space()

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None):
        super().reset(seed=seed)
        self.engine._rngs = [self.np_random]
        return self.engine.reset()[0], {}

    def step(self, action):
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (1,):
            raise ValueError(f"action must have shape (1,), got {action.shape}")
        obs, reward, terminated, truncated, infos = self.engine.step(action, autoreset=False)
        return obs[0], float(reward[0]), bool(terminated[0]), bool(truncated[0]), infos[0]
