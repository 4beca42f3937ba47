"""Train a residual policy on top of a classical DVSA torque controller (stable-baselines3).

    python train.py                       # the documented default run -> models/residual
    python train.py --base none --out models/pure-rl      # pure RL on the same task
    python train.py --resume models/residual/checkpoint.zip

The agent's action is added to the base controller's motor command (agents/residual.py,
Eq. RL1) and decided every ``--decision-period`` seconds; training uses seeded ``random``
scenarios with per-episode ±30 % parameter randomization and the realistic non-idealities on
(the ``training`` preset). A fixed validation suite (other seeds) feeds ``EvalCallback``, which
keeps the best model; control metrics go to TensorBoard next to the reward. Every file is
written atomically; Ctrl-C leaves a loadable ``checkpoint.zip`` that ``--resume`` continues.
"""

from __future__ import annotations

import argparse
import json
import platform
import sys
import time
from pathlib import Path
from typing import Any

import numpy as np

DEFAULTS: dict[str, Any] = {
    "algo": "ppo",
    "base": "drc-i",
    "timesteps": 4_000_000,
    "n_envs": 64,
    "seed": 0,
    "logdir": "runs",
    "out": "models/residual",
    "residual_scale": 0.2,
    "residual_penalty": 0.02,
    "switch_gate": False,
    "residual_highpass": 0.0,
    "decision_period": 1e-4,
    "eval_freq": 1_000_000,
    "validation_episodes": 16,
    "critic_warmup": 50_000,
    "checkpoint_freq": 500_000,
    "random_duration": 2.0,
    "n_steps": 128,
    "batch_size": 1024,
    "n_epochs": 5,
    "gamma": 0.99,
    "learning_rate": 1e-3,
    "log_std_init": -2.0,
    "lr_schedule": "constant",
    "selection": "families",
}
VALIDATION_SEED = 1_000_000
"""Validation episodes use seeds VALIDATION_SEED + i, never drawn in training (seed + i)."""


def parse_args(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    add = parser.add_argument
    add("--algo", choices=["ppo", "sac"], help=f"RL algorithm (default {DEFAULTS['algo']})")
    add(
        "--base",
        choices=["drc-i", "drc", "gs", "pid", "none"],
        help=f"base controller; 'none' is pure RL (default {DEFAULTS['base']})",
    )
    add(
        "--timesteps",
        type=int,
        help=f"agent decisions to train for (default {DEFAULTS['timesteps']:,})",
    )
    add(
        "--n-envs",
        type=int,
        help=f"parallel envs, stepped in one NumPy call (default {DEFAULTS['n_envs']})",
    )
    add("--seed", type=int, help=f"training seed; env i uses seed + i (default {DEFAULTS['seed']})")
    add("--logdir", help=f"TensorBoard log folder (default {DEFAULTS['logdir']})")
    add(
        "--out",
        help=f"model folder: model.zip, checkpoint.zip, config.json (default {DEFAULTS['out']})",
    )
    add("--resume", metavar="PATH", help="continue training from a checkpoint or model .zip")
    add("--config", metavar="FILE", help="JSON file with any of these options (flags override it)")
    add(
        "--residual-scale",
        type=float,
        help=f"residual bound s, fraction of tau_max (default {DEFAULTS['residual_scale']})",
    )
    add(
        "--residual-penalty",
        type=float,
        help="weight c_a of the residual penalty -c_a a^2 in the reward "
        f"(default {DEFAULTS['residual_penalty']})",
    )
    add(
        "--switch-gate",
        action=argparse.BooleanOptionalAction,
        help="freeze the residual while the base supervisor switches the stiffness, Eq. (RL1) "
        f"(default {'on' if DEFAULTS['switch_gate'] else 'off'})",
    )
    add(
        "--residual-highpass",
        type=float,
        metavar="TAU_H",
        help="time constant [s] of the high-pass on the residual, Eq. (RL4); 0 = off "
        f"(default {DEFAULTS['residual_highpass']})",
    )
    add(
        "--decision-period",
        type=float,
        help=f"seconds between agent decisions (default {DEFAULTS['decision_period']})",
    )
    add(
        "--eval-freq",
        type=int,
        help=f"decisions between validations (default {DEFAULTS['eval_freq']:,})",
    )
    add(
        "--validation-episodes",
        type=int,
        help=f"fixed validation episodes (default {DEFAULTS['validation_episodes']})",
    )
    add(
        "--critic-warmup",
        type=int,
        help=f"decisions with only the critic learning (default {DEFAULTS['critic_warmup']:,})",
    )
    add(
        "--checkpoint-freq",
        type=int,
        help=f"decisions between checkpoints (default {DEFAULTS['checkpoint_freq']:,})",
    )
    add(
        "--random-duration",
        type=float,
        help=f"length of each random training scenario [s] (default {DEFAULTS['random_duration']})",
    )
    add(
        "--n-steps",
        type=int,
        help=f"PPO: decisions per env per rollout (default {DEFAULTS['n_steps']})",
    )
    add(
        "--batch-size",
        type=int,
        help=f"minibatch size of each gradient step (default {DEFAULTS['batch_size']})",
    )
    add(
        "--n-epochs",
        type=int,
        help=f"PPO: passes over each rollout (default {DEFAULTS['n_epochs']})",
    )
    add("--gamma", type=float, help=f"discount per decision (default {DEFAULTS['gamma']})")
    add("--learning-rate", type=float, help=f"Adam step size (default {DEFAULTS['learning_rate']})")
    add(
        "--lr-schedule",
        choices=["constant", "linear"],
        help="learning rate over the run: constant, or linear decay to 0 "
        f"(default {DEFAULTS['lr_schedule']})",
    )
    add(
        "--log-std-init",
        type=float,
        help=f"PPO: initial log std of the Gaussian policy (default {DEFAULTS['log_std_init']})",
    )
    add(
        "--selection",
        choices=["families", "reward"],
        help="which validated model to keep: 'families', the lowest worst per-family IAE "
        "ratio to the base controller on the validation suite (the benchmark's families on "
        "other seeds), or 'reward', the highest mean reward on the random validation episodes "
        f"(default {DEFAULTS['selection']})",
    )
    args = vars(parser.parse_args(argv))
    options = dict(DEFAULTS)
    if args.get("config"):
        path = Path(args["config"])
        try:
            from_file = json.loads(path.read_text(encoding="utf-8"))
        except (OSError, json.JSONDecodeError) as error:
            parser.error(f"--config {path}: {error}")
        unknown = set(from_file) - set(DEFAULTS)
        if unknown:
            parser.error(
                f"--config {path}: unknown keys {sorted(unknown)}; allowed {sorted(DEFAULTS)}"
            )
        options.update(from_file)
    options.update({k: v for k, v in args.items() if v is not None and k in DEFAULTS})
    options["resume"] = args.get("resume")
    for key in (
        "timesteps",
        "n_envs",
        "eval_freq",
        "validation_episodes",
        "n_steps",
        "batch_size",
        "n_epochs",
    ):
        if int(options[key]) < 1:
            parser.error(f"--{key.replace('_', '-')} must be >= 1, got {options[key]}")
    try:
        residual_config(options)
    except (TypeError, ValueError) as error:
        parser.error(str(error))
    if not (0.0 < float(options["gamma"]) <= 1.0):
        parser.error(f"--gamma must be in (0, 1], got {options['gamma']}")
    rate = float(options["learning_rate"])
    if not (np.isfinite(rate) and rate > 0):
        parser.error(f"--learning-rate must be > 0, got {options['learning_rate']}")
    if options["selection"] not in ("families", "reward"):
        parser.error(f"--selection must be 'families' or 'reward', got {options['selection']!r}")
    if options["lr_schedule"] not in ("constant", "linear"):
        parser.error(
            f"--lr-schedule must be 'constant' or 'linear', got {options['lr_schedule']!r}"
        )
    return options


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


def main(argv: list[str] | None = None) -> int:
    options = parse_args(argv)
    import gymnasium
    import stable_baselines3
    import torch
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.callbacks import CallbackList
    from stable_baselines3.common.vec_env import VecMonitor

    from agents.residual import CONFIG_FILE, ResidualVecEnv, load_config, save_config
    from agents.training import (
        AtomicCheckpoint,
        ControlEvalCallback,
        CriticWarmup,
        FamilySelection,
        SaveBestAtomic,
        save_atomic,
    )
    from agents.validation import FamilyValidator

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
        "command": " ".join(["python", "train.py", *(argv if argv is not None else sys.argv[1:])]),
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


if __name__ == "__main__":
    sys.exit(main())
