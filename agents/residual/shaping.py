"""The applied residual a_applied of Eq. (RL1) and its optional shapers (docs/residual.md):
the switch gate, the high-pass of Eq. (RL4) and the overshoot guard of Eq. (RL7)."""

from __future__ import annotations

from typing import Any

import numpy as np

from agents.classical.controller import SWITCH
from agents.residual.config import HOLD_CHANGE_WINDOW, ResidualConfig
from agents.residual.moves import fresh_moves, guard_residual, reset_rows, track_moves
from dvsa_gym.observation import ObservationLayout


class AppliedResidual:
    """a_applied of Eq. (RL1) for N rows, with its two shapers (docs/residual.md):

    - the switch gate (``switch_gate``): where the base supervisor is in SWITCH, a_applied
      keeps its value from the period before;
    - the high-pass (``residual_highpass`` tau_h > 0), Eq. (RL4): a_applied = a - m, with m the
      first-order low-pass of a, m <- m + (T / tau_h) (a - m), so a steady residual decays to
      zero instead of fighting the base controller's integral action (m is frozen in SWITCH);
    - the hold change bound (``hold_change_limit_per_nm`` C, None = off), Eq. (RL8): for
      HOLD_CHANGE_WINDOW after a move of height h ends, a_applied stays within C h of its value
      when the hold began;
    - the overshoot guard (``overshoot_guard`` g, None = off), Eq. (RL7): while the observed
      reference is held after a move, a residual that would push the measured torque on past
      it (within g of the move's height, or beyond) is 0;
    - the bumpless start (``bumpless_start``), Eq. (RL14): a_applied is 0 until the observed
      reference first moves from 0 Nm in the episode;
    - the scale of Eq. (RL1) itself, per level and in holds (:meth:`torque_fraction`).
    """

    def __init__(
        self, config: ResidualConfig, num_envs: int, layout: ObservationLayout | None = None
    ) -> None:
        self.config = config
        self.value = np.zeros(num_envs)
        """a_applied in the last control period."""
        self.lowpass = np.zeros(num_envs)
        """m of Eq. (RL4)."""
        self._tracking = config.tracks_holds
        if (self._tracking or config.bumpless_start) and layout is None:
            raise ValueError(
                "the overshoot guard, the hold shapers and the bumpless start need the "
                "observation layout"
            )
        self._columns = None if layout is None else (layout.torque, layout.torque_ref)
        self.moves = fresh_moves(num_envs)
        """The move tracker of Eqs. (RL1) (the hold scale) and (RL7), on the observed
        reference."""
        self.held = np.zeros(num_envs, dtype=np.bool_)
        """Whether each row's observed reference is held after a move, this period."""
        self._hold_state = self._fresh_hold_state(num_envs)
        """rho and a_applied of the last period, and their values where the hold began."""
        self._change_state = self._fresh_change_state(num_envs)
        """Eq. (RL8): a_applied where the current hold began, periods since then, and whether
        the row was held in the last period."""
        self._change_window = round(HOLD_CHANGE_WINDOW / config.control_period)
        self.started = np.zeros(num_envs, dtype=bool)
        """Eq. (RL14): whether each row's observed reference has moved from 0 Nm in this
        episode (with ``bumpless_start``; a_applied is 0 until it has)."""

    @staticmethod
    def _fresh_hold_state(n: int) -> dict[str, np.ndarray]:
        keys = ("last_rho", "last_applied", "anchor_rho", "anchor_applied")
        return {**{key: np.zeros(n) for key in keys}, "was_held": np.zeros(n, dtype=bool)}

    @staticmethod
    def _fresh_change_state(n: int) -> dict[str, np.ndarray]:
        return {
            "anchor": np.zeros(n),
            "periods": np.zeros(n, dtype=np.int64),
            "was_held": np.zeros(n, dtype=bool),
        }

    def torque_fraction(self, applied: np.ndarray, level: np.ndarray) -> np.ndarray | float:
        """rho = s a_applied of Eq. (RL1), the residual as a fraction of tau_max, for rows at
        the measured stiffness ``level`` (N,), after :meth:`__call__` of this period. With a
        hold scale s_h, in a hold that began at period k_0: rho = rho_{k_0 - 1} +
        s_h (a_applied - a_applied, k_0 - 1), so the residual keeps the value it had when the
        move ended and only its change from there is scaled (switching s under a steady
        residual would be a torque step; what each form measured: docs/envelope.md, "The
        overshoot probes")."""
        cfg = self.config
        free = cfg.scales(level)
        if not cfg.scales_holds:
            return free * applied
        state = self._hold_state
        start = self.held & ~state["was_held"]
        state["anchor_rho"] = np.where(start, state["last_rho"], state["anchor_rho"])
        state["anchor_applied"] = np.where(start, state["last_applied"], state["anchor_applied"])
        held_scale = cfg.scales(level, self.held, self.moves["height"])
        change = held_scale * (applied - state["anchor_applied"])
        rho = np.where(self.held, state["anchor_rho"] + change, free * applied)
        state["last_rho"], state["last_applied"] = rho, np.array(applied, dtype=np.float64)
        state["was_held"] = self.held.copy()
        return rho

    def observed_previous(self, action: np.ndarray) -> np.ndarray:
        """Entry 17 of Eq. (RL2) given the agent's last ``action`` (N,): that action, or with
        ``observe_applied`` a_applied of the last control period (0 at an episode's start)."""
        return self.value if self.config.observe_applied else action

    @property
    def observed_lowpass(self) -> np.ndarray | None:
        """m as the agent sees it (Eq. RL2's 26th entry), None with the high-pass off."""
        return self.lowpass if self.config.residual_highpass > 0 else None

    def reset_rows(self, mask: np.ndarray | None = None) -> None:
        if mask is None:
            self.value[:] = 0.0
            self.lowpass[:] = 0.0
            self.moves = fresh_moves(self.value.shape[0])
            self._hold_state = self._fresh_hold_state(self.value.shape[0])
            self._change_state = self._fresh_change_state(self.value.shape[0])
            self.started[:] = False
        else:
            self.value[mask] = 0.0
            self.lowpass[mask] = 0.0
            reset_rows(self.moves, fresh_moves, mask)
            reset_rows(self._hold_state, self._fresh_hold_state, mask)
            reset_rows(self._change_state, self._fresh_change_state, mask)
            self.started[mask] = False

    def __call__(self, action: np.ndarray, base: Any, obs: np.ndarray | None = None) -> np.ndarray:
        """a_applied for this control period, given the agent's held ``action`` (N,) and, for
        the shapers that follow the reference's moves (the guard, the hold rate limit, the hold
        scales' tracker), the env observation ``obs`` (N, size) the base acted on."""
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
        if self._tracking:
            torque, torque_ref = self._columns
            reference = np.ascontiguousarray(obs[:, torque_ref], dtype=np.float64)
            moves = self.moves
            step_starts = (reference != moves["previous_ref"]) & ~moves["moving"]
            track_moves(reference, *moves.values(), self.held)
        if cfg.rate_limited:  # held after a move, or the first period of one
            limited = self.held | step_starts
            height = np.where(step_starts, np.abs(reference - moves["held_ref"]), moves["height"])
            rate = cfg.rate_limits(height)
            bounded = np.clip(shaped, self.value - rate, self.value + rate)
            shaped = np.where(limited, bounded, shaped)
        if cfg.hold_change_limit_per_nm is not None:  # Eq. (RL8)
            change = self._change_state
            start = self.held & ~change["was_held"]
            anchor = self.value
            if cfg.hold_change_anchor != "value":  # Eq. (RL8')
                recentre = start
                if cfg.hold_change_anchor == "zero-on-reversal":
                    moves = self.moves
                    before = moves["held_ref"] - moves["sign"] * moves["height"]
                    recentre = start & (before * moves["held_ref"] < 0.0)
                anchor = np.where(recentre, 0.0, self.value)
            change["anchor"] = np.where(start, anchor, change["anchor"])
            change["periods"] = np.where(start, 0, change["periods"] + 1)
            change["was_held"] = self.held.copy()
            bound = cfg.hold_change_limit_per_nm * self.moves["height"]
            bounded = np.clip(shaped, change["anchor"] - bound, change["anchor"] + bound)
            in_window = self.held & (change["periods"] < self._change_window)
            shaped = np.where(in_window, bounded, shaped)
        if cfg.overshoot_guard is not None:
            shaped = np.array(shaped, dtype=np.float64)
            moves = self.moves
            guard_residual(
                shaped,
                np.ascontiguousarray(obs[:, torque], dtype=np.float64),
                reference,
                float(cfg.overshoot_guard),
                moves["sign"],
                moves["height"],
                self.held,
            )  # Eq. (RL7)
        if cfg.bumpless_start:  # Eq. (RL14)
            self.started |= np.asarray(obs[:, self._columns[1]]) != 0.0
            shaped = np.where(self.started, shaped, 0.0)
        self.value = np.where(hold, self.value, shaped)
        return self.value
