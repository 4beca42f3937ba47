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
  and :class:`DVSATorqueResidualVectorEnv`, its Gymnasium vector env (``gymnasium.make_vec``),
- :class:`ResidualPolicy`, which wraps a trained model and a base controller into the
  ``predict()`` interface of the classical controllers, so ``evaluate.py`` scores both alike.

Modules: :mod:`~agents.residual.config` (:class:`ResidualConfig`, ``config.json``),
:mod:`~agents.residual.features` (Eq. RL2), :mod:`~agents.residual.shaping` (Eqs. RL1, RL4),
:mod:`~agents.residual.engine`, :mod:`~agents.residual.env` and
:mod:`~agents.residual.vector_env` (Gymnasium), :mod:`~agents.residual.vec_env` (SB3),
:mod:`~agents.residual.policy` (loading a model), :mod:`~agents.residual.modelfile` (model zips
bound to their task), :mod:`~agents.residual.folder` (a run's ``config.json``),
:mod:`~agents.residual.training` (SB3 callbacks) and :mod:`~agents.residual.validation` (model
selection, Eq. RL5).

``import agents.residual`` registers ``DVSA-TorqueResidual-v0`` with ``max_episode_steps`` and a
vector entry point (or use ``gym.make("agents.residual:DVSA-TorqueResidual-v0")``, which
imports it).
"""

from __future__ import annotations

from gymnasium.envs.registration import register

from agents.residual.config import (
    BASES,
    CONFIG_FILE,
    MODEL_FILE,
    ResidualConfig,
    load_config,
    save_config,
)
from agents.residual.engine import ResidualEngine
from agents.residual.env import DVSATorqueResidualEnv, action_space, observation_space
from agents.residual.features import FEATURE_NAMES, LOWPASS_FEATURE, feature_names, features
from agents.residual.policy import ResidualPolicy, load_policy, model_actor
from agents.residual.shaping import AppliedResidual
from agents.residual.vec_env import ResidualVecEnv
from agents.residual.vector_env import DVSATorqueResidualVectorEnv

MAX_EPISODE_STEPS = 100_000
"""``max_episode_steps`` of ``DVSA-TorqueResidual-v0`` [decisions]: the longest registered
scenario (``paper-application``, 10 s) at the default 0.1 ms decision period, as
``dvsa_gym.MAX_EPISODE_STEPS``; the default ``"random"`` scenario ends itself after 2 s =
20,000 decisions."""

register(
    id="DVSA-TorqueResidual-v0",
    entry_point="agents.residual.env:DVSATorqueResidualEnv",
    vector_entry_point="agents.residual.vector_env:DVSATorqueResidualVectorEnv",
    max_episode_steps=MAX_EPISODE_STEPS,
)

__all__ = [
    "AppliedResidual",
    "BASES",
    "CONFIG_FILE",
    "DVSATorqueResidualEnv",
    "DVSATorqueResidualVectorEnv",
    "MAX_EPISODE_STEPS",
    "FEATURE_NAMES",
    "LOWPASS_FEATURE",
    "MODEL_FILE",
    "ResidualConfig",
    "ResidualEngine",
    "ResidualPolicy",
    "ResidualVecEnv",
    "action_space",
    "feature_names",
    "features",
    "load_config",
    "load_policy",
    "model_actor",
    "observation_space",
    "save_config",
]
