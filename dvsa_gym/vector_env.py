"""Native vector env: N DVSA joints stepped by one compiled call per step.

Reached with ``gymnasium.make_vec("DVSA-Torque-v0", num_envs=N)`` (``vector_entry_point``). It
runs the same :class:`dvsa_gym.task.Task` as the single env, so physics, reward and observation
are written once. Env i is seeded with ``seed + i`` and draws only from its own Generator, so the
N envs equal N single envs reset with seeds ``seed, seed + 1, ...``.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.error import ResetNeeded
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from dvsa_gym.env import action_space, observation_space, validate_action
from dvsa_gym.generators import RowGenerators
from dvsa_gym.params import DVSAParams, NonIdealities
from dvsa_gym.scenarios import Scenario
from dvsa_gym.task import MAX_STEPS_PER_EPISODE, TRUTH_KEYS, Task, TaskConfig


def row_seeds(seed: int | list[int], num_envs: int) -> list[int]:
    """The seed of each row of a vector env: ``seed + i`` for an int, else the list itself
    (one entry per row, ValueError otherwise)."""
    seeds = [seed + i for i in range(num_envs)] if isinstance(seed, int) else list(seed)
    if len(seeds) != num_envs:
        raise ValueError(f"seed list must have {num_envs} entries, got {len(seeds)}")
    return seeds


class DVSATorqueVectorEnv(VectorEnv):
    """N copies of ``DVSA-Torque-v0`` (see :class:`dvsa_gym.env.DVSATorqueEnv` for the task).

    Actions are the batched Dict ``{"motor": (N, 1), "stiffness": (N,)}``; observations are
    (N, 13) float32; ``info`` holds the same keys as the single env as (N,) arrays.

    Args:
        num_envs: N.
        autoreset_mode: ``AutoresetMode.NEXT_STEP`` (Gymnasium's default: the step after an
            episode ends resets that env) or ``AutoresetMode.SAME_STEP`` (the env resets in the
            step that ends it; the last observation is in ``info["final_obs"]``).
        max_episode_steps: truncate an episode after this many steps, as Gymnasium's
            ``TimeLimit`` does for the single env (``gymnasium.make_vec`` passes the
            registration's value); None: only the scenario's end truncates.
        other arguments: as :class:`dvsa_gym.env.DVSATorqueEnv`.
    """

    def __init__(
        self,
        num_envs: int = 1,
        scenario: str | Scenario = "random",
        params: str | DVSAParams = "paper",
        nonidealities: str | NonIdealities = "realistic",
        control_period: float = 1e-4,
        substeps: int = 1,
        preview_times: tuple[float, ...] | None = None,
        random_duration: float = 2.0,
        max_steps_per_episode: int = MAX_STEPS_PER_EPISODE,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        render_mode: str | None = None,
        max_episode_steps: int | None = None,
    ) -> None:
        self.config = TaskConfig.from_env_kwargs(
            scenario=scenario,
            params=params,
            nonidealities=nonidealities,
            control_period=control_period,
            substeps=substeps,
            preview_times=preview_times,
            random_duration=random_duration,
            max_steps_per_episode=max_steps_per_episode,
        )
        if max_episode_steps is not None and not (
            isinstance(max_episode_steps, int | np.integer) and max_episode_steps >= 1
        ):
            raise ValueError(
                f"max_episode_steps must be a positive integer or None, got {max_episode_steps!r}"
            )
        self.max_episode_steps = max_episode_steps
        self.num_envs = num_envs
        self.task = Task(self.config, num_envs=num_envs)
        self.params = self.task.params
        mode = AutoresetMode(autoreset_mode)
        if mode == AutoresetMode.DISABLED:
            raise ValueError("autoreset_mode must be NEXT_STEP or SAME_STEP, got DISABLED")
        self.autoreset_mode = mode
        self.metadata = {"autoreset_mode": mode, "render_modes": []}
        self.render_mode = render_mode
        self.single_action_space = action_space(self.params.num_levels)
        self.single_observation_space = observation_space(self.task)
        self.action_space = batch_space(self.single_action_space, num_envs)
        self.observation_space = batch_space(self.single_observation_space, num_envs)
        self._rngs = RowGenerators(seeding.np_random()[0] for _ in range(num_envs))
        self._needs_reset = np.zeros(num_envs, dtype=bool)
        self._reset_called = False
        self._observation_size = self.task.layout.size

    def reset(
        self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        if seed is not None:
            seeds = row_seeds(seed, self.num_envs)
            self._rngs = RowGenerators(seeding.np_random(s)[0] for s in seeds)
            self._np_random, self._np_random_seed = seeding.np_random(seeds[0])
        self.task.reset(self._rngs)
        self._reset_called = True
        self._needs_reset[:] = False
        return self._observe(), self.task.info()

    def step(
        self, actions: dict[str, Any]
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        if not self._reset_called:
            raise ResetNeeded("Cannot call env.step() before calling env.reset()")
        motor, level = validate_action(actions, self.num_envs, self.params.num_levels)
        task = self.task
        if self.autoreset_mode == AutoresetMode.NEXT_STEP:
            # Gymnasium's next-step autoreset: envs that ended last step start over now. Step,
            # restarts, observation and truth in one compiled call (Task.step_observe).
            obs = np.empty((self.num_envs, self._observation_size), dtype=np.float32)
            truth = np.empty((len(TRUTH_KEYS), self.num_envs))
            restart = self._needs_reset if self._needs_reset.any() else None
            reward, terminated, truncated = task.step_observe(
                motor, level, self._rngs, obs, truth, restart
            )
            self._time_limit(truncated)
            self._needs_reset = terminated | truncated
            return obs, reward, terminated, truncated, task.info(truth)
        reward, terminated, truncated = task.step(motor, level)
        self._time_limit(truncated)
        done = terminated | truncated
        info = task.info()
        if np.count_nonzero(done):  # same-step autoreset
            info["final_obs"] = self._observe().copy()
            info["final_info"] = info.copy()
            info["_final_obs"] = done.copy()
            task.reset(self._rngs, done)
            info.update(task.info())
        return self._observe(), reward, terminated, truncated, info

    def _time_limit(self, truncated: np.ndarray) -> None:
        """Gymnasium's ``TimeLimit``, per row: truncate (in place) at ``max_episode_steps``."""
        if self.max_episode_steps is not None:
            truncated |= self.task.step_count >= self.max_episode_steps

    def _observe(self) -> np.ndarray:
        """A fresh (N, size) float32 observation, written by the compiled kernel directly."""
        out = np.empty((self.num_envs, self._observation_size), dtype=np.float32)
        return self.task.observation(self._rngs, out)
