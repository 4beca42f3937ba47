"""Specification of the stiffness-switch mechanism and the non-idealities."""

import dataclasses

import numpy as np
import pytest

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
