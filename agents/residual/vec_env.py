"""The residual task as a stable-baselines3 ``VecEnv`` (N envs in one NumPy call).

Its ``infos`` follow SB3's ``VecEnv`` convention, as ``DummyVecEnv``'s: an ended episode's row
holds ``terminal_observation`` and ``TimeLimit.truncated``; ``episode`` comes from
``VecMonitor``, and the control metrics are under ``control_metrics``
(:data:`agents.residual.engine.CONTROL_METRICS_KEY`). The Gymnasium vector env of the same task
is :mod:`agents.residual.vector_env`.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from agents.residual.config import ResidualConfig
from agents.residual.engine import ResidualEngine
from agents.residual.env import action_space, observation_space
from dvsa_gym.params import ENVELOPE_SENSOR_PRESETS


def _indices(indices: int | list[int] | None, num_envs: int) -> list[int]:
    """SB3's ``indices`` argument as a list of env indices (None: all of them)."""
    if indices is None:
        return list(range(num_envs))
    return [indices] if isinstance(indices, int) else list(indices)


class ResidualVecEnv(VecEnv):
    """stable-baselines3 ``VecEnv`` over :class:`ResidualEngine`: N envs in one NumPy call."""

    def __init__(
        self,
        config: ResidualConfig,
        num_envs: int,
        seed: int | None = None,
        fixed_seeds: bool = False,
        reward_baseline: bool = False,
    ) -> None:
        seeds = None if seed is None else [seed + i for i in range(num_envs)]
        self.engine = ResidualEngine(
            config, num_envs, seeds, fixed_seeds, reward_baseline=reward_baseline
        )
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
        return _indices(indices, self.num_envs)


class MixedVecEnv(VecEnv):
    """Several :class:`ResidualVecEnv` blocks as one ``VecEnv``: rows ``0 .. n_0 - 1`` are the
    first block, and so on. Each block has its own task (the training envelope gives each
    sensor setting a block, :func:`training_vec_env`); observation and action spaces must
    match, which they do for tasks that differ only in scenario or non-idealities."""

    def __init__(self, blocks: list[ResidualVecEnv]) -> None:
        if not blocks:
            raise ValueError("MixedVecEnv needs at least one block")
        self.blocks = blocks
        self._bounds = np.cumsum([0] + [b.num_envs for b in blocks])
        first = blocks[0]
        for block in blocks[1:]:
            if block.observation_space != first.observation_space:
                raise ValueError("MixedVecEnv blocks must share one observation space")
        super().__init__(int(self._bounds[-1]), first.observation_space, first.action_space)
        self._actions: np.ndarray | None = None

    def _slices(self):
        bounds = self._bounds
        return [slice(int(a), int(b)) for a, b in zip(bounds[:-1], bounds[1:], strict=True)]

    def seed(self, seed: int | None = None):
        for block, rows in zip(self.blocks, self._slices(), strict=True):
            block.seed(None if seed is None else seed + rows.start)
        return [None if seed is None else seed + i for i in range(self.num_envs)]

    def reset(self) -> np.ndarray:
        return np.concatenate([block.reset() for block in self.blocks])

    def step_async(self, actions: np.ndarray) -> None:
        self._actions = np.asarray(actions)

    def step_wait(self):
        parts = [
            block.step(self._actions[rows])
            for block, rows in zip(self.blocks, self._slices(), strict=True)
        ]
        obs = np.concatenate([p[0] for p in parts])
        reward = np.concatenate([p[1] for p in parts])
        done = np.concatenate([p[2] for p in parts])
        infos = [info for p in parts for info in p[3]]
        return obs, reward, done, infos

    def close(self) -> None:
        pass

    def get_attr(self, attr_name: str, indices=None) -> list[Any]:
        return [getattr(self.blocks[0].engine, attr_name)] * len(self._indices(indices))

    def set_attr(self, attr_name: str, value: Any, indices=None) -> None:
        for block in self.blocks:
            block.set_attr(attr_name, value)

    def env_method(self, method_name: str, *args, indices=None, **kwargs) -> list[Any]:
        out = []
        for block in self.blocks:
            out += block.env_method(method_name, *args, **kwargs)
        return [out[i] for i in self._indices(indices)]

    def env_is_wrapped(self, wrapper_class, indices=None) -> list[bool]:
        return [False] * len(self._indices(indices))

    def _indices(self, indices) -> list[int]:
        return _indices(indices, self.num_envs)


MIXED_NONIDEALITIES = {"envelope": ENVELOPE_SENSOR_PRESETS}
"""A training non-ideality name -> the presets its envs are split over, in equal blocks."""


def training_vec_env(
    config: ResidualConfig,
    num_envs: int,
    seed: int | None = None,
    reward_baseline: bool = False,
) -> VecEnv:
    """The training envs of ``config``: one :class:`ResidualVecEnv`, or for a mixed
    non-ideality name (:data:`MIXED_NONIDEALITIES`, ``envelope``) a :class:`MixedVecEnv`
    whose blocks are its sensor presets, as equal in size as ``num_envs`` allows (a block
    of 0 rows is left out). Row i is seeded with ``seed + i`` either way. With
    ``reward_baseline`` the rewards are Eq. (RL10)'s (:class:`ResidualEngine`)."""
    presets = MIXED_NONIDEALITIES.get(config.nonidealities)
    if presets is None:
        return ResidualVecEnv(config, num_envs, seed=seed, reward_baseline=reward_baseline)
    sizes = [len(part) for part in np.array_split(np.arange(num_envs), len(presets))]
    blocks, start = [], 0
    for preset, size in zip(presets, sizes, strict=True):
        if size == 0:
            continue
        task = dataclasses.replace(config, nonidealities=preset)
        row_seed = None if seed is None else seed + start
        blocks.append(ResidualVecEnv(task, size, seed=row_seed, reward_baseline=reward_baseline))
        start += size
    return MixedVecEnv(blocks)
