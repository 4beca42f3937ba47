"""Train a residual policy on top of a classical DVSA torque controller (stable-baselines3).

    python train.py                       # the documented default run -> models/residual
    python train.py --base none --out models/pure-rl      # pure RL on the same task
    python train.py --resume models/residual/checkpoint.zip

The agent's action is added to the base controller's motor command (agents/residual/,
Eq. RL1) and decided every ``--decision-period`` seconds; training uses seeded ``random``
scenarios with per-episode ±30 % parameter randomization and the realistic non-idealities on
(the ``training`` preset). A fixed validation suite (other seeds) feeds ``EvalCallback``, which
keeps the best model; control metrics go to TensorBoard next to the reward. Every file is
written atomically; Ctrl-C leaves a loadable ``checkpoint.zip`` that ``--resume`` continues.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

from agents.residual.run import build_model, residual_config, run

__all__ = ["DEFAULTS", "build_model", "main", "parse_args", "residual_config", "run"]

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
    if not (math.isfinite(rate) and rate > 0):
        parser.error(f"--learning-rate must be > 0, got {options['learning_rate']}")
    if options["selection"] not in ("families", "reward"):
        parser.error(f"--selection must be 'families' or 'reward', got {options['selection']!r}")
    if options["lr_schedule"] not in ("constant", "linear"):
        parser.error(
            f"--lr-schedule must be 'constant' or 'linear', got {options['lr_schedule']!r}"
        )
    return options


def main(argv: list[str] | None = None) -> int:
    options = parse_args(argv)
    command = " ".join(["python", "train.py", *(argv if argv is not None else sys.argv[1:])])
    return run(options, command)


if __name__ == "__main__":
    sys.exit(main())
