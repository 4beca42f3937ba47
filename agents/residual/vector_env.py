"""``DVSA-TorqueResidual-v0`` as a Gymnasium ``VectorEnv``: N residual episodes in one engine.

Reached with ``gymnasium.make_vec("DVSA-TorqueResidual-v0", num_envs=N)`` (the registration's
``vector_entry_point``), for Gymnasium-style loops such as CleanRL's. The SB3 ``VecEnv`` of the
same task, used by ``train.py``, is :class:`agents.residual.vec_env.ResidualVecEnv`; both drive
one :class:`agents.residual.engine.ResidualEngine`.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from gymnasium.utils import seeding
from gymnasium.vector import AutoresetMode, VectorEnv
from gymnasium.vector.utils import batch_space

from agents.residual.config import ResidualConfig
from agents.residual.engine import CONTROL_METRICS_KEY, ResidualEngine
from agents.residual.env import action_space, observation_space
from dvsa_gym.vector_env import row_seeds


class DVSATorqueResidualVectorEnv(VectorEnv):
    """N copies of ``DVSA-TorqueResidual-v0`` (see
    :class:`agents.residual.env.DVSATorqueResidualEnv` for the task).

    Actions are (N, 1) residuals a in [-1, 1]; observations (N, 25) float32 (26 with the
    high-pass on). When episodes end, ``info["control_metrics"]`` holds each metric as an (N,)
    array and ``info["_control_metrics"]`` marks the rows that ended (Gymnasium's vector-info
    convention). Env i is seeded with ``seed + i``.

    Args:
        num_envs: N.
        autoreset_mode: ``AutoresetMode.NEXT_STEP`` (Gymnasium's default: the step after an
            episode ends resets that env, ignoring its action, with reward 0) or
            ``AutoresetMode.SAME_STEP`` (the env resets in the step that ends it; the last
            observation is in ``info["final_obs"]``, the metrics also in ``info["final_info"]``).
        max_episode_steps: truncate an episode after this many decisions, as Gymnasium's
            ``TimeLimit`` does for the single env (``gymnasium.make_vec`` passes the
            registration's value); None: only the scenario's end truncates.
        render_mode: only None (no rendering).
        other keyword arguments: the fields of :class:`ResidualConfig`.
    """

    def __init__(
        self,
        num_envs: int = 1,
        autoreset_mode: AutoresetMode | str = AutoresetMode.NEXT_STEP,
        max_episode_steps: int | None = None,
        render_mode: str | None = None,
        **kwargs: Any,
    ) -> None:
        if not (isinstance(num_envs, int | np.integer) and num_envs >= 1):
            raise ValueError(f"num_envs must be an int >= 1, got {num_envs!r}")
        mode = AutoresetMode(autoreset_mode)
        if mode == AutoresetMode.DISABLED:
            raise ValueError("autoreset_mode must be NEXT_STEP or SAME_STEP, got DISABLED")
        if max_episode_steps is not None and not (
            isinstance(max_episode_steps, int | np.integer) and max_episode_steps >= 1
        ):
            raise ValueError(
                f"max_episode_steps must be a positive integer or None, got {max_episode_steps!r}"
            )
        if render_mode is not None:
            raise ValueError(f"render_mode must be None (no rendering), got {render_mode!r}")
        self.config = ResidualConfig(**kwargs)
        self.num_envs = int(num_envs)
        self.engine = ResidualEngine(self.config, self.num_envs)
        self.params = self.engine.params
        self.autoreset_mode = mode
        self.max_episode_steps = max_episode_steps
        self.metadata = {"autoreset_mode": mode, "render_modes": []}
        self.render_mode = render_mode
        self.single_observation_space = observation_space(self.config)
        self.single_action_space = action_space()
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self._elapsed = np.zeros(self.num_envs, dtype=np.int64)
        self._needs_reset = np.zeros(self.num_envs, dtype=bool)

    def reset(
        self, *, seed: int | list[int] | None = None, options: dict[str, Any] | None = None
    ) -> tuple[np.ndarray, dict[str, Any]]:
        if seed is not None:
            seeds = row_seeds(seed, self.num_envs)
            self.engine.seed(seeds)
            self._np_random, self._np_random_seed = seeding.np_random(seeds[0])
        obs = self.engine.reset()
        self._elapsed[:] = 0
        self._needs_reset[:] = False
        return obs.astype(np.float32), {}

    def step(
        self, actions: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        n = self.num_envs
        actions = np.asarray(actions, dtype=np.float64)
        if actions.shape != (n, 1):
            raise ValueError(f"actions must have shape {(n, 1)}, got {actions.shape}")
        engine = self.engine
        obs, reward, terminated, truncated, _ = engine.step(actions, autoreset=False)
        self._elapsed += 1
        if self.max_episode_steps is not None:  # Gymnasium's TimeLimit, per row
            truncated = truncated | (self._elapsed >= self.max_episode_steps)
        if self.autoreset_mode == AutoresetMode.NEXT_STEP and self._needs_reset.any():
            # Gymnasium's next-step autoreset: envs that ended last step start over now.
            restart = self._needs_reset
            engine.reset_rows(restart)
            obs = engine.agent_observation()
            reward = np.where(restart, 0.0, reward)
            terminated = terminated & ~restart
            truncated = truncated & ~restart
            self._elapsed[restart] = 0
        done = terminated | truncated
        info: dict[str, Any] = {}
        if done.any():
            stats = engine.episode_stats()
            info[CONTROL_METRICS_KEY] = {k: np.where(done, v, 0) for k, v in stats.items()}
            info[f"_{CONTROL_METRICS_KEY}"] = done.copy()
        if self.autoreset_mode == AutoresetMode.SAME_STEP:
            if done.any():
                info["final_info"] = dict(info)
                info["final_obs"] = obs.astype(np.float32)
                info["_final_obs"] = done.copy()
                engine.reset_rows(done)
                obs = engine.agent_observation()
                self._elapsed[done] = 0
        else:
            self._needs_reset = done
        return obs.astype(np.float32), reward, terminated, truncated, info
