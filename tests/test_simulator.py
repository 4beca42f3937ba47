"""Specification of the stiffness-switch mechanism and the non-idealities."""

import dataclasses

import numpy as np
import pytest

from dvsa_gym import dynamics
from dvsa_gym.params import NonIdealities, preset
from dvsa_gym.simulator import Simulator

PAPER = preset("paper")
DT = 1e-4


def make_sim(nonidealities=None, n=1, level=0):
    sim = Simulator(PAPER, nonidealities or NonIdealities.ideal(), DT, num_envs=n)
    rngs = [np.random.default_rng(i) for i in range(n)]
    sim.reset(rngs, initial_level=level)
    return sim, rngs


def test_switch_is_accepted_near_zero_deflection_and_takes_switch_duration():
    sim, _ = make_sim()
    sim.step(np.zeros(1), np.array([3]))
    assert not sim.switch_blocked[0] and sim.switching[0]
    stiffness = [sim.stiffness[0]]
    steps = 1
    while sim.switching[0]:
        sim.step(np.zeros(1), np.array([3]))
        stiffness.append(sim.stiffness[0])
        steps += 1
    assert steps * DT == pytest.approx(PAPER.switch_duration, abs=1.5 * DT)
    assert sim.level[0] == 3
    assert np.all(np.diff(stiffness) >= 0)  # moves monotonically from K_0 to K_3
    assert stiffness[-1] == pytest.approx(PAPER.level_stiffness[3])


def test_switch_is_refused_under_load():
    sim, _ = make_sim()
    sim.state[0, 0] = 2 * PAPER.switch_deflection_threshold * PAPER.gear_ratio
    assert abs(sim.deflection[0]) > PAPER.switch_deflection_threshold
    sim.step(np.zeros(1), np.array([2]))
    assert sim.switch_blocked[0]
    assert not sim.switching[0] and sim.level[0] == 0


def test_refused_request_is_retried_once_the_joint_is_unloaded():
    sim, _ = make_sim()
    sim.state[0, 0] = 2 * PAPER.switch_deflection_threshold * PAPER.gear_ratio
    sim.step(np.zeros(1), np.array([2]))
    assert sim.switch_blocked[0]
    sim.state[0, :] = 0.0
    sim.step(np.zeros(1), np.array([2]))
    assert not sim.switch_blocked[0] and sim.switching[0]


def test_requests_during_a_switch_are_ignored_until_it_ends():
    sim, _ = make_sim()
    sim.step(np.zeros(1), np.array([3]))
    sim.step(np.zeros(1), np.array([1]))
    assert sim.target[0] == 3


def test_actuation_delay_applies_command_one_period_late():
    ni = dataclasses.replace(NonIdealities.ideal(), actuation_delay=True)
    sim, _ = make_sim(ni)
    sim.step(np.array([0.1]), np.array([0]))
    assert sim.motor_torque[0] == 0.0
    sim.step(np.array([0.2]), np.array([0]))
    assert sim.motor_torque[0] == pytest.approx(0.1)


def test_motor_saturation_follows_torque_speed_envelope():
    ni = dataclasses.replace(NonIdealities.ideal(), motor_saturation=True)
    sim, _ = make_sim(ni)
    sim.step(np.array([5.0]), np.array([0]))
    assert sim.motor_torque[0] == pytest.approx(PAPER.motor_torque_limit)
    sim.state[0, 1] = 0.5 * PAPER.motor_no_load_speed
    sim.step(np.array([5.0]), np.array([0]))
    assert sim.motor_torque[0] == pytest.approx(0.5 * PAPER.motor_torque_limit, rel=1e-3)
    sim.step(np.array([-5.0]), np.array([0]))  # braking keeps the full limit
    assert sim.motor_torque[0] == pytest.approx(-PAPER.motor_torque_limit)


def test_measured_torque_is_quantized_and_noisy_when_realistic():
    sim, rngs = make_sim(NonIdealities.realistic(), level=3)
    readings = np.array([sim.measure(rngs).deflection[0] for _ in range(200)])
    q = NonIdealities.realistic().deflection_resolution
    np.testing.assert_allclose(readings / q, np.round(readings / q), atol=1e-6)
    assert readings.std() > 0


def test_parameter_randomization_is_seeded_and_bounded():
    ni = NonIdealities.realistic(param_randomization=0.3)
    a, _ = make_sim(ni, n=3)
    b, _ = make_sim(ni, n=3)
    for pa, pb in zip(a.true_params, b.true_params, strict=True):
        assert pa == pb
        assert 0.7 <= pa.motor_inertia / PAPER.motor_inertia <= 1.3
    assert a.true_params[0] != a.true_params[1]


def test_rows_with_plants_of_their_own_step_as_simulators_made_with_those_plants():
    """A mismatch case shares a batch with nominal ones: each row, bit for bit, as alone."""
    heavy = PAPER.replace(load_inertia=PAPER.load_inertia * 1.4)
    light = PAPER.replace(motor_damping=PAPER.motor_damping * 0.6)
    plants = [heavy, PAPER, light, heavy]
    ni = NonIdealities.realistic()
    batch = Simulator(PAPER, ni, DT, num_envs=4, plants=plants)
    alone = [Simulator(p, ni, DT) for p in plants]
    batch.reset([np.random.default_rng(i) for i in range(4)], initial_level=2)
    rngs = [[np.random.default_rng(i)] for i in range(4)]
    for sim, rng in zip(alone, rngs, strict=True):
        sim.reset(rng, initial_level=2)
    command = np.array([0.4, -0.2, 0.3, 0.1])
    for _ in range(300):
        batch.step(command, np.full(4, 2))
        for i, sim in enumerate(alone):
            sim.step(command[i : i + 1], np.array([2]))
    for i, sim in enumerate(alone):
        np.testing.assert_array_equal(batch.state[i], sim.state[0])
        np.testing.assert_array_equal(batch.stiffness[i], sim.stiffness[0])
    assert batch.true_params == plants
    assert not np.array_equal(batch.state[0], batch.state[1])  # the plants do differ


def test_a_rows_plant_may_differ_only_in_its_table_fields():
    other = PAPER.replace(gear_ratio=50.0)
    with pytest.raises(ValueError, match="plants\\[1\\].gear_ratio .*motor_inertia"):
        Simulator(PAPER, NonIdealities.ideal(), DT, num_envs=2, plants=[PAPER, other])
    with pytest.raises(ValueError, match="plants has 1 entries, but num_envs is 2"):
        Simulator(PAPER, NonIdealities.ideal(), DT, num_envs=2, plants=[PAPER])
    randomizing = NonIdealities.realistic(param_randomization=0.3)
    with pytest.raises(ValueError, match="param_randomization"):
        Simulator(PAPER, randomizing, DT, num_envs=1, plants=[PAPER])


def test_out_of_range_level_request_raises_before_any_joint_moves():
    sim, _ = make_sim(n=3)
    sim.state[:, 0] = 1e-4
    before = sim.state.copy()
    with pytest.raises(ValueError, match=r"\[0, 3\]"):
        sim.step(np.zeros(3), np.array([0, 4, 1]))
    np.testing.assert_array_equal(sim.state, before)
    assert np.all(sim.time == 0.0)


@pytest.mark.parametrize("omega_m", [0.0, 0.05, -0.3, 2.0, -40.0])
def test_coulomb_friction_opposes_motion_as_smoothed_sign(omega_m):
    """Eq. (M9): one ZOH step with u_ms = -F_c tanh(w_m / w_s), against NumPy's tanh and the
    discretized matrices of dynamics.discretize (Eq. M4)."""
    ni = dataclasses.replace(NonIdealities.ideal(), coulomb_friction=0.005)
    sim, _ = make_sim(ni, level=2)
    x0 = np.array([0.02, omega_m, 0.001, -0.1])
    sim.state[0] = x0
    sim.step(np.zeros(1), np.array([2]))
    model = dynamics.discretize(PAPER, DT)
    friction = -ni.coulomb_friction * np.tanh(omega_m / ni.friction_smoothing_speed)
    expected = model.A_d[0, 2] @ x0 + model.B_d[0, 2] @ np.array([friction, 0.0, 0.0])
    np.testing.assert_allclose(sim.state[0], expected, rtol=1e-12, atol=1e-15)


def test_sensor_noise_comes_from_each_rows_generator_in_blocks_of_256():
    """Row i reads its noise from rngs[i] in (256, 3) blocks of standard normals, last entry
    first, and draws a fresh block when one is used up and at its next reading after a reset
    (here row 1 is reset after 100 readings, so its blocks are out of phase with row 0's)."""
    sigma_z, sigma_w = 2e-6, 1e-3
    ni = dataclasses.replace(
        NonIdealities.ideal(), deflection_noise_std=sigma_z, velocity_noise_std=sigma_w
    )
    sim, rngs = make_sim(ni, n=2)
    reference = [np.random.default_rng(i) for i in range(2)]
    expected = [[], []]

    def draw(row):  # one block, in the order its entries are used
        expected[row].extend(reference[row].standard_normal((256, 3))[::-1])

    draw(0)
    draw(1)
    readings = []
    for k in range(600):
        if k == 100:
            sim.reset(rngs, mask=np.array([False, True]))
            expected[1] = expected[1][:100]
            draw(1)
        for row in range(2):
            if len(expected[row]) == k:
                draw(row)
        m = sim.measure(rngs)  # at rest: the readings are the noise itself
        readings.append(np.stack([m.deflection, m.motor_velocity, m.load_velocity], axis=1))
    readings = np.array(readings)  # (600, 2, 3)
    for row in range(2):
        noise = np.array(expected[row][:600]) * [sigma_z, sigma_w, sigma_w]
        np.testing.assert_array_equal(readings[:, row], noise)


def test_readings_are_fresh_arrays():
    sim, rngs = make_sim(NonIdealities.realistic())
    first = sim.measure(rngs)
    kept = first.deflection.copy()
    sim.step(np.array([0.3]), np.array([0]))
    sim.measure(rngs)
    np.testing.assert_array_equal(first.deflection, kept)
