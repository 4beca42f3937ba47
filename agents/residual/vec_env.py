"""The residual task as a stable-baselines3 ``VecEnv`` (N envs in one NumPy call).

Its ``infos`` follow SB3's ``VecEnv`` convention, as ``DummyVecEnv``'s: an ended episode's row
holds ``terminal_observation`` and ``TimeLimit.truncated``; ``episode`` comes from
``VecMonitor``, and the control metrics are under ``control_metrics``
(:data:`agents.residual.engine.CONTROL_METRICS_KEY`). The Gymnasium vector env of the same task
is :mod:`agents.residual.vector_env`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from agents.residual.config import ResidualConfig
from agents.residual.engine import ResidualEngine
from agents.residual.env import action_space, observation_space


class ResidualVecEnv(VecEnv):
    """stable-baselines3 ``VecEnv`` over :class:`ResidualEngine`: N envs in one NumPy call."""

    def __init__(
        self,
        config: ResidualConfig,
        num_envs: int,
        seed: int | None = None,
        fixed_seeds: bool = False,
    ) -> None:
        seeds = None if seed is None else [seed + i for i in range(num_envs)]
        self.engine = ResidualEngine(config, num_envs, seeds, fixed_seeds)
        super().__init__(num_envs, observation_space(config), action_space())
        self._actions: np.ndarray | None = None

    def reset(self) -> np.ndarray:
        if self._seeds and self._seeds[0] is not None:
            self.engine.seed(self._seeds)
            self._seeds = [None] * self.num_envs
        return self.engine.reset()

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self):
        obs, reward, terminated, truncated, infos = self.engine.step(self._actions)
        done = terminated | truncated
        for i in np.flatnonzero(done):
            # SB3's VecEnv convention (as DummyVecEnv): bootstrap from truncated episodes
            infos[i]["TimeLimit.truncated"] = bool(truncated[i] and not terminated[i])
        return obs, reward.astype(np.float32), done, infos

    def close(self) -> None:
        pass

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        return [getattr(self.engine, attr_name)] * len(self._indices(indices))

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        setattr(self.engine, attr_name, value)

    def env_method(self, method_name: str, *args, indices=None, **kwargs) -> list[Any]:
        return [getattr(self.engine, method_name)(*args, **kwargs)] * len(self._indices(indices))

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False] * len(self._indices(indices))

    def _indices(self, indices) -> list[int]:
        if indices is None:
            return list(range(self.num_envs))
        return [indices] if isinstance(indices, int) else list(indices)
