"""The residual task engine: N residual-control episodes of the native task stepped together.

It is the single source of the residual task; the Gymnasium env and vector env, the SB3 VecEnv
and the validator all drive it.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from typing import Any

import numpy as np
from gymnasium.utils import seeding
from numba import njit

from agents.classical import make_controller
from agents.residual.baseline import BaseShadow
from agents.residual.config import ResidualConfig
from agents.residual.features import NoiseEstimate, ReadingHistory, base_estimates, features
from agents.residual.moves import fresh_moves, overshoot_cost, reset_rows
from agents.residual.shaping import AppliedResidual
from dvsa_gym.generators import RowGenerators
from dvsa_gym.params import DVSAParams
from dvsa_gym.task import TRUTH_KEYS, Task

CONTROL_METRICS_KEY = "control_metrics"
"""The ``info`` key of an ended episode's control metrics: ``return`` (the sum of the agent's
rewards), ``iae`` [Nm s], ``max_abs_error`` [Nm], ``refused_switches`` and ``steps`` (control
periods). Our own key: ``episode``, ``_episode``, ``final_obs``, ``final_info`` and
``TimeLimit.truncated`` belong to Gymnasium's and stable-baselines3's wrappers and vector envs."""


TORQUE_ROW = TRUTH_KEYS.index("torque")
REFERENCE_ROW = TRUTH_KEYS.index("torque_ref")
"""Rows of ``Task.truth`` read by the episode statistics: the true torque and the reference."""


@njit(cache=True, error_model="numpy")
def clip_action(action, out):
    """The agent's a of Eq. (RL1) clipped to [-1, 1] into ``out`` (N,); False (and ``out``
    unfinished) when an entry is not finite."""
    for i in range(action.shape[0]):
        if not math.isfinite(action[i]):
            return False
        out[i] = np.minimum(np.maximum(action[i], -1.0), 1.0)
    return True


@njit(cache=True, error_model="numpy")
def accumulate_period(
    reward,
    term,
    trunc,
    torque,
    torque_ref,
    switch_blocked,
    control_period,
    ended,
    total,
    terminated,
    truncated,
    iae,
    max_abs_error,
    refused_switches,
    steps,
):
    """One control period of a decision, for every row that has not ``ended`` earlier in it:
    the reward sum (``total``, averaged by Eq. RL3), the control metrics
    (:data:`CONTROL_METRICS_KEY`) with the error e = |tau - tau_ref| of the true torque
    (``iae`` += e T, ``max_abs_error``, ``refused_switches``, ``steps``), and the ends:
    ``terminated`` |= term, ``truncated`` |= trunc and not term; a row that ends here has
    ``ended`` for the rest of the decision. All arrays (N,), updated in place."""
    for i in range(ended.shape[0]):
        live = not ended[i]
        error = abs(torque[i] - torque_ref[i])
        total[i] += reward[i] if live else 0.0
        iae[i] += error * control_period if live else 0.0
        if live:
            max_abs_error[i] = np.maximum(max_abs_error[i], error)
            refused_switches[i] += switch_blocked[i]
            steps[i] += 1
            terminated[i] |= term[i]
            truncated[i] |= trunc[i] and not term[i]
            ended[i] = term[i] or trunc[i]


@njit(cache=True, error_model="numpy")
def finish_decision(total, substeps, residual_penalty, action, episode_return, ended, out):
    """Eq. (RL3) for every row into ``out`` (N,): the mean of the ``substeps`` control
    periods' rewards (each already less c_o o of Eq. RL6) minus c_a a^2, also added to
    ``episode_return``; True if a row ended."""
    any_ended = False
    for i in range(out.shape[0]):
        out[i] = total[i] / substeps - residual_penalty * (action[i] * action[i])
        episode_return[i] += out[i]
        any_ended |= ended[i]
    return any_ended


class ResidualEngine:
    """N residual-control episodes stepped together (the single source of the residual task).

    Args:
        config: the residual task.
        num_envs: N.
        seeds: optional fixed seeds: with ``fixed_seeds`` every :meth:`reset` reseeds row i with
            ``seeds[i]`` (a fixed validation suite), else only the first reset does.
        plant: the parameters of the simulated joints, when they differ from the task's (a
            model-mismatch case of the validator), one for every row or a sequence of N, one
            per row (``None`` entries: the task's; :class:`dvsa_gym.task.Task`'s ``plants``, so
            that mismatch cases share a batch with nominal ones); the base controller and the
            agent's features keep the task's parameters, the model the controller knows
            (:attr:`params`), as the evaluator's mismatch cases do.
        reward_baseline: pay the agent its reward less the base controller's alone on the same
            scenario, plant and noise (Eq. RL10, :class:`agents.residual.baseline.BaseShadow`):
            a training option; needs a base.
    """

    render_mode: str | None = None
    """No rendering (read by SB3's ``VecEnv.get_attr``)."""

    def __init__(
        self,
        config: ResidualConfig,
        num_envs: int,
        seeds: Sequence[int] | None = None,
        fixed_seeds: bool = False,
        plant: DVSAParams | Sequence[DVSAParams | None] | None = None,
        reward_baseline: bool = False,
    ) -> None:
        if not isinstance(reward_baseline, bool):
            raise ValueError(f"reward_baseline must be True or False, got {reward_baseline!r}")
        if reward_baseline and config.base == "none":
            raise ValueError("reward_baseline needs a base controller; base is 'none'")
        self.config = config
        self.num_envs = num_envs
        task_config = config.task_config()
        self.params = task_config.resolved_params()
        """The parameters the base controller and the features know (the task's)."""
        plants = None
        if isinstance(plant, DVSAParams):
            task_config = dataclasses.replace(task_config, params=plant)
        elif plant is not None:
            if reward_baseline:
                raise ValueError("reward_baseline needs one plant for every row, not one per row")
            plants = [self.params if p is None else p for p in plant]
            if all(p == self.params for p in plants):
                plants = None
        self.task = Task(task_config, num_envs, plants=plants)
        self.layout = self.task.layout
        self.base = (
            None
            if config.base == "none"
            else make_controller(config.base, self.params, config.control_period, self.layout)
        )
        self._seeds = list(seeds) if seeds is not None else None
        self._fixed_seeds = fixed_seeds
        self._rngs = RowGenerators(seeding.np_random(None)[0] for _ in range(num_envs))
        self.obs = np.zeros((num_envs, self.layout.size))
        self.base_command = np.zeros(num_envs)
        self.base_level = np.zeros(num_envs, dtype=np.intp)
        self.previous_action = np.zeros(num_envs)
        self.applied = AppliedResidual(config, num_envs, self.layout)
        self.noise = (
            NoiseEstimate(num_envs, config.control_period, self.layout.deflection)
            if config.observe_noise
            else None
        )
        """Eq. (RL9) on the readings, with ``observe_noise`` (else None)."""
        self.history = (
            ReadingHistory(num_envs, self.layout, self.params.motor_torque_limit)
            if config.observe_history
            else None
        )
        """Eq. (RL13)'s memory of the readings, with ``observe_history`` (else None)."""
        self.shadow = (
            BaseShadow(task_config, config.base, self.params, config.control_period, num_envs)
            if reward_baseline
            else None
        )
        """The base-alone copy of every row whose reward Eq. (RL10) subtracts (else None)."""
        self._episode_stats = self._zero_stats(num_envs)
        self._level_stiffness = np.asarray(self.params.level_stiffness, dtype=np.float64)
        self._truth = np.empty((len(TRUTH_KEYS), num_envs))
        """The task's physical truth after the latest control period (``Task.truth`` rows)."""
        self._moves = fresh_moves(num_envs)
        """The move tracker of Eq. (RL6) on the true reference, per row."""
        self._overshoot = np.zeros(num_envs)
        self.recorder: Callable[[np.ndarray, np.ndarray], None] | None = None
        """If set, called after every control period with the truth (``Task.truth`` rows) and
        the true stiffness level (N,) (:class:`agents.residual.validation.StepTrace`)."""

    @staticmethod
    def _zero_stats(n: int) -> dict[str, np.ndarray]:
        return {
            "return": np.zeros(n),
            "iae": np.zeros(n),
            "max_abs_error": np.zeros(n),
            "refused_switches": np.zeros(n),
            "steps": np.zeros(n, dtype=np.int64),
        }

    def episode_stats(self) -> dict[str, np.ndarray]:
        """The running episodes' control metrics so far (:data:`CONTROL_METRICS_KEY`), (N,)
        arrays; a copy."""
        return {k: v.copy() for k, v in self._episode_stats.items()}

    def seed(self, seeds: Sequence[int]) -> None:
        self._rngs = RowGenerators(seeding.np_random(int(s))[0] for s in seeds)

    def reset(self) -> np.ndarray:
        if self._seeds is not None and (self._fixed_seeds or not hasattr(self, "_was_reset")):
            self.seed(self._seeds)
        self._was_reset = True
        if self.shadow is not None:
            self.shadow.copy_generators(self._rngs)
        self.task.reset(self._rngs)
        if self.base is not None:
            self.base.reset(self.num_envs)
        self.previous_action[:] = 0.0
        self.applied.reset_rows()
        self._episode_stats = self._zero_stats(self.num_envs)
        self._moves = fresh_moves(self.num_envs)
        self.obs = self.task.observation(self._rngs)
        if self.shadow is not None:
            self.shadow.reset()
        if self.noise is not None:
            self.noise.reset_rows()
            self.noise.update(self.obs)
        self._plan_base()
        if self.history is not None:
            self.history.reset_rows()
            self.history.update(self.obs, self.base_command)
        return self.agent_observation()

    def _plan_base(self, rows: np.ndarray | None = None) -> None:
        """Base controller's command for the next control period (it runs once per period), for
        every row or, after a partial reset, for the restarted ``rows`` alone (the others have
        had their period: :meth:`agents.classical.controller.Controller.act_rows`)."""
        if self.base is None:
            command = np.zeros(self.num_envs)
            level = np.rint(self.obs[:, self.layout.requested_level]).astype(np.intp)
        elif rows is None:
            command, level = self.base.act(self.obs)
        else:
            command, level = self.base.act_rows(self.obs, rows)
        if rows is None:
            self.base_command, self.base_level = command, level
        else:
            self.base_command = np.where(rows, command, self.base_command)
            self.base_level = np.where(rows, level, self.base_level)

    def agent_observation(self) -> np.ndarray:
        return features(
            self.obs,
            self.base_command,
            self.applied.observed_previous(self.previous_action),
            self.params,
            self.layout,
            self.base,
            self.applied.observed_lowpass,
            self._level_stiffness,
            self.config.preview,
            None if self.noise is None else self.noise.value,
            base_estimates(self.base) if self.config.observe_estimates else None,
            None if self.history is None else self.history.value,
        )

    def step(
        self, action: np.ndarray, autoreset: bool = True
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        """One agent decision: ``substeps`` control periods with the residual held.

        Returns (agent obs, mean reward over the decision, terminated, truncated, infos); the
        infos of rows that ended hold :data:`CONTROL_METRICS_KEY`. With ``autoreset`` those
        rows are reset and their last observation is in ``infos[i]["terminal_observation"]``
        (stable-baselines3's ``VecEnv`` convention); without it they are left as they ended
        (the returned observation is their last one) until :meth:`reset_rows`.
        """
        action = np.asarray(action, dtype=np.float64).reshape(self.num_envs)
        clipped = np.empty(self.num_envs)
        if not clip_action(action, clipped):
            raise ValueError(f"residual action must be finite, got {action}")
        action = clipped
        cfg, p = self.config, self.params
        tau_s = cfg.scale * p.motor_torque_limit
        n = self.num_envs
        total = np.zeros(n)
        ended = np.zeros(n, dtype=bool)
        terminated = np.zeros(n, dtype=bool)
        truncated = np.zeros(n, dtype=bool)
        dt = cfg.control_period
        stats = self._episode_stats
        truth = self._truth
        task, sim = self.task, self.task.sim
        for _ in range(cfg.substeps):
            applied = self.applied(action, self.base, self.obs)
            if cfg.scale_varies:
                level = self.obs[:, self.layout.stiffness_level]
                rho = self.applied.torque_fraction(applied, level)
                u = self.base_command + p.motor_torque_limit * rho  # Eq. (RL1)
            else:
                u = self.base_command + tau_s * applied  # Eq. (RL1)
            obs = np.empty((n, self.layout.size))
            # step, observation and truth (true torque, reference) in one compiled call
            reward, term, trunc = task.step_observe(
                u / p.motor_torque_limit, self.base_level, self._rngs, obs, truth
            )
            if self.recorder is not None:
                self.recorder(truth, sim.level)
            if self.shadow is not None:
                reward = reward - self.shadow.step()  # Eq. (RL10)
            if cfg.overshoot_penalty > 0.0:
                moves = self._moves
                overshoot_cost(
                    truth[TORQUE_ROW], truth[REFERENCE_ROW], ended, *moves.values(), self._overshoot
                )
                reward = reward - cfg.overshoot_penalty * self._overshoot  # Eq. (RL3)
            accumulate_period(
                reward,
                term,
                trunc,
                truth[TORQUE_ROW],
                truth[REFERENCE_ROW],
                sim.switch_blocked,
                dt,
                ended,
                total,
                terminated,
                truncated,
                stats["iae"],
                stats["max_abs_error"],
                stats["refused_switches"],
                stats["steps"],
            )
            self.obs = obs
            if self.noise is not None:
                self.noise.update(obs, ~ended)
            self._plan_base()
            if self.history is not None:
                self.history.update(obs, self.base_command, ~ended)
        mean_reward = np.empty(n)
        any_done = finish_decision(
            total, cfg.substeps, cfg.residual_penalty, action, stats["return"], ended, mean_reward
        )
        self.previous_action = action
        infos: list[dict[str, Any]] = [{} for _ in range(n)]
        if any_done:
            done = terminated | truncated
            final = self.agent_observation()
            for i in np.flatnonzero(done):
                infos[i][CONTROL_METRICS_KEY] = {k: float(v[i]) for k, v in stats.items()}
                if autoreset:
                    infos[i]["terminal_observation"] = final[i]
            if not autoreset:
                return final, mean_reward, terminated, truncated, infos
            self.reset_rows(done)
        return self.agent_observation(), mean_reward, terminated, truncated, infos

    def reset_rows(self, mask: np.ndarray) -> None:
        """Start new episodes in the rows selected by ``mask`` (the others carry on)."""
        if self._seeds is not None and self._fixed_seeds:
            for i in np.flatnonzero(mask):
                self._rngs[i] = seeding.np_random(int(self._seeds[i]))[0]
        if self.shadow is not None:
            self.shadow.copy_generators(self._rngs, mask)
        self.task.reset(self._rngs, mask)
        if self.base is not None:
            self.base.reset_rows(mask)
        self.previous_action[mask] = 0.0
        self.applied.reset_rows(mask)
        for value in self._episode_stats.values():
            value[mask] = 0
        reset_rows(self._moves, fresh_moves, mask)
        fresh = self.task.observation(self._rngs)
        self.obs = np.where(mask[:, None], fresh, self.obs)
        if self.shadow is not None:
            self.shadow.reset_rows(mask)
        if self.noise is not None:
            self.noise.reset_rows(mask)
            self.noise.update(self.obs, mask)
        self._plan_base(mask)
        if self.history is not None:
            self.history.reset_rows(mask)
            self.history.update(self.obs, self.base_command, mask)
