"""dvsa-gym: torque control of a Discrete Variable Stiffness Actuator.

``import dvsa_gym`` registers ``DVSA-Torque-v0`` (single env and native vector env) and
``DVSA-TorqueResidual-v0`` (a residual policy's task on top of a classical controller, in
``agents.residual``).
"""

from gymnasium.envs.registration import register

from dvsa_gym.params import DVSAParams, NonIdealities

__version__ = "0.1.0"

register(
    id="DVSA-Torque-v0",
    entry_point="dvsa_gym.env:DVSATorqueEnv",
    vector_entry_point="dvsa_gym.vector_env:DVSATorqueVectorEnv",
)

register(
    id="DVSA-TorqueResidual-v0",
    entry_point="agents.residual:DVSATorqueResidualEnv",
)

__all__ = ["DVSAParams", "NonIdealities", "__version__"]
