"""Specifications of the classical controllers (agents/), checked on the bare model.

The floors (docs/controllers.md, "Requirements") are asserted with margins on the nominal,
ideal model for a 1 Nm step at each of the four levels at 10 kHz:

- DRC: 2 % settling within 50 ms, overshoot < 1 %;
- gain scheduling: 2 % settling within 20 ms, overshoot <= 2 %;
- no controller saturates the motor (|u| < 0.5 Nm).
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from agents import CONTROLLER_NAMES, make_controller
from agents.classical.controller import SWITCH, TRACK
from agents.classical.drc import DRC, UncertaintySet, theta_bounds
from agents.classical.pid import PID, PIDGains
from agents.classical.prefilter import SETTLING_FACTOR, ReferencePrefilter
from agents.classical.rollout import simulate, step_metrics
from agents.classical.verification import mismatch_plants
from dvsa_gym import dynamics
from dvsa_gym.observation import ObservationLayout
from dvsa_gym.params import DVSAParams, NonIdealities
from dvsa_gym.simulator import Simulator

PARAMS = DVSAParams()
DT = 1e-4
LEVELS = np.arange(PARAMS.num_levels)
STEP_DURATION = 0.15
"""Long enough for the one-gain-set PID (about 80 ms) to settle."""


@pytest.fixture(scope="module")
def step_runs() -> dict:
    """1 Nm step at every level for every controller: rows 0-3 on the nominal ideal model,
    rows 4-7 with ``NonIdealities.realistic()``."""
    runs = {}
    for name in CONTROLLER_NAMES:
        controller = make_controller(name, PARAMS, DT)
        sims = [
            Simulator(PARAMS, NonIdealities.ideal(), DT, num_envs=LEVELS.size),
            Simulator(PARAMS, NonIdealities.realistic(), DT, num_envs=LEVELS.size),
        ]
        traj = simulate(
            controller,
            sims,
            1.0,
            round(STEP_DURATION / DT),
            initial_level=np.tile(LEVELS, 2),
            rng=np.random.default_rng(7),
        )
        runs[name] = traj
    return runs


@pytest.fixture(scope="module")
def nominal_steps(step_runs) -> dict:
    """Step metrics of the nominal ideal rows."""
    out = {}
    for name, traj in step_runs.items():
        m = step_metrics(traj, 1.0)
        out[name] = type(m)(**{k: v[: LEVELS.size] for k, v in vars(m).items()})
    return out


# ----------------------------------------------------------------------------- floors
def test_drc_settles_within_50_ms_without_overshoot(nominal_steps):
    for name in ("drc", "drc-i"):
        m = nominal_steps[name]
        assert np.all(m.settling_time < 0.040), (name, m.settling_time)
        assert np.all(m.overshoot < 0.005), (name, m.overshoot)


def test_gain_scheduling_settles_within_20_ms_with_at_most_2_percent_overshoot(nominal_steps):
    m = nominal_steps["gs"]
    assert np.all(m.settling_time < 0.015), m.settling_time
    assert np.all(m.overshoot < 0.015), m.overshoot


@pytest.mark.parametrize("name", CONTROLLER_NAMES)
def test_one_nm_step_does_not_saturate_the_motor(nominal_steps, name):
    assert np.all(nominal_steps[name].peak_motor_torque < 0.9 * PARAMS.motor_torque_limit)


@pytest.mark.parametrize("name", CONTROLLER_NAMES)
def test_step_response_reaches_the_reference(nominal_steps, name):
    assert np.all(nominal_steps[name].final_error < 0.02)


# ----------------------------------------------------------------------------- paper claims
def test_gain_scheduling_settles_faster_than_pid_at_the_lowest_level(nominal_steps):
    assert nominal_steps["gs"].settling_time[0] < 0.5 * nominal_steps["pid"].settling_time[0]


def test_drc_has_no_overshoot_at_any_level(nominal_steps):
    assert np.all(nominal_steps["drc"].overshoot < 0.003)


def test_one_pid_gain_set_is_slower_than_gain_scheduling_at_every_level(nominal_steps):
    """The designed single set stays stable at all levels (with the one-period delay) only by
    being slow; see docs/controllers.md, "What the paper's claims become"."""
    assert np.all(nominal_steps["pid"].settling_time > 3 * nominal_steps["gs"].settling_time)


def test_pid_gains_tuned_for_the_lowest_level_overshoot_at_the_next():
    """Fixed gains fail at another stiffness (paper Sec. 5.1): the gain-scheduled set of
    level 0, used unchanged at level 1, overshoots by more than 10 %."""
    gs = make_controller("gs", PARAMS, DT)
    controller = PID(PARAMS, DT, gs.level_gains[0])
    sim = Simulator(PARAMS, NonIdealities.ideal(), DT, num_envs=1)
    m = step_metrics(simulate(controller, sim, 1.0, 400, initial_level=1))
    assert m.overshoot[0] > 0.10


# ----------------------------------------------------------------------------- robustness
@pytest.mark.parametrize("name", CONTROLLER_NAMES)
def test_realistic_nonidealities_do_not_destabilize(step_runs, name):
    traj = step_runs[name]
    real = slice(LEVELS.size, None)
    late = traj.time > 0.1
    torque = traj.torque[:, real]
    assert np.all(np.isfinite(torque))
    assert np.all(np.abs(traj.deflection[:, real]) < PARAMS.deflection_limit)
    # Sensor noise (0.07 Nm at the stiffest level) and, for plain DRC, Coulomb friction
    # (docs/controllers.md) limit the accuracy, but every loop stays near the reference.
    assert np.all(np.abs(torque[late] - 1.0) < 0.3), np.abs(torque[late] - 1).max(0)
    assert np.all(np.abs(traj.motor_command[late][:, real]) < PARAMS.motor_torque_limit)


def test_drc_i_meets_its_aim_under_single_parameter_mismatch():
    """+/- 30 % on one of J_m, J_l, B_m, B_l at every level (controller nominal): stable,
    overshoot <= 5 %, final error within 2 %."""
    cases = mismatch_plants(PARAMS, 0.3)
    sims = [Simulator(q, NonIdealities.ideal(), DT, num_envs=LEVELS.size) for _, q in cases]
    controller = make_controller("drc-i", PARAMS, DT)
    traj = simulate(controller, sims, 1.0, 1000, initial_level=np.tile(LEVELS, len(cases)))
    m = step_metrics(traj, 1.0)
    assert np.all(m.overshoot <= 0.05), m.overshoot.max()
    assert np.all(m.final_error <= 0.02), m.final_error.max()
    assert np.all(m.tail_error <= 0.02)


def test_seeded_realistic_rollouts_are_identical():
    def rollout(seed: int):
        sim = Simulator(PARAMS, NonIdealities.realistic(param_randomization=0.3), DT, num_envs=1)
        controller = make_controller("gs", PARAMS, DT)
        return simulate(controller, sim, 1.0, 200, rng=np.random.default_rng(seed))

    first, second, other = rollout(5), rollout(5), rollout(6)
    np.testing.assert_array_equal(first.torque, second.torque)
    np.testing.assert_array_equal(first.motor_command, second.motor_command)
    assert not np.array_equal(first.torque, other.torque)


# ----------------------------------------------------------------------------- switching
SWITCH_START = np.array([0, 3, 1])
SWITCH_GOAL = np.array([3, 0, 3])
"""Row 0 is loaded at the soft level (1 Nm = 5.6 x the threshold deflection): must unload.
Rows 1, 2 carry 1 Nm at a stiff level (deflection far below the threshold): switch at once."""


@pytest.fixture(scope="module")
def switch_runs() -> dict:
    runs = {}
    for name in CONTROLLER_NAMES:
        controller = make_controller(name, PARAMS, DT)
        sim = Simulator(PARAMS, NonIdealities.ideal(), DT, num_envs=3)
        traj = simulate(
            controller,
            sim,
            1.0,
            2200,
            initial_level=SWITCH_START,
            requested_level=lambda t: np.where(t >= 0.05, SWITCH_GOAL, SWITCH_START),
        )
        runs[name] = (controller, traj)
    return runs


@pytest.mark.parametrize("name", CONTROLLER_NAMES)
def test_loaded_switch_unloads_first_and_is_never_refused(switch_runs, name):
    controller, traj = switch_runs[name]
    assert not traj.switch_blocked.any()
    np.testing.assert_array_equal(controller.unload_events, [1, 0, 0])
    np.testing.assert_array_equal(controller.switch_events, [1, 1, 1])
    np.testing.assert_array_equal(traj.level[-1], SWITCH_GOAL)
    assert np.all(controller.phase == TRACK)
    # The unloaded row really was at ~0 Nm when its switch started.
    started = np.argmax(traj.level_request[:, 0] == SWITCH_GOAL[0])
    threshold = PARAMS.switch_deflection_threshold
    assert abs(traj.deflection[started, 0]) < threshold


@pytest.mark.parametrize("name", ("gs", "drc", "drc-i"))
def test_reference_is_resumed_after_the_switch(switch_runs, name):
    _, traj = switch_runs[name]
    late = traj.time > 0.2
    assert np.all(np.abs(traj.torque[late] - 1.0) < 0.02)


def test_request_is_held_back_while_loaded():
    """An observation with a pending request and a large deflection gives no level request."""
    controller = make_controller("gs", PARAMS, DT)
    L = controller.layout
    obs = np.zeros((1, L.size))
    obs[0, L.deflection] = 5 * PARAMS.switch_deflection_threshold
    obs[0, L.torque] = obs[0, L.deflection] * PARAMS.level_stiffness[0]
    obs[0, L.requested_level] = 2
    for _ in range(3):
        _, level = controller.act(obs)
        assert level[0] == 0
    assert controller.unload_events[0] == 1
    obs[0, L.deflection] = obs[0, L.torque] = 0.0
    _, level = controller.act(obs)
    assert level[0] == 2 and controller.phase[0] == SWITCH


@pytest.mark.parametrize("name", ("pid", "gs", "drc-i"))
def test_transfer_across_a_switch_is_bumpless(name):
    """A constant 0.02 Nm motor disturbance is held by the integral terms (kept in motor-torque
    units); the switch 1 -> 3 changes every scheduled gain without a jump in u."""
    controller = make_controller(name, PARAMS, DT)
    sim = Simulator(PARAMS, NonIdealities.ideal(), DT, num_envs=1)
    traj = simulate(
        controller,
        sim,
        0.0,
        1700,
        initial_level=1,
        requested_level=lambda t: np.where(t >= 0.06, 3, 1),
        motor_disturbance=0.02,
    )
    assert traj.level[-1, 0] == 3
    du = np.abs(np.diff(traj.motor_command[:, 0]))
    during = (traj.time[1:] > 0.06) & (traj.time[1:] < 0.17)
    assert du[during].max() < 5e-3


# ----------------------------------------------------------------------------- interface
def test_nan_observation_raises_value_error_naming_the_entry():
    controller = make_controller("drc", PARAMS, DT)
    layout = controller.layout
    obs = np.zeros((2, layout.size))
    obs[1, layout.load_velocity] = np.nan
    with pytest.raises(ValueError, match="load_velocity"):
        controller.act(obs)
    obs[1, layout.load_velocity] = 0.0
    obs[0, 2] = np.inf
    with pytest.raises(ValueError, match=r"torque_ref\(t\+2 ms\)"):
        controller.predict(obs[0])


@pytest.mark.parametrize("name", CONTROLLER_NAMES)
def test_outputs_are_finite_and_within_the_limit_for_extreme_observations(name):
    controller = make_controller(name, PARAMS, DT)
    layout = controller.layout
    rng = np.random.default_rng(3)
    obs = rng.normal(scale=1e6, size=(64, layout.size))
    obs[:, layout.stiffness_level] = rng.integers(0, 4, 64)
    obs[:, layout.requested_level] = rng.integers(0, 4, 64)
    obs[:, layout.switch_progress] = rng.uniform(0, 1, 64) * (rng.random(64) < 0.5)
    for _ in range(20):
        motor, level = controller.act(obs)
        assert np.all(np.isfinite(motor))
        assert np.all(np.abs(motor) <= PARAMS.motor_torque_limit)
        assert np.all((level >= 0) & (level < PARAMS.num_levels))


def test_level_outside_the_range_raises():
    controller = make_controller("pid", PARAMS, DT)
    obs = np.zeros(controller.layout.size)
    obs[controller.layout.requested_level] = 7
    with pytest.raises(ValueError, match="requested_level"):
        controller.predict(obs)


def test_predict_gives_the_env_action_in_sb3_shape():
    controller = make_controller("gs", PARAMS, DT)
    size = controller.layout.size
    action, state = controller.predict(np.zeros((5, size)), episode_start=np.ones(5, bool))
    assert state is None
    assert action["motor"].shape == (5, 1) and action["motor"].dtype == np.float32
    assert action["stiffness"].shape == (5,) and action["stiffness"].dtype == np.int64
    single, _ = controller.predict(np.zeros(size))
    assert single["motor"].shape == (1,) and np.ndim(single["stiffness"]) == 0
    obs = np.zeros((1, size))
    obs[0, 0] = 100.0  # a huge reference: the normalized command is clipped
    for _ in range(50):
        action, _ = controller.predict(obs)
    assert np.all(np.abs(action["motor"]) <= 1.0)


def test_episode_start_resets_only_those_rows():
    controller = make_controller("pid", PARAMS, DT)
    obs = np.zeros((2, controller.layout.size))
    obs[:, 0] = 1.0
    for _ in range(100):
        controller.predict(obs)
    assert np.all(controller.integral != 0)
    controller.predict(obs, episode_start=np.array([True, False]))
    # Row 0 restarted (integral of one period only), row 1 kept integrating.
    assert abs(controller.integral[0]) < abs(controller.integral[1]) / 50


@pytest.mark.parametrize("name", CONTROLLER_NAMES)
def test_act_rows_advances_only_those_rows(name):
    """``act_rows`` gives the selected rows the period ``act`` would, and leaves every other
    row's state as it was: the next period of those rows is as if the call had not happened."""
    rng = np.random.default_rng(3)
    layout = ObservationLayout()
    readings = [rng.normal(0.0, 0.3, (3, layout.size)) for _ in range(60)]
    for obs in readings:
        obs[:, layout.stiffness_level] = obs[:, layout.requested_level] = 1.0
        obs[:, layout.switch_progress] = 0.0
    plain, partial = (make_controller(name, PARAMS, DT) for _ in range(2))
    for c in (plain, partial):
        c.reset(3)
        for obs in readings[:40]:
            c.act(obs)
    rows = np.array([False, True, False])
    partial.reset_rows(rows)
    partial.act_rows(readings[40], rows)
    for obs in readings[41:]:
        expected, _ = plain.act(obs)
        got, _ = partial.act(obs)
        np.testing.assert_array_equal(got[~rows], expected[~rows])
    fresh = make_controller(name, PARAMS, DT)
    fresh.reset(1)
    for obs in readings[40:]:
        alone, _ = fresh.act(obs[1:2])
    np.testing.assert_allclose(got[1], alone[0], rtol=1e-12, atol=1e-15)


def test_unknown_controller_name_lists_the_choices():
    with pytest.raises(ValueError, match="pid.*gs.*drc.*drc-i"):
        make_controller("lqr", PARAMS, DT)


def test_custom_preview_layout_is_respected():
    layout = ObservationLayout(preview_times=(0.001,))
    controller = make_controller("drc", PARAMS, DT, layout=layout)
    with pytest.raises(ValueError, match=f"shape \\(N, {layout.size}\\)"):
        controller.act(np.zeros((1, ObservationLayout().size)))
    motor, _ = controller.act(np.zeros((1, layout.size)))
    assert motor.shape == (1,)


# ----------------------------------------------------------------------------- building blocks
def test_prefilter_step_matches_the_closed_form():
    """Eq. (C1): y(t) = r (1 - (1 + w t) e^{-w t}) for a step r from rest."""
    w, steps = 500.0, 200
    f = ReferencePrefilter(DT, 1)
    f.reset(np.zeros(1))
    y = []
    for _ in range(steps):
        f.step(np.ones(1), w)
        y.append(f.target[0])
    t = DT * np.arange(1, steps + 1)
    np.testing.assert_allclose(y, 1 - (1 + w * t) * np.exp(-w * t), atol=1e-12)
    assert abs((1 + SETTLING_FACTOR) * np.exp(-SETTLING_FACTOR) - 0.02) < 1e-5


def test_drc_model_compensation_cancels_the_strict_feedback_dynamics():
    """With a zero target and k_1 = k_2 = 0, Eq. (C6) reduces to u_a = theta_1 z_1 +
    theta_2 z_2 - theta_3 w_l, so Eq. (M5) (dvsa_gym.dynamics, free motion, no disturbance)
    predicts z_2' = 0: the model part of DRC is the exact inverse of the nominal model."""
    gains = make_controller("drc", PARAMS, DT).level_gains
    zero = [dataclasses.replace(g, k1=0.0, k2=0.0) for g in gains]
    controller = DRC(PARAMS, DT, zero, UncertaintySet(disturbance_bound=0.0, fraction=0.0))
    rng = np.random.default_rng(0)
    n = 8
    state = rng.normal(size=(n, 4)) * [0.1, 10.0, 0.1, 1.0]
    level = rng.integers(0, 4, n)
    K = np.asarray(PARAMS.level_stiffness)[level]
    layout = controller.layout
    obs = np.zeros((n, layout.size))
    obs[:, layout.deflection] = dynamics.deflection(state, PARAMS.gear_ratio)
    obs[:, layout.torque] = K * obs[:, layout.deflection]
    obs[:, layout.deflection_rate] = dynamics.deflection_rate(state, PARAMS.gear_ratio)
    obs[:, layout.motor_velocity] = state[:, 1]
    obs[:, layout.load_velocity] = state[:, 3]
    obs[:, layout.stiffness_level] = obs[:, layout.requested_level] = level
    controller.reset(n)
    controller._started[:] = True  # keep the prefilter at a zero target
    controller.motor_torque_limit = np.inf
    u, _ = controller.act(obs)
    inputs = np.zeros((n, 3))
    inputs[:, 0] = u
    accel = dynamics.strict_feedback_deflection_acceleration(state, inputs, PARAMS, K, False)
    theta_0 = PARAMS.gear_ratio * PARAMS.motor_inertia
    np.testing.assert_allclose(accel, 0.0, atol=1e-9 * np.abs(u).max() / theta_0)


def test_theta_bounds_enclose_the_nominal_coefficients():
    lo, hi = theta_bounds(PARAMS, 0.3)
    nominal = dynamics.strict_feedback_coefficients(PARAMS, 1.0, False).as_array()
    assert np.all(lo <= nominal) and np.all(nominal <= hi)
    assert np.all(hi[:4] > lo[:4])


def test_pid_gains_can_be_given_directly():
    controller = PID(PARAMS, DT, PIDGains(kp=0.1, ki=10.0, kd=0.0, prefilter_bandwidth=100.0))
    motor, level = controller.act(np.zeros((3, controller.layout.size)))
    assert motor.shape == (3,) and np.all(level == 0)
