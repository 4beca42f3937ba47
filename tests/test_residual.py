"""Specification of the residual task, train.py (tiny budgets) and model loading."""

import json
import zipfile
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from stable_baselines3.common.env_checker import check_env

import dvsa_gym  # noqa: F401
import train
from agents.residual import (
    FEATURE_NAMES,
    ResidualConfig,
    ResidualEngine,
    ResidualVecEnv,
    load_policy,
)

TINY = [
    "--timesteps",
    "256",
    "--n-envs",
    "2",
    "--eval-freq",
    "128",
    "--validation-episodes",
    "2",
    "--critic-warmup",
    "64",
    "--checkpoint-freq",
    "128",
    "--random-duration",
    "0.02",
    "--n-steps",
    "64",
    "--batch-size",
    "64",
    "--selection",
    "reward",
]
"""A training run of a few hundred decisions (the family selection has its own test)."""


def test_residual_env_is_registered_and_passes_sb3_checker():
    env = gym.make("DVSA-TorqueResidual-v0", base="none", random_duration=0.05)
    check_env(env.unwrapped)
    obs, _ = env.reset(seed=0)
    assert obs.shape == (len(FEATURE_NAMES),)


def test_residual_decision_holds_for_substeps_and_averages_reward():
    config = ResidualConfig(base="none", decision_period=1e-3, random_duration=0.05)
    assert config.substeps == 10
    engine = ResidualEngine(config, 2, seeds=[0, 1])
    engine.reset()
    before = engine.task.step_count.copy()
    _, reward, *_ = engine.step(np.zeros(2))
    assert np.all(engine.task.step_count - before == config.substeps)
    assert np.all((-1.11 <= reward) & (reward <= 0))


@pytest.mark.parametrize("base", ["arc", "drc-i"])
def test_a_rows_episode_does_not_depend_on_when_the_other_rows_restart(base):
    """Restarting some rows gives only them a fresh start: the rows that carry on get one base
    period per control period, as if the others had not restarted (exact sensors, so that no
    noise draw is shared; :meth:`Controller.act_rows`)."""
    config = ResidualConfig(base=base, nonidealities="ideal", scenario="random")
    actions = np.random.default_rng(0).uniform(-0.3, 0.3, (600, 2))

    def run(restart_at: int | None) -> np.ndarray:
        engine = ResidualEngine(config, 2, seeds=[5, 6])
        engine.reset()
        commands = []
        for k, action in enumerate(actions):
            engine.step(action)
            if k == restart_at:
                engine.reset_rows(np.array([False, True]))
            commands.append(engine.base_command[0])
        return np.array(commands)

    np.testing.assert_array_equal(run(300), run(None))


def test_nan_residual_action_is_rejected():
    engine = ResidualEngine(ResidualConfig(base="none", random_duration=0.05), 1, seeds=[0])
    engine.reset()
    with pytest.raises(ValueError, match="finite"):
        engine.step(np.array([np.nan]))


def test_control_metrics_and_reward_follow_the_true_torque_of_every_control_period():
    """The engine's episode metrics and Eq. (RL3)'s reward against a plain loop over the bare
    Task (step, then the true torque and reference queried afresh): a decision holds its
    action for 3 periods, and the 305-step episode ends inside a decision."""
    from gymnasium.utils import seeding

    from dvsa_gym.task import Task

    config = ResidualConfig(base="none", decision_period=3e-4, random_duration=0.0305)
    n, seeds = 2, [3, 4]
    engine = ResidualEngine(config, n, seeds=seeds)
    engine.reset()
    task = Task(config.task_config(), n)
    rngs = [seeding.np_random(s)[0] for s in seeds]
    task.reset(rngs)
    obs = task.observation(rngs)
    dt, limit = config.control_period, task.params.motor_torque_limit
    iae, peak, steps, total = np.zeros(n), np.zeros(n), np.zeros(n, int), np.zeros(n)
    actions = np.random.default_rng(0).uniform(-0.2, 0.2, (200, n))
    for action in actions:
        _, reward, terminated, truncated, infos = engine.step(action, autoreset=False)
        alive, summed = np.ones(n, dtype=bool), np.zeros(n)
        for _ in range(config.substeps):
            level = np.rint(obs[:, task.layout.requested_level]).astype(np.intp)
            r, term, trunc = task.step(action * config.scale * limit / limit, level)
            obs = task.observation(rngs)
            error = np.abs(task.sim.torque - task.torque_reference()[:, 0])
            summed += np.where(alive, r, 0.0)
            iae += np.where(alive, error * dt, 0.0)
            peak = np.where(alive, np.maximum(peak, error), peak)
            steps += alive
            alive &= ~(term | trunc)
        np.testing.assert_array_equal(reward, summed / config.substeps)
        total += reward
        if (terminated | truncated).all():
            break
    assert truncated.all() and steps.tolist() == [305, 305]
    for i, info in enumerate(infos):
        metrics = info["control_metrics"]
        assert metrics["steps"] == steps[i]
        assert metrics["return"] == pytest.approx(total[i], rel=1e-12)
        assert metrics["iae"] == pytest.approx(iae[i], rel=1e-12)
        assert metrics["max_abs_error"] == peak[i]


@pytest.mark.parametrize(("lowpass", "preview"), [(False, True), (True, True), (False, False)])
def test_features_are_eq_rl2_entry_by_entry(lowpass, preview):
    """Eq. (RL2) written out with NumPy column by column (docs/residual.md), against
    ``features`` on random observations with levels 0-3, entries beyond +/-10 and the base
    controller's phases; with the preview off its four entries are 0."""
    from agents import make_controller
    from agents.classical.controller import SWITCH, UNLOAD
    from agents.residual import features
    from dvsa_gym.observation import ObservationLayout
    from dvsa_gym.params import DVSAParams

    params, L, n = DVSAParams(), ObservationLayout(), 40
    rng = np.random.default_rng(5)
    obs = rng.normal(scale=20.0, size=(n, L.size))
    obs[:, L.stiffness_level] = rng.integers(0, 4, n)
    obs[:, L.requested_level] = rng.integers(0, 4, n)
    obs[:, L.switch_progress] = rng.uniform(0, 1, n)
    base = make_controller("drc-i", params)
    base.reset(n)
    base.last_target = rng.normal(size=n)
    base.phase = rng.integers(0, 3, n).astype(np.int8)
    u_base = rng.uniform(-1, 1, n) * params.motor_torque_limit
    previous = rng.uniform(-1, 1, n)
    m = rng.normal(size=n) if lowpass else None
    out = features(obs, u_base, previous, params, L, base, m, preview=preview)

    ref, torque = obs[:, L.torque_ref], obs[:, L.torque]
    level = obs[:, L.stiffness_level].astype(int)
    one_hot = np.eye(4)[level]
    u = u_base / params.motor_torque_limit
    columns = [
        ref / 5.0,
        *((obs[:, L.preview] - ref[:, None]) * preview).T,
        ref - torque,
        torque / 5.0,
        np.asarray(params.level_stiffness)[level] * obs[:, L.deflection_rate] / 1000.0,
        obs[:, L.motor_velocity] / 100.0,
        obs[:, L.load_velocity] / 10.0,
        *one_hot.T,
        obs[:, L.requested_level] != obs[:, L.stiffness_level],
        obs[:, L.switch_progress],
        u,
        previous,
        base.last_target - torque,
        base.phase == UNLOAD,
        base.phase == SWITCH,
        *(one_hot * u[:, None]).T,
        *([m] if lowpass else []),
    ]
    expected = np.clip(np.stack(columns, axis=1).astype(np.float32), -10.0, 10.0)
    assert out.dtype == np.float32 and out.shape == (n, 25 + lowpass)
    np.testing.assert_allclose(out, expected, rtol=1e-6, atol=0)
    assert (np.abs(out) == 10.0).any()  # the clip was exercised


def overshoot_reference(torque: np.ndarray, torque_ref: np.ndarray) -> np.ndarray:
    """Eq. (RL6) written out for one row, period by period (docs/residual.md)."""
    out, held, moving, sign, height = np.zeros(len(torque)), 0.0, False, 0.0, 0.0
    previous = np.concatenate(([0.0], torque_ref[:-1]))  # an episode starts unloaded
    for k in range(len(torque)):
        if torque_ref[k] != previous[k]:
            if not moving:
                held = previous[k]
            moving = True
        elif moving:
            moving = False
            sign, height = np.sign(torque_ref[k] - held), abs(torque_ref[k] - held)
            held = torque_ref[k]
        if not moving and height >= 0.05:
            out[k] = min(max(sign * (torque[k] - torque_ref[k]), 0.0) / height, 1.0)
    return out


def test_overshoot_cost_prices_torque_past_a_held_reference_relative_to_its_last_move():
    """Eq. (RL6): a step up to 1 Nm that overshoots to 1.2 Nm costs 0.2 once the reference is
    held; torque short of it costs nothing; a ramp down from 1 to 0.5 Nm prices torque below
    0.5 Nm relative to 0.5 Nm; a 0.01 Nm move is below h_min and turns the cost off."""
    from agents.residual.moves import fresh_moves, overshoot_cost

    ref = np.array([0, 0, 1, 1, 1, 1, 0.75, 0.5, 0.5, 0.5, 0.51, 0.51])
    tau = np.array([0, 0, 0, 0.5, 1.2, 0.9, 1.0, 0.5, 0.4, 0.6, 0.5, 0.0])
    tracker = list(fresh_moves(1).values())
    cost = np.zeros(len(ref))
    for k in range(len(ref)):
        out = np.zeros(1)
        overshoot_cost(tau[k : k + 1], ref[k : k + 1], np.zeros(1, bool), *tracker, out)
        cost[k] = out[0]
    expected = [0, 0, 0, 0, 0.2, 0, 0, 0, 0.2, 0, 0, 0]
    np.testing.assert_allclose(cost, expected, atol=1e-15)
    np.testing.assert_allclose(overshoot_reference(tau, ref), expected, atol=1e-15)


def test_overshoot_penalty_subtracts_c_o_times_eq_rl6_from_every_control_period():
    """The same episodes with c_o = 0 and c_o = 3, one control period per decision: every
    reward differs by 3 o, with o Eq. (RL6) written out on the true torque and reference of
    the episode so far; an autoreset row starts its move tracker afresh."""
    from agents.residual.engine import REFERENCE_ROW, TORQUE_ROW

    n, seeds = 3, [5, 6, 7]
    common = {"base": "arc", "random_duration": 0.05, "scenario": "random-envelope"}
    plain = ResidualEngine(ResidualConfig(**common), n, seeds=seeds)
    priced = ResidualEngine(ResidualConfig(**common, overshoot_penalty=3.0), n, seeds=seeds)
    plain.reset(), priced.reset()
    episodes = [[[], [], []] for _ in range(n)]  # per row: torque, reference, reward gap
    finished = [[] for _ in range(n)]
    actions = np.random.default_rng(1).uniform(-1, 1, (1200, n))
    for action in actions:
        _, r0, *_ = plain.step(action)
        _, r3, terminated, truncated, _ = priced.step(action)
        for i in range(n):
            episodes[i][0].append(priced._truth[TORQUE_ROW, i])
            episodes[i][1].append(priced._truth[REFERENCE_ROW, i])
            episodes[i][2].append(r0[i] - r3[i])
            if terminated[i] or truncated[i]:
                finished[i].append(episodes[i])
                episodes[i] = [[], [], []]
    assert all(len(f) >= 2 for f in finished)
    active = 0
    for torque, ref, gap in (e for f in finished for e in f):
        expected = 3.0 * overshoot_reference(np.array(torque), np.array(ref))
        np.testing.assert_allclose(gap, expected, rtol=1e-12, atol=1e-12)
        active += np.count_nonzero(expected)
    assert active > 100


@pytest.mark.parametrize(("scenario", "scale"), [("step-1", 0.2), ("step-2", 0.1)])
def test_level_scales_bound_the_residual_by_the_measured_level(scenario, scale):
    """Eq. (RL1) with ``level_scales`` (0.2, 0.2, 0.1, 0.1): at level 1 the episode is the one of
    a uniform s = 0.2, at level 2 that of s = 0.1, reward for reward."""
    common = {"base": "arc", "scenario": scenario, "nonidealities": "ideal"}
    per_level = ResidualEngine(ResidualConfig(**common, level_scales=(0.2, 0.2, 0.1, 0.1)), 2)
    uniform = ResidualEngine(ResidualConfig(**common, residual_scale=scale), 2)
    other = ResidualEngine(ResidualConfig(**common, residual_scale=0.3 - scale), 2)
    per_level.reset(), uniform.reset(), other.reset()
    differs = False
    for action in np.random.default_rng(2).uniform(-1, 1, (300, 2)):
        reward = uniform.step(action)[1]
        np.testing.assert_array_equal(per_level.step(action)[1], reward)
        differs |= not np.array_equal(other.step(action)[1], reward)
    assert differs  # the other level's scale gives another episode


def test_overshoot_guard_lets_the_residual_only_pull_back_near_or_past_a_held_reference():
    """Eq. (RL7) with g = 0.1 on a step up to 1 Nm: a push (a > 0) passes while the measured
    torque is short of 0.9 Nm, is 0 from there on, and a pull (a < 0) always passes; while the
    reference moves, and after a move below h_min, nothing is changed."""
    from agents.residual.moves import fresh_moves, guard_residual, track_moves

    ref = np.array([0, 1, 1, 1, 1, 1, 1.5, 1.5, 1.52, 1.52])
    tau = np.array([0, 0, 0.5, 0.95, 1.1, 1.1, 1.2, 1.2, 1.6, 1.6])
    act = np.array([1, 1, 1, 1, 1, -1, 1, 1, 1, 1.0])
    moves = fresh_moves(1)
    applied = np.zeros(len(ref))
    for k in range(len(ref)):
        value, held = act[k : k + 1].copy(), np.zeros(1, dtype=bool)
        track_moves(ref[k : k + 1], *moves.values(), held)
        sign, height = moves["sign"], moves["height"]
        guard_residual(value, tau[k : k + 1], ref[k : k + 1], 0.1, sign, height, held)
        applied[k] = value[0]
    np.testing.assert_array_equal(applied, [1, 1, 1, 0, 0, -1, 1, 1, 1, 1])


@pytest.mark.parametrize("level", [1, 2])
def test_guarded_residual_never_pushes_past_a_held_reference_in_the_engine(level):
    """In the residual task with the guard (g = 0), on a 1 Nm step with ideal sensors: in
    every period where the measured torque is at or past the held step, the applied residual
    does not push on."""
    config = ResidualConfig(
        base="arc", scenario=f"step-{level}", nonidealities="ideal", overshoot_guard=0.0
    )
    engine = ResidualEngine(config, 1)
    engine.reset()
    layout = engine.layout
    pushes = 0
    for _ in range(3000):
        obs = engine.obs.copy()
        engine.step(np.ones(1))
        held = obs[0, layout.torque_ref] == 1.0 and engine.applied.moves["height"][0] == 1.0
        if held and obs[0, layout.torque] >= 1.0:
            assert engine.applied.value[0] <= 0.0
        pushes += held and engine.applied.value[0] > 0.0
    assert pushes > 0  # short of the reference the push passes


@pytest.mark.parametrize(
    ("fields", "held_scale"),
    [({"hold_scale": 0.05}, 0.05), ({"hold_scale_per_nm": 0.03}, 0.03)],
)
def test_hold_scales_bound_the_change_of_the_residual_while_the_reference_is_held(
    fields, held_scale
):
    """Eq. (RL1) with ``hold_scale`` 0.05, or ``hold_scale_per_nm`` 0.03 on a 1 Nm step: with
    ideal sensors (no delay, no saturation) the motor torque of each period is
    u_base + tau_max rho, rho = 0.2 a before the step is held; from there rho keeps the value it
    had and moves by s_h (a - a_0), s_h = 0.05 (0.03 / Nm x 1 Nm), a_0 the action before."""
    from agents.residual.engine import TRUTH_KEYS

    config = ResidualConfig(base="arc", scenario="step-1", nonidealities="ideal", **fields)
    engine = ResidualEngine(config, 1)
    engine.reset()
    limit = engine.params.motor_torque_limit
    actions = np.random.default_rng(3).uniform(-1, 1, 400)
    rho, was_held, anchor, previous = [0.0], False, None, 0.0
    for action in actions:
        u_base = engine.base_command[0]
        engine.step(np.array([action]))
        held = bool(engine.applied.held[0])
        if held and not was_held:
            anchor = (rho[-1], previous)
        expected = anchor[0] + held_scale * (action - anchor[1]) if held else 0.2 * action
        motor = engine._truth[TRUTH_KEYS.index("motor_torque"), 0]
        assert (motor - u_base) / limit == pytest.approx(expected, abs=1e-12)
        rho.append(expected)
        was_held, previous = held, action
    assert was_held and anchor is not None and len(rho) == 401


def test_hold_rate_limit_slows_the_residual_only_where_the_reference_is_held_after_a_move():
    """``hold_rate_limit`` R = 0.001: on random envelope scenarios with random actions, the
    applied residual moves by at most R per period wherever the observed reference is held
    after a move, and freely (by more than R) in some other period."""
    config = ResidualConfig(base="arc", scenario="random-envelope", hold_rate_limit=1e-3)
    engine = ResidualEngine(config, 4, seeds=[0, 1, 2, 3])
    engine.reset()
    last = engine.applied.value.copy()
    free = 0
    for action in np.random.default_rng(4).uniform(-1, 1, (3000, 4)):
        engine.step(action, autoreset=False)
        change = np.abs(engine.applied.value - last)
        held = engine.applied.held
        assert np.all(change[held] <= 1e-3 + 1e-12)
        free += np.count_nonzero(change[~held] > 1e-3)
        last = engine.applied.value.copy()
    assert free > 0 and engine.applied.held.any()


def test_hold_rate_limit_per_nm_sizes_the_limit_to_the_move_held():
    """``hold_rate_limit_per_nm`` k = 0.002 / Nm: wherever the observed reference is held after
    a move of h, the applied residual moves by at most k h per period, so a small step's
    residual moves less than a large step's; with ``hold_rate_limit`` also set, by at most the
    smaller of the two."""
    for cap in (None, 1e-3):
        config = ResidualConfig(
            base="arc", scenario="random-envelope", hold_rate_limit=cap, hold_rate_limit_per_nm=2e-3
        )
        engine = ResidualEngine(config, 4, seeds=[0, 1, 2, 3])
        engine.reset()
        last = engine.applied.value.copy()
        heights = set()
        for action in np.random.default_rng(4).uniform(-1, 1, (3000, 4)):
            engine.step(action, autoreset=False)
            change = np.abs(engine.applied.value - last)
            held = engine.applied.held
            height = engine.applied.moves["height"]
            limit = 2e-3 * height if cap is None else np.minimum(cap, 2e-3 * height)
            assert np.all(change[held] <= limit[held] + 1e-12)
            heights |= set(np.round(height[held], 3).tolist())
            last = engine.applied.value.copy()
        assert len(heights) > 1  # moves of several heights were held
    assert config.rate_limits(np.array([0.1, 1.0])) == pytest.approx([2e-4, 1e-3])


def test_hold_change_limit_bounds_the_residual_for_its_window_after_a_move_then_frees_it():
    """Eq. (RL8), ``hold_change_limit_per_nm`` C = 0.004 / Nm: on random envelope scenarios
    with random actions, for the first HOLD_CHANGE_WINDOW after a move of h ends the applied
    residual stays within C h of its value when the hold began; later in the same hold it
    leaves that band in some period."""
    from agents.residual.config import HOLD_CHANGE_WINDOW

    config = ResidualConfig(base="arc", scenario="random-envelope", hold_change_limit_per_nm=4e-3)
    window = round(HOLD_CHANGE_WINDOW / config.control_period)
    engine = ResidualEngine(config, 4, seeds=[0, 1, 2, 3])
    engine.reset()
    anchor, periods = np.zeros(4), np.zeros(4, dtype=int)
    was_held = np.zeros(4, dtype=bool)
    bounded = beyond = 0
    for action in np.random.default_rng(5).uniform(-1, 1, (6000, 4)):
        before = engine.applied.value.copy()
        engine.step(action, autoreset=False)
        held = engine.applied.held
        start = held & ~was_held
        anchor = np.where(start, before, anchor)
        periods = np.where(start, 0, periods + 1)
        offset = np.abs(engine.applied.value - anchor)
        band = 4e-3 * engine.applied.moves["height"]
        inside = held & (periods < window)
        assert np.all(offset[inside] <= band[inside] + 1e-12)
        bounded += np.count_nonzero(inside)
        beyond += np.count_nonzero(held & (periods >= window) & (offset > band))
        was_held = held.copy()
    assert bounded > 0 and beyond > 0


def test_hold_change_anchor_recentres_eq_rl8_band_at_zero_where_the_reference_reverses():
    """Eq. (RL8'): with ``hold_change_anchor`` 'zero-on-reversal', a hold that a move through
    0 Nm began (+1 -> -1 Nm, h = 2) bounds a_applied within C h of 0 instead of the hold value
    of the operating point before; a move that keeps the sign (+1 -> +2 Nm) keeps the band
    around a_applied as with 'value'; 'zero' recentres both. A bad name is refused."""
    from agents.residual.shaping import AppliedResidual
    from dvsa_gym.observation import ObservationLayout

    layout = ObservationLayout()
    action = np.array([0.05, 0.05])
    held_value = {}
    for anchor in ("value", "zero-on-reversal", "zero"):
        config = ResidualConfig(
            base="arc", hold_change_limit_per_nm=2e-3, hold_change_anchor=anchor
        )
        applied = AppliedResidual(config, 2, layout)
        obs = np.zeros((2, layout.size))
        obs[:, layout.torque_ref] = 1.0
        for _ in range(10):
            applied(action, None, obs)
        obs[:, layout.torque_ref] = [-1.0, 2.0]  # row 0 reverses, row 1 keeps its sign
        applied(action, None, obs)  # the step's own period
        held_value[anchor] = applied(action, None, obs).copy()  # the hold's first period
        assert applied.held.all()
    bands = 2e-3 * np.array([2.0, 1.0])
    np.testing.assert_allclose(held_value["value"], action)
    np.testing.assert_allclose(held_value["zero-on-reversal"], [bands[0], action[1]])
    np.testing.assert_allclose(held_value["zero"], bands)
    assert ResidualConfig(hold_change_anchor="zero").env_signature()["hold_change_anchor"] == "zero"
    assert "hold_change_anchor" not in ResidualConfig().env_signature()
    with pytest.raises(ValueError, match="hold_change_anchor must be one of"):
        ResidualConfig(hold_change_anchor="previous")


def test_bad_residual_config_names_the_field():
    with pytest.raises(ValueError, match="base"):
        ResidualConfig(base="lqr")
    with pytest.raises(ValueError, match="decision_period"):
        ResidualConfig(decision_period=1.5e-4)
    with pytest.raises(ValueError, match="residual_highpass"):
        ResidualConfig(residual_highpass=5e-5)
    with pytest.raises(ValueError, match="switch_gate"):
        ResidualConfig(switch_gate="no")
    with pytest.raises(ValueError, match="overshoot_penalty"):
        ResidualConfig(overshoot_penalty=-1.0)
    for scales in ((0.2, 0.1), (0.2, 0.2, 0.1, 0.0), "fast"):
        with pytest.raises(ValueError, match="level_scales"):
            ResidualConfig(level_scales=scales)
    with pytest.raises(ValueError, match="level_scales"):
        ResidualConfig(base="none", level_scales=(0.2, 0.2, 0.1, 0.1))
    for hold in (0.0, 1.5, float("nan"), "low"):
        with pytest.raises(ValueError, match="hold_scale"):
            ResidualConfig(hold_scale=hold)
    with pytest.raises(ValueError, match="overshoot_guard"):
        ResidualConfig(overshoot_guard=-0.1)
    with pytest.raises(ValueError, match="hold_scale_per_nm"):
        ResidualConfig(hold_scale_per_nm=0.0)
    with pytest.raises(ValueError, match="hold_rate_limit"):
        ResidualConfig(hold_rate_limit=-1e-3)
    with pytest.raises(ValueError, match="hold_rate_limit_per_nm"):
        ResidualConfig(hold_rate_limit_per_nm=float("inf"))


def test_vec_env_episode_end_carries_terminal_observation():
    config = ResidualConfig(base="none", decision_period=1e-3, random_duration=0.003)
    env = ResidualVecEnv(config, 2, seed=0)
    env.reset()
    for _ in range(3):
        _, _, dones, infos = env.step(np.zeros((2, 1)))
    assert dones.all()
    assert all("terminal_observation" in info and info["TimeLimit.truncated"] for info in infos)


def test_train_writes_model_config_and_tensorboard_logs(tmp_path):
    out, logs = tmp_path / "model", tmp_path / "runs"
    assert train.main([*TINY, "--base", "none", "--out", str(out), "--logdir", str(logs)]) == 0
    config = json.loads((out / "config.json").read_text())
    assert config["status"] == "finished" and config["num_timesteps"] >= 256
    assert {"numpy", "torch", "stable_baselines3", "cpu", "torch_cpu_capability"} <= set(
        config["versions"]
    )
    assert list(logs.rglob("events.out.tfevents*"))
    policy = load_policy(out)
    action, _ = policy.predict(np.zeros((3, 13)))
    assert action["motor"].shape == (3, 1) and np.isfinite(action["motor"]).all()


def test_interrupted_training_leaves_a_checkpoint_that_resume_continues(tmp_path, monkeypatch):
    import agents.residual.training as training

    out = tmp_path / "model"
    original = training.AtomicCheckpoint._on_step

    def interrupt(self):
        if self.n_calls == 40:
            raise KeyboardInterrupt
        return original(self)

    monkeypatch.setattr(training.AtomicCheckpoint, "_on_step", interrupt)
    args = [*TINY, "--base", "none", "--out", str(out), "--logdir", str(tmp_path / "runs")]
    assert train.main(args) == 0
    config = json.loads((out / "config.json").read_text())
    assert config["status"] == "interrupted"
    interrupted_at = config["num_timesteps"]
    assert 0 < interrupted_at < 256
    monkeypatch.setattr(training.AtomicCheckpoint, "_on_step", original)
    assert train.main([*args, "--resume", str(out / "checkpoint.zip")]) == 0
    config = json.loads((out / "config.json").read_text())
    assert config["status"] == "finished" and config["num_timesteps"] >= 256
    (out / "config.json").write_text("{not json")
    assert train.main([*args, "--resume", str(out / "checkpoint.zip")]) == 2  # says which file


def test_model_files_from_before_the_preview_option_are_preview_on_and_off_is_its_own_task():
    """``preview`` was added after model files were written: a record leaves it out at True
    (what those files had), so they still match; a preview-off task differs in the record and
    in the observation names of the signature."""
    from agents.residual.modelfile import task_record

    on, off = task_record(ResidualConfig()), task_record(ResidualConfig(preview=False))
    assert "preview" not in on["residual"] and off["residual"]["preview"] is False
    assert on["signature"]["observation"] == list(FEATURE_NAMES)
    assert off["signature"]["observation"] != on["signature"]["observation"]
    earlier = Path(__file__).resolve().parents[1] / "models" / "pure-rl"  # from before it
    assert "preview" not in json.loads((earlier / "config.json").read_text())["residual"]
    assert load_policy(earlier).config.preview is True
    with pytest.raises(ValueError, match="preview"):
        ResidualConfig(preview="no")


def test_overshoot_penalty_is_a_reward_term_that_earlier_model_files_had_at_zero():
    """``overshoot_penalty`` changes the reward only: the signature (what a model's inputs and
    outputs mean) is the same at any c_o, a record leaves the field out at 0, and a model file
    from before the field loads with c_o = 0."""
    from agents.residual.modelfile import task_record

    off, on = task_record(ResidualConfig()), task_record(ResidualConfig(overshoot_penalty=2.0))
    assert "overshoot_penalty" not in off["residual"]
    assert on["residual"]["overshoot_penalty"] == 2.0
    assert on["signature"] == off["signature"]
    earlier = Path(__file__).resolve().parents[1] / "models" / "pure-rl"
    assert load_policy(earlier).config.overshoot_penalty == 0.0


def test_a_preview_off_run_trains_reloads_with_its_preview_off_and_resumes(tmp_path):
    out = tmp_path / "model"
    args = [*TINY, "--no-preview", "--out", str(out), "--logdir", str(tmp_path / "runs")]
    assert train.main(args) == 0
    assert load_policy(out).config.preview is False
    more = [*args, "--timesteps", "384", "--resume", str(out / "checkpoint.zip")]
    assert train.main(more) == 0
    on = [*TINY, "--preview", "--out", str(out), "--resume", str(out / "checkpoint.zip")]
    assert train.main(on) == 2  # refused: the preview-on task is another task


def test_resuming_a_run_from_before_validation_suite_keeps_the_suite_it_selected_on(tmp_path):
    """A folder written before --validation-suite existed selected on ``validation``; resuming it
    with today's defaults (``validation-envelope``) must not compare S across two suites."""
    out = tmp_path / "model"
    args = [*TINY, "--base", "none", "--out", str(out), "--logdir", str(tmp_path / "runs")]
    assert train.main(args) == 0
    config = json.loads((out / "config.json").read_text())
    del config["options"]["validation_suite"]  # as an older train.py wrote it
    (out / "config.json").write_text(json.dumps(config))
    more = [*args, "--timesteps", "384", "--resume", str(out / "checkpoint.zip")]
    assert train.main(more) == 0
    assert json.loads((out / "config.json").read_text())["options"]["validation_suite"] == (
        "validation"
    )


def test_a_resumed_selection_does_not_compare_s_with_a_model_scored_on_other_families(tmp_path):
    """A run resumed after its validation suite gained a family (``validation-envelope`` gained
    ``mismatch-40``) starts selection afresh: its kept model's S came from another suite."""
    from agents.residual.training import FamilySelection
    from agents.residual.validation import FamilyValidator

    validator = FamilyValidator(ResidualConfig(base="drc-i"), _tiny_suite())
    common = {"best classical": 0.9, "worst": 0.9}
    same = {"decisions": 10, "ratios": {"step": 0.9, "randomized": 0.8, **common}}
    other = {"decisions": 10, "ratios": {"step": 0.9, **common}}
    assert FamilySelection(validator, tmp_path / "m.zip", same).best == same
    fresh = FamilySelection(validator, tmp_path / "m.zip", other)
    assert fresh.best is None and fresh.best_key == (True, np.inf)


def test_missing_corrupt_or_mismatched_model_is_refused(tmp_path):
    with pytest.raises(ValueError, match="does not exist"):
        load_policy(tmp_path / "nothing")
    out = tmp_path / "model"
    train.main([*TINY, "--base", "none", "--out", str(out), "--logdir", str(tmp_path / "runs")])
    with pytest.raises(ValueError, match="control_period"):
        load_policy(out, control_period=2e-4)
    config = json.loads((out / "config.json").read_text())
    config["signature"]["decision_period"] = 0.5
    (out / "config.json").write_text(json.dumps(config))
    with pytest.raises(ValueError, match="another env configuration"):
        load_policy(out)
    (out / "config.json").write_text("{not json")
    with pytest.raises(ValueError, match="corrupt"):
        load_policy(out)
    good = tmp_path / "good"
    train.main([*TINY, "--base", "none", "--out", str(good), "--logdir", str(tmp_path / "runs")])
    with zipfile.ZipFile(good / "model.zip", "w") as broken:
        broken.writestr("junk", "junk")
    with pytest.raises(ValueError, match="corrupt"):
        load_policy(good)


class _ZeroModel:
    """Stands in for a trained model whose residual is exactly zero."""

    def predict(self, observation, deterministic=True):
        return np.zeros((len(observation), 1), dtype=np.float32), None


@pytest.mark.parametrize("base", ["gs", "drc-i"])
def test_zero_residual_reproduces_the_base_controller_exactly(base):
    from agents import make_controller
    from agents.evaluation import run_case, scenario_case
    from agents.residual import ResidualPolicy
    from dvsa_gym.params import DVSAParams

    config = ResidualConfig(base=base)
    zero = ResidualPolicy(_ZeroModel(), config, DVSAParams())
    case = scenario_case("step-3", "realistic", seeds=(0, 1))
    result = run_case(case, {"base": make_controller(base), "zero residual": zero})
    for plain, residual in zip(
        result.episodes["base"], result.episodes["zero residual"], strict=True
    ):
        np.testing.assert_array_equal(plain.torque, residual.torque)
        np.testing.assert_array_equal(plain.motor_torque, residual.motor_torque)


class _PhaseModel:
    """Stands in for a trained model that asks for +0.5 normally and -0.5 once it sees the base
    supervisor switching (observation entry "base phase: switching")."""

    def predict(self, observation, deterministic=True):
        switching = observation[:, FEATURE_NAMES.index("base phase: switching (0/1)")]
        return np.where(switching > 0, -0.5, 0.5).astype(np.float32)[:, None], None


@pytest.mark.parametrize("gate", [True, False])
def test_residual_holds_its_pre_switch_value_while_the_supervisor_switches(gate):
    from agents import make_controller
    from agents.classical.controller import SWITCH
    from agents.residual import ResidualPolicy
    from dvsa_gym.params import DVSAParams
    from dvsa_gym.scenarios import ReferenceSegment, Scenario, StiffnessRequest
    from dvsa_gym.vector_env import DVSATorqueVectorEnv

    scenario = Scenario(
        "switch under a constant reference",
        0.4,
        (ReferenceSegment("step", 0.0, value=0.5),),
        stiffness=(StiffnessRequest(0.1, 3),),
    )
    params = DVSAParams()
    env = DVSATorqueVectorEnv(num_envs=1, scenario=scenario, nonidealities="ideal")
    policy = ResidualPolicy(_PhaseModel(), ResidualConfig(switch_gate=gate), params)
    twin = make_controller("drc-i", params)  # sees the same observations: its command is u_base
    twin.reset(1)
    obs, _ = env.reset(seed=0)
    phases, residuals = [], []
    for _ in range(round(scenario.duration / 1e-4)):
        action, _ = policy.predict(obs)
        u_base, _ = twin.act(obs)
        phases.append(int(policy.base.phase[0]))
        residuals.append(float(action["motor"][0, 0]) * params.motor_torque_limit - u_base[0])
        obs, *_ = env.step(action)
    phases, residuals = np.array(phases), np.array(residuals)
    switching = phases == SWITCH
    assert switching.sum() > 100 and (~switching).sum() > 100  # the 0.1 s switch ran
    full = 0.5 * 0.2 * params.motor_torque_limit
    # Outside the switch the agent's +0.5 applies; inside it, the held +0.5 (gate) or its -0.5.
    np.testing.assert_allclose(residuals[~switching], full, atol=1e-6)
    np.testing.assert_allclose(residuals[switching], full if gate else -full, atol=1e-6)


def test_highpass_lets_a_steady_residual_decay_and_freezes_during_a_switch():
    from types import SimpleNamespace

    from agents.classical.controller import SWITCH, TRACK
    from agents.residual import AppliedResidual

    config = ResidualConfig(switch_gate=True, residual_highpass=0.01)  # tau_h = 100 periods
    applied = AppliedResidual(config, 1)
    base = SimpleNamespace(phase=np.array([TRACK]))
    a = np.array([0.5])
    values = [applied(a, base)[0] for _ in range(300)]
    # Eq. (RL4): a_applied_k = a (1 - T / tau_h)^k for a constant a.
    np.testing.assert_allclose(values, 0.5 * 0.99 ** np.arange(300), rtol=1e-12)
    base.phase[:] = SWITCH
    frozen = [applied(-a, base)[0] for _ in range(50)]
    np.testing.assert_array_equal(frozen, values[-1])
    base.phase[:] = TRACK
    assert applied(-a, base)[0] == pytest.approx(-0.5 - 0.5 * (1 - 0.99**300))  # a - m


def test_untrained_policy_adds_a_zero_residual():
    options = train.parse_args(["--base", "gs", "--n-envs", "2"])
    env = ResidualVecEnv(ResidualConfig(base="gs", random_duration=0.01), 2, seed=0)
    model = train.build_model(options, env, tensorboard_log=None)
    obs = env.reset()
    action, _ = model.predict(obs, deterministic=True)
    np.testing.assert_array_equal(action, np.zeros_like(action))


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_each_algorithm_trains_saves_reloads_and_evaluates_one_episode(tmp_path, algo):
    from agents.evaluation import run_case, scenario_case

    out = tmp_path / "model"
    args = [*TINY, "--algo", algo, "--base", "gs", "--out", str(out)]
    assert train.main([*args, "--logdir", str(tmp_path / "runs")]) == 0
    policy = load_policy(out)
    result = run_case(scenario_case("step-0", "realistic"), {"residual": policy})
    (episode,) = result.episodes["residual"]
    assert episode.time.size == 10_001 and np.isfinite(episode.torque).all()
    assert not episode.terminated


def test_tensorboard_events_hold_the_validation_control_metrics(tmp_path):
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    logs = tmp_path / "runs"
    args = [*TINY, "--base", "gs", "--out", str(tmp_path / "m"), "--logdir", str(logs)]
    assert train.main([*args, "--decision-period", "1e-3"]) == 0  # 20-decision episodes end
    (events,) = logs.rglob("events.out.tfevents*")
    accumulator = EventAccumulator(str(events))
    accumulator.Reload()
    tags = set(accumulator.Tags()["scalars"])
    expected = {
        "eval/mean_reward",
        "eval/iae_Nms",
        "eval/max_abs_error_Nm",
        "eval/refused_switches",
        "eval/limit_violations",
        "rollout/ep_rew_mean",
    }
    assert expected <= tags, f"missing {sorted(expected - tags)}"
    iae = [point.value for point in accumulator.Scalars("eval/iae_Nms")]
    assert iae and all(value > 0 for value in iae)


def _tiny_step(level: int, duration: float = 0.03):
    from dvsa_gym.scenarios import ReferenceSegment, Scenario

    return Scenario(
        f"tiny step at level {level}",
        duration,
        (ReferenceSegment("step", 0.005, value=1.0),),
        initial_level=level,
    )


def _tiny_suite():
    from agents.evaluation.suites import EvalCase

    return (
        EvalCase("tiny step", _tiny_step(0), "step", nonidealities="realistic", seeds=(5, 6)),
        EvalCase("tiny stiff", _tiny_step(3), "randomized", nonidealities="training", seeds=(7,)),
    )


def test_family_validator_scores_what_evaluate_scores():
    from agents import make_controller
    from agents.evaluation import run_case
    from agents.residual.validation import FamilyValidator

    suite = _tiny_suite()
    scores = FamilyValidator(ResidualConfig(base="drc-i"), suite).run_base()
    for case in suite:
        result = run_case(case, {"drc-i": make_controller("drc-i")})
        iae = [np.sum(np.abs(e.torque - e.torque_ref)[1:]) * 1e-4 for e in result.episodes["drc-i"]]
        assert scores.iae[case.family] == pytest.approx(np.mean(iae), rel=1e-6)
    assert scores.terminated == 0 and scores.refused_switches == 0


def test_family_validator_measures_the_step_overshoot_that_evaluate_measures():
    """Eq. (RL5″) reads issue 14's overshoot check off the validation rollouts: the same
    segments (E10) and the same overshoot (E8) as the evaluator's metrics, step by step."""
    from agents import make_controller
    from agents.evaluation import run_case
    from agents.evaluation.metrics import episode_metrics
    from agents.residual.validation import FamilyValidator
    from dvsa_gym.params import DVSAParams

    suite = _tiny_suite()
    scores = FamilyValidator(ResidualConfig(base="drc-i"), suite, overshoot=True).run_base()
    limit = DVSAParams().motor_torque_limit
    expected = []
    for case in suite:
        result = run_case(case, {"drc-i": make_controller("drc-i")})
        for episode in result.episodes["drc-i"]:
            metrics = episode_metrics(episode, result.scenario, limit)
            expected += [s["overshoot_pct"] for s in metrics["segments"] if s["kind"] == "step"]
    assert len(expected) == 3 and max(expected) > 0.0  # one step per episode, some overshoot
    # to the float32 cast of the evaluator's motor action, as the IAE above
    measured = [x for episode in scores.step_overshoot_pct for x in episode]
    assert [len(episode) for episode in scores.step_overshoot_pct] == [1, 1, 1]
    np.testing.assert_allclose(measured, expected, rtol=1e-6, atol=1e-9)
    plain = FamilyValidator(ResidualConfig(base="drc-i"), suite).run_base()
    assert plain.step_overshoot_pct is None and plain.iae == scores.iae  # recording is passive


def test_selection_key_ranks_models_over_the_overshoot_margin_after_all_within_it():
    from agents.residual.validation import selection_key

    def record(worst: float, excess: float | None, margin: float | None = 1.0) -> dict:
        out = {"ratios": {"worst": worst}}
        if margin is not None:
            out.update(overshoot_margin_pp=margin, overshoot_excess_pp=excess)
        return out

    within, better_but_over = record(1.05, 0.8), record(0.90, 1.2)
    assert selection_key(within) < selection_key(better_but_over)  # Eq. (RL5″)
    assert selection_key(record(0.95, 0.9)) < selection_key(within)  # within: S decides
    assert selection_key(record(0.80, 3.0)) > selection_key(record(1.20, 2.0))  # over: excess
    assert selection_key(record(0.90, None)) > selection_key(record(1.5, 9.0))  # unmeasured
    assert selection_key(record(0.9, None, margin=None)) == (False, 0.9)  # Eq. (RL5)


def test_the_overshoot_excess_compares_each_episode_over_the_segments_both_have():
    from agents.residual.validation import FamilyScores, overshoot_excess

    def scores(overshoots: list[list[float]]) -> FamilyScores:
        return FamilyScores({"step": 1.0}, {"step": len(overshoots)}, 0, 0, overshoots)

    base = scores([[0.0, 2.0], [1.0]])
    assert overshoot_excess(scores([[0.5, 2.5], [3.0]]), base) == 2.0  # episode 2: 3 - 1
    ended_early = scores([[0.5], [1.2]])  # its first episode ended at a limit after one step
    assert overshoot_excess(ended_early, base) == pytest.approx(0.5)
    with pytest.raises(ValueError, match="episodes"):
        overshoot_excess(scores([[0.0]]), base)


@pytest.mark.parametrize("value", ["-1", "nan", "inf"])
def test_train_refuses_a_negative_or_non_finite_overshoot_margin(value, capsys):
    with pytest.raises(SystemExit):
        train.parse_args(["--selection-overshoot-margin", value])
    assert "--selection-overshoot-margin" in capsys.readouterr().err


def test_family_validator_scores_what_evaluate_scores_with_arc_on_the_envelope_presets():
    """The envelope's selection suite runs ``arc`` (its observer gain depends on the sensors)
    under the envelope's presets: random +/-40 % plants, ideal and 3x-noise sensors."""
    from agents import make_controller
    from agents.evaluation import run_case
    from agents.evaluation.suites import EvalCase
    from agents.residual.validation import FamilyValidator

    suite = (
        EvalCase(
            "ideal", _tiny_step(2), "randomized-40", nonidealities="envelope-ideal", seeds=(3,)
        ),
        EvalCase("noisy", _tiny_step(1), "sensors", nonidealities="envelope-noisy", seeds=(4, 5)),
    )
    scores = FamilyValidator(ResidualConfig(base="arc"), suite).run_base()
    for case in suite:
        result = run_case(case, {"arc": make_controller("arc")})
        iae = [np.sum(np.abs(e.torque - e.torque_ref)[1:]) * 1e-4 for e in result.episodes["arc"]]
        assert scores.iae[case.family] == pytest.approx(np.mean(iae), rel=1e-6)


def test_family_validator_simulates_a_mismatched_plant_under_the_nominal_controller():
    """A ``mismatch-40`` case shares an engine with the nominal cases of its sensor preset, its
    rows simulating the case's plant while ``arc`` keeps the nominal model, as the evaluator
    runs it; each case scores as it does alone (to round-off: NumPy's matrix products in
    ``arc``'s law may sum in another order for another number of rows)."""
    from agents import make_controller
    from agents.evaluation import run_case
    from agents.evaluation.suites import NOMINAL, EvalCase
    from agents.residual.validation import FamilyValidator

    heavy = NOMINAL.replace(load_inertia=NOMINAL.load_inertia * 1.4)
    suite = (
        EvalCase("nominal", _tiny_step(1), "step", seeds=(8,)),
        EvalCase("heavy", _tiny_step(1), "mismatch-40", plant=heavy, seeds=(8,)),
    )
    scores = FamilyValidator(ResidualConfig(base="arc"), suite).run_base()
    for case in suite:
        result = run_case(case, {"arc": make_controller("arc")})
        iae = [np.sum(np.abs(e.torque - e.torque_ref)[1:]) * 1e-4 for e in result.episodes["arc"]]
        assert scores.iae[case.family] == pytest.approx(np.mean(iae), rel=1e-6)
    assert scores.iae["mismatch-40"] != pytest.approx(scores.iae["step"], rel=1e-3)
    validator = FamilyValidator(ResidualConfig(base="arc"), suite)
    assert validator.batch_sizes == (2,)  # one engine for both plants
    for case in suite:
        alone = FamilyValidator(ResidualConfig(base="arc"), (case,)).run_base()
        assert alone.iae[case.family] == pytest.approx(scores.iae[case.family], rel=1e-12)


def test_model_actor_is_exactly_sb3_predict():
    import torch

    from agents.residual import model_actor

    env = ResidualVecEnv(ResidualConfig(random_duration=0.01), 4, seed=0)
    model = train.build_model(train.parse_args(["--n-envs", "4"]), env, tensorboard_log=None)
    generator = torch.Generator().manual_seed(0)
    with torch.no_grad():  # a policy that is not the zero-head start
        for parameter in model.policy.parameters():
            parameter += 0.5 * torch.randn(parameter.shape, generator=generator)
    obs = np.random.default_rng(0).normal(0, 2, (64, len(FEATURE_NAMES))).astype(np.float32)
    expected, _ = model.predict(obs, deterministic=True)
    actual = model_actor(model)(obs)
    assert np.abs(actual).max() == 1.0 and np.abs(actual).min() < 1.0  # some clipped, some not
    np.testing.assert_array_equal(actual, expected.reshape(-1).astype(np.float64))


def test_family_selection_keeps_the_model_with_the_lowest_worst_family_ratio(tmp_path):
    import torch
    from stable_baselines3.common.logger import configure

    from agents.residual.training import FamilySelection
    from agents.residual.validation import FamilyValidator

    env = ResidualVecEnv(ResidualConfig(random_duration=0.01), 2, seed=0)
    model = train.build_model(train.parse_args(["--n-envs", "2"]), env, tensorboard_log=None)
    model.set_logger(configure(None, []))
    kept = tmp_path / "model.zip"
    selection = FamilySelection(FamilyValidator(env.engine.config, _tiny_suite()), kept)
    selection.init_callback(model)
    selection.on_step()  # the untrained policy is the base controller: every ratio is 1
    assert {k: selection.best["ratios"][k] for k in ("step", "randomized")} == {
        "step": 1.0,
        "randomized": 1.0,
    }
    worst = selection.best["ratios"]["worst"]
    assert kept.is_file() and selection.best_key == (False, worst) and worst >= 1.0
    first = selection.best_key
    kept.unlink()
    with torch.no_grad():
        model.policy.action_net.bias.fill_(1.0)  # a full positive residual: far worse
    selection.on_step()
    assert selection.best_key == first and not kept.exists()


def test_family_selection_with_an_overshoot_margin_records_and_ranks_by_the_excess(tmp_path):
    import torch
    from stable_baselines3.common.logger import configure

    from agents.residual.training import FamilySelection
    from agents.residual.validation import FamilyValidator

    env = ResidualVecEnv(ResidualConfig(random_duration=0.01), 2, seed=0)
    model = train.build_model(train.parse_args(["--n-envs", "2"]), env, tensorboard_log=None)
    model.set_logger(configure(None, []))
    kept = tmp_path / "model.zip"
    validator = FamilyValidator(env.engine.config, _tiny_suite(), overshoot=True)
    with pytest.raises(ValueError, match="overshoot=True"):
        FamilySelection(
            FamilyValidator(env.engine.config, _tiny_suite()),
            kept,
            None,
            None,
            overshoot_margin=1.0,
        )
    selection = FamilySelection(validator, kept, overshoot_margin=1.0)
    selection.init_callback(model)
    selection.on_step()  # the untrained policy is the base: no excess, within the margin
    assert selection.best["overshoot_excess_pp"] == 0.0
    assert selection.best["overshoot_margin_pp"] == 1.0 and selection.best_key[0] is False
    kept.unlink()
    with torch.no_grad():
        model.policy.action_net.bias.fill_(1.0)  # a full positive residual: overshoots
    selection.on_step()
    assert not kept.exists() and selection.best["overshoot_excess_pp"] == 0.0


def test_a_mean_target_below_one_holds_the_mean_to_that_fraction_of_the_best_classical():
    from agents.residual.validation import FamilyScores, selection_score

    def scores(step: float, sine: float) -> FamilyScores:
        return FamilyScores({"step": step, "sine": sine}, {"step": 1, "sine": 1}, 0, 0)

    base = scores(1.0, 1.0)
    model = scores(1.02, 0.7)  # 2 % worse on steps, mean 0.86 of the base's
    plain = selection_score(model, base, {"arc": base})
    assert plain["best classical"] == pytest.approx(0.86)
    assert plain["worst"] == pytest.approx(1.02)  # Eq. (RL5): the step family decides
    held = selection_score(model, base, {"arc": base}, mean_target=0.8)
    assert held["best classical"] == pytest.approx(0.86)  # the logged ratio is the raw one
    assert held["worst"] == pytest.approx(0.86 / 0.8)  # the mean, 7.5 % short of 0.8, decides
    for bad in (0.0, 1.5, float("nan")):
        with pytest.raises(ValueError, match="mean_target must be in \\(0, 1\\]"):
            selection_score(model, base, {"arc": base}, mean_target=bad)


@pytest.mark.parametrize("value", ["0", "1.2", "nan"])
def test_train_refuses_a_selection_mean_target_outside_0_1(value, capsys):
    with pytest.raises(SystemExit):
        train.parse_args(["--selection-mean-target", value])
    assert "--selection-mean-target must be in (0, 1]" in capsys.readouterr().err


def test_observe_applied_shows_the_agent_the_residual_the_shapers_let_through():
    """With a rate limit the applied residual lags the agent's action; ``observe_applied``
    puts a_applied of the last period in entry 17 of Eq. (RL2), renamed in the signature."""
    from agents.residual.features import APPLIED_FEATURE, PREVIOUS_ACTION, feature_names

    config = ResidualConfig(
        base="arc", scenario="random-envelope", hold_rate_limit=1e-4, observe_applied=True
    )
    assert feature_names(config)[17] == APPLIED_FEATURE
    assert feature_names(ResidualConfig())[17] == PREVIOUS_ACTION
    assert config.env_signature()["observe_applied"] is True
    assert "observe_applied" not in ResidualConfig().env_signature()
    engine = ResidualEngine(config, 4, seeds=[0, 1, 2, 3])
    obs = engine.reset()
    assert np.all(obs[:, 17] == 0.0)
    lagged = 0
    for action in np.random.default_rng(5).uniform(-1, 1, (2000, 4)):
        obs, *_ = engine.step(action, autoreset=False)
        np.testing.assert_array_equal(obs[:, 17], engine.applied.value.astype(np.float32))
        lagged += np.count_nonzero(np.abs(engine.applied.value - action) > 1e-3)
    assert lagged > 0  # the rate limit held the applied residual back somewhere
    with pytest.raises(ValueError, match="observe_applied"):
        ResidualConfig(observe_applied=1)


@pytest.mark.parametrize(
    ("flags", "trained_as"),
    [
        (
            ["--hold-rate-limit-per-nm", "1e-3", "--observe-applied"],
            lambda c: c.observe_applied and c.hold_rate_limit_per_nm == 1e-3,
        ),
        (["--observe-noise"], lambda c: c.observe_noise),
        (["--observe-estimates"], lambda c: c.observe_estimates),
        (["--observe-history"], lambda c: c.observe_history),
        (["--bumpless-start"], lambda c: c.bumpless_start),
    ],
    ids=[
        "rate-limited-observe-applied",
        "observe-noise",
        "observe-estimates",
        "observe-history",
        "bumpless-start",
    ],
)
def test_a_model_with_policy_state_scores_the_same_in_validation_and_evaluate(
    tmp_path, flags, trained_as
):
    """The deployed policy (``evaluate.py``) rebuilds the state that the training engine keeps
    across control periods, a_applied and entry 17 (a rate-limited ``--observe-applied``
    model), Eq. (RL9)'s noise estimate (``--observe-noise``) or, from the base's own state,
    Eq. (RL12)'s estimates (``--observe-estimates``): a trained folder, its weights perturbed so
    that the residual is not zero, scores the same IAE both ways."""
    import torch
    from stable_baselines3 import PPO

    from agents.evaluation import run_case
    from agents.residual import model_actor
    from agents.residual.policy import ResidualPolicy
    from agents.residual.validation import FamilyValidator

    out = tmp_path / "model"
    flags = ["--base", "arc", *flags]
    assert train.main([*TINY, *flags, "--out", str(out), "--logdir", str(tmp_path / "r")]) == 0
    model = PPO.load(out / "model.zip", device="cpu")
    generator = torch.Generator().manual_seed(1)
    with torch.no_grad():
        for parameter in model.policy.parameters():  # a policy whose action follows its input
            parameter += 0.3 * torch.randn(parameter.shape, generator=generator)
    loaded = load_policy(out)
    policy = ResidualPolicy(model, loaded.config, loaded.params)  # the perturbed weights
    assert trained_as(policy.config)
    (case,) = _tiny_suite()[:1]
    scores = FamilyValidator(policy.config, (case,)).run(model_actor(model))
    result = run_case(case, {"residual": policy})
    iae = [np.sum(np.abs(e.torque - e.torque_ref)[1:]) * 1e-4 for e in result.episodes["residual"]]
    base = FamilyValidator(policy.config, (case,)).run_base()
    assert scores.iae[case.family] != pytest.approx(base.iae[case.family], rel=1e-3)
    assert scores.iae[case.family] == pytest.approx(np.mean(iae), rel=1e-6)


def test_the_noise_estimate_measures_white_noise_and_ignores_smooth_motion():
    """Eq. (RL9): sigma of white noise on the deflection reading, in units of 2 urad (on
    average over time within a few percent; each reading is a 10 ms average, so it scatters
    more); 0 to rounding where the reading moves as a quadratic in time (a settled hold, a
    ramp, a constant acceleration); each row on its own, restarted by ``reset_rows``."""
    from agents.residual.features import NoiseEstimate
    from dvsa_gym.observation import ObservationLayout

    layout = ObservationLayout()
    estimate = NoiseEstimate(3, 1e-4, layout.deflection)
    obs = np.zeros((3, layout.size))
    rng = np.random.default_rng(0)
    values = []
    for k in range(5000):
        t = k * 1e-4
        obs[0, layout.deflection] = 2e-6 * rng.standard_normal()
        obs[1, layout.deflection] = 1e-3 + 0.5 * t - 20.0 * t * t
        obs[2, layout.deflection] = 6e-6 * rng.standard_normal() + 1e-3 * np.sin(20 * np.pi * t)
        estimate.update(obs)
        values.append(estimate.value.copy())
    mean = np.mean(values[1000:], axis=0)
    assert mean[0] == pytest.approx(1.0, rel=0.03)
    assert np.max(np.asarray(values)[:, 1]) < 1e-3
    assert mean[2] == pytest.approx(3.0, rel=0.03)
    estimate.reset_rows(np.array([True, False, False]))
    assert estimate.value[0] == 0.0 and estimate.value[2] > 2.0


def test_observe_noise_ends_the_observation_with_the_noise_estimate():
    """With ``observe_noise`` the last entry of Eq. (RL2) is Eq. (RL9) on the readings: near 0
    with exact sensors (only the motion's third difference), about 1 with the realistic ones
    and about 3 with the noisy preset; it is in the signature only when on."""
    from agents.residual.features import NOISE_FEATURE, feature_names

    assert NOISE_FEATURE not in feature_names(ResidualConfig())
    assert "observe_noise" not in ResidualConfig().env_signature()
    seen = {}
    for preset in ("envelope-ideal", "envelope", "envelope-noisy"):
        config = ResidualConfig(base="arc", nonidealities=preset, observe_noise=True)
        assert feature_names(config)[-1] == NOISE_FEATURE
        assert config.env_signature()["observe_noise"] is True
        engine = ResidualEngine(config, 2, seeds=[0, 1])
        obs = engine.reset()
        assert obs.shape[1] == len(feature_names(config))
        for _ in range(300):
            obs, *_ = engine.step(np.zeros(2), autoreset=False)
        np.testing.assert_array_equal(obs[:, -1], engine.noise.value.astype(np.float32))
        seen[preset] = obs[:, -1]
    assert np.all(seen["envelope-ideal"] < 0.2)
    assert np.all((seen["envelope"] > 0.7) & (seen["envelope"] < 1.5))
    assert np.all((seen["envelope-noisy"] > 2.2) & (seen["envelope-noisy"] < 4.0))
    with pytest.raises(ValueError, match="observe_noise"):
        ResidualConfig(observe_noise=1)


def test_observe_estimates_ends_the_observation_with_arcs_adapted_parameters():
    """With ``observe_estimates`` the last six entries of Eq. (RL2) are Eq. (RL12): near 0 at an
    episode's start (arc starts at its initial estimates and has adapted once), then what it
    has adapted, in units of its projection range; it is in the signature, the validator's
    classical references run without it, and it needs the ``arc`` base."""
    from agents.residual.features import ESTIMATE_FEATURES, base_estimates, feature_names

    config = ResidualConfig(base="arc", nonidealities="training", observe_estimates=True)
    assert feature_names(config)[-6:] == ESTIMATE_FEATURES
    assert config.env_signature()["observe_estimates"] is True
    assert "observe_estimates" not in ResidualConfig(base="arc").env_signature()
    engine = ResidualEngine(config, 3, seeds=[1, 2, 3])
    assert np.all(np.abs(engine.reset()[:, -6:]) < 1e-4)
    for _ in range(2000):
        obs, *_ = engine.step(np.zeros(3))
    expected = (engine.base.estimates - engine.base.initial) / np.where(
        engine.base.range > 0, engine.base.range, 1.0
    )
    np.testing.assert_allclose(obs[:, -6:], expected.astype(np.float32), rtol=1e-6)
    np.testing.assert_array_equal(base_estimates(engine.base), expected)
    assert np.any(np.abs(obs[:, -6:]) > 1e-3)  # arc has adapted something
    from agents.evaluation.suites import suite
    from agents.residual.validation import FamilyValidator

    validator = FamilyValidator(config, suite("validation-envelope")[:1])
    pid = validator.run_controller("pid").iae  # the classical references run without it
    assert pid and all(np.isfinite(v) and v > 0 for v in pid.values())
    with pytest.raises(ValueError, match="observe_estimates needs base 'arc'"):
        ResidualConfig(base="drc-i", observe_estimates=True)
    with pytest.raises(ValueError, match="observe_estimates must be True or False"):
        ResidualConfig(base="arc", observe_estimates="yes")


@pytest.mark.parametrize("base", ["arc", "none"])
def test_observe_history_ends_the_observation_with_the_readings_of_1_to_128_periods_ago(base):
    """With ``observe_history`` the last 16 entries of Eq. (RL2) are Eq. (RL13): the torque
    error and u_base / tau_max as they were 1, 2, 4, ..., 128 control periods ago (clipped to
    [-10, 10] as every entry), the first values where the episode is younger than that; a
    restarted row starts its memory over; it is in the signature."""
    from agents.residual.features import HISTORY_FEATURES, HISTORY_LAGS, feature_names

    config = ResidualConfig(base=base, nonidealities="realistic", observe_history=True)
    assert feature_names(config)[-16:] == HISTORY_FEATURES
    assert config.env_signature()["observe_history"] is True
    assert "observe_history" not in ResidualConfig(base=base).env_signature()
    engine = ResidualEngine(config, 2, seeds=[1, 2])
    layout, tau_max = engine.layout, engine.params.motor_torque_limit
    errors, commands = [], []

    def remember() -> None:
        errors.append(engine.obs[:, layout.torque_ref] - engine.obs[:, layout.torque])
        commands.append(engine.base_command / tau_max)

    obs = engine.reset()
    remember()
    np.testing.assert_allclose(obs[:, -16:-8], np.repeat(errors[0][:, None], 8, 1), atol=1e-6)
    actions = np.random.default_rng(0).uniform(-0.5, 0.5, (300, 2))
    for action in actions:
        obs, *_ = engine.step(action)
        remember()
    for j, lag in enumerate(HISTORY_LAGS):
        then = max(len(errors) - 1 - lag, 0)
        np.testing.assert_allclose(obs[:, -16 + j], np.clip(errors[then], -10, 10), atol=1e-6)
        np.testing.assert_allclose(obs[:, -8 + j], commands[then], atol=1e-6)
    assert np.ptp(obs[:, -16:-8]) > 1e-3  # the readings differ over 12.8 ms
    engine.reset_rows(np.array([True, False]))
    fresh = engine.agent_observation()
    now = engine.obs[0, layout.torque_ref] - engine.obs[0, layout.torque]
    np.testing.assert_allclose(fresh[0, -16:-8], now, atol=1e-6)
    np.testing.assert_array_equal(fresh[1, -16:], obs[1, -16:])  # row 1 carries on
    with pytest.raises(ValueError, match="observe_history must be True or False"):
        ResidualConfig(observe_history=1)


def test_bumpless_start_keeps_the_residual_at_zero_until_the_reference_first_moves():
    """Eq. (RL14): a_applied is 0 while the observed reference has stayed at 0 Nm since the
    episode started, then follows the agent (and stays free when the reference comes back to
    0); a restarted row waits for its own first move; without the option nothing changes; it is
    in the signature."""
    from agents.residual.shaping import AppliedResidual
    from dvsa_gym.observation import ObservationLayout

    layout = ObservationLayout()
    config = ResidualConfig(bumpless_start=True)
    assert config.env_signature()["bumpless_start"] is True
    assert "bumpless_start" not in ResidualConfig().env_signature()
    applied = AppliedResidual(config, 2, layout)
    plain = AppliedResidual(ResidualConfig(), 2, layout)
    obs = np.zeros((2, layout.size))
    action = np.array([0.3, -0.2])
    for _ in range(5):
        np.testing.assert_array_equal(applied(action, None, obs), [0.0, 0.0])
        np.testing.assert_array_equal(plain(action, None, obs), action)
    obs[1, layout.torque_ref] = 0.5  # row 1's reference moves
    np.testing.assert_array_equal(applied(action, None, obs), [0.0, -0.2])
    obs[1, layout.torque_ref] = 0.0  # and comes back: the residual stays free
    np.testing.assert_array_equal(applied(action, None, obs), [0.0, -0.2])
    applied.reset_rows(np.array([False, True]))
    np.testing.assert_array_equal(applied(action, None, obs), [0.0, 0.0])
    with pytest.raises(ValueError, match="bumpless_start must be True or False"):
        ResidualConfig(bumpless_start="on")


def test_train_defaults_are_the_adopted_recipe_and_pure_rl_drops_its_shapers():
    """train.py's defaults (docs/envelope.md, "The adopted recipe"): the residual's change
    limited per Nm of the move and bounded for 50 ms after it (Eq. RL8, C = 2e-3 / Nm), the
    agent told what was applied, and selection by Eq. (RL5″) with m = 0.8 and a 1 pp overshoot
    margin, and the residual held at 0 until the reference first moves (Eq. RL14). ``--base
    none`` has no base to correct, so the rate limit, the change bound, the applied-residual
    entry, the bumpless start and the overshoot margin are off unless given (selection by S of
    Eq. RL5′); 'off' (or ``--no-...``) turns each off."""
    options = train.parse_args([])
    assert options["hold_rate_limit_per_nm"] == 1e-4 and options["observe_applied"] is True
    assert options["hold_change_limit_per_nm"] == 2e-3
    assert options["bumpless_start"] is True
    assert train.parse_args(["--no-bumpless-start"])["bumpless_start"] is False
    assert options["selection_mean_target"] == 0.8
    assert options["selection_overshoot_margin"] == 1.0
    pure = train.parse_args(["--base", "none"])
    assert pure["hold_rate_limit_per_nm"] is None and pure["observe_applied"] is False
    assert pure["hold_change_limit_per_nm"] is None and pure["bumpless_start"] is False
    assert pure["selection_overshoot_margin"] is None
    assert train.parse_args(["--base", "none", "--bumpless-start"])["bumpless_start"] is True
    assert pure["selection_mean_target"] == 0.8
    asked = train.parse_args(
        ["--base", "none", "--hold-rate-limit-per-nm", "2e-4", "--selection-overshoot-margin", "1"]
    )
    assert asked["hold_rate_limit_per_nm"] == 2e-4
    assert asked["selection_overshoot_margin"] == 1.0
    off = train.parse_args(
        [
            "--hold-rate-limit-per-nm",
            "off",
            "--hold-change-limit-per-nm",
            "off",
            "--selection-overshoot-margin",
            "off",
        ]
    )
    assert off["hold_rate_limit_per_nm"] is None and off["selection_overshoot_margin"] is None
    assert off["hold_change_limit_per_nm"] is None
