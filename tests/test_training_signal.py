"""Two training options that change what PPO learns from (docs/residual.md): Eq. (RL10), the
reward baseline (the agent is paid its reward less the base controller's alone on the same
scenario, plant and sensor noise), and Eq. (RL11), the exploration noise on a fixed schedule."""

import numpy as np
import pytest

import train
from agents.residual import ResidualConfig, ResidualEngine
from agents.residual.run import residual_config
from agents.residual.vec_env import training_vec_env

ROWS, SEEDS = 4, [11, 12, 13, 14]
SHORT = {"base": "arc", "random_duration": 0.03, "scenario": "random-envelope"}
"""Episodes of 300 control periods, so that a few thousand decisions hold several autoresets."""


@pytest.mark.parametrize("nonidealities", ["realistic", "training"])
def test_a_zero_residual_is_paid_exactly_nothing_across_autoresets(nonidealities):
    """The base alone and the base with a zero residual are the same joint: with the shadow's
    Generators copies of the row's, taken before each reset, the noise, the scenarios and the
    randomized plants agree, and so every reward is 0 exactly (``training`` draws the plants)."""
    config = ResidualConfig(**SHORT, nonidealities=nonidealities)
    engine = ResidualEngine(config, ROWS, seeds=SEEDS, reward_baseline=True)
    engine.reset()
    ended = 0
    for _ in range(1500):
        _, reward, terminated, truncated, _ = engine.step(np.zeros(ROWS))
        assert np.all(reward == 0.0)
        ended += np.count_nonzero(terminated | truncated)
    assert ended >= 3 * ROWS


def test_the_reward_is_the_plain_reward_less_the_base_alone_s():
    """With any residual, the reward is the same task's plain reward less the reward of the
    base alone (a zero residual) on the same seeds, period by period, autoresets included."""
    config = ResidualConfig(**SHORT, nonidealities="realistic")
    plain = ResidualEngine(config, ROWS, seeds=SEEDS)
    alone = ResidualEngine(config, ROWS, seeds=SEEDS)
    paid = ResidualEngine(config, ROWS, seeds=SEEDS, reward_baseline=True)
    for engine in (plain, alone, paid):
        engine.reset()
    actions = np.random.default_rng(3).normal(0.0, 0.3, (1500, ROWS))
    differs = 0
    for action in actions:
        _, r_plain, *_ = plain.step(action)
        _, r_alone, *_ = alone.step(np.zeros(ROWS))
        _, r_paid, *_ = paid.step(action)
        np.testing.assert_allclose(r_paid, r_plain - r_alone, rtol=0, atol=1e-12)
        differs += np.count_nonzero(np.abs(r_paid - r_plain) > 1e-9)
    assert differs > 100  # the baseline is not zero: the base alone tracks with an error too


def test_the_training_envs_take_the_baseline_in_every_sensor_block():
    """train.py's envs (the ``envelope`` sensor blocks) with the option: a zero residual is
    paid nothing in every block."""
    options = dict(train.DEFAULTS, random_duration=0.03)
    env = training_vec_env(residual_config(options), 8, seed=0, reward_baseline=True)
    env.reset()
    for _ in range(400):
        env.step_async(np.zeros((8, 1)))
        _, reward, _, _ = env.step_wait()
        assert np.all(reward == 0.0)


def test_the_baseline_needs_a_base_and_a_bool():
    with pytest.raises(ValueError, match="reward_baseline needs a base controller"):
        ResidualEngine(ResidualConfig(base="none"), 1, reward_baseline=True)
    with pytest.raises(ValueError, match="reward_baseline must be True or False"):
        ResidualEngine(ResidualConfig(base="arc"), 1, reward_baseline=1)
    with pytest.raises(SystemExit):
        train.parse_args(["--base", "none", "--reward-baseline"])


def test_the_std_schedule_sets_log_std_at_every_rollout_and_does_not_learn_it(tmp_path):
    """Eq. (RL11): with --log-std-final, PPO's log std is the linear schedule's value at the
    last rollout's start, untouched by the updates, and the option needs PPO."""
    from stable_baselines3 import PPO

    from agents.residual.training import StdSchedule
    from tests.test_residual import TINY

    schedule = StdSchedule(-2.0, -3.0, 256)
    assert [schedule.value(k) for k in (0, 128, 256, 512)] == [-2.0, -2.5, -3.0, -3.0]
    out = tmp_path / "model"
    flags = ["--base", "arc", "--log-std-final", "-3.0", "--out", str(out)]
    assert train.main([*TINY, *flags, "--logdir", str(tmp_path / "runs")]) == 0
    final = PPO.load(out / "final.zip", device="cpu")
    assert final.policy.log_std.item() == pytest.approx(-2.5, abs=1e-6)  # set at 128 decisions
    with pytest.raises(SystemExit):
        train.parse_args(["--algo", "sac", "--log-std-final", "-3"])
    with pytest.raises(SystemExit):
        train.parse_args(["--log-std-final", "nan"])
