"""Moves of the reference and what happens past them: the move tracker shared by the overshoot
cost of Eq. (RL6) (on the true torque, in training) and the overshoot guard of Eq. (RL7) (on
the measured torque, a shaper of the applied residual); docs/residual.md."""

from __future__ import annotations

import numpy as np
from numba import njit

OVERSHOOT_SMALLEST_MOVE = 0.05
"""h_min [Nm] of Eqs. (RL6), (RL7): a held reference after a move smaller than this is not
watched for overshoot (the smallest step of the envelope, docs/envelope.md)."""


def fresh_moves(n: int) -> dict[str, np.ndarray]:
    """The move tracker of ``n`` rows that have seen no move yet, in the argument order of
    :func:`track_move`'s arrays: ``previous_ref`` r_{k-1}, ``held_ref`` the reference held
    before the current or last move, ``moving`` whether r changed in the last period, and the
    last finished move's ``sign`` d and ``height`` h. An episode starts from an unloaded joint,
    so both references start at 0 Nm: a reference that starts elsewhere is a move from 0."""
    return {
        "previous_ref": np.zeros(n),
        "held_ref": np.zeros(n),
        "moving": np.zeros(n, dtype=np.bool_),
        "sign": np.zeros(n),
        "height": np.zeros(n),
    }


def reset_rows(state: dict[str, np.ndarray], fresh, mask: np.ndarray) -> None:
    """Put the rows of ``mask`` of a per-row ``state`` (arrays by name) back to what
    ``fresh(n)`` gives for n new rows, in place."""
    for key, value in fresh(int(np.count_nonzero(mask))).items():
        state[key][mask] = value


@njit(cache=True, error_model="numpy")
def track_move(i, r, previous_ref, held_ref, moving, sign, height):
    """Row ``i`` sees the reference ``r``; returns True while it is held after a move of
    h >= :data:`OVERSHOOT_SMALLEST_MOVE` (the tracker of :func:`fresh_moves`, updated in
    place). A move is a run of periods with r_k != r_{k-1}; when it ends, d = sign(r - r_held)
    and h = |r - r_held|."""
    if r != previous_ref[i]:
        if not moving[i]:
            held_ref[i] = previous_ref[i]
        moving[i] = True
    elif moving[i]:
        moving[i] = False
        change = r - held_ref[i]
        sign[i] = 1.0 if change > 0.0 else -1.0
        height[i] = abs(change)
        held_ref[i] = r
    previous_ref[i] = r
    return not moving[i] and height[i] >= OVERSHOOT_SMALLEST_MOVE


@njit(cache=True, error_model="numpy")
def overshoot_cost(torque, torque_ref, ended, previous_ref, held_ref, moving, sign, height, out):
    """Eq. (RL6) for every row into ``out`` (N,): while the reference is held after a move
    (:func:`track_move`), o = min(max(0, d (tau - r)) / h, 1); else 0. Rows that ``ended``
    earlier in the decision get 0 and keep their tracker."""
    for i in range(out.shape[0]):
        out[i] = 0.0
        if ended[i]:
            continue
        r = torque_ref[i]
        if track_move(i, r, previous_ref, held_ref, moving, sign, height):
            past = sign[i] * (torque[i] - r)
            out[i] = min(past / height[i], 1.0) if past > 0.0 else 0.0


@njit(cache=True, error_model="numpy")
def track_moves(torque_ref, previous_ref, held_ref, moving, sign, height, held):
    """:func:`track_move` for every row into ``held`` (N,): whether its reference is held after
    a move of h >= :data:`OVERSHOOT_SMALLEST_MOVE`."""
    for i in range(held.shape[0]):
        held[i] = track_move(i, torque_ref[i], previous_ref, held_ref, moving, sign, height)


@njit(cache=True, error_model="numpy")
def guard_residual(value, torque, torque_ref, margin, sign, height, held):
    """Eq. (RL7) for every row, ``value`` (N,) a_applied updated in place: while the reference
    is ``held`` after a move (:func:`track_moves`, which gives its sign d and height h) and the
    measured torque is within ``margin`` h of it or past it, d (r - tau) <= g h, a residual
    that pushes on (d a > 0) is set to 0, so it may only pull back."""
    for i in range(value.shape[0]):
        if held[i] and sign[i] * (torque_ref[i] - torque[i]) <= margin * height[i]:
            if sign[i] * value[i] > 0.0:
                value[i] = 0.0
