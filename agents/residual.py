"""Residual policy learning on top of a classical controller (docs/residual.md).

The agent's action a in [-1, 1] is added to the base controller's motor command,

    u = u_base + s * tau_max * a_applied                           (Eq. RL1)

with s = ``residual_scale``. By default a_applied = a; :class:`AppliedResidual` holds the two
optional shapers (the switch gate, and the high-pass of Eq. RL4). The base controller runs at
the env's control rate (10 kHz); the agent decides every ``decision_period`` (0.1 ms by
default: every control period) and its residual is held in between.

One batched engine, :class:`ResidualEngine`, drives N episodes of the native
:class:`dvsa_gym.task.Task` (the engine of the native vector env) together; it serves

- :class:`ResidualVecEnv`, a stable-baselines3 ``VecEnv`` (N envs in one NumPy call),
- :class:`DVSATorqueResidualEnv`, the Gymnasium env registered as ``DVSA-TorqueResidual-v0``,
- :class:`ResidualPolicy`, which wraps a trained model and a base controller into the
  ``predict()`` interface of the classical controllers, so ``evaluate.py`` scores both alike.
"""

from __future__ import annotations

import dataclasses
import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces
from gymnasium.utils import seeding
from stable_baselines3.common.vec_env.base_vec_env import VecEnv

from agents import CONTROLLER_NAMES, make_controller
from agents.controller import SWITCH, UNLOAD
from agents.evaluation import atomic_write_text
from dvsa_gym.observation import ObservationLayout
from dvsa_gym.params import DVSAParams
from dvsa_gym.task import Task, TaskConfig

BASES = (*CONTROLLER_NAMES, "none")
"""Base controllers a residual can sit on; ``none`` is pure RL on the same task."""

CONFIG_FILE = "config.json"
MODEL_FILE = "model.zip"


@dataclass(frozen=True)
class ResidualConfig:
    """Everything that defines the residual task; saved next to a trained model.

    Attributes:
        base: base controller name (``drc-i``, ``drc``, ``gs``, ``pid``) or ``none``.
        residual_scale: s of Eq. (RL1), fraction of the motor torque limit; ``none`` uses 1.
        residual_penalty: c_a of Eq. (RL3), the weight of -c_a a^2 in the agent's reward.
        switch_gate: while the base supervisor is in its SWITCH phase, the applied residual
            of Eq. (RL1) stays at its value from before the switch (the flexure is being
            reconfigured and the beam must stay undeflected); off by default.
        residual_highpass: tau_h [s] of Eq. (RL4), the high-pass on the residual; 0 = off.
        decision_period: seconds between agent decisions, a multiple of the control period.
        scenario, nonidealities, control_period, random_duration: the task (TaskConfig).
    """

    base: str = "drc-i"
    residual_scale: float = 0.2
    residual_penalty: float = 0.0
    switch_gate: bool = False
    residual_highpass: float = 0.0
    decision_period: float = 1e-4
    scenario: str = "random"
    nonidealities: str = "training"
    control_period: float = 1e-4
    random_duration: float = 2.0

    def __post_init__(self) -> None:
        if self.base not in BASES:
            raise ValueError(f"base must be one of {list(BASES)}, got {self.base!r}")
        if not isinstance(self.switch_gate, bool):
            raise ValueError(f"switch_gate must be True or False, got {self.switch_gate!r}")
        if not (math.isfinite(self.residual_penalty) and self.residual_penalty >= 0.0):
            raise ValueError(f"residual_penalty must be >= 0, got {self.residual_penalty!r}")
        tau_h = self.residual_highpass
        if not (math.isfinite(tau_h) and (tau_h == 0.0 or tau_h >= self.control_period)):
            raise ValueError(
                f"residual_highpass must be 0 (off) or >= control_period "
                f"({self.control_period!r} s), got {tau_h!r}"
            )
        if not (0.0 < self.residual_scale <= 1.0):
            raise ValueError(f"residual_scale must be in (0, 1], got {self.residual_scale!r}")
        k = self.decision_period / self.control_period
        if not (k >= 1 and math.isclose(k, round(k), rel_tol=1e-9)):
            raise ValueError(
                f"decision_period ({self.decision_period!r} s) must be a positive multiple of "
                f"control_period ({self.control_period!r} s)"
            )

    @property
    def substeps(self) -> int:
        """Control periods per agent decision."""
        return round(self.decision_period / self.control_period)

    @property
    def scale(self) -> float:
        """Effective s of Eq. (RL1)."""
        return 1.0 if self.base == "none" else self.residual_scale

    def task_config(self) -> TaskConfig:
        return TaskConfig(
            scenario=self.scenario,
            nonidealities=self.nonidealities,
            control_period=self.control_period,
            random_duration=self.random_duration,
        )

    def env_signature(self) -> dict[str, Any]:
        """The fields a model depends on: a model is refused for any other signature."""
        return {
            "base": self.base,
            "residual_scale": self.residual_scale,
            "switch_gate": self.switch_gate,
            "residual_highpass": self.residual_highpass,
            "decision_period": self.decision_period,
            "control_period": self.control_period,
            "observation": feature_names(self),
        }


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


class AppliedResidual:
    """a_applied of Eq. (RL1) for N rows, with its two shapers (docs/residual.md):

    - the switch gate (``switch_gate``): where the base supervisor is in SWITCH, a_applied
      keeps its value from the period before;
    - the high-pass (``residual_highpass`` tau_h > 0), Eq. (RL4): a_applied = a - m, with m the
      first-order low-pass of a, m <- m + (T / tau_h) (a - m), so a steady residual decays to
      zero instead of fighting the base controller's integral action (m is frozen in SWITCH).
    """

    def __init__(self, config: ResidualConfig, num_envs: int) -> None:
        self.config = config
        self.value = np.zeros(num_envs)
        """a_applied in the last control period."""
        self.lowpass = np.zeros(num_envs)
        """m of Eq. (RL4)."""

    @property
    def observed_lowpass(self) -> np.ndarray | None:
        """m as the agent sees it (Eq. RL2's 26th entry), None with the high-pass off."""
        return self.lowpass if self.config.residual_highpass > 0 else None

    def reset_rows(self, mask: np.ndarray | None = None) -> None:
        if mask is None:
            self.value[:] = 0.0
            self.lowpass[:] = 0.0
        else:
            self.value[mask] = 0.0
            self.lowpass[mask] = 0.0

    def __call__(self, action: np.ndarray, base: Any) -> np.ndarray:
        """a_applied for this control period, given the agent's held ``action`` (N,)."""
        cfg = self.config
        hold = (
            base.phase == SWITCH
            if base is not None and cfg.switch_gate
            else np.zeros(action.shape, dtype=bool)
        )
        shaped = action
        if cfg.residual_highpass > 0.0:
            shaped = action - self.lowpass  # Eq. (RL4)
            step = cfg.control_period / cfg.residual_highpass
            moved = self.lowpass + step * (action - self.lowpass)
            self.lowpass = np.where(hold, self.lowpass, moved)
        self.value = np.where(hold, self.value, shaped)
        return self.value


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


class ResidualEngine:
    """N residual-control episodes stepped together (the single source of the residual task).

    Args:
        config: the residual task.
        num_envs: N.
        seeds: optional fixed seeds: with ``fixed_seeds`` every :meth:`reset` reseeds row i with
            ``seeds[i]`` (a fixed validation suite), else only the first reset does.
    """

    render_mode: str | None = None
    """No rendering (read by SB3's ``VecEnv.get_attr``)."""

    def __init__(
        self,
        config: ResidualConfig,
        num_envs: int,
        seeds: Sequence[int] | None = None,
        fixed_seeds: bool = False,
    ) -> None:
        self.config = config
        self.num_envs = num_envs
        self.task = Task(config.task_config(), num_envs)
        self.params = self.task.params
        self.layout = self.task.layout
        self.base = (
            None
            if config.base == "none"
            else make_controller(config.base, self.params, config.control_period, self.layout)
        )
        self._seeds = list(seeds) if seeds is not None else None
        self._fixed_seeds = fixed_seeds
        self._rngs = [seeding.np_random(None)[0] for _ in range(num_envs)]
        self.obs = np.zeros((num_envs, self.layout.size))
        self.base_command = np.zeros(num_envs)
        self.base_level = np.zeros(num_envs, dtype=np.intp)
        self.previous_action = np.zeros(num_envs)
        self.applied = AppliedResidual(config, num_envs)
        self._episode_stats = self._zero_stats(num_envs)

    @staticmethod
    def _zero_stats(n: int) -> dict[str, np.ndarray]:
        return {
            "return": np.zeros(n),
            "iae": np.zeros(n),
            "max_abs_error": np.zeros(n),
            "refused_switches": np.zeros(n),
            "steps": np.zeros(n, dtype=np.int64),
        }

    def seed(self, seeds: Sequence[int]) -> None:
        self._rngs = [seeding.np_random(int(s))[0] for s in seeds]

    def reset(self) -> np.ndarray:
        if self._seeds is not None and (self._fixed_seeds or not hasattr(self, "_was_reset")):
            self.seed(self._seeds)
        self._was_reset = True
        self.task.reset(self._rngs)
        if self.base is not None:
            self.base.reset(self.num_envs)
        self.previous_action[:] = 0.0
        self.applied.reset_rows()
        self._episode_stats = self._zero_stats(self.num_envs)
        self.obs = self.task.observation(self._rngs)
        self._plan_base()
        return self.agent_observation()

    def _plan_base(self) -> None:
        """Base controller's command for the next control period (it runs once per period)."""
        if self.base is None:
            self.base_command = np.zeros(self.num_envs)
            self.base_level = np.rint(self.obs[:, self.layout.requested_level]).astype(np.intp)
        else:
            self.base_command, self.base_level = self.base.act(self.obs)

    def agent_observation(self) -> np.ndarray:
        return features(
            self.obs,
            self.base_command,
            self.previous_action,
            self.params,
            self.layout,
            self.base,
            self.applied.observed_lowpass,
        )

    def step(
        self, action: np.ndarray
    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray, list[dict[str, Any]]]:
        """One agent decision: ``substeps`` control periods with the residual held.

        Returns (agent obs, mean reward over the decision, terminated, truncated, infos); rows
        that ended are reset, their last observation is in ``infos[i]["terminal_observation"]``.
        """
        action = np.asarray(action, dtype=np.float64).reshape(self.num_envs)
        if not np.isfinite(action).all():
            raise ValueError(f"residual action must be finite, got {action}")
        action = np.clip(action, -1.0, 1.0)
        cfg, p = self.config, self.params
        tau_s = cfg.scale * p.motor_torque_limit
        n = self.num_envs
        total = np.zeros(n)
        alive = np.ones(n, dtype=bool)
        terminated = np.zeros(n, dtype=bool)
        truncated = np.zeros(n, dtype=bool)
        dt = cfg.control_period
        stats = self._episode_stats
        for _ in range(cfg.substeps):
            u = self.base_command + tau_s * self.applied(action, self.base)  # Eq. (RL1)
            reward, term, trunc = self.task.step(u / p.motor_torque_limit, self.base_level)
            error = np.abs(self.task.sim.torque - self.task.torque_reference()[:, 0])
            total += np.where(alive, reward, 0.0)
            stats["iae"] += np.where(alive, error * dt, 0.0)
            stats["max_abs_error"] = np.where(
                alive, np.maximum(stats["max_abs_error"], error), stats["max_abs_error"]
            )
            stats["refused_switches"] += alive & self.task.sim.switch_blocked
            stats["steps"] += alive
            terminated |= term & alive
            truncated |= trunc & alive & ~term
            alive &= ~(term | trunc)
            self.obs = self.task.observation(self._rngs)
            self._plan_base()
        mean_reward = total / cfg.substeps - cfg.residual_penalty * action**2  # Eq. (RL3)
        stats["return"] += mean_reward
        self.previous_action = action
        done = terminated | truncated
        infos: list[dict[str, Any]] = [{} for _ in range(n)]
        if done.any():
            final = self.agent_observation()
            for i in np.flatnonzero(done):
                infos[i]["terminal_observation"] = final[i]
                infos[i]["TimeLimit.truncated"] = bool(truncated[i])
                infos[i]["episode_metrics"] = {k: float(v[i]) for k, v in stats.items()}
                infos[i]["episode"] = {
                    "r": float(stats["return"][i]),
                    "l": int(stats["steps"][i] // cfg.substeps),
                }
            self._reset_rows(done)
        return self.agent_observation(), mean_reward, terminated, truncated, infos

    def _reset_rows(self, mask: np.ndarray) -> None:
        if self._seeds is not None and self._fixed_seeds:
            for i in np.flatnonzero(mask):
                self._rngs[i] = seeding.np_random(int(self._seeds[i]))[0]
        self.task.reset(self._rngs, mask)
        if self.base is not None:
            self.base.reset_rows(mask)
        self.previous_action[mask] = 0.0
        self.applied.reset_rows(mask)
        for value in self._episode_stats.values():
            value[mask] = 0
        fresh = self.task.observation(self._rngs)
        self.obs = np.where(mask[:, None], fresh, self.obs)
        self._plan_base()


def observation_space(config: ResidualConfig) -> spaces.Box:
    return spaces.Box(-10.0, 10.0, shape=(len(feature_names(config)),), dtype=np.float32)


def action_space() -> spaces.Box:
    return spaces.Box(-1.0, 1.0, shape=(1,), dtype=np.float32)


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
        return obs, reward.astype(np.float32), terminated | truncated, infos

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
    As ``DVSA-Torque-v0``: terminated at the deflection limit, truncated at the scenario's end.

    ## Arguments
    The fields of :class:`ResidualConfig`: ``base``, ``residual_scale``, ``residual_penalty``,
    ``switch_gate``, ``residual_highpass``, ``decision_period``, ``scenario``, ``nonidealities``,
    ``control_period``, ``random_duration``.

    ## Version History
    * v0: initial release.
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
        obs, reward, terminated, truncated, infos = self.engine.step(action)
        info = infos[0]
        if terminated[0] or truncated[0]:
            obs = info.pop("terminal_observation")[None]
        return obs[0], float(reward[0]), bool(terminated[0]), bool(truncated[0]), info


# ---------------------------------------------------------------------------- saving / loading
def save_config(directory: Path, config: ResidualConfig, extra: dict[str, Any]) -> None:
    """Write ``config.json`` atomically: the residual task, its signature and run metadata."""
    data = {"residual": dataclasses.asdict(config), "signature": config.env_signature(), **extra}
    atomic_write_text(directory / CONFIG_FILE, json.dumps(data, indent=2, default=str) + "\n")


def load_config(directory: str | Path) -> dict[str, Any]:
    """Read and check ``config.json`` of a model folder; ValueError names what is wrong."""
    directory = Path(directory)
    path = directory / CONFIG_FILE if directory.is_dir() else directory.parent / CONFIG_FILE
    if not path.is_file():
        raise ValueError(f"model config {str(path)!r} does not exist (expected next to the model)")
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
        config = ResidualConfig(**data["residual"])
    except (json.JSONDecodeError, KeyError, TypeError, ValueError) as error:
        raise ValueError(f"model config {str(path)!r} is corrupt: {error}") from None
    if data.get("signature") != json.loads(json.dumps(config.env_signature())):
        raise ValueError(
            f"model config {str(path)!r} was written for another env configuration: "
            f"{data.get('signature')} != {config.env_signature()}"
        )
    data["config"] = config
    return data


@dataclass
class ResidualPolicy:
    """A trained residual model plus its base controller, as a ``predict()`` policy on the
    native env's observation (N, 13) -> Dict action; it reproduces the training-time decision
    rate (the residual is held for ``substeps`` calls)."""

    model: Any
    config: ResidualConfig
    params: DVSAParams
    layout: ObservationLayout = field(default_factory=ObservationLayout)
    name: str = "residual"

    def __post_init__(self) -> None:
        self._actors = {d: model_actor(self.model, d) for d in (True, False)}
        self.base = (
            None
            if self.config.base == "none"
            else make_controller(
                self.config.base, self.params, self.config.control_period, self.layout
            )
        )
        self.reset(1)

    @property
    def unload_events(self) -> np.ndarray | None:
        """The base controller's unload counter (N,), None for pure RL."""
        return None if self.base is None else self.base.unload_events

    def reset(self, num_envs: int) -> None:
        self.num_envs = num_envs
        self._count = np.zeros(num_envs, dtype=np.int64)
        self._action = np.zeros(num_envs)
        self._applied = AppliedResidual(self.config, num_envs)
        if self.base is not None:
            self.base.reset(num_envs)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs = np.asarray(observation, dtype=np.float64)
        single = obs.ndim == 1
        obs = obs[None] if single else obs
        n = obs.shape[0]
        if n != self.num_envs:
            self.reset(n)
        if episode_start is not None:
            start = np.asarray(episode_start, dtype=bool).reshape(n)
            if start.any():
                self._count[start] = 0
                self._action[start] = 0.0
                self._applied.reset_rows(start)
                if self.base is not None:
                    self.base.reset_rows(start)
        if not np.isfinite(obs).all():
            raise ValueError("observation must be finite")
        if self.base is None:
            u_base = np.zeros(n)
            level = np.rint(obs[:, self.layout.requested_level]).astype(np.int64)
        else:
            u_base, level = self.base.act(obs)
        decide = self._count % self.config.substeps == 0
        if decide.any():
            agent_obs = features(
                obs,
                u_base,
                self._action,
                self.params,
                self.layout,
                self.base,
                self._applied.observed_lowpass,
            )
            act = self._actors[bool(deterministic)](agent_obs)
            self._action = np.where(decide, act, self._action)
        self._count += 1
        tau_max = self.params.motor_torque_limit
        applied = self._applied(self._action, self.base)
        u = u_base + self.config.scale * tau_max * applied  # Eq. (RL1)
        motor = np.clip(u / tau_max, -1.0, 1.0).astype(np.float32)[:, None]
        action = {"motor": motor, "stiffness": level.astype(np.int64)}
        if single:
            action = {"motor": motor[0], "stiffness": action["stiffness"][0]}
        return action, state


def model_actor(model: Any, deterministic: bool = True) -> Callable[[np.ndarray], np.ndarray]:
    """``obs (N, d) -> a (N,)``: the model's action, clipped to [-1, 1].

    Deterministic for PPO, it is the same computation as ``model.predict(obs,
    deterministic=True)`` (the Gaussian's mean, ``action_net`` of the actor's latent, then the
    clip), without SB3's per-call overhead (about 0.4 ms, most of a 10 kHz rollout's time);
    otherwise (other algorithms, or ``deterministic=False``: a sampled action) it goes through
    ``model.predict``. ``tests/test_residual.py`` checks that the two agree exactly.
    """
    import torch
    from stable_baselines3.common.policies import ActorCriticPolicy

    policy = getattr(model, "policy", None)
    if not (deterministic and isinstance(policy, ActorCriticPolicy)):

        def predict(obs: np.ndarray) -> np.ndarray:
            act, _ = model.predict(obs, deterministic=deterministic)
            return np.clip(np.asarray(act, dtype=np.float64).reshape(len(obs)), -1.0, 1.0)

        return predict

    def forward(obs: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            tensor = torch.as_tensor(obs, dtype=torch.float32)
            features = policy.extract_features(tensor, policy.pi_features_extractor)
            mean = policy.action_net(policy.mlp_extractor.forward_actor(features))
        act = np.clip(mean.numpy().reshape(len(obs)), -1.0, 1.0)
        return act.astype(np.float64)

    return forward


def load_policy(
    path: str | Path, params: DVSAParams | None = None, control_period: float = 1e-4
) -> ResidualPolicy:
    """Load a trained residual model folder (``model.zip`` + ``config.json``).

    Raises ValueError if the folder or file is missing, corrupt, or was trained for another
    env configuration (control period, base, residual scale, observation).
    """
    from stable_baselines3 import PPO, SAC

    path = Path(path)
    model_file = path / MODEL_FILE if path.is_dir() else path
    if not model_file.is_file():
        raise ValueError(f"model file {str(model_file)!r} does not exist")
    data = load_config(model_file.parent)
    config: ResidualConfig = data["config"]
    if not math.isclose(config.control_period, control_period):
        raise ValueError(
            f"model {str(model_file)!r} was trained at control_period {config.control_period} s, "
            f"the env runs at {control_period} s"
        )
    algo = {"PPO": PPO, "SAC": SAC}.get(str(data.get("algo", "PPO")).upper())
    if algo is None:
        raise ValueError(f"model config names unknown algo {data.get('algo')!r}")
    try:
        model = algo.load(model_file, device="cpu")
    except Exception as error:  # zip/pickle/torch errors: report as a corrupt file
        raise ValueError(f"model file {str(model_file)!r} is corrupt: {error}") from None
    expected = observation_space(config).shape
    if model.observation_space.shape != expected:
        raise ValueError(
            f"model {str(model_file)!r} expects observations of shape "
            f"{model.observation_space.shape}, the residual env gives {expected}"
        )
    return ResidualPolicy(model, config, params if params is not None else DVSAParams())
