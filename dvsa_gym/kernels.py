"""Compiled per-step kernels: the hot loops of the simulator and of the task.

The kernels are ``numba.njit(cache=True)`` functions that loop over the N rows of a batch with
plain scalar code, so one env (N = 1) pays a few compiled calls per step instead of ~80 small
NumPy calls, and N envs pay one pass over memory. The same kernels serve the single env, the
native vector env and controllers on the bare :class:`dvsa_gym.simulator.Simulator`; there is no
second implementation of the physics. The matrices and tables they index (A_d, B_d of Eq. M4 for
every (contact, stage) mode) are built by :mod:`dvsa_gym.dynamics` with SciPy's ``expm``.

What is implemented (equations of ``docs/model.md``):

- :func:`advance_joints`: the switch mechanism (D5), the actuation delay, motor saturation
  (Eq. M8, :func:`saturate`), Coulomb friction (Eq. M9, :func:`coulomb_friction`) and the exact
  ZOH step (Eq. M4);
- :func:`measure_joints`: the sensors (Eq. M10): noise, quantization, nominal-stiffness torque;
- :func:`true_torques`: the true torque, deflection and stiffness (Eq. M3);
- :func:`step_episodes`, :func:`observe_episodes`, :func:`episode_truth`: the task around the
  joints: action scaling (Eq. A1), reward (Eqs. R1, R2), termination, scenario look-ups and the
  observation;
- :func:`reset_joint_rows`, :func:`start_episode_rows`, :func:`restart_rows`: resets, the
  last the whole of a vector env's autoreset (scenario draw, batch arrays, joints, episode
  counters, window columns).

The batch functions take whole arrays and are called once per step (also from one another);
only scalar helpers are called once per row, because handing arrays to a compiled function costs
reference counting on every call.

Batches of ``PARALLEL_MIN_ROWS`` rows or more run the ``*_parallel`` drivers, which split the
rows into one tile per numba thread and call the same per-row workers (``*_rows``, over rows
lo <= i < hi) that the serial kernels call over all rows. The workers take lo and hi as
unsigned integers (``np.uintp``): numba adds NumPy's negative-index wraparound to every array
index it cannot prove non-negative, and with signed bounds that made the fused step 25 %
slower. The kernels live in this one module on purpose: numba's cache is keyed on the source
file of the compiled function only, so a kernel in another file would keep running a stale copy
of a function edited here. The one exception is :func:`restart_rows`, which calls the compiled
draws of :mod:`dvsa_gym.generators` and :mod:`dvsa_gym.scenarios.kernels`: this file holds
:data:`CALLEE_SOURCES_SHA256`, the hash of those two files, which a test checks, so that an edit
there is an edit here too and the cache is rebuilt.

The kernels take the simulator's arrays as tuples, in these orders (built by
``Simulator._joints()``, ``Simulator._tables()``, ``Simulator._noise()`` and
``Simulator._constants``):

- ``joints``: (state (N, 4), level, target, switch_elapsed, contact, contact_angle,
  pending_command, motor_torque, switch_blocked, time), each (N,) after ``state``;
- ``tables``: (transition (T, 2, S, 4, 7) = [A_d | B_d] per table, contact and stage,
  table_row (N,) = each row's table, true_stiffness (T, S) [Nm/rad], nominal_stiffness (S,));
- ``noise``: (noise_ring (B, N, 3) standard normals for [z_1, w_m, w_l], noise_left (N,) entries
  left in each row's block, slot of this reading in the ring), see :func:`place_noise`;
- ``constants``: (gear_ratio, switch_threshold, switch_duration, num_levels, num_stages,
  actuation_delay, motor_saturation, torque_limit, no_load_speed, coulomb_friction,
  smoothing_speed, substeps, sim_period, control_period, deflection_noise_std,
  velocity_noise_std, deflection_resolution), see :meth:`Simulator.__init__`.
"""

from __future__ import annotations

import math

import numba
import numpy as np
from numba import njit, prange
from numba.extending import register_jitable

from dvsa_gym import generators
from dvsa_gym.scenarios import kernels as scenario_kernels

TH_M, W_M, TH_L, W_L = 0, 1, 2, 3
"""State components x = [th_m, w_m, th_l, w_l] (same order as :mod:`dvsa_gym.dynamics`)."""
PLACE_TILE = 32
"""Rows per tile in :func:`place_noise` (32 blocks of 256 x 3 doubles = 192 KiB)."""
TRANSPOSE_TILE = 64
"""Tile edge of :func:`transpose_into` (64 x 64 doubles = 32 KiB)."""
SCHEDULE_TILE = 128
"""Rows per tile in :func:`fill_schedules` (their ~20 schedule columns, 20 KiB, stay in L1)."""
PARALLEL_MIN_ROWS = 2048
"""Batches of at least this many rows step, observe and refill on numba's threads (the
``*_parallel`` kernels, docs/env.md "Threads", where the choice is measured). Each row's
arithmetic is the same either way, so the numbers are too."""
CALLEE_SOURCES = ("generators.py", "scenarios/kernels.py")
"""The files (under ``dvsa_gym/``) whose compiled functions :func:`restart_rows` calls."""
CALLEE_SOURCES_SHA256 = "fdf49b7133aad0ed80382caf23e56e98219831445d11eef48e0f6932ef9ec5e0"
"""SHA-256 of :data:`CALLEE_SOURCES`' bytes with ``\\n`` line ends, one file after the other
(module docstring; checked by ``tests/test_env.py``, which gives the new value after an edit
there)."""
SWITCH_DONE_TOLERANCE = 1e-12
"""[s] a switch ends when its elapsed time reaches switch_duration within this rounding slack."""


def threaded(num_rows: int) -> bool:
    """Whether a batch of ``num_rows`` rows runs the ``*_parallel`` kernels (the one place the
    rule is: at least ``PARALLEL_MIN_ROWS`` rows, read at each call)."""
    return num_rows >= PARALLEL_MIN_ROWS


def parallel_tiles(num_rows: int) -> int:
    """Row tiles of a ``*_parallel`` kernel over ``num_rows`` rows: one per numba thread
    (``numba.get_num_threads()``, read at each call, so ``numba.set_num_threads`` applies), but
    no tile under ``PARALLEL_MIN_ROWS // 2`` rows (the smallest tile that paid here, docs/env.md
    "Threads"), so a machine with many cores does not split a batch into slivers."""
    return max(1, min(numba.get_num_threads(), num_rows // max(1, PARALLEL_MIN_ROWS // 2)))


# ------------------------------------------------------------------- scalar helpers (per row)
@register_jitable
def stage_index(level, target, stage, num_levels, num_stages):
    """Row of :func:`dvsa_gym.dynamics.stage_stiffness` for one joint: ``level`` when idle
    (level == target), else stage ``stage`` of the switch level -> target (pairs in the order of
    :func:`dvsa_gym.dynamics.switch_pairs`)."""
    if level == target:
        return level
    pair = level * (num_levels - 1) + target - (1 if target > level else 0)
    return num_levels + pair * num_stages + stage


@register_jitable
def current_stage(level, target, switch_elapsed, switch_duration, num_levels, num_stages):
    """Stage-table row of one joint now: during a switch the stiffness moves in ``num_stages``
    piecewise-constant stages of switch_duration / num_stages each (decision D5)."""
    if level == target:
        return level
    stage = min(int(switch_elapsed / switch_duration * num_stages), num_stages - 1)
    return stage_index(level, target, stage, num_levels, num_stages)


@register_jitable
def saturate(command, omega_m, torque_limit, no_load_speed):
    """Eq. (M8): clip u to [-tau_max - c min(w_m, 0), tau_max - c max(w_m, 0)], c = tau_max/w_0:
    the driving torque falls linearly to 0 at the no-load speed, braking keeps tau_max [Nm]."""
    slope = torque_limit / no_load_speed  # torque lost to back-EMF per rad/s
    upper = torque_limit - slope * max(omega_m, 0.0)
    lower = -torque_limit - slope * min(omega_m, 0.0)
    return min(max(command, lower), upper)


@register_jitable
def coulomb_friction(omega_m, friction, smoothing_speed):
    """Eq. (M9): motor-side Coulomb friction F_c tanh(w_m / w_s) [Nm] (opposes the motion).

    tanh(x) is evaluated as 1 - 2 / (exp(2x) + 1), the same function in exact arithmetic: in
    floating point it is within 5e-16 of libm's tanh (absolute; 3e-18 Nm of friction), exactly
    0 at rest and +-1 beyond |x| = 19, and half as costly as libm's tanh in the step kernel.
    """
    x = omega_m * (1.0 / smoothing_speed)
    return friction * (1.0 - 2.0 / (math.exp(2.0 * x) + 1.0))


# ---------------------------------------------------------------------------- joint batches
@njit(cache=True, error_model="numpy")
def advance_joints(
    motor_command,
    level_request,
    motor_disturbance,
    load_disturbance,
    contact_request,
    set_contact,
    schedule_row,
    joints,
    tables,
    constants,
):
    """One control period of every joint (docs/model.md, "Simulation kernels").

    Per row:

    1. contact: if ``set_contact``, the contact state becomes ``contact_request``; at onset the
       environment's rest angle th_c is the load angle (D3);
    2. the stiffness request starts a switch only if the joint is idle at another level and
       |z_1| < switch_threshold, else it is refused (``switch_blocked``); requests during a
       switch are ignored (D5);
    3. the command passes the one-period actuation delay (if on);
    4. ``substeps`` ZOH steps x <- A_d x + B_d [u_ms, d_l, th_c] (Eq. M4), each with the motor
       torque limited to the torque-speed envelope (Eq. M8, if on) and Coulomb friction
       (Eq. M9, if F_c > 0) at the step's start velocity, u_ms = u + d_m - friction, and the
       switch advanced by one simulation period.

    Args:
        motor_command: commanded motor torque u [Nm], (N,).
        level_request: requested stiffness levels, (N,) ints; all are checked to lie in
            [0, num_levels) before any row moves (ValueError otherwise).
        motor_disturbance, load_disturbance: d_m, d_l [Nm], held over the period, and
        contact_request: contact state to apply if ``set_contact``; (K, N) schedules of which
            row ``schedule_row`` is this period (the task hands over its scenario windows,
            the simulator a single row).
        joints, tables, constants: the simulator's tuples (module docstring).
    """
    check_levels(level_request, constants[3])
    advance_rows(
        0,
        motor_command.shape[0],
        motor_command,
        level_request,
        motor_disturbance,
        load_disturbance,
        contact_request,
        set_contact,
        schedule_row,
        joints,
        tables,
        constants,
        np.zeros(motor_command.shape[0], dtype=np.bool_),
    )


@njit(cache=True, error_model="numpy")
def check_levels(level_request, num_levels):
    """ValueError unless every level request lies in [0, num_levels) (before any row moves)."""
    for i in range(level_request.shape[0]):
        if level_request[i] < 0 or level_request[i] >= num_levels:
            raise ValueError("level_request holds a level outside [0, num_levels)")


@njit(cache=True, error_model="numpy")
def advance_rows(
    lo,
    hi,
    motor_command,
    level_request,
    motor_disturbance,
    load_disturbance,
    contact_request,
    set_contact,
    schedule_row,
    joints,
    tables,
    constants,
    frozen,
):
    """:func:`advance_joints` of the rows lo <= i < hi, whose level requests are checked, except
    those with ``frozen[i]`` (N,), which do not move."""
    lo, hi = np.uintp(lo), np.uintp(hi)  # unsigned indices (module docstring)
    (
        state,
        level,
        target,
        switch_elapsed,
        contact,
        contact_angle,
        pending_command,
        motor_torque,
        switch_blocked,
        time,
    ) = joints
    transition, table_row, _, _ = tables
    (
        gear_ratio,
        switch_threshold,
        switch_duration,
        num_levels,
        num_stages,
        actuation_delay,
        motor_saturation,
        torque_limit,
        no_load_speed,
        friction,
        smoothing_speed,
        substeps,
        sim_period,
        control_period,
        _,
        _,
        _,
    ) = constants
    for i in range(lo, hi):
        if frozen[i]:
            continue
        if set_contact:
            touching = contact_request[schedule_row, i]
            if touching and not contact[i]:
                contact_angle[i] = state[i, TH_L]
            contact[i] = touching

        # Switch mechanism (D5), on z_1 = th_m / N - th_l at the start of the period (Eq. M3).
        deflection = state[i, TH_M] / gear_ratio - state[i, TH_L]
        switch_blocked[i] = False
        if level[i] == target[i] and level_request[i] != level[i]:
            if abs(deflection) < switch_threshold:
                target[i] = level_request[i]
                switch_elapsed[i] = 0.0
            else:
                switch_blocked[i] = True

        if actuation_delay:
            command = pending_command[i]
            pending_command[i] = motor_command[i]
        else:
            command = motor_command[i]

        table = table_row[i]
        in_contact = 1 if contact[i] else 0
        d_m = motor_disturbance[schedule_row, i]
        d_l = load_disturbance[schedule_row, i]
        angle = contact_angle[i]
        applied = command
        for _ in range(substeps):
            x0, x1, x2, x3 = state[i, TH_M], state[i, W_M], state[i, TH_L], state[i, W_L]
            if motor_saturation:
                applied = saturate(command, x1, torque_limit, no_load_speed)
            motor_side = applied + d_m
            if friction > 0.0:
                motor_side = motor_side - coulomb_friction(x1, friction, smoothing_speed)
            stage = current_stage(
                level[i], target[i], switch_elapsed[i], switch_duration, num_levels, num_stages
            )
            # Eq. (M4) with [A_d | B_d] of this row's (table, contact, stage) mode.
            mode = (table, in_contact, stage)
            for r in range(4):
                state[i, r] = (
                    transition[mode + (r, 0)] * x0
                    + transition[mode + (r, 1)] * x1
                    + transition[mode + (r, 2)] * x2
                    + transition[mode + (r, 3)] * x3
                    + transition[mode + (r, 4)] * motor_side
                    + transition[mode + (r, 5)] * d_l
                    + transition[mode + (r, 6)] * angle
                )
            if level[i] != target[i]:  # the blocks slide on for one simulation period
                switch_elapsed[i] += sim_period
                if switch_elapsed[i] >= switch_duration - SWITCH_DONE_TOLERANCE:
                    level[i] = target[i]
                    switch_elapsed[i] = 0.0
        motor_torque[i] = applied
        time[i] += control_period


@njit(cache=True, error_model="numpy")
def measure_joints(out, columns, joints, noise, tables, constants):
    """Eq. (M10), the sensors of every joint, into the ``columns`` of ``out`` (N, C): measured
    torque [Nm], deflection z_1 [rad], deflection rate z_2 = w_m / N - w_l [rad/s], w_m and
    w_l [rad/s], in that order.

    White noise (the row's next pre-drawn standard normal times the standard deviation) on z_1,
    w_m and w_l; z_1 quantized to the encoder resolution; torque = nominal K of the current stage
    times the measured z_1 (the controller cannot know the true K). The caller refills used-up
    noise blocks from each row's own Generator first. Returns how many rows used up their block.
    """
    return measure_rows(0, out.shape[0], out, columns, joints, noise, tables, constants)


@njit(cache=True, error_model="numpy")
def measure_rows(lo, hi, out, columns, joints, noise, tables, constants):
    """:func:`measure_joints` of the rows lo <= i < hi."""
    lo, hi = np.uintp(lo), np.uintp(hi)  # unsigned indices (module docstring)
    state, level, target, switch_elapsed = joints[0], joints[1], joints[2], joints[3]
    nominal_stiffness = tables[3]
    noise_ring, noise_left, slot = noise
    gear_ratio, switch_duration = constants[0], constants[2]
    num_levels, num_stages = constants[3], constants[4]
    deflection_noise_std, velocity_noise_std, resolution = constants[14:17]
    noisy = deflection_noise_std > 0.0 or velocity_noise_std > 0.0
    torque_col, deflection_col, rate_col, motor_col, load_col = (
        columns[0],
        columns[1],
        columns[2],
        columns[3],
        columns[4],
    )
    exhausted = 0
    for i in range(lo, hi):
        deflection = state[i, TH_M] / gear_ratio - state[i, TH_L]
        omega_m = state[i, W_M]
        omega_l = state[i, W_L]
        if noisy:
            noise_left[i] -= 1
            exhausted += noise_left[i] == 0
            deflection = deflection + noise_ring[slot, i, 0] * deflection_noise_std
            omega_m = omega_m + noise_ring[slot, i, 1] * velocity_noise_std
            omega_l = omega_l + noise_ring[slot, i, 2] * velocity_noise_std
        if resolution > 0.0:
            deflection = np.rint(deflection * (1.0 / resolution)) * resolution
        stage = current_stage(
            level[i], target[i], switch_elapsed[i], switch_duration, num_levels, num_stages
        )
        out[i, torque_col] = nominal_stiffness[stage] * deflection
        out[i, deflection_col] = deflection
        out[i, rate_col] = omega_m / gear_ratio - omega_l
        out[i, motor_col] = omega_m
        out[i, load_col] = omega_l
    return exhausted


@njit(cache=True, error_model="numpy")
def place_noise(noise_ring, blocks, rows, slot):
    """Put fresh noise blocks (R, B, 3), drawn for ``rows`` at the reading in ring slot ``slot``,
    into ``noise_ring`` (B, N, 3): the block's entries are used last first, so entry B - 1 - j
    serves the j-th reading from now, which reads slot (slot + j) mod B. (Rows are copied in
    tiles of PLACE_TILE so that both sides of this transpose stay in cache.)"""
    size = noise_ring.shape[0]
    for first in range(0, rows.shape[0], PLACE_TILE):
        last = min(first + PLACE_TILE, rows.shape[0])
        for j in range(size):
            position = (slot + j) % size
            for r in range(first, last):
                i = rows[r]
                for c in range(3):
                    noise_ring[position, i, c] = blocks[r, size - 1 - j, c]


@njit(cache=True, error_model="numpy")
def true_torques(out, joints, tables, constants):
    """The truth of every joint into ``out`` (3, N): torque tau = K z_1 [Nm] (Eq. M3),
    deflection z_1 = th_m / N - th_l [rad] and the true K of its current stage [Nm/rad]."""
    true_torque_rows(0, out.shape[1], out, joints, tables, constants)


@njit(cache=True, error_model="numpy")
def true_torque_rows(lo, hi, out, joints, tables, constants):
    """:func:`true_torques` of the rows lo <= i < hi."""
    lo, hi = np.uintp(lo), np.uintp(hi)  # unsigned indices (module docstring)
    state, level, target, switch_elapsed = joints[0], joints[1], joints[2], joints[3]
    table_row, true_stiffness = tables[1], tables[2]
    gear_ratio, switch_duration = constants[0], constants[2]
    num_levels, num_stages = constants[3], constants[4]
    for i in range(lo, hi):
        deflection = state[i, TH_M] / gear_ratio - state[i, TH_L]
        stage = current_stage(
            level[i], target[i], switch_elapsed[i], switch_duration, num_levels, num_stages
        )
        stiffness = true_stiffness[table_row[i], stage]
        out[0, i] = stiffness * deflection
        out[1, i] = deflection
        out[2, i] = stiffness


@njit(cache=True, error_model="numpy")
def current_stages(joints, constants):
    """(N,) stage-table row of every joint now (see :func:`current_stage`)."""
    level, target, switch_elapsed = joints[1], joints[2], joints[3]
    switch_duration, num_levels, num_stages = constants[2], constants[3], constants[4]
    out = np.empty(level.shape[0], dtype=np.intp)
    for i in range(level.shape[0]):
        out[i] = current_stage(
            level[i], target[i], switch_elapsed[i], switch_duration, num_levels, num_stages
        )
    return out


# ------------------------------------------------------------------------------ task batches
@njit(cache=True, error_model="numpy")
def transpose_into(destination, source, first_row):
    """destination[first_row + c, i] = source[i, c] for a (N, K) ``source``: a window refill
    of every row, copied in tiles of TRANSPOSE_TILE so that both sides stay in cache."""
    rows, columns = source.shape
    for i0 in range(0, rows, TRANSPOSE_TILE):
        i1 = min(i0 + TRANSPOSE_TILE, rows)
        for c0 in range(0, columns, TRANSPOSE_TILE):
            c1 = min(c0 + TRANSPOSE_TILE, columns)
            for c in range(c0, c1):
                for i in range(i0, i1):
                    destination[first_row + c, i] = source[i, c]


@njit(cache=True, error_model="numpy")
def count_invalid_actions(motor_action, level_request, num_levels):
    """(non-finite motor actions, levels outside [0, num_levels)) of a batch, for the env's
    action check: one pass over both (N,) arrays."""
    non_finite = 0
    out_of_range = 0
    for i in range(motor_action.shape[0]):
        non_finite += not math.isfinite(motor_action[i])
        out_of_range += level_request[i] < 0 or level_request[i] >= num_levels
    return non_finite, out_of_range


@njit(cache=True, error_model="numpy")
def step_episodes(
    motor_action,
    level_request,
    column,
    episodes,
    windows,
    has_contact_events,
    deflection_limit,
    joint_torque_limit,
    reward_weights,
    reward,
    terminated,
    truncated,
    frozen,
    joints,
    tables,
    constants,
):
    """:meth:`Task.step` for every row; writes ``reward``, ``terminated`` and ``truncated`` (N,).

    u = clip(a, -1, 1) tau_max (Eq. A1); :func:`advance_joints` with the scenario's disturbances
    and contact of this step (window column ``column``); then, at the end of the period (column
    ``column + 1``), the scenario's next level request is looked up, and per row

    r = -min(|tau - tau_ref| / tau_s, 1) - c_u (u / tau_max)^2 - c_b [refused]   (Eq. R1)

    with the true torque tau and the reference at the same instant. Terminated: |z_1| beyond
    ``deflection_limit``, the true |tau| beyond ``joint_torque_limit`` or a non-finite state; a
    termination adds the worst step reward for every step left (Eq. R2) and is never also a
    truncation. Truncated: the scenario's end.

    Args:
        motor_action: normalized motor commands a, (N,).
        level_request: stiffness levels sent to the mechanism, (N,).
        column: the window column of this step, the same for every row.
        episodes: (step_count, max_steps, window_start, requested_level), (N,) each.
        windows: (reference, motor_disturbance, load_disturbance, level, contact), (W, N) each:
            the scenario sampled on the control grid; column c of row i is its step
            ``window_start[i] + c``.
        has_contact_events: apply the window's contact state (else contact stays as it is).
        deflection_limit: |z_1| [rad] beyond which the episode terminates.
        joint_torque_limit: true |tau| = |K z_1| [Nm] beyond which the episode terminates.
        reward_weights: (tau_s, c_u, c_b, worst_step_reward) of Eqs. (R1), (R2).
        frozen: (N,) bool, rows that sit this step out: they neither move nor count a step, and
            get reward 0, not terminated, not truncated (a next-step autoreset whose new
            episode starts at column ``column + 1``, :meth:`dvsa_gym.task.Task.step_observe`).
        joints, tables, constants: the simulator's tuples (module docstring).
    """
    n = motor_action.shape[0]
    check_levels(level_request, constants[3])
    command, truth = np.empty(n), np.empty((3, n))
    step_rows(
        0,
        n,
        motor_action,
        level_request,
        column,
        episodes,
        windows,
        has_contact_events,
        deflection_limit,
        joint_torque_limit,
        reward_weights,
        reward,
        terminated,
        truncated,
        frozen,
        command,
        truth,
        joints,
        tables,
        constants,
    )


@njit(cache=True, parallel=True, error_model="numpy")
def step_episodes_parallel(
    motor_action,
    level_request,
    column,
    episodes,
    windows,
    has_contact_events,
    deflection_limit,
    joint_torque_limit,
    reward_weights,
    reward,
    terminated,
    truncated,
    frozen,
    joints,
    tables,
    constants,
    tiles,
):
    """:func:`step_episodes`, its rows split into ``tiles`` (1 <= tiles <= N) equal tiles run on
    numba's threads (one per thread: :func:`parallel_tiles`)."""
    n = motor_action.shape[0]
    check_levels(level_request, constants[3])
    command, truth = np.empty(n), np.empty((3, n))
    for tile in prange(tiles):
        step_rows(
            tile * n // tiles,
            (tile + 1) * n // tiles,
            motor_action,
            level_request,
            column,
            episodes,
            windows,
            has_contact_events,
            deflection_limit,
            joint_torque_limit,
            reward_weights,
            reward,
            terminated,
            truncated,
            frozen,
            command,
            truth,
            joints,
            tables,
            constants,
        )


@njit(cache=True, error_model="numpy")
def step_rows(
    lo,
    hi,
    motor_action,
    level_request,
    column,
    episodes,
    windows,
    has_contact_events,
    deflection_limit,
    joint_torque_limit,
    reward_weights,
    reward,
    terminated,
    truncated,
    frozen,
    command,
    truth,
    joints,
    tables,
    constants,
):
    """:func:`step_episodes` of the rows lo <= i < hi (levels checked), with scratch
    ``command`` (N,) and ``truth`` (3, N) of which it uses those rows."""
    lo, hi = np.uintp(lo), np.uintp(hi)  # unsigned indices (module docstring)
    step_count, max_steps, _, requested_level = episodes
    reference, motor_disturbance, load_disturbance, level_window, contact_window = windows
    torque_error_scale, effort_weight, refusal_weight, worst_step_reward = reward_weights
    state, motor_torque, switch_blocked = joints[0], joints[7], joints[8]
    torque_limit = constants[7]
    for i in range(lo, hi):
        command[i] = min(max(motor_action[i], -1.0), 1.0) * torque_limit

    advance_rows(
        lo,
        hi,
        command,
        level_request,
        motor_disturbance,
        load_disturbance,
        contact_window,
        has_contact_events,
        column,
        joints,
        tables,
        constants,
        frozen,
    )

    true_torque_rows(lo, hi, truth, joints, tables, constants)
    after = column + 1
    for i in range(lo, hi):
        if frozen[i]:  # starts its episode at the next column (Task.step_observe)
            reward[i], terminated[i], truncated[i] = 0.0, False, False
            continue
        step_count[i] += 1
        requested_level[i] = level_window[after, i]
        error = abs(truth[0, i] - reference[after, i])
        tracking = min(error * (1.0 / torque_error_scale), 1.0)
        effort = effort_weight * (motor_torque[i] * (1.0 / torque_limit)) ** 2
        r = -tracking - effort
        if switch_blocked[i]:
            r = r - refusal_weight
        finite = (
            math.isfinite(state[i, TH_M])
            and math.isfinite(state[i, W_M])
            and math.isfinite(state[i, TH_L])
            and math.isfinite(state[i, W_L])
        )
        ended = (
            abs(truth[1, i]) > deflection_limit
            or abs(truth[0, i]) > joint_torque_limit
            or not finite
        )
        terminated[i] = ended
        truncated[i] = step_count[i] >= max_steps[i] and not ended
        if ended:
            left = max(max_steps[i] - step_count[i], 0)
            r = r + worst_step_reward * left
        reward[i] = r


@njit(cache=True, error_model="numpy")
def observe_episodes(
    obs,
    column,
    requested_level,
    reference,
    reference_offsets,
    reference_columns,
    entry_columns,
    joints,
    noise,
    tables,
    constants,
):
    """:meth:`Task.observation` for every row into ``obs`` (N, size), float32 or float64.

    Writes the torque reference now (window column ``column``) and at the preview offsets
    [steps] into ``reference_columns``, and the readings of :func:`measure_joints` (Eq. M10), the
    current and the requested level and the switch progress into ``entry_columns`` = (torque,
    deflection, deflection rate, w_m, w_l, level, requested level, switch progress), the column
    indices of :class:`dvsa_gym.observation.ObservationLayout`. Returns how many rows used up
    their noise block.
    """
    return observe_rows(
        0,
        obs.shape[0],
        obs,
        column,
        requested_level,
        reference,
        reference_offsets,
        reference_columns,
        entry_columns,
        joints,
        noise,
        tables,
        constants,
    )


@njit(cache=True, parallel=True, error_model="numpy")
def observe_episodes_parallel(
    obs,
    column,
    requested_level,
    reference,
    reference_offsets,
    reference_columns,
    entry_columns,
    joints,
    noise,
    tables,
    constants,
    tiles,
):
    """:func:`observe_episodes`, its rows split into ``tiles`` tiles run on numba's threads
    (:func:`parallel_tiles`)."""
    n = obs.shape[0]
    exhausted = 0
    for tile in prange(tiles):
        exhausted += observe_rows(
            tile * n // tiles,
            (tile + 1) * n // tiles,
            obs,
            column,
            requested_level,
            reference,
            reference_offsets,
            reference_columns,
            entry_columns,
            joints,
            noise,
            tables,
            constants,
        )
    return exhausted


@njit(cache=True, error_model="numpy")
def observe_rows(
    lo,
    hi,
    obs,
    column,
    requested_level,
    reference,
    reference_offsets,
    reference_columns,
    entry_columns,
    joints,
    noise,
    tables,
    constants,
):
    """:func:`observe_episodes` of the rows lo <= i < hi; returns how many of them used up
    their noise block."""
    lo, hi = np.uintp(lo), np.uintp(hi)  # unsigned indices (module docstring)
    level, target, switch_elapsed = joints[1], joints[2], joints[3]
    switch_duration = constants[2]
    exhausted = measure_rows(lo, hi, obs, entry_columns[:5], joints, noise, tables, constants)
    level_col, requested_col, progress_col = entry_columns[5], entry_columns[6], entry_columns[7]
    for j in range(reference_offsets.shape[0]):
        source = reference[column + reference_offsets[j]]
        target_col = reference_columns[j]
        for i in range(lo, hi):
            obs[i, target_col] = source[i]
    for i in range(lo, hi):
        obs[i, level_col] = level[i]
        obs[i, requested_col] = requested_level[i]
        switching = level[i] != target[i]
        obs[i, progress_col] = switch_elapsed[i] / switch_duration if switching else 0.0
    return exhausted


@njit(cache=True, error_model="numpy")
def episode_truth(out, column, reference, joints, tables, constants):
    """The physical truth of every row into ``out`` (6, N), rows in ``task.TRUTH_KEYS`` order:
    true torque K z_1 [Nm], true deflection [rad], true stiffness of the current stage [Nm/rad]
    (:func:`true_torques`), time [s], torque reference now (window column ``column``) [Nm] and
    the applied motor torque [Nm]."""
    truth_rows(0, out.shape[1], out, column, reference, joints, tables, constants)


@njit(cache=True, error_model="numpy")
def truth_rows(lo, hi, out, column, reference, joints, tables, constants):
    """:func:`episode_truth` of the rows lo <= i < hi."""
    true_torque_rows(lo, hi, out[:3], joints, tables, constants)
    truth_rest_rows(lo, hi, out, column, reference, joints)


@njit(cache=True, error_model="numpy")
def truth_rest_rows(lo, hi, out, column, reference, joints):
    """Rows 3-5 of :func:`episode_truth` (time, reference, applied motor torque) of the rows
    lo <= i < hi."""
    lo, hi = np.uintp(lo), np.uintp(hi)  # unsigned indices (module docstring)
    motor_torque, time = joints[7], joints[9]
    for i in range(lo, hi):
        out[3, i] = time[i]
        out[4, i] = reference[column, i]
        out[5, i] = motor_torque[i]


# ------------------------------------------------------------------ batched ZOH (Eq. M4)
ZOH_STATES, ZOH_INPUTS = 4, 3
"""n and m of :func:`zoh_transitions`: the plant's state and input sizes (fixed at compile
time, so that the small loops unroll)."""
ZOH_WIDTH = ZOH_STATES + ZOH_INPUTS
PADE_THETA_7 = 9.504178996162932e-1
"""Largest 1-norm for which the degree-7 Pade approximant of exp meets double precision
(Higham 2005, Table 2.3)."""
PADE_7 = (17297280.0, 8648640.0, 1995840.0, 277200.0, 25200.0, 1512.0, 56.0, 1.0)
"""b_0 ... b_7 of the degree-7 diagonal Pade approximant of exp, p(X) = sum b_k X^k,
q(X) = p(-X)."""


@register_jitable
def _balance(F, d):
    """Scale F <- D^-1 F D in place with D = diag(d), d powers of 2 (exact in floating point),
    until the off-diagonal row and column 1-norms of F are balanced (the Parlett-Reinsch
    iteration of LAPACK's gebal, without permutations)."""
    n = ZOH_STATES
    for i in range(n):
        d[i] = 1.0
    converged = False
    while not converged:
        converged = True
        for i in range(n):
            c = 0.0
            r = 0.0
            for j in range(n):
                if j != i:
                    c += abs(F[j, i])
                    r += abs(F[i, j])
            if c == 0.0 or r == 0.0:
                continue
            g = r / 2.0
            f = 1.0
            s = c + r
            while c < g:
                f *= 2.0
                c *= 4.0
            g = r * 2.0
            while c >= g:
                f /= 2.0
                c /= 4.0
            if (c + r) / f < 0.95 * s:
                converged = False
                d[i] *= f
                for j in range(n):
                    F[i, j] /= f
                    F[j, i] *= f


@register_jitable
def _lane_product(P, Q, out):
    """out = P1 @ [Q1 | Q2] lane by lane: the top rows of the product of two augmented matrices
    [[P1, P2], [0, 0]] and [[Q1, Q2], [0, 0]] whose last m rows are zero. P, Q and out are
    (n, n + m, L): entry (i, j) of L matrices, the lanes contiguous."""
    lanes = out.shape[2]
    for i in range(ZOH_STATES):
        for j in range(ZOH_WIDTH):
            for lane in range(lanes):
                out[i, j, lane] = P[i, 0, lane] * Q[0, j, lane]
            for k in range(1, ZOH_STATES):
                for lane in range(lanes):
                    out[i, j, lane] += P[i, k, lane] * Q[k, j, lane]


@njit(cache=True, error_model="numpy")
def zoh_transitions(A, B, dt, group, out):
    """Eq. (M4) for a batch: out[r] = [A_d | B_d] with exp([[A, B], [0, 0]] dt) =
    [[A_d, B_d], [0, I]], for A (R, 4, 4), B (R, 4, 3) and out (R, 4, 7).

    The R matrices come in groups of ``group`` consecutive ones (the modes of one plant, which
    differ in K and contact only), and each group is computed on its own, so a row's result
    depends on nothing else in the batch. Per group:

    1. one exact power-of-2 diagonal similarity D^-1 M D, computed from the group's A of the
       largest 1-norm (the stiffest mode; :func:`_balance`): the plant's angles and
       velocities differ in scale by 1e4, which costs SciPy's ``expm`` ~16 squarings;
    2. the scaling 2^-s that brings the group's largest 1-norm to PADE_THETA_7, and the
       degree-7 Pade approximant r(X) = q(X)^-1 p(X) (Higham 2005), then s squarings;
       every product, the solve and the squarings use only the top n rows (the last m rows of
       the augmented matrix are zero), and q(X) is column diagonally dominant at this norm, so
       the elimination needs no pivoting;
    3. the loops run over the group's matrices innermost (SIMD lanes), in plain compiled code:
       no BLAS, so no thread pool.

    ``tests/test_dynamics.py`` checks the result against SciPy's ``expm`` to 1e-12.
    """
    rows, n, m, width = A.shape[0], ZOH_STATES, ZOH_INPUTS, ZOH_WIDTH
    if A.shape[1:] != (n, n) or B.shape[1:] != (n, m) or out.shape != (rows, n, width):
        raise ValueError("zoh_transitions takes A (R, 4, 4), B (R, 4, 3) and out (R, 4, 7)")
    if group < 1 or rows % group != 0:
        raise ValueError("zoh_transitions: R must be a multiple of group >= 1")
    b = PADE_7
    F = np.empty((n, n))
    d = np.empty(n)
    X = np.empty((n, width, group))
    X2 = np.empty((n, width, group))
    X4 = np.empty((n, width, group))
    X6 = np.empty((n, width, group))
    W = np.empty((n, width, group))
    U = np.empty((n, width, group))
    R = np.empty((n, width, group))
    Q = np.empty((n, n, group))
    factor = np.empty(group)
    column = np.empty(group)
    for first in range(0, rows, group):
        stiffest, largest = first, -1.0  # the mode whose A has the largest 1-norm
        for r in range(first, first + group):
            for j in range(n):
                total = 0.0
                for i in range(n):
                    total += abs(A[r, i, j])
                if total > largest:
                    stiffest, largest = r, total
        for i in range(n):
            for j in range(n):
                F[i, j] = A[stiffest, i, j] * dt
        _balance(F, d)
        for lane in range(group):
            r = first + lane
            for i in range(n):
                for j in range(n):
                    X[i, j, lane] = A[r, i, j] * dt * d[j] / d[i]
                for j in range(m):
                    X[i, n + j, lane] = B[r, i, j] * dt / d[i]
        norm = 0.0  # the largest 1-norm of the group's augmented matrices
        for j in range(width):
            for lane in range(group):
                column[lane] = 0.0
            for i in range(n):
                for lane in range(group):
                    column[lane] += abs(X[i, j, lane])
            for lane in range(group):
                norm = max(norm, column[lane])
        squarings = 0
        if norm > PADE_THETA_7:
            squarings = int(math.ceil(math.log2(norm / PADE_THETA_7)))
            scale = 0.5**squarings
            for i in range(n):
                for j in range(width):
                    for lane in range(group):
                        X[i, j, lane] *= scale
        _lane_product(X, X, X2)
        _lane_product(X2, X2, X4)
        _lane_product(X4, X2, X6)
        # W = b_1 I + b_3 X^2 + b_5 X^4 + b_7 X^6 and V = b_0 I + b_2 X^2 + b_4 X^4 + b_6 X^6
        # (top rows; the identity's bottom-right block is the b_1 I, b_0 I below them); U = X W.
        for i in range(n):
            for j in range(width):
                for lane in range(group):
                    W[i, j, lane] = b[3] * X2[i, j, lane] + b[5] * X4[i, j, lane]
                    W[i, j, lane] += b[7] * X6[i, j, lane]
            for lane in range(group):
                W[i, i, lane] += b[1]
        _lane_product(X, W, U)
        for i in range(n):
            for j in range(n, width):
                for lane in range(group):
                    U[i, j, lane] += b[1] * X[i, j, lane]
        # r(X) = (V - U)^-1 (V + U); both have the bottom-right block b_0 I, so its top rows are
        # Q^-1 [V1 + U1 | 2 U2] with Q = V1 - U1 (n x n), solved into R.
        for i in range(n):
            for j in range(width):
                for lane in range(group):
                    V = b[2] * X2[i, j, lane] + b[4] * X4[i, j, lane] + b[6] * X6[i, j, lane]
                    if j == i:
                        V += b[0]
                    if j < n:
                        Q[i, j, lane] = V - U[i, j, lane]
                        R[i, j, lane] = V + U[i, j, lane]
                    else:
                        R[i, j, lane] = 2.0 * U[i, j, lane]
        for k in range(n):  # Gaussian elimination, no pivoting (Q column diagonally dominant)
            for i in range(k + 1, n):
                for lane in range(group):
                    factor[lane] = Q[i, k, lane] / Q[k, k, lane]
                for j in range(k + 1, n):
                    for lane in range(group):
                        Q[i, j, lane] -= factor[lane] * Q[k, j, lane]
                for j in range(width):
                    for lane in range(group):
                        R[i, j, lane] -= factor[lane] * R[k, j, lane]
        for k in range(n - 1, -1, -1):
            for j in range(width):
                for i in range(k + 1, n):
                    for lane in range(group):
                        R[k, j, lane] -= Q[k, i, lane] * R[i, j, lane]
                for lane in range(group):
                    R[k, j, lane] /= Q[k, k, lane]
        for _ in range(squarings):  # [[E, H], [0, I]]^2 = [[E E, E H + H], [0, I]]
            _lane_product(R, R, W)
            for i in range(n):
                for j in range(width):
                    for lane in range(group):
                        R[i, j, lane] = W[i, j, lane] + (R[i, j, lane] if j >= n else 0.0)
        for lane in range(group):  # undo the similarity: A_d = D E D^-1, B_d = D H
            r = first + lane
            for i in range(n):
                for j in range(n):
                    out[r, i, j] = R[i, j, lane] * d[i] / d[j]
                for j in range(n, width):
                    out[r, i, j] = R[i, j, lane] * d[i]


# ------------------------------------------------------------------ scenario window refills
@register_jitable
def _disturbance_sum(t, i, disturbances):
    """Sum over one side's disturbances (start, end, amplitude, omega, phase), each (D, N), of
    those active on row i at t: A sin(omega t + phase) for a sine (omega != 0), A for a step."""
    start, end, amplitude, omega, phase = disturbances
    total = 0.0
    for j in range(start.shape[0]):
        if t >= start[j, i] and t < end[j, i]:
            if omega[j, i] != 0.0:
                wave = math.sin(omega[j, i] * t + phase[j, i])
                total += wave * amplitude[j, i]
            else:
                total += amplitude[j, i]
    return total


@njit(cache=True, error_model="numpy")
def fill_schedules(
    rows,
    first_column,
    window_start,
    control_period,
    levels,
    contacts,
    motor_disturbances,
    load_disturbances,
    windows,
    stop_column,
):
    """The per-step schedules of a scenario window refill, written in the window layout:
    column c of row i (``first_column`` <= c < ``stop_column``) is step ``window_start[i] + c`` at
    t = (window_start[i] + c) control_period [s]. The rules of
    :meth:`dvsa_gym.scenarios.ScenarioBatch.schedules_rows`, in the same arithmetic:

    - requested level: ``initial_level``, replaced by each request with t_request <= t (in
      time order); contact likewise with the contact events;
    - d_m and d_l [Nm]: per side the sum, in column order, of the disturbances active at t
      (t_0 <= t < t_0 + duration), each A sin(omega t + phase) (a sine, omega != 0) or A (a
      step); an inactive one adds nothing (it added A x 0).

    Args:
        rows: the rows to fill, (R,) ints.
        first_column: the first window column to fill.
        window_start: (N,) step of each row's window column 0.
        control_period: seconds per step.
        levels: (initial_level (N,), request_t (Q, N), request_level (Q, N)).
        contacts: (initial_contact (N,), event_t (E, N), event_on (E, N)).
        motor_disturbances, load_disturbances: (start, end, amplitude, omega, phase), each
            (D, N), padded with start = end = 0 (never active).
        windows: (motor (W, N), load (W, N), level (W, N), contact (W, N)) to write.
        stop_column: one past the last window column to fill (<= W).
    """
    for first in range(0, rows.shape[0], SCHEDULE_TILE):  # the tile's schedules stay in cache
        _schedule_tile(
            first,
            rows,
            first_column,
            window_start,
            control_period,
            levels,
            contacts,
            motor_disturbances,
            load_disturbances,
            windows,
            stop_column,
        )


@njit(cache=True, parallel=True, error_model="numpy")
def fill_schedules_parallel(
    rows,
    first_column,
    window_start,
    control_period,
    levels,
    contacts,
    motor_disturbances,
    load_disturbances,
    windows,
    stop_column,
):
    """:func:`fill_schedules`, its tiles of rows shared among numba's threads."""
    for tile in prange((rows.shape[0] + SCHEDULE_TILE - 1) // SCHEDULE_TILE):
        _schedule_tile(
            tile * SCHEDULE_TILE,
            rows,
            first_column,
            window_start,
            control_period,
            levels,
            contacts,
            motor_disturbances,
            load_disturbances,
            windows,
            stop_column,
        )


@njit(cache=True, error_model="numpy")
def _schedule_tile(
    first,
    rows,
    first_column,
    window_start,
    control_period,
    levels,
    contacts,
    motor_disturbances,
    load_disturbances,
    windows,
    stop_column,
):
    """The rows ``rows[first:first + SCHEDULE_TILE]`` of :func:`fill_schedules`, row by row (the
    tile's columns, SCHEDULE_TILE x 8 bytes each, stay in cache): each row walks its level
    requests and contact events in time order with one pointer each, and a side none of whose
    disturbances is active in these columns is written as the zeros the sum would give."""
    initial_level, request_t, request_level = levels
    initial_contact, event_t, event_on = contacts
    motor_window, load_window, level_window, contact_window = windows
    stop = min(stop_column, level_window.shape[0])
    for r in range(first, min(first + SCHEDULE_TILE, rows.shape[0])):
        i = rows[r]
        level, request = initial_level[i], 0
        on, event = initial_contact[i], 0
        first_t = (window_start[i] + first_column) * control_period
        last_t = (window_start[i] + stop - 1) * control_period
        motor_active = _any_active(first_t, last_t, i, motor_disturbances)
        load_active = _any_active(first_t, last_t, i, load_disturbances)
        for c in range(first_column, stop):
            t = (window_start[i] + c) * control_period
            # the last request (event) with t_request <= t: in time order, padded with inf
            while request < request_t.shape[0] and t >= request_t[request, i]:
                level = request_level[request, i]
                request += 1
            level_window[c, i] = level
            while event < event_t.shape[0] and t >= event_t[event, i]:
                on = event_on[event, i]
                event += 1
            contact_window[c, i] = on
            d_m = _disturbance_sum(t, i, motor_disturbances) if motor_active else 0.0
            d_l = _disturbance_sum(t, i, load_disturbances) if load_active else 0.0
            motor_window[c, i] = d_m
            load_window[c, i] = d_l


@register_jitable
def _any_active(first_t, last_t, i, disturbances):
    """Whether any of one side's disturbances (start, end, ...) of row i is active somewhere
    in [first_t, last_t] (start <= last_t and end > first_t)."""
    start, end = disturbances[0], disturbances[1]
    for j in range(start.shape[0]):
        if start[j, i] <= last_t and end[j, i] > first_t:
            return True
    return False


@njit(cache=True, error_model="numpy")
def fill_reference(
    rows,
    first_column,
    window_start,
    control_period,
    piece_start,
    coefficients,
    window,
    stop_column,
):
    """The torque reference of a window refill, Eq. (S5), written in the window layout:
    column c of row i (``first_column`` <= c < ``stop_column``, at most W) is r(t) at
    t = (window_start[i] + c) control_period [s].

    The piece at t is the number of piece starts <= t (``piece_start`` (P + 1, N), strictly
    increasing, padded with inf; ``coefficients`` (6, N, P + 1) = (a_0, a_1, A, b_0, b_1,
    b_2), column 0 the zero reference before the first piece), and
    r = a_0 + A sin(b_0 + t (b_1 + b_2 t)) + a_1 t, in the arithmetic of
    :meth:`dvsa_gym.scenarios.ScenarioBatch.reference_rows`: the wave only where A != 0, the
    sweep only where b_2 != 0 and the slope only where a_1 != 0 (it adds them as exact zeros
    elsewhere).
    """
    for first in range(0, rows.shape[0], SCHEDULE_TILE):
        _reference_tile(
            first,
            rows,
            first_column,
            window_start,
            control_period,
            piece_start,
            coefficients,
            window,
            stop_column,
        )


@njit(cache=True, parallel=True, error_model="numpy")
def fill_reference_parallel(
    rows,
    first_column,
    window_start,
    control_period,
    piece_start,
    coefficients,
    window,
    stop_column,
):
    """:func:`fill_reference`, its tiles of rows shared among numba's threads."""
    for tile in prange((rows.shape[0] + SCHEDULE_TILE - 1) // SCHEDULE_TILE):
        _reference_tile(
            tile * SCHEDULE_TILE,
            rows,
            first_column,
            window_start,
            control_period,
            piece_start,
            coefficients,
            window,
            stop_column,
        )


@njit(cache=True, error_model="numpy")
def _reference_tile(
    first,
    rows,
    first_column,
    window_start,
    control_period,
    piece_start,
    coefficients,
    window,
    stop_column,
):
    """The rows ``rows[first:first + SCHEDULE_TILE]`` of :func:`fill_reference`, row by row,
    each walking its piece starts in time order with one pointer."""
    a0, a1, A, b0, b1, b2 = (
        coefficients[0],
        coefficients[1],
        coefficients[2],
        coefficients[3],
        coefficients[4],
        coefficients[5],
    )
    starts = piece_start.shape[0]
    stop = min(stop_column, window.shape[0])
    for r in range(first, min(first + SCHEDULE_TILE, rows.shape[0])):
        i = rows[r]
        k = 0  # the number of piece starts <= t (strictly increasing, padded with inf)
        for c in range(first_column, stop):
            t = (window_start[i] + c) * control_period
            while k < starts and piece_start[k, i] <= t:
                k += 1
            if A[i, k] != 0.0:
                if b2[i, k] != 0.0:
                    x = b2[i, k] * t
                    x += b1[i, k]
                    x *= t
                else:
                    x = b1[i, k] * t
                x += b0[i, k]
                x = math.sin(x)
                x *= A[i, k]
                x += a0[i, k]
            else:
                x = a0[i, k]
            if a1[i, k] != 0.0:
                x += a1[i, k] * t
            window[c, i] = x


@njit(cache=True, error_model="numpy")
def step_observe_episodes(
    motor_action,
    level_request,
    column,
    episodes,
    windows,
    has_contact_events,
    deflection_limit,
    joint_torque_limit,
    reward_weights,
    reward,
    terminated,
    truncated,
    frozen,
    obs,
    reference_offsets,
    reference_columns,
    entry_columns,
    truth,
    joints,
    noise,
    tables,
    constants,
):
    """:func:`step_episodes` at window column ``column``, then :func:`observe_episodes` into
    ``obs`` and :func:`episode_truth` into ``truth`` at ``column + 1``: one compiled call for
    the single env's step (the caller refills used-up noise blocks first and makes sure that
    no window refill falls between them). Returns how many rows used up their noise block."""
    n = motor_action.shape[0]
    check_levels(level_request, constants[3])
    command = np.empty(n)
    return step_observe_rows(
        0,
        n,
        motor_action,
        level_request,
        column,
        episodes,
        windows,
        has_contact_events,
        deflection_limit,
        joint_torque_limit,
        reward_weights,
        reward,
        terminated,
        truncated,
        frozen,
        obs,
        reference_offsets,
        reference_columns,
        entry_columns,
        truth,
        command,
        joints,
        noise,
        tables,
        constants,
    )


@njit(cache=True, parallel=True, error_model="numpy")
def step_observe_episodes_parallel(
    motor_action,
    level_request,
    column,
    episodes,
    windows,
    has_contact_events,
    deflection_limit,
    joint_torque_limit,
    reward_weights,
    reward,
    terminated,
    truncated,
    frozen,
    obs,
    reference_offsets,
    reference_columns,
    entry_columns,
    truth,
    joints,
    noise,
    tables,
    constants,
    tiles,
):
    """:func:`step_observe_episodes`, its rows split into ``tiles`` tiles run on numba's threads
    (:func:`parallel_tiles`): step, observation and truth of a tile run together, so that its
    rows stay in one core's cache."""
    n = motor_action.shape[0]
    check_levels(level_request, constants[3])
    command = np.empty(n)
    exhausted = 0
    for tile in prange(tiles):
        exhausted += step_observe_rows(
            tile * n // tiles,
            (tile + 1) * n // tiles,
            motor_action,
            level_request,
            column,
            episodes,
            windows,
            has_contact_events,
            deflection_limit,
            joint_torque_limit,
            reward_weights,
            reward,
            terminated,
            truncated,
            frozen,
            obs,
            reference_offsets,
            reference_columns,
            entry_columns,
            truth,
            command,
            joints,
            noise,
            tables,
            constants,
        )
    return exhausted


@njit(cache=True, error_model="numpy")
def step_observe_rows(
    lo,
    hi,
    motor_action,
    level_request,
    column,
    episodes,
    windows,
    has_contact_events,
    deflection_limit,
    joint_torque_limit,
    reward_weights,
    reward,
    terminated,
    truncated,
    frozen,
    obs,
    reference_offsets,
    reference_columns,
    entry_columns,
    truth,
    command,
    joints,
    noise,
    tables,
    constants,
):
    """:func:`step_observe_episodes` of the rows lo <= i < hi (levels checked), with the
    scratch ``command`` of :func:`step_rows`; returns how many of them used up their noise
    block. The true torque, deflection and stiffness that the reward is computed from go
    straight to ``truth[:3]``: the observation does not move the joints, so they are the truth
    at ``column + 1`` too."""
    step_rows(
        lo,
        hi,
        motor_action,
        level_request,
        column,
        episodes,
        windows,
        has_contact_events,
        deflection_limit,
        joint_torque_limit,
        reward_weights,
        reward,
        terminated,
        truncated,
        frozen,
        command,
        truth[:3],
        joints,
        tables,
        constants,
    )
    exhausted = observe_rows(
        lo,
        hi,
        obs,
        column + 1,
        episodes[3],
        windows[0],
        reference_offsets,
        reference_columns,
        entry_columns,
        joints,
        noise,
        tables,
        constants,
    )
    truth_rest_rows(lo, hi, truth, column + 1, windows[0], joints)
    return exhausted


# ------------------------------------------------------------------ resets
@njit(cache=True, error_model="numpy")
def reset_joint_rows(rows, level, contact, joints, noise_left):
    """:meth:`dvsa_gym.simulator.Simulator.reset` of the joints ``rows`` (R,): at rest,
    undeflected, idle at ``level`` (R,) with contact ``contact`` (R,), no switch, delayed
    command, applied torque or time, and a fresh noise block due at the next reading."""
    (state, joint_level, target, switch_elapsed, in_contact, contact_angle, pending_command,
     motor_torque, switch_blocked, time) = joints  # fmt: skip
    for r in range(rows.shape[0]):
        i = rows[r]
        for k in range(state.shape[1]):
            state[i, k] = 0.0
        joint_level[i] = level[r]
        target[i] = level[r]
        in_contact[i] = contact[r]
        switch_elapsed[i] = 0.0
        contact_angle[i] = 0.0
        pending_command[i] = 0.0
        motor_torque[i] = 0.0
        time[i] = 0.0
        switch_blocked[i] = False
        noise_left[i] = 0


@njit(cache=True, error_model="numpy")
def start_episode_rows(rows, column, duration, initial_level, control_period, episodes):
    """New episodes in ``rows`` (R,), at window column ``column`` of the shared grid: in
    ``episodes`` = (step_count, max_steps, window_start, requested_level), step 0, max_steps =
    max(1, rint(duration / T)) of the scenario's ``duration`` (N,) [s], window column 0 at step
    -``column``, and the requested level the scenario's ``initial_level`` (N,)."""
    step_count, max_steps, window_start, requested_level = episodes
    for r in range(rows.shape[0]):
        i = rows[r]
        step_count[i] = 0
        max_steps[i] = max(1.0, np.rint(duration[i] / control_period))
        window_start[i] = -column
        requested_level[i] = initial_level[i]


@njit(cache=True, error_model="numpy")
def restart_rows(rows, column, states, generator, batch, joints, noise_left, episodes, windows,
                 grid):  # fmt: skip
    """A partial reset of a task whose scenarios are generated, in one call: the new episodes
    of ``rows`` (R,) start at window column ``column``, with the numbers of
    :meth:`dvsa_gym.task.Task.reset` (a test compares the two).

    1. Each row draws its scenario's uniforms from its PCG64 state (``states`` (N, 4),
       :func:`dvsa_gym.generators.random_rows`) and the generator turns them into scenario
       table rows (:func:`dvsa_gym.scenarios.kernels.draw_rows`, ``generator`` = (num_levels,
       duration, constants, envelope, table width)).
    2. The table rows are stored and written into the batch arrays
       (:func:`dvsa_gym.scenarios.kernels.write_rows`; ``batch`` = (table (N, width), caps,
       header, piece starts, coefficients, requests, events, sides, flags)).
    3. The joints are reset at the scenarios' initial level and contact
       (:func:`reset_joint_rows`).
    4. The episodes start (:func:`start_episode_rows`).
    5. The window columns ``column`` up to the frontier are sampled (:func:`fill_reference`,
       to the preview beyond, and :func:`fill_schedules`; ``grid`` = (control period T [s],
       frontier, preview columns)).
    """
    num_levels, duration, constants, envelope, width = generator
    table, caps, header, piece_start, coefficients, requests, events, sides, flags = batch
    window_start = episodes[2]
    control_period, frontier, preview_columns = grid
    initial_duration, initial_level, initial_contact = header
    n = rows.shape[0]
    uniforms = np.empty((n, scenario_kernels.UNIFORMS))
    generators.random_rows(states, rows, uniforms)
    drawn = np.empty((n, width))
    scenario_kernels.draw_rows(uniforms, num_levels, duration, constants, envelope, drawn)
    for r in range(n):
        table[rows[r]] = drawn[r]
    scenario_kernels.write_rows(
        rows, drawn, caps, header, piece_start, coefficients, requests, events, sides, flags
    )
    level, contact = np.empty(n, dtype=np.intp), np.empty(n, dtype=np.bool_)
    for r in range(n):
        level[r], contact[r] = initial_level[rows[r]], initial_contact[rows[r]]
    reset_joint_rows(rows, level, contact, joints, noise_left)
    start_episode_rows(rows, column, initial_duration, initial_level, control_period, episodes)
    fill_reference(rows, column, window_start, control_period, piece_start, coefficients,
                   windows[0], frontier + preview_columns)  # fmt: skip
    fill_schedules(
        rows,
        column,
        window_start,
        control_period,
        (initial_level, requests[0], requests[1]),
        (initial_contact, events[0], events[1]),
        sides[0],
        sides[1],
        (windows[1], windows[2], windows[3], windows[4]),
        frontier,
    )
