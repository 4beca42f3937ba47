"""Specification: every registered id works unmodified in the RL code people use (issue 11).

CleanRL's continuous-action wrapper chain (single envs, CleanRL's own ``SyncVectorEnv`` of them,
and the native vector envs with Gymnasium's vector wrappers), Gymnasium's and stable-baselines3's
env checkers, SB3's PPO and SAC created from the id string alone, and rl-zoo3 with the shipped
hyperparameter files. Episodes are 3 ms (30 steps at 10 kHz) so that each test sees two ends.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import gymnasium as gym
import numpy as np
import pytest
from gymnasium.utils.env_checker import check_env as gym_check_env
from gymnasium.vector import AutoresetMode
from stable_baselines3.common.env_checker import check_env as sb3_check_env

import agents.residual  # noqa: F401  (registers DVSA-TorqueResidual-v0)
import dvsa_gym
from dvsa_gym.env import DVSATorqueEnv
from dvsa_gym.scenarios import SCENARIOS
from dvsa_gym.wrappers import FlattenHybridAction, FollowScenarioStiffness

ROOT = Path(__file__).resolve().parents[1]
IDS = ("DVSA-Torque-v0", "DVSA-TorqueContinuous-v0", "DVSA-TorqueResidual-v0")
BOX_IDS = ("dvsa_gym:DVSA-TorqueContinuous-v0", "agents.residual:DVSA-TorqueResidual-v0")
"""The ids with a plain Box action, as a user writes them (no import needed)."""
SHORT = {"random_duration": 0.003}
"""A short scenario: 3 ms = 30 steps (decisions) at the default 10 kHz."""
EPISODE_STEPS = 30
OWNED_KEYS = ("episode", "_episode", "final_obs", "_final_obs", "final_info", "TimeLimit.truncated")
"""info keys that belong to Gymnasium's and SB3's wrappers (and SAME_STEP vector envs)."""
MOTOR = 0.1
"""The constant motor command (or residual) of the rollouts."""
GAMMA = 0.99


def single_forms() -> dict[str, callable]:
    """Every single env with a Box action: the Box ids, and DVSA-Torque-v0 through each public
    Box wrapper (its own Dict action cannot go through ``ClipAction``)."""
    return {
        "DVSA-TorqueContinuous-v0": lambda: gym.make(BOX_IDS[0], **SHORT),
        "DVSA-TorqueResidual-v0": lambda: gym.make(BOX_IDS[1], **SHORT),
        "DVSA-Torque-v0+FollowScenarioStiffness": lambda: FollowScenarioStiffness(
            gym.make("DVSA-Torque-v0", **SHORT)
        ),
        "DVSA-Torque-v0+FlattenHybridAction": lambda: FlattenHybridAction(
            gym.make("DVSA-Torque-v0", **SHORT)
        ),
    }


SINGLE = single_forms()


def constant_action(space: gym.Space) -> np.ndarray:
    return np.full(space.shape, MOTOR, dtype=np.float32)


def cleanrl_chain(env: gym.Env) -> gym.Env:
    """The wrappers of CleanRL's ``ppo_continuous_action.py`` / ``sac_continuous_action.py``
    (Gymnasium 1.x: ``TransformObservation`` takes the new observation space)."""
    env = gym.wrappers.RecordEpisodeStatistics(env)
    env = gym.wrappers.FlattenObservation(env)
    env = gym.wrappers.ClipAction(env)
    env = gym.wrappers.NormalizeObservation(env)
    env = gym.wrappers.TransformObservation(
        env, lambda obs: np.clip(obs, -10, 10), env.observation_space
    )
    env = gym.wrappers.NormalizeReward(env, gamma=GAMMA)
    return gym.wrappers.TransformReward(env, lambda reward: np.clip(reward, -10, 10))


def cleanrl_vector_chain(env: gym.vector.VectorEnv, clip_action: bool = True):
    """The same chain from ``gymnasium.wrappers.vector``."""
    vector = gym.wrappers.vector
    env = vector.RecordEpisodeStatistics(env)
    env = vector.FlattenObservation(env)
    if clip_action:
        env = vector.ClipAction(env)
    env = vector.NormalizeObservation(env)
    env = vector.TransformObservation(env, lambda obs: np.clip(obs, -10, 10), env.observation_space)
    env = vector.NormalizeReward(env, gamma=GAMMA)
    return vector.TransformReward(env, lambda reward: np.clip(reward, -10, 10))


def reference_returns(make, action, seed: int, episodes: int) -> list[float]:
    """Returns of ``episodes`` consecutive episodes of the bare env (reset with ``seed``, then
    unseeded), summed here: the yardstick for RecordEpisodeStatistics."""
    env = make()
    env.reset(seed=seed)
    returns, total = [], 0.0
    while len(returns) < episodes:
        _, reward, terminated, truncated, _ = env.step(action)
        total += reward
        if terminated or truncated:
            returns.append(total)
            total = 0.0
            env.reset()
    return returns


@pytest.mark.parametrize("form", list(SINGLE))
def test_cleanrl_chain_records_the_true_return_and_length_of_two_episodes(form):
    make = SINGLE[form]
    env = cleanrl_chain(make())
    action = constant_action(env.action_space)
    env.reset(seed=3)
    episodes = []
    for _ in range(3 * EPISODE_STEPS):
        _, reward, terminated, truncated, info = env.step(action)
        assert np.isfinite(reward)
        assert not any(key in info for key in OWNED_KEYS if key != "episode")
        if terminated or truncated:
            episodes.append(info["episode"])
            env.reset()
        if len(episodes) == 2:
            break
    assert len(episodes) == 2
    expected = reference_returns(make, action, seed=3, episodes=2)
    assert [e["l"] for e in episodes] == [EPISODE_STEPS, EPISODE_STEPS]
    assert [e["r"] for e in episodes] == pytest.approx(expected, rel=1e-9)


def sync_vector(env_id: str, num_envs: int):
    """CleanRL's form: ``SyncVectorEnv`` of thunks that build the single chain."""
    return gym.vector.SyncVectorEnv(
        [lambda: cleanrl_chain(gym.make(env_id, **SHORT)) for _ in range(num_envs)]
    )


def native_vector(env_id: str, num_envs: int, mode: AutoresetMode):
    """The native vector env through the chain; Gymnasium's vector observation wrappers take
    only NEXT_STEP autoreset, so SAME_STEP gets RecordEpisodeStatistics alone."""
    env = gym.make_vec(
        env_id,
        num_envs=num_envs,
        vectorization_mode="vector_entry_point",
        autoreset_mode=mode,
        **SHORT,
    )
    if mode == AutoresetMode.SAME_STEP:
        return gym.wrappers.vector.RecordEpisodeStatistics(env)
    return cleanrl_vector_chain(env, clip_action=env_id != "DVSA-Torque-v0")


def vector_action(env_id: str, num_envs: int):
    if env_id == "DVSA-Torque-v0":  # the Dict action: level 0 throughout
        return {"motor": np.full((num_envs, 1), MOTOR), "stiffness": np.zeros(num_envs, int)}
    return np.full((num_envs, 1), MOTOR, dtype=np.float32)


def single_action(env_id: str):
    if env_id == "DVSA-Torque-v0":
        return {"motor": np.full(1, MOTOR), "stiffness": 0}
    return np.full(1, MOTOR, dtype=np.float32)


VECTOR_CASES = [
    *[(env_id, "native", AutoresetMode.NEXT_STEP) for env_id in IDS],
    *[(env_id, "native", AutoresetMode.SAME_STEP) for env_id in IDS],
    *[(env_id, "sync", AutoresetMode.NEXT_STEP) for env_id in IDS[1:]],
]


@pytest.mark.parametrize(("env_id", "kind", "mode"), VECTOR_CASES)
def test_vector_cleanrl_chain_records_the_true_returns_of_two_episodes_per_env(env_id, kind, mode):
    n, seed = 2, 11
    env = native_vector(env_id, n, mode) if kind == "native" else sync_vector(env_id, n)
    action = vector_action(env_id, n)
    env.reset(seed=seed)
    returns: list[list[float]] = [[] for _ in range(n)]
    lengths: list[list[int]] = [[] for _ in range(n)]
    for _ in range(3 * EPISODE_STEPS):
        _, reward, _, _, info = env.step(action)
        assert np.isfinite(reward).all()
        if kind == "native" and mode == AutoresetMode.NEXT_STEP:
            assert not any(key in info for key in OWNED_KEYS if key not in ("episode", "_episode"))
        if "episode" in info:
            for i in np.flatnonzero(info["_episode"]):
                returns[i].append(float(info["episode"]["r"][i]))
                lengths[i].append(int(info["episode"]["l"][i]))
        if all(len(r) >= 2 for r in returns):
            break
    for i in range(n):
        assert lengths[i][:2] == [EPISODE_STEPS, EPISODE_STEPS]
        make = lambda: gym.make(env_id, **SHORT)  # noqa: E731
        expected = reference_returns(make, single_action(env_id), seed=seed + i, episodes=2)
        assert returns[i][:2] == pytest.approx(expected, rel=1e-6)


CHECKED = {
    **{
        f"{env_id} (unwrapped)": (lambda env_id=env_id: gym.make(env_id).unwrapped)
        for env_id in IDS
    },
    **{f"{env_id} (gym.make)": (lambda env_id=env_id: gym.make(env_id)) for env_id in IDS},
    "DVSA-Torque-v0+FollowScenarioStiffness": lambda: FollowScenarioStiffness(
        gym.make("DVSA-Torque-v0")
    ),
    "DVSA-Torque-v0+FlattenHybridAction": lambda: FlattenHybridAction(gym.make("DVSA-Torque-v0")),
}


@pytest.mark.parametrize("form", list(CHECKED))
def test_gymnasium_and_sb3_checkers_pass_on_every_id_and_wrapper(form):
    gym_check_env(CHECKED[form](), skip_render_check=True)
    sb3_check_env(CHECKED[form](), warn=True)  # the Dict action only earns SB3's warning


@pytest.mark.parametrize("wrapper", [FollowScenarioStiffness, FlattenHybridAction])
def test_wrappers_record_their_constructor_args_so_the_spec_rebuilds_them(wrapper):
    env = wrapper(gym.make("DVSA-Torque-v0", **SHORT))
    assert isinstance(env, gym.utils.RecordConstructorArgs)
    rebuilt = gym.make(env.spec)
    assert type(rebuilt) is wrapper
    assert rebuilt.action_space == env.action_space


@pytest.mark.parametrize("env_id", IDS)
def test_no_env_writes_keys_that_wrappers_own(env_id):
    env = gym.make(env_id, **SHORT)
    _, info = env.reset(seed=0)
    infos = [info]
    for _ in range(EPISODE_STEPS):
        *_, terminated, truncated, info = env.step(single_action(env_id))
        infos.append(info)
    assert terminated or truncated
    for info in infos:
        assert not set(OWNED_KEYS) & set(info)


def test_residual_episode_end_reports_its_control_metrics_under_our_own_key():
    env = gym.make(BOX_IDS[1], **SHORT)
    env.reset(seed=0)
    total = 0.0
    for _ in range(EPISODE_STEPS):
        _, reward, terminated, truncated, info = env.step(np.zeros(1, np.float32))
        total += reward
    assert truncated and not terminated
    metrics = info["control_metrics"]
    assert metrics["return"] == pytest.approx(total)
    assert metrics["steps"] == EPISODE_STEPS
    assert metrics["iae"] > 0 and metrics["max_abs_error"] > 0


@pytest.mark.parametrize("env_id", IDS)
def test_every_id_has_a_vector_entry_point_and_a_time_limit_that_fits_every_scenario(env_id):
    spec = gym.spec(env_id)
    assert spec.vector_entry_point is not None
    longest = max(round(s.duration / 1e-4) for s in SCENARIOS.values())  # default 10 kHz
    assert spec.max_episode_steps == dvsa_gym.MAX_EPISODE_STEPS == longest == 100_000
    default_episode = round(2.0 / 1e-4)  # the default "random" scenario, 2 s
    assert default_episode <= spec.max_episode_steps
    vec = gym.make_vec(env_id, num_envs=2)
    assert vec.max_episode_steps == spec.max_episode_steps


@pytest.mark.parametrize("env_id", IDS)
def test_vector_time_limit_truncates_like_gymnasium_time_limit(env_id):
    vec = gym.make_vec(env_id, num_envs=2, max_episode_steps=7, **SHORT)
    vec.reset(seed=0)
    for step in range(1, 8):
        _, _, terminated, truncated, _ = vec.step(vector_action(env_id, 2))
        assert not terminated.any()
        assert truncated.all() == (step == 7)


def test_vector_time_limit_starts_counting_again_after_the_next_step_autoreset():
    """Truncated at step 7; step 8 is the autoreset (reward 0, nothing ended), and the new
    episode is truncated 7 steps later, at step 15."""
    vec = gym.make_vec("DVSA-Torque-v0", num_envs=3, max_episode_steps=7, **SHORT)
    vec.reset(seed=0)
    for step in range(1, 17):
        _, reward, terminated, truncated, info = vec.step(vector_action("DVSA-Torque-v0", 3))
        assert not terminated.any()
        assert truncated.all() == (step in (7, 15)) and truncated.any() == truncated.all()
        if step in (8, 16):
            assert (reward == 0.0).all() and (info["time_s"] == 0.0).all()


def test_continuous_id_is_the_raw_task_with_the_scenario_s_stiffness():
    """DVSA-TorqueContinuous-v0 equals FollowScenarioStiffness on DVSA-Torque-v0, bit for bit."""
    kwargs = {"nonidealities": "training", "random_duration": 0.05}
    boxed = gym.make("DVSA-TorqueContinuous-v0", **kwargs)
    wrapped = FollowScenarioStiffness(DVSATorqueEnv(**kwargs))
    a, _ = boxed.reset(seed=5)
    b, _ = wrapped.reset(seed=5)
    rng = np.random.default_rng(0)
    for _ in range(500):
        action = rng.uniform(-1, 1, size=1).astype(np.float32)
        a, ra, ta, ua, ia = boxed.step(action)
        b, rb, tb, ub, ib = wrapped.step(action)
        np.testing.assert_array_equal(a, b)
        assert (ra, ta, ua, ia) == (rb, tb, ub, ib)
        if ta or ua:
            a, _ = boxed.reset()
            b, _ = wrapped.reset()


@pytest.mark.parametrize("env_id", BOX_IDS)
def test_sb3_ppo_and_sac_learn_from_the_id_string_alone(env_id):
    from stable_baselines3 import PPO, SAC

    ppo = PPO("MlpPolicy", env_id, n_steps=64, batch_size=32, n_epochs=1, seed=0, device="cpu")
    before = [p.detach().clone() for p in ppo.policy.parameters()]
    ppo.learn(128)
    assert ppo.num_timesteps >= 128
    assert any((p != q).any() for p, q in zip(ppo.policy.parameters(), before, strict=True))
    sac = SAC(
        "MlpPolicy", env_id, learning_starts=64, batch_size=32, buffer_size=1000, seed=0,
        device="cpu",
    )  # fmt: skip
    sac.learn(160)
    assert sac.num_timesteps >= 160 and sac.replay_buffer.size() == 160


ZOO = {
    "DVSA-TorqueContinuous-v0": "dvsa_gym",
    "DVSA-TorqueResidual-v0": "agents.residual",
}


@pytest.mark.parametrize("algo", ["ppo", "sac"])
def test_hyperparameter_files_have_an_entry_for_each_box_id(algo):
    yaml = pytest.importorskip("yaml", reason="PyYAML comes with the zoo extra")
    entries = yaml.safe_load((ROOT / "hyperparams" / f"{algo}.yml").read_text())
    assert set(ZOO) <= set(entries)


@pytest.mark.parametrize("algo", ["ppo", "sac"])
@pytest.mark.parametrize("env_id", list(ZOO))
def test_rl_zoo3_trains_a_few_hundred_steps_with_the_shipped_file(tmp_path, algo, env_id):
    pytest.importorskip(
        "rl_zoo3", reason="rl-zoo3 is not installed (optional extra: pip install -e '.[zoo]')"
    )
    small = ["n_envs:2", "n_steps:64", "batch_size:64"] if algo == "ppo" else [
        "n_envs:1", "learning_starts:100", "batch_size:32", "buffer_size:1000"
    ]  # fmt: skip
    command = [
        sys.executable, "-m", "rl_zoo3.train", "--algo", algo, "--env", env_id,
        "--gym-packages", ZOO[env_id], "--conf-file", str(ROOT / "hyperparams" / f"{algo}.yml"),
        "-n", "256", "--eval-freq", "-1", "--seed", "0", "--log-folder", str(tmp_path),
        "--env-kwargs", "random_duration:0.01", "--hyperparams", *small,
    ]  # fmt: skip
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join([str(ROOT), os.environ.get("PYTHONPATH", "")]),
    }
    out = subprocess.run(command, capture_output=True, text=True, env=env, cwd=tmp_path)
    assert out.returncode == 0, out.stdout[-3000:] + out.stderr[-3000:]
    assert list(tmp_path.rglob(f"{env_id}.zip"))
