"""Bad and extreme inputs get a clear error naming the field, the value and the allowed range
(issue 12, findings 3-5), and whatever is accepted runs with finite values (the fuzz test).

Each test reproduces one finding of the issue; none is timed.
"""

from __future__ import annotations

import json
import math

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.error import ResetNeeded
from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

import dvsa_gym  # noqa: F401  (registers DVSA-Torque-v0)
import evaluate
from dvsa_gym.env import DVSATorqueEnv
from dvsa_gym.params import PARAM_RANGES, DVSAParams, NonIdealities
from dvsa_gym.scenarios import (
    MAX_TORQUE,
    ReferenceSegment,
    Scenario,
    load_scenario,
    random_scenario,
)
from dvsa_gym.task import CONTROL_PERIOD_RANGE, Task, TaskConfig
from dvsa_gym.vector_env import DVSATorqueVectorEnv

LOW_T, HIGH_T = CONTROL_PERIOD_RANGE


# ------------------------------------------------------------------ 3. allocation has a bound
@pytest.mark.parametrize("period", [1e-12, 1e-10, 0.0, -1e-4, math.nan, math.inf, 0.1])
def test_control_period_outside_its_range_is_refused_naming_it(period):
    with pytest.raises(ValueError, match=r"control_period must be a finite number in \[1e-05"):
        DVSATorqueEnv(control_period=period)


def test_preview_problems_are_reported_as_preview_times_only_for_a_valid_period():
    with pytest.raises(ValueError, match="preview_times"):
        DVSATorqueEnv(control_period=1e-4, preview_times=(1.5e-4,))


@pytest.mark.parametrize("duration", [1e9, 1e300])
def test_huge_scenario_duration_is_refused_with_its_bound(tmp_path, duration, capsys):
    path = tmp_path / "long.json"
    path.write_text(json.dumps({"name": "long", "duration": duration, "reference": []}))
    with pytest.raises(ValueError, match=r"duration must be <= 3600 s"):
        load_scenario(path)
    assert evaluate.main(["--policy", "pid", "--scenario", str(path), "--no-progress"]) == 2
    assert "duration must be <= 3600 s" in capsys.readouterr().err


def test_episode_longer_than_the_step_cap_is_refused_before_any_allocation():
    hour = Scenario("hour", 3600.0, (ReferenceSegment.step(0.0, 1.0),))
    with pytest.raises(ValueError, match=r"max_steps_per_episode = 1,000,000"):
        DVSATorqueEnv(scenario=hour)
    env = DVSATorqueEnv(scenario=hour, control_period=1e-3, max_steps_per_episode=4_000_000)
    assert env.reset(seed=0)[0].shape == env.observation_space.shape


def test_random_duration_beyond_the_cap_is_refused():
    with pytest.raises(ValueError, match="random_duration"):
        TaskConfig(random_duration=200.0)


# ------------------------------------------------------------------ 4. non-finite values
def test_reference_beyond_the_physical_range_is_refused():
    with pytest.raises(ValueError, match=r"value must be in \[-10000, 10000\] Nm, got 4e\+38"):
        Scenario("huge", 1.0, (ReferenceSegment.step(0.0, 4e38),))


def test_observation_space_bounds_the_reference_and_refuses_non_finite_readings():
    env = DVSATorqueEnv(scenario="step-0")
    obs, _ = env.reset(seed=0)
    space = env.observation_space
    assert space.contains(obs)
    assert space.high[0] == MAX_TORQUE and np.isfinite(space.low).all()
    for bad in (np.inf, -np.inf, np.nan):
        broken = obs.copy()
        broken[5] = bad  # the measured torque
        assert not space.contains(broken)
    broken = obs.copy()
    broken[0] = 2 * MAX_TORQUE
    assert not space.contains(broken)


@pytest.mark.parametrize("value", [1e-300, 0.0, -1.0, math.nan, math.inf, 1.0])
def test_motor_inertia_outside_its_range_is_refused(value):
    with pytest.raises(ValueError, match=r"DVSAParams.motor_inertia must be a finite number in"):
        DVSAParams(motor_inertia=value)


def test_every_param_range_admits_the_paper_preset_and_refuses_its_ends():
    paper = DVSAParams()
    for name, (low, high, low_open) in PARAM_RANGES.items():
        assert low <= getattr(paper, name) <= high
        with pytest.raises(ValueError, match=f"DVSAParams.{name}"):
            DVSAParams(**{name: high * 2 + 1})
        if low_open:
            with pytest.raises(ValueError, match=f"DVSAParams.{name}"):
                DVSAParams(**{name: low})


def test_nonidealities_outside_their_range_are_refused():
    with pytest.raises(ValueError, match="NonIdealities.velocity_noise_std"):
        NonIdealities(velocity_noise_std=1e6)
    with pytest.raises(ValueError, match="NonIdealities.actuation_delay"):
        NonIdealities(actuation_delay="yes")


# ------------------------------------------------------------------ 5. errors that say what
@pytest.mark.parametrize("field", ["params", "nonidealities", "scenario"])
def test_none_is_refused_where_an_object_is_required(field):
    with pytest.raises(TypeError, match=f"{field} must be"):
        DVSATorqueEnv(**{field: None})


def test_step_before_reset_is_refused_like_gymnasium():
    with pytest.raises(ResetNeeded, match=r"Cannot call env.step\(\) before calling env.reset\(\)"):
        DVSATorqueEnv().step({"motor": np.zeros(1, np.float32), "stiffness": 0})
    vec = DVSATorqueVectorEnv(num_envs=2)
    with pytest.raises(ResetNeeded, match="before calling env.reset"):
        vec.step({"motor": np.zeros((2, 1), np.float32), "stiffness": np.zeros(2, int)})


@pytest.mark.parametrize("motor", [["a"], ["0.5"], [True], [None]])
def test_non_numeric_motor_command_is_refused_naming_it(motor):
    env = DVSATorqueEnv()
    env.reset(seed=0)
    with pytest.raises(TypeError, match=r"action\['motor'\] must be numeric"):
        env.step({"motor": motor, "stiffness": 0})


def test_unknown_action_keys_are_refused():
    env = DVSATorqueEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=r"unknown \['brake'\]"):
        env.step({"motor": np.zeros(1), "stiffness": 0, "brake": 1})


def test_vector_shapes_are_exact():
    n = 4
    vec = DVSATorqueVectorEnv(num_envs=n)
    vec.reset(seed=0)
    shape = r"action\['motor'\] must have shape \(4, 1\), got \(2, 2\)"
    with pytest.raises(ValueError, match=shape):
        vec.step({"motor": np.zeros((2, n // 2)), "stiffness": np.zeros(n, int)})
    with pytest.raises(ValueError, match=r"action\['stiffness'\] must have shape \(4,\)"):
        vec.step({"motor": np.zeros((n, 1)), "stiffness": np.zeros((2, 2), int)})


@pytest.mark.parametrize("level", [1e20, np.array(1e20), 2.5])
def test_a_huge_or_fractional_level_is_reported_as_given(level):
    vec = DVSATorqueVectorEnv(num_envs=1)
    vec.reset(seed=0)
    with pytest.raises(ValueError, match=r"integer level in \[0, 3\], got \[(1\.?e\+20|2\.5)\]"):
        vec.step({"motor": np.zeros((1, 1)), "stiffness": np.array([level], dtype=float)})


def test_num_envs_is_bounded():
    with pytest.raises(ValueError, match=r"num_envs must be an integer in \[1, "):
        Task(TaskConfig(), 0)


# ------------------------------------------------------------------ fuzz
NUMBERS = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.floats(-20.0, 20.0),
    st.integers(-5, 5),
    st.sampled_from(["1", None, True, [1.0]]),
)
SEGMENT_FIELDS = ("kind", "t", "value", "to", "duration", "amplitude", "frequency", "f0", "f1")


@st.composite
def scenario_json(draw) -> dict:
    """A random scenario's JSON dict (the generator's), half of the time with one field broken
    or one unknown field added."""
    rng = np.random.default_rng(draw(st.integers(0, 2**32 - 1)))
    d = random_scenario(rng, 4, draw(st.floats(0.01, 0.2))).to_dict()
    if draw(st.booleans()):
        value = draw(NUMBERS)
        where = draw(st.sampled_from(["top", "segment", "list", "unknown"]))
        if where == "top":
            d[draw(st.sampled_from(["duration", "initial_level", "name", "initial_contact"]))] = (
                value
            )
        elif where == "segment" and d["reference"]:
            segment = d["reference"][draw(st.integers(0, len(d["reference"]) - 1))]
            segment[draw(st.sampled_from(SEGMENT_FIELDS))] = value
        elif where == "list":
            d[draw(st.sampled_from(["stiffness", "contact", "disturbances"]))] = [{"t": value}]
        else:
            d["colour"] = value
    return d


SCENARIO = scenario_json()
PARAMS = st.dictionaries(
    st.sampled_from(sorted(PARAM_RANGES)),
    st.one_of(
        st.floats(0.0, 1.0), st.floats(0.0, 1.0), st.floats(allow_nan=True, allow_infinity=True)
    ),
    max_size=2,
).map(
    # a value in [0, 1] stands for that fraction of the field's allowed range
    lambda d: {
        k: PARAM_RANGES[k][0] + v * (PARAM_RANGES[k][1] - PARAM_RANGES[k][0])
        if 0.0 <= v <= 1.0
        else v
        for k, v in d.items()
    }
)
VALID_ACTION = st.fixed_dictionaries(
    {"motor": st.lists(st.floats(-2, 2), min_size=1, max_size=1), "stiffness": st.integers(0, 3)}
)
BAD_ACTION = st.one_of(
    st.fixed_dictionaries(
        {
            "motor": st.lists(
                st.one_of(st.floats(allow_nan=True, allow_infinity=True), st.just("0.5")),
                min_size=1,
                max_size=2,
            ),
            "stiffness": st.one_of(st.integers(-2, 5), st.floats(), st.just("1")),
        }
    ),
    st.just({"motor": [0.1]}),
)
ACTIONS = st.one_of(VALID_ACTION, VALID_ACTION, BAD_ACTION)
"""Two valid actions for one bad one, so that most accepted plants also run."""
ERROR_FIELDS = (
    "scenario",
    "DVSAParams",
    "duration",
    "reference",
    "stiffness",
    "contact",
    "disturbances",
    "name",
    "initial_level",
    "colour",
    "action",
    "max_steps_per_episode",
    "levels",
    "level",
)


def _names_a_field(error: Exception) -> bool:
    return any(field in str(error) for field in ERROR_FIELDS)


@settings(max_examples=80, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(scenario=SCENARIO, params=PARAMS, action=ACTIONS, seed=st.integers(0, 2**16))
def test_fuzz_every_input_is_refused_naming_a_field_or_runs_finite(scenario, params, action, seed):
    try:
        plant = DVSAParams(**params)
        built = Scenario.from_dict(scenario)
        env = gym.make("DVSA-Torque-v0", scenario=built, params=plant, nonidealities="training")
        obs, info = env.reset(seed=seed)
        env.unwrapped.step(action)  # the action is checked before any state changes
    except (ValueError, TypeError) as error:
        assert _names_a_field(error), f"error names no field: {error!r}"
        event(f"refused: {type(error).__name__}")
        return
    event("ran 1000 steps")
    rng = np.random.default_rng(seed)
    for _ in range(1000):
        act = {"motor": rng.uniform(-1.5, 1.5, 1), "stiffness": int(rng.integers(0, 4))}
        obs, reward, terminated, truncated, info = env.step(act)
        assert np.isfinite(obs).all() and math.isfinite(reward)
        assert env.observation_space.contains(obs)
        assert all(math.isfinite(v) for v in info.values() if isinstance(v, float))
        if terminated or truncated:
            obs, info = env.reset()


def test_a_randomization_that_can_leave_the_ranges_is_refused_when_the_env_is_built():
    edge = DVSAParams(motor_inertia=PARAM_RANGES["motor_inertia"][0])
    DVSATorqueEnv(params=edge, nonidealities="realistic")  # not randomized: fine
    drawn = r"param_randomization = 0.3 can draw DVSAParams.motor_inertia"
    with pytest.raises(ValueError, match=drawn):
        DVSATorqueEnv(params=edge, nonidealities="training")
