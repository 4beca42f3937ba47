"""Specification of the two-mass model: each property checked against an independent reference
(SciPy's solve_ivp or a closed form), never against the code's own output."""

import math

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from dvsa_gym import dynamics, kernels
from dvsa_gym.params import DEG, DVSAParams, NonIdealities, preset
from dvsa_gym.simulator import Simulator

PAPER = preset("paper")
LEVELS = range(PAPER.num_levels)
DT = 1e-4


def test_paper_stiffness_levels_span_table1_range():
    K = np.array(PAPER.level_stiffness) * DEG  # Nm/deg
    assert K[0] == pytest.approx(3.61)
    assert K[-1] == pytest.approx(650.31)
    assert K[-1] / K[0] == pytest.approx(180.14, abs=0.01)  # Sec. 2.1: "180.14 times"
    assert np.all(np.diff(K) > 0)


@pytest.mark.parametrize("level", LEVELS)
@pytest.mark.parametrize("contact", [False, True])
def test_zoh_matches_solve_ivp(level, contact):
    """Eq. (M4) is exact for piecewise-constant input: compare 200 steps with solve_ivp at
    rtol 1e-10; the documented tolerance is 1e-7 relative to the state's scale."""
    rng = np.random.default_rng(level + 10 * contact)
    model = dynamics.discretize(PAPER, DT)
    A_d, B_d = model.A_d[int(contact), level], model.B_d[int(contact), level]
    K = PAPER.level_stiffness[level]
    A, B = dynamics.continuous_matrices(PAPER, np.array(K), np.array(contact))
    x = np.array([0.01, -0.5, 0.002, 0.1])
    x_ref = x.copy()
    for _ in range(200):
        w = np.array([rng.uniform(-0.5, 0.5), rng.uniform(-1, 1), 0.003])
        x = A_d @ x + B_d @ w
        sol = solve_ivp(
            lambda t, s, w=w: A @ s + B @ w,
            (0.0, DT),
            x_ref,
            method="DOP853",
            rtol=1e-10,
            atol=1e-13,
        )
        x_ref = sol.y[:, -1]
    scale = np.abs(x_ref) + 1e-6
    assert np.all(np.abs(x - x_ref) / scale < 1e-7)


@pytest.mark.parametrize("fraction", [0.0, 0.3])
@pytest.mark.parametrize("dt", [DT, 1e-5, 2.5e-4])
def test_batched_zoh_matches_scipy_expm(fraction, dt):
    """The batched ZOH of randomized plants (dynamics.zoh_modes, Eq. M4) agrees with SciPy's
    expm of the augmented matrix to 1e-12 relative (2-norm of A_d and of each B_d column, every
    (contact, stage) mode of 16 plants drawn within +/- fraction). (At dt = 1 ms both are
    ~1e-12 from a 40-digit mpmath reference, and they differ by up to 3e-12.)"""
    from scipy.linalg import expm

    from dvsa_gym.params import randomized

    rng = np.random.default_rng(7)
    plants = [randomized(PAPER, fraction, rng) for _ in range(16)]
    K = np.stack([dynamics.stage_stiffness(p) for p in plants])
    A, B = dynamics.plant_matrices(plants, K)
    G = dynamics.zoh_modes(A.reshape(16, -1, 4, 4), B.reshape(16, -1, 4, 3), dt)
    G = G.reshape(A.shape[:-1] + (7,))
    M = np.zeros(A.shape[:-2] + (7, 7))
    M[..., :4, :4] = A * dt
    M[..., :4, 4:] = B * dt
    E = expm(M.reshape(-1, 7, 7)).reshape(M.shape)
    A_d, B_d = E[..., :4, :4], E[..., :4, 4:]
    rel_A = np.linalg.norm(G[..., :4] - A_d, axis=(-2, -1)) / np.linalg.norm(A_d, axis=(-2, -1))
    assert rel_A.max() < 1e-12
    used = np.abs(B).sum(axis=-2) > 0  # th_c acts only in contact (K_e = 0 when free)
    column_error = np.linalg.norm(G[..., 4:] - B_d, axis=-2)
    rel_B = column_error[used] / np.linalg.norm(B_d, axis=-2)[used]
    assert rel_B.max() < 1e-12
    scale = np.broadcast_to(np.linalg.norm(B_d, axis=(-2, -1))[..., None], used.shape)
    assert np.all(column_error[~used] < 1e-12 * scale[~used])


def test_batched_zoh_of_a_plant_does_not_depend_on_the_batch():
    """Each plant's modes are discretized on their own: the same plant gives bit-identical
    matrices alone and in a batch (N envs equal N single envs)."""
    from dvsa_gym.params import randomized

    rng = np.random.default_rng(3)
    plants = [randomized(PAPER, 0.3, rng) for _ in range(5)]
    K = np.stack([dynamics.stage_stiffness(p) for p in plants])
    A, B = dynamics.plant_matrices(plants, K)
    A, B = A.reshape(5, -1, 4, 4), B.reshape(5, -1, 4, 3)
    batch = dynamics.zoh_modes(A, B, DT)
    for i in range(5):
        assert np.array_equal(dynamics.zoh_modes(A[i : i + 1], B[i : i + 1], DT)[0], batch[i])


def test_plant_matrices_equal_continuous_matrices_per_plant():
    from dvsa_gym.params import randomized

    rng = np.random.default_rng(5)
    plants = [randomized(PAPER, 0.3, rng) for _ in range(4)]
    K = np.stack([dynamics.stage_stiffness(p) for p in plants])
    assert np.array_equal(
        K, dynamics.stage_stiffness_rows([p.level_stiffness for p in plants], PAPER.switch_stages)
    )
    A, B = dynamics.plant_matrices(plants, K)
    for i, p in enumerate(plants):
        a, b = dynamics.continuous_matrices(
            p, np.broadcast_to(K[i], (2, K.shape[1])), np.array([False, True])[:, None]
        )
        assert np.array_equal(a, A[i]) and np.array_equal(b, B[i])


@pytest.mark.parametrize("level", LEVELS)
def test_resonance_frequency_matches_two_mass_closed_form(level):
    """Undamped free two-mass resonance: w^2 = K (1/J_l + 1/(N^2 J_m)) (Eq. M7)."""
    undamped = PAPER.replace(motor_damping=0.0, load_damping=0.0)
    K = PAPER.level_stiffness[level]
    A, _ = dynamics.continuous_matrices(undamped, np.array(K), np.array(False))
    omega = np.max(np.abs(np.linalg.eigvals(A).imag))
    J_m, J_l, N = PAPER.motor_inertia, PAPER.load_inertia, PAPER.gear_ratio
    expected = math.sqrt(K * (1.0 / J_l + 1.0 / (N**2 * J_m)))
    assert omega == pytest.approx(expected, rel=1e-9)
    assert PAPER.resonance_frequency(level) == pytest.approx(expected / (2 * math.pi), rel=1e-12)


def test_resonances_span_50_to_700_hz():
    f = [PAPER.resonance_frequency(level) for level in LEVELS]
    assert 45 < f[0] < 60 and 650 < f[-1] < 750


@pytest.mark.parametrize("level", LEVELS)
def test_static_deflection_against_locked_load_follows_hookes_law(level):
    """Load held by a very stiff wall: at rest u = K z1 / N, i.e. tau = N u and z1 = N u / K."""
    # extra motor damping only shortens the transient; the static balance does not depend on it
    params = PAPER.replace(env_stiffness=1e7, motor_damping=1e-3)
    sim = Simulator(params, NonIdealities.ideal(), 1e-3, substeps=1, num_envs=1)
    rng = [np.random.default_rng(0)]
    sim.reset(rng, initial_level=level, initial_contact=True)
    u = 0.02
    for _ in range(20000):
        sim.step(np.array([u]), np.array([level]), contact=True)
    K = params.level_stiffness[level]
    N = params.gear_ratio
    assert sim.torque[0] == pytest.approx(N * u, rel=1e-6)
    assert sim.deflection[0] == pytest.approx(N * u / K, rel=1e-6)


@pytest.mark.parametrize("contact", [False, True])
def test_energy_is_conserved_without_damping(contact):
    params = PAPER.replace(motor_damping=0.0, load_damping=0.0)
    sim = Simulator(params, NonIdealities.ideal(), DT, num_envs=1)
    sim.reset([np.random.default_rng(0)], initial_level=1, initial_contact=contact)
    sim.state[:] = [0.01, 0.0, 0.0, 0.0]
    e0 = dynamics.mechanical_energy(sim.state, params, sim.stiffness, contact)
    for _ in range(5000):
        sim.step(np.zeros(1), np.array([1]))
    e1 = dynamics.mechanical_energy(sim.state, params, sim.stiffness, contact)
    assert e1 == pytest.approx(e0, rel=1e-9)


@pytest.mark.parametrize("contact", [False, True])
def test_energy_is_dissipated_with_damping(contact):
    sim = Simulator(PAPER, NonIdealities.ideal(), DT, num_envs=1)
    sim.reset([np.random.default_rng(0)], initial_level=1, initial_contact=contact)
    sim.state[:] = [0.01, 0.0, 0.0, 0.0]
    energy = [dynamics.mechanical_energy(sim.state, PAPER, sim.stiffness, contact)[0]]
    for _ in range(2000):
        sim.step(np.zeros(1), np.array([1]))
        energy.append(dynamics.mechanical_energy(sim.state, PAPER, sim.stiffness, contact)[0])
    energy = np.array(energy)
    assert np.all(np.diff(energy) <= 1e-15 * energy[0])
    assert energy[-1] < 0.9 * energy[0]


@pytest.mark.parametrize("contact", [False, True])
def test_strict_feedback_form_reproduces_deflection_acceleration(contact):
    """Eq. (M5) gives the same z_2' as the simulator's equations of motion (M1)-(M2)."""
    rng = np.random.default_rng(3)
    n = 500
    state = rng.normal(size=(n, 4)) * [0.5, 50.0, 0.02, 2.0]
    inputs = rng.normal(size=(n, 3)) * [0.3, 1.0, 0.01]
    K = rng.choice(PAPER.level_stiffness, size=n)
    x_dot = dynamics.derivative(state, inputs, PAPER, K, contact)
    z2_dot = x_dot[:, dynamics.W_M] / PAPER.gear_ratio - x_dot[:, dynamics.W_L]
    sf = dynamics.strict_feedback_deflection_acceleration(state, inputs, PAPER, K, contact)
    np.testing.assert_allclose(sf, z2_dot, rtol=1e-12, atol=1e-9 * np.abs(z2_dot).max())


def test_strict_feedback_coefficients_have_consistent_units():
    """theta_1 / theta_0 is a squared frequency: the motor-side resonance with the load locked
    plus the load-side term, K (1/(N^2 J_m) + 1/J_n) in rad^2/s^2 (the paper's Eq. 6 is not)."""
    K = PAPER.level_stiffness[2]
    c = dynamics.strict_feedback_coefficients(PAPER, K, False)
    J_m, J_l, N = PAPER.motor_inertia, PAPER.load_inertia, PAPER.gear_ratio
    assert c.theta_0 == pytest.approx(N * J_m)
    assert c.theta_1 / c.theta_0 == pytest.approx(K * (1 / (N**2 * J_m) + 1 / J_l))


@pytest.mark.parametrize(
    "field, value",
    [
        ("motor_inertia", 0.0),
        ("load_inertia", -1.0),
        ("gear_ratio", 0.0),
        ("branch_stiffness_on", -5.0),
        ("branch_stiffness_off", float("nan")),
        ("load_damping", -0.1),
    ],
)
def test_non_physical_parameter_is_rejected_with_its_name(field, value):
    with pytest.raises(ValueError, match=field):
        DVSAParams(**{field: value})


def test_unknown_preset_lists_choices():
    with pytest.raises(ValueError, match="paper"):
        preset("nope")


@pytest.mark.parametrize("level", LEVELS)
@pytest.mark.parametrize("target", LEVELS)
def test_switch_stage_index_points_at_the_stage_midpoint_stiffness(level, target):
    """During a switch a -> b, stage j of S uses K_a + (j + 1/2)/S (K_b - K_a) (decision D5);
    kernels.stage_index finds it in dynamics.stage_stiffness' table."""
    K = PAPER.level_stiffness
    S = PAPER.switch_stages
    table = dynamics.stage_stiffness(PAPER)
    for j in range(S):
        index = kernels.stage_index(level, target, j, PAPER.num_levels, S)
        expected = K[level] + (j + 0.5) / S * (K[target] - K[level])
        assert table[index] == pytest.approx(expected, rel=1e-12)
