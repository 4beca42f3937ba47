"""Specifications of the adaptive robust controller ``arc`` (agents/classical/arc.py,
docs/controllers.md Eqs. C10-C19), checked on the bare model."""

from __future__ import annotations

import numpy as np
import pytest

from agents import make_controller
from agents.classical.arc import (
    ARC,
    ESTIMATES,
    ARCSettings,
    observer_gain,
    parameter_bounds,
    sampled_loop_damping,
)
from agents.classical.drc import DRC
from agents.classical.rollout import simulate
from dvsa_gym.observation import ObservationLayout, observe
from dvsa_gym.params import DVSAParams, NonIdealities
from dvsa_gym.simulator import Simulator

PARAMS = DVSAParams()
DT = 1e-4
LEVELS = np.arange(PARAMS.num_levels)


class EstimateLog:
    """Wraps a controller's law to record its estimates after every period."""

    def __init__(self, controller: ARC) -> None:
        self.controller = controller
        self.history: list[np.ndarray] = []
        law = controller._law

        def logged(signals):
            u = law(signals)
            self.history.append(controller.estimates.copy())
            return u

        controller._law = logged

    def array(self) -> np.ndarray:
        return np.array(self.history)  # (steps, N, 6)


def mismatched_plants() -> list[DVSAParams]:
    """Plants at the corners of the +/-40 % box and beyond it (J_m x 0.5 is outside)."""
    return [
        PARAMS.replace(motor_inertia=PARAMS.motor_inertia * 0.6, load_damping=0.4697 * 1.4),
        PARAMS.replace(motor_inertia=PARAMS.motor_inertia * 1.4, load_inertia=0.0225 * 0.6),
        PARAMS.replace(motor_inertia=PARAMS.motor_inertia * 0.5, motor_damping=4.5356e-6 * 3),
    ]


def test_adaptation_keeps_every_estimate_inside_its_projection_bounds():
    """Closed loop on mismatched plants with friction, sensor noise and a motor disturbance
    four times the disturbance bound: the estimates never leave the box, and the disturbance
    estimate reaches the bound it is pushed against and stops there (the projection, not
    luck, holds it)."""
    controller = make_controller("arc", PARAMS, DT)
    log = EstimateLog(controller)
    plants = mismatched_plants()
    sims = [Simulator(p, NonIdealities.realistic(), DT, num_envs=LEVELS.size) for p in plants]
    bound = controller.settings.disturbance_max
    simulate(
        controller,
        sims,
        lambda t: np.where(t < 0.05, 1.0, -0.5),
        1500,
        initial_level=np.tile(LEVELS, len(plants)),
        motor_disturbance=-4 * bound,
        rng=np.random.default_rng(3),
    )
    estimates = log.array()
    lower, upper = parameter_bounds(PARAMS, controller.settings)
    assert np.all(estimates >= lower - 1e-15)
    assert np.all(estimates <= upper + 1e-15)
    d = ESTIMATES.index("disturbance")
    # d enters as +d in Eq. (C11); the plant's motor disturbance is -4 x bound.
    np.testing.assert_array_equal(estimates[:, :, d].min(axis=0), -bound)


def drc_equivalent(drc: DRC) -> ARC:
    """ARC with DRC's gains and bounds, no adaptation, no friction or disturbance estimate, no
    deflection observer (noise-free deflection assumed: G = 1 in Eq. C19)."""
    settings = ARCSettings(
        fraction=drc.uncertainty.fraction,
        friction_max=0.0,
        disturbance_max=0.0,
        remainder_bound=drc.uncertainty.disturbance_bound,
        adaptation_scale=0.0,
        prediction_horizon=0.0,
        deflection_noise=0.0,
        deflection_resolution=0.0,
    )
    return ARC(PARAMS, DT, drc.level_gains, drc.robust_gain_max, settings)


def test_without_adaptation_and_with_a_perfect_model_arc_commands_what_drc_commands():
    """Same observations (a DRC closed loop: steps, a switch 1 -> 3 under load, ideal plant)
    into DRC and into ARC without adaptation: the motor commands agree to rounding."""
    drc = make_controller("drc", PARAMS, DT)
    arc = drc_equivalent(drc)
    assert arc.epsilon == pytest.approx(drc.epsilon, rel=1e-12)
    sim = Simulator(PARAMS, NonIdealities.ideal(), DT, num_envs=2)
    layout = ObservationLayout()
    rngs = [np.random.default_rng(0), np.random.default_rng(1)]
    sim.reset(rngs, initial_level=np.array([0, 1]))
    drc.reset(2)
    arc.reset(2)
    preview = 1 + len(layout.preview_times)
    worst = 0.0
    for k in range(3000):
        t = k * DT
        reference = np.full((2, preview), 1.0 if t < 0.12 else 0.6)
        requested = np.array([0, 1 if t < 0.1 else 3])
        obs = observe(
            layout, reference, sim.measure(rngs), sim.level, requested, sim.switch_progress
        )
        u_drc, level_drc = drc.act(obs)
        u_arc, level_arc = arc.act(obs)
        np.testing.assert_array_equal(level_arc, level_drc)
        worst = max(worst, float(np.max(np.abs(u_arc - u_drc))))
        sim.step(u_drc, level_drc)
    assert sim.level[1] == 3, "the loaded switch 1 -> 3 must have happened"
    assert worst < 1e-12


def test_estimates_are_carried_over_a_stiffness_switch():
    """Estimates are frozen while the stiffness moves and kept (not reset) when it arrives."""
    controller = make_controller("arc", PARAMS, DT)
    log = EstimateLog(controller)
    sim = Simulator(PARAMS, NonIdealities.realistic(), DT, num_envs=1)
    traj = simulate(
        controller,
        sim,
        0.5,
        2500,
        initial_level=1,
        requested_level=lambda t: np.where(t < 0.05, 1, 3),
        rng=np.random.default_rng(0),
    )
    estimates = log.array()[:, 0, :]
    switching = np.flatnonzero(np.diff(traj.level[:, 0]) != 0)
    assert switching.size == 1, "the switch 1 -> 3 must complete"
    started = controller.switch_events[0]
    assert started == 1
    # During the switch (switch progress > 0) nothing adapts; afterwards the row goes on from
    # the same estimates instead of the nominal ones.
    end = switching[0]
    during = estimates[end - 900 : end]
    assert np.all(during == during[0][None, :])
    assert not np.allclose(estimates[end + 1], controller.initial)


@pytest.mark.parametrize("kappa, stable", [(0.1, True), (0.25, True), (0.4, True), (1.0, False)])
def test_sampled_e2_loop_damping_matches_its_roots(kappa, stable):
    """z^2 - z + kappa: damping 1 for real roots, 0 at the unit circle (kappa = 1)."""
    zeta = sampled_loop_damping(kappa)
    roots = np.roots([1.0, -1.0, kappa])
    assert (np.max(np.abs(roots)) < 1.0) == stable
    if kappa <= 0.25:
        assert zeta == 1.0
    elif stable:
        s = np.log(roots[0]) / DT
        assert zeta == pytest.approx(-s.real / abs(s), rel=1e-9)


def test_observer_gain_is_the_steady_state_kalman_gain_of_scipys_riccati_solution():
    """Eq. (C19) against SciPy's discrete algebraic Riccati equation for the scalar random walk
    x[k] = x[k-1] + w, y = x + n (A = C = 1, Q = q, R = r)."""
    from scipy.linalg import solve_discrete_are

    settings = ARCSettings()
    r = settings.deflection_noise**2 + settings.deflection_resolution**2 / 12
    q = (DT * settings.rate_noise) ** 2
    prior = solve_discrete_are(np.eye(1), np.eye(1), np.array([[q]]), np.array([[r]]))[0, 0]
    assert observer_gain(settings, DT) == pytest.approx(prior / (prior + r), rel=1e-9)
    noiseless = ARCSettings(deflection_noise=0.0, deflection_resolution=0.0)
    assert observer_gain(noiseless, DT) == 1.0


def test_deflection_observer_follows_a_noise_free_parabola_exactly_and_filters_white_noise():
    """With z_2 linear in time the trapezoidal prior of Eq. (C18) is exact, so the estimate has
    no lag; white noise of sigma_z on z_1 (z_2 clean) leaves sqrt(G / (2 - G)) sigma_z, the
    variance of a first-order filter with gain G."""
    controller = make_controller("arc", PARAMS, DT)
    controller.reset(1)
    steps = 4000
    t = np.arange(steps) * DT
    rate = 0.03 + 1.0 * t
    deflection = 1e-3 + 0.03 * t + 0.5 * t**2
    estimate = [controller.observe_deflection(deflection[[k]], rate[[k]])[0] for k in range(steps)]
    np.testing.assert_allclose(estimate, deflection, rtol=0, atol=1e-14)
    controller.reset(1)
    sigma = controller.settings.deflection_noise
    noisy = deflection + sigma * np.random.default_rng(0).standard_normal(steps)
    error = (
        np.array([controller.observe_deflection(noisy[[k]], rate[[k]])[0] for k in range(steps)])
        - deflection
    )
    G = controller.observer_gain
    assert np.std(error[500:]) == pytest.approx(sigma * np.sqrt(G / (2 - G)), rel=0.15)


def test_settings_errors_name_the_field_and_range():
    with pytest.raises(ValueError, match=r"ARCSettings.fraction must be in \[0.0, 0.99\]"):
        ARCSettings(fraction=1.5)
    with pytest.raises(ValueError, match="adaptation_weights must hold 6"):
        ARCSettings(adaptation_weights=(1.0,))


# ---------------------------------------------------------------- joint torque rating
@pytest.mark.parametrize("level", LEVELS)
def test_torque_rating_terminates_at_the_documented_torque_at_every_level(level):
    """Deflections preloaded to 0.85 ... 1.35 x the rating at rest: exactly the rows whose true
    torque after the step exceeds 41.4 Nm (3.61 Nm/deg x 11.46 deg) end as terminated, and the
    deflection limit alone would not have ended them at the stiff levels."""
    from dvsa_gym.vector_env import DVSATorqueVectorEnv

    rating = 3.61 * 11.46  # Nm: Nm/deg x deg, Table 1
    assert PARAMS.joint_torque_limit == pytest.approx(rating, rel=1e-12)
    fractions = np.linspace(0.85, 1.35, 26)
    n = fractions.size
    env = DVSATorqueVectorEnv(num_envs=n, scenario=f"step-{level}", nonidealities="ideal")
    env.reset(seed=0)
    sim = env.task.sim
    K = PARAMS.level_stiffness[level]
    sim.state[:] = 0.0
    sim.state[:, 0] = PARAMS.gear_ratio * fractions * rating / K  # theta_m: z_1 = tau / K
    action = {"motor": np.zeros((n, 1), dtype=np.float32), "stiffness": np.full(n, level)}
    _, _, terminated, truncated, info = env.step(action)
    over = np.abs(info["torque"]) > rating
    assert over.any() and (~over).any(), "the preloads must straddle the rating"
    np.testing.assert_array_equal(terminated, over)
    assert not truncated.any()
    if level > 0:
        assert np.all(np.abs(info["deflection"]) < PARAMS.deflection_limit)


# ---------------------------------------------------------------- switch rule (decision D7)
@pytest.mark.parametrize("name", ["pid", "gs", "drc", "drc-i", "arc"])
def test_no_supervisor_starts_a_switch_while_the_joint_oscillates(name):
    """The pid Fig. 8 case under +/-30 % parameters: a 48 Hz, +/-24 Nm oscillation at level 0
    while the stiffest level is requested. The deflection passes through zero twice a period
    (where the mechanism alone would accept a request), yet no supervisor sends it; once the
    joint is at rest the request goes out."""
    controller = make_controller(name, PARAMS, DT)
    layout = ObservationLayout()
    K = PARAMS.level_stiffness[0]
    amplitude = 24.0 / K  # rad
    omega = 2 * np.pi * 48.0
    controller.reset(1)
    obs = np.zeros((1, layout.size))
    obs[0, layout.stiffness_level] = 0
    obs[0, layout.requested_level] = 3
    requests = []
    crossings = 0
    for k in range(2000):  # 0.2 s of oscillation, then at rest
        t = k * DT
        swinging = t < 0.1
        z1 = amplitude * np.sin(omega * t) if swinging else 0.0
        z2 = amplitude * omega * np.cos(omega * t) if swinging else 0.0
        crossings += swinging and abs(z1) < 0.5 * PARAMS.switch_deflection_threshold
        obs[0, list(layout.reference_columns())] = 0.0
        obs[0, layout.torque] = K * z1
        obs[0, layout.deflection] = z1
        obs[0, layout.deflection_rate] = z2
        obs[0, layout.motor_velocity] = PARAMS.gear_ratio * z2
        _, level = controller.act(obs)
        requests.append(int(level[0]))
    requests = np.array(requests)
    assert crossings > 0, "the oscillation must pass through the mechanism's deflection window"
    assert np.all(requests[:1000] == 0)
    assert np.any(requests[1000:] == 3)


# ---------------------------------------------------------------- limit-cycle metric (E12)
def test_limit_cycle_metric_flags_a_sustained_oscillation_and_passes_a_clean_step_or_a_drift():
    from agents.evaluation import LIMIT_CYCLE_THRESHOLD, limit_cycle_amplitude

    t = np.arange(10001) * DT
    segments = [{"start": 0, "stop": t.size, "kind": "step"}]
    rng = np.random.default_rng(0)
    settled = np.exp(-t / 0.005) * -1.0 + 0.02 * rng.standard_normal(t.size)  # step + noise
    cycling = settled + 0.3 * np.sin(2 * np.pi * 1700 * t)  # the 1.7 kHz limit cycle
    assert limit_cycle_amplitude(t, settled, segments) < LIMIT_CYCLE_THRESHOLD
    assert limit_cycle_amplitude(t, cycling, segments) == pytest.approx(0.3, rel=0.05)
    drifting = settled + 0.3 * t  # a slow convergence, 0.15 Nm over the window
    assert limit_cycle_amplitude(t, drifting, segments) < LIMIT_CYCLE_THRESHOLD
    ramp = [{"start": 0, "stop": t.size, "kind": "ramp"}]
    assert limit_cycle_amplitude(t, cycling, ramp) == 0.0  # only constant references count
