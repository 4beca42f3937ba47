"""Specification of DVSA-Torque-v0: Gymnasium API, wrappers, seeding, vector env, bad input."""

import subprocess
import sys

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import dvsa_gym  # noqa: F401
from dvsa_gym import kernels
from dvsa_gym.env import DVSATorqueEnv
from dvsa_gym.params import DVSAParams
from dvsa_gym.task import Task, TaskConfig
from dvsa_gym.wrappers import FlattenHybridAction, FollowScenarioStiffness

INFO_KEYS = {
    "time_s",
    "torque",
    "torque_ref",
    "motor_torque",
    "deflection",
    "stiffness_level",
    "stiffness",
    "switch_blocked",
}


def test_gymnasium_env_checker_passes():
    gym_check_env(DVSATorqueEnv(), skip_render_check=True)


@pytest.mark.parametrize("wrapper", [FlattenHybridAction, FollowScenarioStiffness])
def test_sb3_env_checker_passes_on_each_box_form(wrapper):
    sb3_check_env(wrapper(DVSATorqueEnv()), warn=True)


def test_make_works_in_a_fresh_process():
    code = (
        "import gymnasium; env = gymnasium.make('dvsa_gym:DVSA-Torque-v0'); "
        "obs, info = env.reset(seed=0); print(obs.shape)"
    )
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == "(13,)"


def test_info_carries_the_physical_truth_and_params():
    env = gym.make("DVSA-Torque-v0", scenario="step-1", nonidealities="ideal")
    _, info = env.reset(seed=0)
    assert INFO_KEYS <= set(info)
    assert isinstance(env.unwrapped.params, DVSAParams)
    _, _, _, _, info = env.step({"motor": np.array([0.5], np.float32), "stiffness": 1})
    assert info["time_s"] == pytest.approx(1e-4)
    assert info["torque_ref"] == pytest.approx(1.0)
    assert info["motor_torque"] == pytest.approx(0.25)
    assert info["stiffness"] == pytest.approx(env.unwrapped.params.level_stiffness[1])
    assert info["torque"] == pytest.approx(info["stiffness"] * info["deflection"])


def test_reward_is_within_documented_bounds():
    env = gym.make("DVSA-Torque-v0", scenario="step-0")
    env.reset(seed=1)
    env.action_space.seed(1)
    for _ in range(500):
        _, reward, terminated, truncated, _ = env.step(env.action_space.sample())
        assert -1.11 - 1e-9 <= reward <= 0.0
        assert not terminated


def test_scenario_end_is_truncation():
    env = gym.make("DVSA-Torque-v0", scenario="step-2", control_period=1e-3)
    env.reset(seed=0)
    steps, truncated = 0, False
    while not truncated:
        _, _, terminated, truncated, _ = env.step({"motor": np.zeros(1), "stiffness": 2})
        assert not terminated
        steps += 1
    assert steps == 1000  # 1 s at 1 kHz


def test_deflection_limit_terminates():
    """Full torque reversed at level 0's resonance (52 Hz) winds the beam past 11.46 deg."""
    env = gym.make("DVSA-Torque-v0", scenario="step-0", nonidealities="ideal")
    env.reset(seed=0)
    half_period = round(1 / (2 * env.unwrapped.params.resonance_frequency(0)) / 1e-4)
    for k in range(5000):
        motor = np.array([1.0 if (k // half_period) % 2 == 0 else -1.0])
        _, reward, terminated, truncated, info = env.step({"motor": motor, "stiffness": 0})
        if terminated:
            break
    assert abs(info["deflection"]) > env.unwrapped.params.deflection_limit
    assert terminated and not truncated
    assert reward < -100  # Eq. (R2): the remaining steps are charged


def test_two_seeded_rollouts_are_identical():
    def rollout(seed):
        env = gym.make("DVSA-Torque-v0", nonidealities="training")
        obs, _ = env.reset(seed=seed)
        env.action_space.seed(seed)
        trace = [obs]
        for _ in range(300):
            obs, reward, *_ = env.step(env.action_space.sample())
            trace.append(np.append(obs, reward))
        return np.concatenate(trace), env.unwrapped.scenario

    a, scenario_a = rollout(7)
    b, scenario_b = rollout(7)
    c, _ = rollout(8)
    np.testing.assert_array_equal(a, b)
    assert scenario_a == scenario_b
    assert not np.array_equal(a, c)


def test_vector_env_equals_single_envs_with_the_same_seeds():
    n, steps = 3, 400
    vec = gym.make_vec("DVSA-Torque-v0", num_envs=n, nonidealities="training", random_duration=0.02)
    singles = [
        gym.make("DVSA-Torque-v0", nonidealities="training", random_duration=0.02) for _ in range(n)
    ]
    obs_v, _ = vec.reset(seed=10)
    obs_s = [env.reset(seed=10 + i)[0] for i, env in enumerate(singles)]
    np.testing.assert_array_equal(obs_v, np.stack(obs_s))
    rng = np.random.default_rng(0)
    needs_reset = [False] * n
    for _ in range(steps):  # episodes of 200 steps: crosses a next-step autoreset
        motor = rng.uniform(-1, 1, size=(n, 1)).astype(np.float32)
        level = rng.integers(0, 4, size=n)
        obs_v, rew_v, term_v, trunc_v, _ = vec.step({"motor": motor, "stiffness": level})
        for i, env in enumerate(singles):
            if needs_reset[i]:
                o, _ = env.reset()
                r, te, tr = 0.0, False, False
            else:
                o, r, te, tr, _ = env.step({"motor": motor[i], "stiffness": int(level[i])})
            needs_reset[i] = te or tr
            np.testing.assert_array_equal(obs_v[i], o)
            assert rew_v[i] == pytest.approx(r, abs=1e-12)
            assert (term_v[i], trunc_v[i]) == (te, tr)


@pytest.mark.parametrize(
    "action, match",
    [
        ({"motor": np.array([np.nan]), "stiffness": 0}, "finite"),
        ({"motor": np.array([np.inf]), "stiffness": 0}, "finite"),
        ({"motor": np.zeros(3), "stiffness": 0}, "shape"),
        ({"motor": np.zeros(1), "stiffness": 7}, r"\[0, 3\]"),
        ({"motor": np.zeros(1), "stiffness": -1}, r"\[0, 3\]"),
        (np.zeros(2), "dict"),
    ],
)
def test_bad_action_raises_naming_the_problem(action, match):
    env = DVSATorqueEnv()
    env.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        env.step(action)


def test_out_of_range_motor_command_is_clipped_as_documented():
    env = DVSATorqueEnv(scenario="step-0", nonidealities="ideal")
    env.reset(seed=0)
    _, _, _, _, info = env.step({"motor": np.array([5.0]), "stiffness": 0})
    assert info["motor_torque"] == pytest.approx(env.params.motor_torque_limit)


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"params": "nope"}, "preset"),
        ({"scenario": "nope"}, "scenario"),
        ({"nonidealities": "nope"}, "nonidealities"),
        ({"control_period": -1.0}, "control_period"),
        ({"params": DVSAParams(branches_on_per_level=(0, 4)), "scenario": "step-3"}, "level"),
    ],
)
def test_bad_configuration_raises_naming_the_field(kwargs, match):
    with pytest.raises(ValueError, match=match):
        DVSATorqueEnv(**kwargs)


def test_random_actions_at_every_level_never_produce_non_finite_state():
    """10^6 random actions: 250 envs x 1000 steps at each of the 4 levels (vector env)."""
    for level in range(4):
        vec = gym.make_vec(
            "DVSA-Torque-v0", num_envs=250, scenario=f"step-{level}", nonidealities="realistic"
        )
        vec.reset(seed=level)
        rng = np.random.default_rng(level)
        for _ in range(1000):
            motor = rng.uniform(-1, 1, size=(250, 1))
            obs, reward, *_ = vec.step({"motor": motor, "stiffness": np.full(250, level)})
        assert np.isfinite(obs).all() and np.isfinite(reward).all()
        assert np.isfinite(vec.unwrapped.task.sim.state).all()


def test_rgb_render_draws_an_image():
    env = DVSATorqueEnv(scenario="step-1", render_mode="rgb_array", control_period=1e-3)
    env.reset(seed=0)
    for _ in range(50):
        env.step({"motor": np.array([0.1]), "stiffness": 1})
    frame = env.render()
    assert frame.ndim == 3 and frame.shape[2] == 3 and frame.dtype == np.uint8
    assert frame.std() > 0


def test_vector_env_rows_equal_single_envs_in_a_larger_batch():
    """Rows anywhere in a batch of 37 (compiled loops may treat blocks of rows differently)
    equal single envs seeded alike, bit for bit."""
    n, rows, steps = 37, (0, 18, 36), 300
    vec = gym.make_vec("DVSA-Torque-v0", num_envs=n)
    singles = {i: gym.make("DVSA-Torque-v0") for i in rows}
    obs_v, _ = vec.reset(seed=100)
    for i, env in singles.items():
        np.testing.assert_array_equal(obs_v[i], env.reset(seed=100 + i)[0])
    rng = np.random.default_rng(1)
    for _ in range(steps):
        motor = rng.uniform(-1, 1, size=(n, 1)).astype(np.float32)
        level = rng.integers(0, 4, size=n)
        obs_v, rew_v, *_ = vec.step({"motor": motor, "stiffness": level})
        for i, env in singles.items():
            o, r, *_ = env.step({"motor": motor[i], "stiffness": int(level[i])})
            np.testing.assert_array_equal(obs_v[i], o)
            assert rew_v[i] == r


@pytest.mark.parametrize("autoreset_mode", ["NextStep", "SameStep"])
def test_the_threaded_kernels_give_the_numbers_of_the_serial_ones(monkeypatch, autoreset_mode):
    """Large batches step, observe, refill their windows and draw their noise on numba's
    threads (kernels.PARALLEL_MIN_ROWS); forced on for 37 rows split into two tiles, with
    randomized plants and episodes short enough to autoreset on most steps, every output
    equals that of the serial kernels, bit for bit."""

    def rollout(parallel_from: int) -> list[np.ndarray]:
        monkeypatch.setattr(kernels, "PARALLEL_MIN_ROWS", parallel_from)
        monkeypatch.setattr(kernels, "parallel_tiles", lambda num_rows: 2)
        vec = gym.make_vec(
            "DVSA-Torque-v0",
            num_envs=37,
            nonidealities="training",
            random_duration=0.01,
            autoreset_mode=autoreset_mode,
        )
        assert vec.unwrapped.task._parallel == (parallel_from == 1)
        out = list(vec.reset(seed=3)[:1])
        rng = np.random.default_rng(4)
        for _ in range(700):  # 100-step episodes, a window refill every 64 steps
            motor = rng.uniform(-1, 1, size=(37, 1)).astype(np.float32)
            obs, reward, terminated, truncated, info = vec.step(
                {"motor": motor, "stiffness": rng.integers(0, 4, size=37)}
            )
            out += [obs, reward, terminated, truncated, info["torque"], info["stiffness"]]
        return out

    serial, threaded = rollout(1 << 30), rollout(1)
    for a, b in zip(serial, threaded, strict=True):
        np.testing.assert_array_equal(a, b)


def test_threaded_kernels_take_one_tile_per_thread_and_no_tile_under_half_the_threshold(
    monkeypatch,
):
    monkeypatch.setattr(kernels.numba, "get_num_threads", lambda: 64)
    half = kernels.PARALLEL_MIN_ROWS // 2
    assert kernels.parallel_tiles(4 * half) == 4  # 64 threads, but tiles of >= half rows
    assert kernels.parallel_tiles(200 * half) == 64  # one per thread
    assert kernels.parallel_tiles(1) == 1
    monkeypatch.setattr(kernels.numba, "get_num_threads", lambda: 1)
    assert kernels.parallel_tiles(200 * half) == 1


def test_rows_reset_at_different_times_equal_single_envs_across_window_refills():
    """A row reset mid-episode starts its new episode in the middle of the shared scenario
    window; over 2600 steps (two window refills) every row still equals a single env."""
    config = TaskConfig(random_duration=1.0)
    n, steps, reset_at = 3, 2600, {700: 1, 1500: 0, 1900: 2}
    batch = Task(config, n)
    batch_rngs = [np.random.default_rng(50 + i) for i in range(n)]
    batch.reset(batch_rngs)
    singles = [Task(config, 1) for _ in range(n)]
    single_rngs = [[np.random.default_rng(50 + i)] for i in range(n)]
    for task, rngs in zip(singles, single_rngs, strict=True):
        task.reset(rngs)
    rng = np.random.default_rng(2)
    for k in range(steps):
        if k in reset_at:
            row = reset_at[k]
            batch.reset(batch_rngs, mask=np.arange(n) == row)
            singles[row].reset(single_rngs[row])
        motor = rng.uniform(-0.2, 0.2, size=n)
        level = batch.requested_level.copy()
        reward, _, _ = batch.step(motor, level)
        obs = batch.observation(batch_rngs)
        for i in range(n):
            r, _, _ = singles[i].step(motor[i : i + 1], level[i : i + 1])
            np.testing.assert_array_equal(obs[i], singles[i].observation(single_rngs[i])[0])
            assert reward[i] == r[0]


@pytest.mark.parametrize("chunk", [1, 37, 64])
def test_windows_sampled_a_chunk_ahead_equal_windows_sampled_whole(monkeypatch, chunk):
    """The scenario windows are sampled up to a frontier FILL_CHUNK columns ahead; with short
    random episodes (autoresets on most steps) and 2,500 steps (two window restarts) every
    observation, reward and episode end equals that of windows sampled whole at once."""
    import dvsa_gym.task as task_module

    def run(fill_chunk: int) -> list[np.ndarray]:
        monkeypatch.setattr(task_module, "FILL_CHUNK", fill_chunk)
        monkeypatch.setattr(task_module, "FILL_ELEMENTS", 0)  # the chunk, whatever N
        env = gym.make_vec(
            "DVSA-Torque-v0",
            num_envs=16,
            vectorization_mode="vector_entry_point",
            random_duration=0.02,
        )
        assert env.unwrapped.task._chunk == max(2, fill_chunk)  # the patch took effect
        env.action_space.seed(4)
        out = [env.reset(seed=7)[0]]
        for _ in range(2500):
            obs, reward, terminated, truncated, info = env.step(env.action_space.sample())
            out += [obs, reward, terminated | truncated, info["torque_ref"]]
        return out

    whole = run(task_module.WINDOW_STEPS)
    for expected, found in zip(whole, run(chunk), strict=True):
        np.testing.assert_array_equal(found, expected)


def test_a_tuple_of_scenarios_gives_each_row_its_own_and_equals_single_tasks():
    names = ("step-0", "step-3-contact", "paper-application")
    batch = Task(TaskConfig(scenario=names), len(names))
    singles = [Task(TaskConfig(scenario=name), 1) for name in names]
    batch.reset([np.random.default_rng(i) for i in range(3)])
    for i, task in enumerate(singles):
        task.reset([np.random.default_rng(i)])
    assert [batch.scenario_of(i).name for i in range(3)] == list(names)
    np.testing.assert_array_equal(batch.max_steps, [10_000, 10_000, 100_000])
    for _ in range(50):
        reward, _, _ = batch.step(np.full(3, 0.1), batch.requested_level.copy())
        for i, task in enumerate(singles):
            r, _, _ = task.step(np.array([0.1]), task.requested_level.copy())
            assert reward[i] == r[0]
    with pytest.raises(ValueError, match="scenario has 3 entries"):
        Task(TaskConfig(scenario=names), 2)


def test_observations_are_fresh_float32_arrays():
    env = gym.make("DVSA-Torque-v0")
    first, _ = env.reset(seed=0)
    kept = first.copy()
    second, *_ = env.step({"motor": np.array([0.5], np.float32), "stiffness": 0})
    assert first.dtype == second.dtype == np.float32 and second.shape == (13,)
    np.testing.assert_array_equal(first, kept)
    vec = gym.make_vec("DVSA-Torque-v0", num_envs=4)
    first, _ = vec.reset(seed=0)
    kept = first.copy()
    second, *_ = vec.step(vec.action_space.sample())
    assert second.dtype == np.float32 and second.shape == (4, 13)
    np.testing.assert_array_equal(first, kept)


def test_info_holds_python_scalars_for_the_single_env_and_arrays_for_the_vector_env():
    env = gym.make("DVSA-Torque-v0")
    env.reset(seed=0)
    *_, info = env.step(env.action_space.sample())
    assert set(info) == INFO_KEYS
    assert type(info["stiffness_level"]) is int and type(info["switch_blocked"]) is bool
    assert all(type(info[k]) is float for k in INFO_KEYS - {"stiffness_level", "switch_blocked"})
    vec = gym.make_vec("DVSA-Torque-v0", num_envs=3)
    vec.reset(seed=0)
    *_, info = vec.step(vec.action_space.sample())
    assert INFO_KEYS <= set(info)
    assert all(np.asarray(info[k]).shape == (3,) for k in INFO_KEYS)
    assert info["stiffness_level"].dtype.kind == "i" and info["switch_blocked"].dtype == bool


@pytest.mark.parametrize(
    "action, match",
    [
        ({"motor": np.array([[0.0], [np.nan], [0.0]]), "stiffness": np.zeros(3, int)}, "finite"),
        ({"motor": np.zeros((3, 1)), "stiffness": np.array([0, 4, 1])}, r"\[0, 3\]"),
        ({"motor": np.zeros((3, 1)), "stiffness": np.array([0.0, 1.5, 1.0])}, "integer"),
        ({"motor": np.zeros((2, 1)), "stiffness": np.zeros(3, int)}, "shape"),
    ],
)
def test_bad_vector_action_raises_naming_the_problem(action, match):
    vec = gym.make_vec("DVSA-Torque-v0", num_envs=3)
    vec.reset(seed=0)
    with pytest.raises(ValueError, match=match):
        vec.step(action)


@pytest.mark.parametrize("nonidealities", ["realistic", "training"])
def test_a_reset_of_no_rows_changes_nothing(nonidealities):
    """Task.reset with an all-False mask (e.g. a partial reset where no episode ended) is a
    no-op, also with randomized plants."""
    task = Task(TaskConfig(nonidealities=nonidealities), num_envs=3)
    rngs = [np.random.default_rng(s) for s in range(3)]
    task.reset(rngs)
    for _ in range(10):
        task.step(np.full(3, 0.1), task.requested_level.copy())
    before = (task.sim.state.copy(), task.step_count.copy(), task.scenarios)
    task.reset(rngs, np.zeros(3, dtype=bool))
    assert np.array_equal(task.sim.state, before[0])
    assert np.array_equal(task.step_count, before[1])
    assert task.scenarios == before[2]


@pytest.mark.parametrize("scenario", ["random", "random-envelope"])
def test_a_compiled_restart_gives_the_numbers_of_the_general_reset(monkeypatch, scenario):
    """A partial reset of a task with generated scenarios and RowGenerators (a vector env's
    autoresets) is one compiled call (Task._restart, kernels.restart_rows); with it turned
    off, 500 steps in which random rows restart at random columns give the same outputs, bit
    for bit."""
    from dvsa_gym.generators import RowGenerators

    def rollout(compiled: bool) -> tuple[list[np.ndarray], int]:
        taken = []
        compiled_restart = Task._restart
        monkeypatch.setattr(Task, "_restart", lambda *a: taken.append(1) or compiled_restart(*a))
        if not compiled:
            monkeypatch.setattr(Task, "_restarts_compiled", lambda self, rngs, rows: False)
        task = Task(TaskConfig(scenario=scenario, random_duration=0.05), 9)
        rngs = RowGenerators(np.random.default_rng(40 + i) for i in range(9))
        task.reset(rngs)
        rng = np.random.default_rng(6)
        out = []
        for _ in range(500):  # a window refill every 64 columns
            motor = rng.uniform(-1, 1, size=9)
            level = rng.integers(0, 4, size=9).astype(np.intp)
            obs, truth = np.empty((9, task.layout.size), dtype=np.float32), np.empty((6, 9))
            restart = rng.random(9) < 0.05
            out += [*task.step_observe(motor, level, rngs, obs, truth, restart), obs, truth]
        monkeypatch.undo()
        return out, len(taken)

    (compiled, restarts), (general, none) = rollout(True), rollout(False)
    assert restarts > 100 and none == 0
    for a, b in zip(compiled, general, strict=True):
        np.testing.assert_array_equal(a, b)


def test_the_kernels_cache_key_covers_the_compiled_code_they_call_in_other_files():
    """numba's cache of dvsa_gym/kernels.py is keyed on that file alone, and restart_rows calls
    compiled functions of other files: kernels.CALLEE_SOURCES_SHA256 is their hash, so that
    editing them means editing kernels.py (and its cache is rebuilt)."""
    import hashlib
    from pathlib import Path

    package = Path(kernels.__file__).parent
    sources = (
        (package / f).read_bytes().replace(b"\r\n", b"\n") for f in kernels.CALLEE_SOURCES
    )  # with \n line ends, as git stores them (a checkout with CRLF ends hashes the same)
    digest = hashlib.sha256(b"".join(sources))
    assert kernels.CALLEE_SOURCES_SHA256 == digest.hexdigest(), (
        f"a file restart_rows calls changed: set CALLEE_SOURCES_SHA256 in dvsa_gym/kernels.py "
        f'to "{digest.hexdigest()}"'
    )
