"""One residual training run: the SB3 model of the recipe, its envs and callbacks, and the
model folder it writes (docs/residual.md). ``train.py`` is its command line."""

from __future__ import annotations

import platform
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

VALIDATION_SEED = 1_000_000
"""Validation episodes use seeds VALIDATION_SEED + i, never drawn in training (seed + i)."""


def residual_config(options: dict[str, Any]):
    """The :class:`ResidualConfig` of the options; ValueError names a bad field."""
    from agents.residual import ResidualConfig

    return ResidualConfig(
        base=options["base"],
        residual_scale=float(options["residual_scale"]),
        residual_penalty=float(options["residual_penalty"]),
        switch_gate=options["switch_gate"],
        residual_highpass=float(options["residual_highpass"]),
        decision_period=float(options["decision_period"]),
        random_duration=float(options["random_duration"]),
    )


def learning_rate(options: dict[str, Any]):
    """The Adam step size, or SB3's schedule of it (progress runs from 1 to 0); the options are
    checked by :func:`parse_args`."""
    rate = float(options["learning_rate"])
    if options["lr_schedule"] == "linear":
        return lambda progress: progress * rate
    return rate


def build_model(options: dict[str, Any], env, tensorboard_log: str):
    import torch
    from stable_baselines3 import PPO, SAC

    if options["algo"] == "ppo":
        model = PPO(
            "MlpPolicy",
            env,
            n_steps=options["n_steps"],
            batch_size=options["batch_size"],
            n_epochs=options["n_epochs"],
            learning_rate=learning_rate(options),
            gamma=options["gamma"],
            gae_lambda=0.95,
            clip_range=0.2,
            ent_coef=0.0,
            max_grad_norm=0.5,
            policy_kwargs={"net_arch": [64, 64], "log_std_init": options["log_std_init"]},
            tensorboard_log=tensorboard_log,
            seed=options["seed"],
            device="cpu",
            verbose=0,
        )
        head = model.policy.action_net
    else:
        model = SAC(
            "MlpPolicy",
            env,
            learning_rate=learning_rate(options),
            buffer_size=300_000,
            batch_size=options["batch_size"],
            gamma=options["gamma"],
            train_freq=1,
            gradient_steps=1,
            learning_starts=5_000,
            policy_kwargs={"net_arch": [64, 64], "log_std_init": -1.6},
            tensorboard_log=tensorboard_log,
            seed=options["seed"],
            device="cpu",
            verbose=0,
        )
        head = model.policy.actor.mu
    # Residual recipe: a zero output layer, so the untrained policy is exactly the base controller.
    with torch.no_grad():
        head.weight.zero_()
        head.bias.zero_()
    return model


def run(options: dict[str, Any], command: str) -> int:
    """One training run of ``options`` (train.py's parsed flags); returns the exit status.

    Writes the model folder ``options["out"]`` (``model.zip``, ``checkpoint.zip``,
    ``final.zip``, ``config.json``, every file atomically) and TensorBoard logs under
    ``options["logdir"]``. ``command`` is recorded in ``config.json``.
    """
    import gymnasium
    import stable_baselines3
    import torch
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.callbacks import CallbackList
    from stable_baselines3.common.vec_env import VecMonitor

    from agents.residual import CONFIG_FILE, ResidualVecEnv, load_config, save_config
    from agents.residual.training import (
        AtomicCheckpoint,
        ControlEvalCallback,
        CriticWarmup,
        FamilySelection,
        SaveBestAtomic,
        save_atomic,
    )
    from agents.residual.validation import FamilyValidator

    # One thread for rollout inference (64 rows) and for the updates (batches of 1024), chosen
    # by measurement (README, "Speed"): on the shared 2-core machine an Adam step of the
    # 64-64 MLP on 1024 rows took 2.4 ms with 1 thread and 13-19 ms with 2.
    torch.set_num_threads(1)
    out = Path(options["out"])
    out.mkdir(parents=True, exist_ok=True)
    config = residual_config(options)
    env = VecMonitor(ResidualVecEnv(config, options["n_envs"], seed=options["seed"]))
    eval_env = VecMonitor(
        ResidualVecEnv(
            config, options["validation_episodes"], seed=VALIDATION_SEED, fixed_seeds=True
        )
    )
    stamp = time.strftime("%Y%m%d-%H%M%S")
    run_name = f"{options['algo']}-{options['base']}-seed{options['seed']}-{stamp}"
    meta = {
        "algo": options["algo"].upper(),
        "options": {k: v for k, v in options.items() if k != "resume"},
        "run_name": run_name,
        "versions": {
            "python": platform.python_version(),
            "numpy": np.__version__,
            "torch": torch.__version__,
            "gymnasium": gymnasium.__version__,
            "stable_baselines3": stable_baselines3.__version__,
        },
        "command": command,
    }
    previous_best = None
    if options["resume"] and (out / CONFIG_FILE).is_file():  # the run being resumed
        try:
            previous_best = load_config(out).get("selected")  # its kept model
        except ValueError as error:
            print(f"error: cannot resume into {str(out)!r}: {error}", file=sys.stderr)
            return 2
    save_config(out, config, {**meta, "status": "training"})

    if options["resume"]:
        algo = PPO if options["algo"] == "ppo" else SAC
        try:
            model = algo.load(
                options["resume"], env=env, device="cpu", tensorboard_log=options["logdir"]
            )
        except Exception as error:
            print(f"error: cannot resume from {options['resume']!r}: {error}", file=sys.stderr)
            return 2
        print(f"resuming from {options['resume']} at {model.num_timesteps:,} decisions")
    else:
        model = build_model(options, env, options["logdir"])
    remaining = max(0, int(options["timesteps"]) - int(model.num_timesteps))

    per_env = lambda steps: max(1, int(steps) // options["n_envs"])  # noqa: E731
    selection = None
    if options["selection"] == "families":
        selection = FamilySelection(
            FamilyValidator(config), out / "model.zip", previous_best, out / "evaluated"
        )
    eval_callback = ControlEvalCallback(
        eval_env,
        n_eval_episodes=options["validation_episodes"],
        eval_freq=per_env(options["eval_freq"]),
        callback_on_new_best=SaveBestAtomic(out / "model.zip") if selection is None else None,
        callback_after_eval=selection,
        deterministic=True,
        verbose=0,
    )
    callbacks = CallbackList(
        [
            CriticWarmup(options["critic_warmup"]),
            eval_callback,
            AtomicCheckpoint(out / "checkpoint.zip", per_env(options["checkpoint_freq"])),
        ]
    )
    start = time.perf_counter()
    status = "finished"
    try:
        model.learn(
            total_timesteps=remaining,
            callback=callbacks,
            progress_bar=True,
            tb_log_name=run_name,
            reset_num_timesteps=not options["resume"],
        )
    except KeyboardInterrupt:
        status = "interrupted"
        print(
            f"\ninterrupted at {model.num_timesteps:,} decisions; saving {out / 'checkpoint.zip'}"
        )
    wall = time.perf_counter() - start
    save_atomic(model, out / "checkpoint.zip")
    save_atomic(model, out / "final.zip")
    if not (out / "model.zip").exists():
        save_atomic(model, out / "model.zip")
    save_config(
        out,
        config,
        {
            **meta,
            "status": status,
            "num_timesteps": int(model.num_timesteps),
            "wall_time_s": round(wall, 1),
            "best_validation_reward": float(eval_callback.best_mean_reward),
            "selected": None if selection is None else selection.best,
        },
    )
    print(
        f"{status}: {model.num_timesteps:,} decisions in {wall / 60:.1f} min; "
        f"best model {out / 'model.zip'}; TensorBoard: tensorboard --logdir {options['logdir']}"
    )
    if status == "interrupted":
        print(
            f"continue with: python train.py --resume {out / 'checkpoint.zip'} "
            f"--out {out} --base {options['base']} --algo {options['algo']}"
        )
    return 0
