"""Score the models rl-zoo3 trained with ``hyperparams/*.yml`` on fixed episodes (README, rl-zoo3).

Each model (``best_model.zip`` and the final one) is run deterministically, with its
VecNormalize statistics if it has them, on the same random 0.2 s episodes (seeds 1000, 1001, ...),
beside the zero action on the same episodes (the zero command, or the bare ``drc-i`` for the
residual id).

    python benchmarks/zoo_score.py --log-folder logs --episodes 20
"""

from __future__ import annotations

import argparse
from pathlib import Path

import gymnasium as gym
import numpy as np
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.vec_env import DummyVecEnv, VecNormalize

import agents.residual  # noqa: F401  (registers DVSA-TorqueResidual-v0)
import dvsa_gym  # noqa: F401

IDS = ("DVSA-TorqueContinuous-v0", "DVSA-TorqueResidual-v0")
ALGOS = {"ppo": PPO, "sac": SAC}
EPISODE_KWARGS = {"random_duration": 0.2}
"""The episodes of the shipped hyperparameter files: 0.2 s random scenarios."""


def returns(env_id: str, act, episodes: int) -> np.ndarray:
    env = gym.make(env_id, **EPISODE_KWARGS)
    out = []
    for episode in range(episodes):
        obs, _ = env.reset(seed=1000 + episode)
        total, done = 0.0, False
        while not done:
            obs, reward, terminated, truncated, _ = env.step(act(obs))
            total += reward
            done = terminated or truncated
        out.append(total)
    return np.asarray(out)


def model_actor(run: Path, model_file: Path, algo: str, env_id: str):
    model = ALGOS[algo].load(model_file, device="cpu")
    stats = run / env_id / "vecnormalize.pkl"
    norm = None
    if stats.exists():
        norm = VecNormalize.load(str(stats), DummyVecEnv([lambda: gym.make(env_id)]))
        norm.training = False

    def act(obs: np.ndarray) -> np.ndarray:
        if norm is not None:
            obs = norm.normalize_obs(obs[None])[0]
        return model.predict(obs, deterministic=True)[0]

    return act


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--log-folder", default="logs", help="rl-zoo3 --log-folder (default logs)")
    parser.add_argument("--episodes", type=int, default=20, help="episodes per policy (default 20)")
    args = parser.parse_args(argv)
    for env_id in IDS:
        zero = returns(env_id, lambda obs: np.zeros(1, np.float32), args.episodes)
        print(f"{env_id} zero action: {zero.mean():.1f} +/- {zero.std():.1f}")
        for algo in ALGOS:
            for run in sorted(Path(args.log_folder, algo).glob(f"{env_id}_*")):
                for model_file in (run / "best_model.zip", run / f"{env_id}.zip"):
                    if model_file.exists():
                        act = model_actor(run, model_file, algo, env_id)
                        r = returns(env_id, act, args.episodes)
                        print(f"{run} {model_file.name}: {r.mean():.1f} +/- {r.std():.1f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
