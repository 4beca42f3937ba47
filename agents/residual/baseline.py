"""The base-alone shadow of the training engine: the reward baseline of Eq. (RL10)
(docs/residual.md).

With ``--reward-baseline`` every training row runs twice: the residual task itself, and a shadow
copy of its joint that the base controller drives alone, on the same scenario, the same
(randomized) plant and the same sensor noise, because the shadow's row Generators are copies of
the row's, taken before every reset and used in the same order. The agent's reward of a control
period is its own reward (Eq. R1) less the shadow's, so what it is paid is how much better than
its base it tracked, on common random numbers. The shadow never sees the agent's actions, so its
rewards are the same whatever the policy: subtracting them does not move the optimum, it only
takes out of the return what the base would have scored anyway (Eq. RL10's derivation).
"""

from __future__ import annotations

import copy

import numpy as np

from agents.classical import make_controller
from dvsa_gym.generators import RowGenerators
from dvsa_gym.params import DVSAParams
from dvsa_gym.task import TRUTH_KEYS, Task, TaskConfig


class BaseShadow:
    """N joints driven by the base controller alone, kept in step with a residual engine's rows.

    The engine calls, in this order and at the same points as its own task's calls:
    :meth:`copy_generators` before it resets rows (so the shadow draws what the row will draw),
    :meth:`reset` or :meth:`reset_rows` after, and :meth:`step` once per control period.

    Args:
        task_config: the engine's task (the same plant and non-idealities).
        base: the base controller's name.
        params: the parameters the base controller knows (the engine's).
        control_period: [s].
        num_envs: N.
    """

    def __init__(
        self,
        task_config: TaskConfig,
        base: str,
        params: DVSAParams,
        control_period: float,
        num_envs: int,
    ) -> None:
        self.task = Task(task_config, num_envs)
        self.base = make_controller(base, params, control_period, self.task.layout)
        self._torque_limit = float(params.motor_torque_limit)
        self._rngs = RowGenerators(np.random.default_rng(0) for _ in range(num_envs))
        self._truth = np.empty((len(TRUTH_KEYS), num_envs))
        self.obs = np.zeros((num_envs, self.task.layout.size))
        self.live = np.ones(num_envs, dtype=bool)
        """Rows whose shadow has not ended by a limit (Eq. R2) in the current episode; the
        others pay no baseline until the engine resets them."""
        self._command = np.zeros(num_envs)
        self._level = np.zeros(num_envs, dtype=np.intp)

    def copy_generators(self, rngs: RowGenerators, mask: np.ndarray | None = None) -> None:
        """Take copies of the rows' Generators (all rows, or those of ``mask``) as they are now."""
        if mask is None:
            self._rngs = copy.deepcopy(rngs)
            return
        for i in np.flatnonzero(mask):
            self._rngs[i] = copy.deepcopy(rngs[i])

    def reset(self) -> None:
        """Start every row over, as :meth:`ResidualEngine.reset` does its own."""
        self.task.reset(self._rngs)
        self.base.reset(self.task.num_envs)
        self.live[:] = True
        self.obs = self.task.observation(self._rngs)
        self._plan()

    def reset_rows(self, mask: np.ndarray) -> None:
        """Start the rows of ``mask`` over, as :meth:`ResidualEngine.reset_rows` does its own
        (the same task calls, so every row's Generator stays in step)."""
        self.task.reset(self._rngs, mask)
        self.base.reset_rows(mask)
        self.live[mask] = True
        fresh = self.task.observation(self._rngs)
        self.obs = np.where(mask[:, None], fresh, self.obs)
        self._plan(mask)

    def _plan(self, rows: np.ndarray | None = None) -> None:
        """The base's command for the next period: every row, or the restarted ``rows`` alone
        (the others have had their period; ``Controller.act_rows``)."""
        if rows is None:
            self._command, self._level = self.base.act(self.obs)
            return
        command, level = self.base.act_rows(self.obs, rows)
        self._command = np.where(rows, command, self._command)
        self._level = np.where(rows, level, self._level)

    def step(self) -> np.ndarray:
        """One control period of the base alone; returns its reward (Eq. R1) per row, 0 where
        the shadow ends by a limit in this period or has in this episode (it is restarted at
        once, so that its state stays finite, and rejoins when the engine resets the row; its
        Eq. R2 charge is not paid out)."""
        obs = np.empty_like(self.obs)
        reward, terminated, _ = self.task.step_observe(
            self._command / self._torque_limit, self._level, self._rngs, obs, self._truth
        )
        paid = np.where(self.live & ~terminated, reward, 0.0)
        self.obs = obs
        if terminated.any():
            self.live &= ~terminated
            self.task.reset(self._rngs, terminated)
            self.base.reset_rows(terminated)
            self.obs = np.where(terminated[:, None], self.task.observation(self._rngs), self.obs)
        self._plan()
        return paid
