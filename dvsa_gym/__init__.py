"""dvsa-gym: torque control of a Discrete Variable Stiffness Actuator.

``import dvsa_gym`` registers two ids, each with a single env and a native vector env
(``gymnasium.make_vec(..., vectorization_mode="vector_entry_point")``):

- ``DVSA-Torque-v0``: the hybrid Dict action (motor command and stiffness level);
- ``DVSA-TorqueContinuous-v0``: the same task with a Box action (the motor command; the level
  follows the scenario), for Box-only trainers (CleanRL, stable-baselines3, rl-zoo3).

Without an import, ``gymnasium.make("dvsa_gym:DVSA-TorqueContinuous-v0")`` imports the package
first. The env package knows nothing of the agents; the residual policy's task,
``DVSA-TorqueResidual-v0``, is registered by ``agents.residual``, which builds on it.
"""

from gymnasium.envs.registration import register

from dvsa_gym.params import DVSAParams, NonIdealities

__version__ = "0.1.0"

MAX_EPISODE_STEPS = 100_000
"""``max_episode_steps`` of the registrations: the longest registered scenario
(``paper-application``, 10 s) at the default 10 kHz control period, so Gymnasium's
``TimeLimit`` never ends a registered scenario early; the default ``"random"`` scenario ends
itself after 2 s = 20,000 steps (``docs/env.md``, Episode end)."""

register(
    id="DVSA-Torque-v0",
    entry_point="dvsa_gym.env:DVSATorqueEnv",
    vector_entry_point="dvsa_gym.vector_env:DVSATorqueVectorEnv",
    max_episode_steps=MAX_EPISODE_STEPS,
)
register(
    id="DVSA-TorqueContinuous-v0",
    entry_point="dvsa_gym.continuous:DVSATorqueContinuousEnv",
    vector_entry_point="dvsa_gym.continuous:DVSATorqueContinuousVectorEnv",
    max_episode_steps=MAX_EPISODE_STEPS,
)

__all__ = ["DVSAParams", "MAX_EPISODE_STEPS", "NonIdealities", "__version__"]
