"""Wrappers that give ``DVSA-Torque-v0`` a plain Box action (stable-baselines3, CleanRL, rl-zoo3).

Both follow Gymnasium's wrapper conventions: they inherit
:class:`gymnasium.utils.RecordConstructorArgs` (so ``env.spec`` can rebuild them and
``check_env`` accepts them) and declare their spaces in ``__init__``. The registered id
``DVSA-TorqueContinuous-v0`` is ``FollowScenarioStiffness``'s task without a wrapper.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from dvsa_gym.observation import ObservationLayout


class FlattenHybridAction(gym.ActionWrapper, gym.utils.RecordConstructorArgs):
    """Box(-1, 1, (2,)) action: [motor, stiffness code].

    ``motor`` is passed through (Eq. A1). The stiffness code c in [-1, 1] selects level
    floor((c + 1) / 2 * L), the top level for c = 1 (L = number of levels), so each level owns
    an equal share of the interval.
    """

    def __init__(self, env: gym.Env) -> None:
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.ActionWrapper.__init__(self, env)
        self.num_levels = int(env.action_space["stiffness"].n)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)

    def action(self, action: np.ndarray) -> dict[str, Any]:
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (2,):
            raise ValueError(
                f"action must have shape (2,) [motor, stiffness code], got {action.shape}"
            )
        if not np.isfinite(action).all():
            raise ValueError(f"action must be finite, got {action}")
        code = min(max(action[1], -1.0), 1.0)
        level = min(int((code + 1.0) / 2.0 * self.num_levels), self.num_levels - 1)
        return {"motor": action[:1], "stiffness": level}


class FollowScenarioStiffness(gym.Wrapper, gym.utils.RecordConstructorArgs):
    """Box(-1, 1, (1,)) action: the motor command only; the stiffness level sent to the
    mechanism is the one the scenario requests (read from the latest observation).

    A request made under load is still refused by the mechanism, as in the bare env.
    """

    def __init__(self, env: gym.Env) -> None:
        gym.utils.RecordConstructorArgs.__init__(self)
        gym.Wrapper.__init__(self, env)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)
        layout: ObservationLayout = env.unwrapped.task.layout
        self._requested_index = layout.requested_level
        self._requested = 0

    def reset(
        self, *, seed: int | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        obs, info = self.env.reset(seed=seed, options=options)
        self._requested = int(obs[self._requested_index])
        return obs, info

    def step(self, action: np.ndarray) -> tuple[np.ndarray, float, bool, bool, dict[str, Any]]:
        action = np.asarray(action, dtype=np.float64)
        if action.shape != (1,):
            raise ValueError(f"action must have shape (1,) [motor], got {action.shape}")
        obs, reward, terminated, truncated, info = self.env.step(
            {"motor": action, "stiffness": self._requested}
        )
        self._requested = int(obs[self._requested_index])
        return obs, reward, terminated, truncated, info
