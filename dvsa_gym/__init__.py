"""dvsa-gym: torque control of a Discrete Variable Stiffness Actuator.

``import dvsa_gym`` registers ``DVSA-Torque-v0`` (single env and native vector env).
"""

from gymnasium.envs.registration import register

from dvsa_gym.params import DVSAParams, NonIdealities

__version__ = "0.1.0"

register(
    id="DVSA-Torque-v0",
    entry_point="dvsa_gym.env:DVSATorqueEnv",
    vector_entry_point="dvsa_gym.vector_env:DVSATorqueVectorEnv",
)

__all__ = ["DVSAParams", "NonIdealities", "__version__"]
