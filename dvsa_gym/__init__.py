"""dvsa-gym: torque control of a Discrete Variable Stiffness Actuator.

``import dvsa_gym`` registers ``DVSA-Torque-v0`` (single env and native vector env). The env
package knows nothing of the agents; the residual policy's task, ``DVSA-TorqueResidual-v0``, is
registered by ``agents.residual``, which builds on it.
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
