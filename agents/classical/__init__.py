"""Classical torque controllers for the DVSA and their design, independent of Gymnasium, SB3 and
torch.

:func:`make_controller` builds one by name with the designed gains of
``agents/classical/gains.json``
(regenerate with ``python -m agents.classical.design``). Every controller has ``reset(num_envs)``,
``act(obs) -> (motor torque [Nm], level request)`` and SB3's ``predict(obs, state,
episode_start, deterministic)``; see :class:`agents.classical.controller.Controller`.
"""

from __future__ import annotations

from pathlib import Path

from agents.classical.arc import ARC
from agents.classical.controller import Controller
from agents.classical.drc import DRC
from agents.classical.gain_scheduling import GainScheduledPID
from agents.classical.pid import PID
from dvsa_gym.observation import ObservationLayout
from dvsa_gym.params import DVSAParams

CONTROLLER_NAMES = ("pid", "gs", "drc", "drc-i", "arc")
"""Names accepted by :func:`make_controller`."""


def make_controller(
    name: str,
    params: DVSAParams | None = None,
    control_period: float = 1e-4,
    layout: ObservationLayout | None = None,
    gains_path: str | Path | None = None,
) -> Controller:
    """A controller with its designed gains.

    Args:
        name: ``"pid"`` (one PID gain set), ``"gs"`` (gain-scheduled PID), ``"drc"``
            (Deterministic Robust Control), ``"drc-i"`` (DRC with integral action) or ``"arc"``
            (Adaptive Robust Control, docs/controllers.md Eqs. C10-C19).
        params: nominal parameters (default: the ``paper`` preset).
        control_period: T [s].
        layout: observation index map (default: the env's default preview).
        gains_path: gains file (default: ``agents/classical/gains.json``).
    """
    params = params if params is not None else DVSAParams()
    if name == "pid":
        return PID.from_gains(params, control_period, layout, gains_path)
    if name == "gs":
        return GainScheduledPID.from_gains(params, control_period, layout, gains_path)
    if name in ("drc", "drc-i"):
        return DRC.from_gains(params, control_period, layout, gains_path, integral=name == "drc-i")
    if name == "arc":
        return ARC.from_gains(params, control_period, layout, gains_path)
    raise ValueError(f"unknown controller {name!r}; choose one of {list(CONTROLLER_NAMES)}")


__all__ = [
    "ARC",
    "CONTROLLER_NAMES",
    "Controller",
    "DRC",
    "GainScheduledPID",
    "PID",
    "make_controller",
]
