"""Gain-scheduled PID (paper Sec. 4.1, Eqs. 7-8): one PID gain set per stiffness level.

The law is Eq. (C2) of :mod:`agents.classical.pid` with gains {K_pn, K_in, K_dn} and prefilter
bandwidth
omega_fn of level n. The scheduling variable is the nominal stiffness K^ of the current level,
or of the current stage during a switch; between levels every gain is interpolated linearly in
log K (:func:`agents.classical.controller.schedule`), which at a level gives exactly that level's
set.

Bumpless transfer: the integral term I is kept in motor-torque units [Nm], so a change of K_i
never changes the output, and the proportional and derivative terms change only with the error,
which the supervisor has driven to ~0 before a switch.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from agents.classical.gains import load_gains
from agents.classical.pid import PID, PIDGains
from dvsa_gym.observation import ObservationLayout
from dvsa_gym.params import DVSAParams


class GainScheduledPID(PID):
    """PID of Eq. (C2) with one gain set per level (Eq. 8), scheduled on K^.

    Args:
        params: nominal parameters.
        control_period: T [s].
        level_gains: one :class:`PIDGains` per level, lowest stiffness first. A field may be an
            (N,) array (N candidate designs run as N rows).
        layout: observation index map.
    """

    name = "gs"

    def __init__(
        self,
        params: DVSAParams,
        control_period: float,
        level_gains: Sequence[PIDGains],
        layout: ObservationLayout | None = None,
    ) -> None:
        if len(level_gains) != params.num_levels:
            raise ValueError(
                f"level_gains must hold one PIDGains per level ({params.num_levels}), got "
                f"{len(level_gains)}"
            )
        self.level_gains = tuple(level_gains)
        self._tables = {
            name: np.array([np.asarray(getattr(g, name), dtype=float) for g in level_gains])
            for name in ("kp", "ki", "kd", "derivative_filter", "prefilter_bandwidth")
        }
        super().__init__(params, control_period, level_gains[0], layout)

    @classmethod
    def from_gains(
        cls,
        params: DVSAParams,
        control_period: float,
        layout: ObservationLayout | None = None,
        path: str | None = None,
    ) -> GainScheduledPID:
        """The controller with the designed gains of ``agents/classical/gains.json`` (or
        ``path``)."""
        entry = load_gains(path, params, control_period)["gs"]
        gains = [PIDGains(**g) for g in entry["levels"]]
        return cls(params, control_period, gains, layout)

    def _scheduled(self, stiffness: np.ndarray) -> tuple[np.ndarray, ...]:
        names = ("kp", "ki", "kd", "derivative_filter")
        return tuple(self.scheduled(self._tables[name]) for name in names)

    def _prefilter_bandwidth(self, stiffness: np.ndarray) -> np.ndarray:
        return self.scheduled(self._tables["prefilter_bandwidth"])
