"""Compiled scenario kernels: the random generators and the batch writer, on scenario tables.

- :func:`draw_rows`: the random generators of docs/scenarios.md ("The random generator") and
  docs/envelope.md, one table row per block of uniforms, so that a reset of R rows costs one
  Generator call per row (its block) and one compiled call;
- :func:`write_rows`: table rows into :class:`~dvsa_gym.scenarios.ScenarioBatch`'s padded
  arrays: the reference compiled to pieces of Eq. (S5), requests, contact events and the
  disturbances of Eqs. (S6)-(S7) as A sin(omega t + phase) on [start, end).

The table layout is that of :mod:`dvsa_gym.scenarios.tables`. These functions call only
functions of this module (numba's cache is keyed on the source file of the compiled function;
see :mod:`dvsa_gym.kernels`).
"""

from __future__ import annotations

import math

import numpy as np
from numba import njit

_TWO_PI = 2.0 * math.pi
# Table layout constants (dvsa_gym.scenarios.tables; repeated as literals for numba).
_HEADER, _SEGMENT, _REQUEST, _EVENT, _DISTURBANCE = 7, 7, 2, 2, 7
_STEP, _RAMP, _SINE, _CHIRP = 0, 1, 2, 3

# ------------------------------------------------------------------ uniforms of one scenario
U_COUNT = 0
"""Slot of the segment count; then 5 slots of segment lengths (Dirichlet), 5 of kinds."""
U_LENGTHS = 1
U_KINDS = 6
U_SEGMENTS = 11
"""First slot of the segments' parameters, :data:`U_PER_SEGMENT` per segment."""
U_PER_SEGMENT = 6
MAX_SEGMENTS = 5
"""Most segments of a generated scenario (``RANDOM_SEGMENTS[1]``, checked by the generator)."""
U_SCHEDULES = U_SEGMENTS + U_PER_SEGMENT * MAX_SEGMENTS
"""First slot of the schedules: initial level, request count, 3 times, 3 level steps, initial
contact, toggle, toggle time, disturbances, sides, then 2 disturbances of 7 slots."""
MAX_REQUESTS = 3
UNIFORMS = U_SCHEDULES + 13 + 2 * 7
"""Uniforms per generated scenario (one Generator call, ``rng.random(UNIFORMS)``)."""
GENERATED_CAPS = (MAX_SEGMENTS, MAX_REQUESTS, 1, 2)
"""Table capacities (S, Q, E, D) of a generated scenario."""


@njit(cache=True, error_model="numpy")
def _uniform(low, high, u):
    return low + (high - low) * u


@njit(cache=True, error_model="numpy")
def _log_uniform(low, high, u):
    return math.exp(math.log(low) + (math.log(high) - math.log(low)) * u)


@njit(cache=True, error_model="numpy")
def _amplitude_limit(constants, frequency, offset):
    """Eq. (S8) with f_c = constants[13]; without the 1/f roll-off when f_c is inf."""
    limit = constants[0]
    return min(limit - abs(offset), 0.5 * limit) * min(1.0, constants[13] / frequency)


@njit(cache=True, error_model="numpy")
def _segment(out, k, kind, t, length, u, constants, envelope):
    """Segment ``kind`` from t lasting ``length`` into table columns out[k:k + 7]."""
    limit = constants[0]
    out[k] = kind
    out[k + 1] = t
    if kind == _STEP:
        if envelope:
            size = _log_uniform(constants[12], limit, u[0])
            out[k + 2] = size if u[1] < 0.5 else -size
        else:
            out[k + 2] = _uniform(-limit, limit, u[0])
    elif kind == _RAMP:
        out[k + 2] = math.nan  # start: continue from where the reference is
        out[k + 4] = _uniform(0.2, 1.0, u[0]) * length
        out[k + 3] = _uniform(-limit, limit, u[1])
    elif kind == _SINE:
        offset = _uniform(-0.6 * limit, 0.6 * limit, u[0])
        frequency = _log_uniform(constants[8], constants[9], u[1])
        out[k + 2] = _uniform(0.1, 1.0, u[2]) * _amplitude_limit(constants, frequency, offset)
        out[k + 3] = frequency
        out[k + 4] = offset
        out[k + 5] = _uniform(0.0, _TWO_PI, u[3])
    else:
        offset = _uniform(-0.6 * limit, 0.6 * limit, u[0])
        f0 = _log_uniform(constants[10], constants[11], u[1])
        f1 = _log_uniform(constants[10], constants[11], u[2])
        out[k + 2] = _uniform(0.1, 1.0, u[3]) * _amplitude_limit(constants, max(f0, f1), offset)
        out[k + 3] = f0
        out[k + 4] = f1
        out[k + 5] = _uniform(0.5, 1.0, u[4]) * length
        out[k + 6] = offset


@njit(cache=True, error_model="numpy")
def _disturbance(out, k, side, duration, u, constants):
    """One random disturbance on ``side`` (0 motor, 1 load) into table columns out[k:k + 7]."""
    bound = constants[16] if side == 0 else constants[17]
    out[k] = side
    out[k + 2] = _uniform(0.0, 0.8 * duration, u[0])
    out[k + 6] = math.inf if u[1] < 0.5 else _uniform(0.1, 0.5, u[2]) * duration
    if u[3] < 0.5:  # step
        out[k + 1] = 0
        out[k + 3] = _uniform(-bound, bound, u[4])
    else:
        out[k + 1] = 1
        out[k + 3] = _uniform(0.2, 1.0, u[4]) * bound
        if side == 0:
            out[k + 4] = _log_uniform(1.0, 20.0, u[5])
        else:
            out[k + 4] = _log_uniform(0.5, 5.0, u[5])
        out[k + 5] = _uniform(0.0, _TWO_PI, u[6])


@njit(cache=True, error_model="numpy")
def draw_rows(uniforms, num_levels, duration, constants, envelope, table):
    """One generated scenario per row of ``uniforms`` (R, UNIFORMS) into ``table`` (R, width of
    :data:`GENERATED_CAPS`), with the rules of :func:`dvsa_gym.scenarios.random_scenario`
    (``envelope`` False) or :func:`dvsa_gym.scenarios.envelope_scenario` (True).

    ``constants`` = (torque limit, shortest segment, fewest and most segments, the four kind
    probabilities, sine f range, chirp f range, smallest envelope step, f_c of Eq. S8 (inf: no
    roll-off), fewest and most requests, motor and load disturbance bounds). Each random draw
    of the Python generators is one uniform u in [0, 1) here: uniform(a, b) = a + (b - a) u,
    log-uniform = exp of that in log space, integers(k) = floor(k u), a Dirichlet(1, ..., 1)
    draw = normalized exponentials -log(1 - u), a categorical draw = the first cumulative
    probability above u.
    """
    first_request = _HEADER + _SEGMENT * MAX_SEGMENTS
    first_event = first_request + _REQUEST * MAX_REQUESTS
    first_disturbance = first_event + _EVENT * 1
    fewest, most = int(constants[2]), int(constants[3])
    for r in range(uniforms.shape[0]):
        u = uniforms[r]
        out = table[r]
        out[:] = 0.0
        count = fewest + min(int(u[U_COUNT] * (most - fewest + 1)), most - fewest)
        shortest = min(constants[1], duration / (2 * count))
        total = 0.0
        for j in range(count):
            total += -math.log1p(-u[U_LENGTHS + j])
        free = duration - count * shortest
        t = 0.0
        for j in range(count):
            exponential = -math.log1p(-u[U_LENGTHS + j])
            length = shortest + (exponential / total if total > 0.0 else 1.0 / count) * free
            kind = _CHIRP
            cumulative = 0.0
            for k in range(3):
                cumulative += constants[4 + k]
                if u[U_KINDS + j] < cumulative:
                    kind = k
                    break
            first = U_SEGMENTS + U_PER_SEGMENT * j
            _segment(
                out,
                _HEADER + _SEGMENT * j,
                kind,
                t,
                length,
                u[first : first + U_PER_SEGMENT],
                constants,
                envelope,
            )
            t += length

        s = U_SCHEDULES
        level = min(int(u[s] * num_levels), num_levels - 1)
        out[1] = level
        requests = 0
        if num_levels > 1:
            low, high = int(constants[14]), int(constants[15])
            requests = low + min(int(u[s + 1] * (high - low + 1)), high - low)
            times = np.sort(u[s + 2 : s + 2 + requests].copy())
            for j in range(requests):
                step = 1 + min(int(u[s + 5 + j] * (num_levels - 1)), num_levels - 2)
                level = (level + step) % num_levels
                out[first_request + _REQUEST * j] = _uniform(0.1, 0.9, times[j]) * duration
                out[first_request + _REQUEST * j + 1] = level
        initial_contact = u[s + 8] < 0.5
        out[2] = 1.0 if initial_contact else 0.0
        events = 0
        if u[s + 9] < 0.3:
            events = 1
            out[first_event] = _uniform(0.2, 0.8, u[s + 10]) * duration
            out[first_event + 1] = 0.0 if initial_contact else 1.0
        disturbances = 0
        if u[s + 11] >= 0.3:
            sides = min(int(u[s + 12] * 3), 2)  # motor, load, or both
            for side in range(2):
                if sides == 2 or sides == side:
                    first = s + 13 + 7 * disturbances
                    _disturbance(
                        out,
                        first_disturbance + _DISTURBANCE * disturbances,
                        side,
                        duration,
                        u[first : first + 7],
                        constants,
                    )
                    disturbances += 1
        out[0] = duration
        out[3] = count
        out[4] = requests
        out[5] = events
        out[6] = disturbances


# ------------------------------------------------------------------ table rows into a batch
@njit(cache=True, error_model="numpy")
def _eq_s5(t, piece):
    """Eq. (S5) of one piece (a_0, a_1, A, b_0, b_1, b_2) at time t [s]."""
    return piece[0] + piece[1] * t + piece[2] * math.sin(piece[3] + t * (piece[4] + piece[5] * t))


@njit(cache=True, error_model="numpy")
def write_rows(
    rows, table, caps, header, piece_start, coefficients, requests, events, sides, flags
):
    """Write table rows into the batch arrays of ``rows`` (row r of ``table`` is batch row
    ``rows[r]``). The arrays: ``header`` = (duration, initial_level, initial_contact) (N,)
    each; ``piece_start`` (P + 1, N) and ``coefficients`` (6, N, P + 1) (see
    ``ScenarioBatch``); ``requests`` = (t, level) (Q', N), ``events`` = (t, on) (E', N), and
    per side (start, end, amplitude, omega, phase) (D', N) in ``sides`` = (motor, load).

    The reference becomes pieces of Eq. (S5) (docs/scenarios.md; coefficients in absolute time
    from Eqs. S2-S4 with tau = t - t_0):

    - step:  a_0 = value;
    - ramp:  a_1 = (to - start) / D, a_0 = start - a_1 t_0, ``start`` (NaN) = the reference
      at t_0; then the constant ``to`` from t_0 + D if the next segment starts later;
    - sine:  a_0 = offset, b_1 = 2 pi f, b_0 = phi - b_1 t_0;
    - chirp: a_0 = offset, b_2 = pi (f_1 - f_0) / D, b_1 = 2 pi f_0 - 2 b_2 t_0,
      b_0 = b_2 t_0^2 - 2 pi f_0 t_0; then the constant ``offset`` from t_0 + D.

    A disturbance is A sin(omega t + phase) on [t_0, t_0 + duration): a sine has omega = 2 pi f
    and phase = phi - omega t_0, a step omega = 0 and phase = pi / 2 (sin = 1 exactly).
    The caller makes the arrays wide enough (pieces <= 2 S per row). ``flags`` = (in_use (2,):
    the most requests and events of any row written so far, used (2, D'): which disturbance
    columns of each side some row has used, sine (2, D'): which held a sine) are updated.
    """
    in_use, used, sine = flags
    duration, initial_level, initial_contact = header
    request_t, request_level = requests
    event_t, event_on = events
    first_request = _HEADER + _SEGMENT * caps[0]
    first_event = first_request + _REQUEST * caps[1]
    first_disturbance = first_event + _EVENT * caps[2]
    piece = np.zeros(6)
    tail = np.zeros(6)
    for r in range(rows.shape[0]):
        i = rows[r]
        row = table[r]
        duration[i] = row[0]
        initial_level[i] = int(row[1])
        initial_contact[i] = row[2] != 0.0
        segments, num_requests, num_events, num_disturbances = (
            int(row[3]),
            int(row[4]),
            int(row[5]),
            int(row[6]),
        )

        piece_start[:, i] = math.inf
        coefficients[:, i, :] = 0.0
        current = np.zeros(6)  # the zero reference before the first segment
        p = 0
        for j in range(segments):
            k = _HEADER + _SEGMENT * j
            kind = int(row[k])
            t0 = row[k + 1]
            t_next = row[k + _SEGMENT + 1] if j + 1 < segments else math.inf
            piece[:] = 0.0
            has_tail = False
            end = 0.0
            if kind == _STEP:
                piece[0] = row[k + 2]
            elif kind == _RAMP:
                start = _eq_s5(t0, current) if math.isnan(row[k + 2]) else row[k + 2]
                to, length = row[k + 3], row[k + 4]
                slope = (to - start) / length
                piece[0] = start - slope * t0
                piece[1] = slope
                has_tail, end = True, t0 + length
                tail[:] = 0.0
                tail[0] = to
            elif kind == _SINE:
                omega = _TWO_PI * row[k + 3]
                piece[0] = row[k + 4]
                piece[2] = row[k + 2]
                piece[3] = row[k + 5] - omega * t0
                piece[4] = omega
            else:
                amplitude, f0, f1, length, offset = (
                    row[k + 2],
                    row[k + 3],
                    row[k + 4],
                    row[k + 5],
                    row[k + 6],
                )
                b2 = math.pi * (f1 - f0) / length
                omega = _TWO_PI * f0
                piece[0] = offset
                piece[2] = amplitude
                piece[3] = b2 * t0 * t0 - omega * t0
                piece[4] = omega - 2.0 * b2 * t0
                piece[5] = b2
                has_tail, end = True, t0 + length
                tail[:] = 0.0
                tail[0] = offset
            piece_start[p, i] = t0
            coefficients[:, i, p + 1] = piece
            current[:] = piece
            p += 1
            if has_tail and end < t_next:
                piece_start[p, i] = end
                coefficients[:, i, p + 1] = tail
                current[:] = tail
                p += 1

        in_use[0] = max(in_use[0], num_requests)
        in_use[1] = max(in_use[1], num_events)
        request_t[:, i] = math.inf
        request_level[:, i] = 0
        for j in range(num_requests):
            request_t[j, i] = row[first_request + _REQUEST * j]
            request_level[j, i] = int(row[first_request + _REQUEST * j + 1])
        event_t[:, i] = math.inf
        event_on[:, i] = False
        for j in range(num_events):
            event_t[j, i] = row[first_event + _EVENT * j]
            event_on[j, i] = row[first_event + _EVENT * j + 1] != 0.0

        for side in range(2):
            start, stop, amplitude, omega, phase = sides[side]
            start[:, i] = 0.0
            stop[:, i] = 0.0
            amplitude[:, i] = 0.0
            omega[:, i] = 0.0
            phase[:, i] = 0.0
            column = 0
            for j in range(num_disturbances):
                k = first_disturbance + _DISTURBANCE * j
                if int(row[k]) != side:
                    continue
                t0 = row[k + 2]
                start[column, i] = t0
                stop[column, i] = t0 + row[k + 6]
                amplitude[column, i] = row[k + 3]
                used[side, column] = True
                if int(row[k + 1]) == 1:  # sine
                    sine[side, column] = True
                    w = _TWO_PI * row[k + 4]
                    omega[column, i] = w
                    phase[column, i] = row[k + 5] - w * t0
                else:
                    phase[column, i] = math.pi / 2.0
                column += 1
