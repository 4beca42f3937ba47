"""Train a residual policy on top of a classical DVSA torque controller (stable-baselines3).

    python train.py                       # the documented default run -> models/residual
    python train.py --base none --out models/pure-rl      # pure RL on the same task
    python train.py --resume models/residual/checkpoint.zip
    python train.py --seeds 0 1 2 3 4 --ray               # five seeds on Ray (docs/distributed.md)

The agent's action is added to the base controller's motor command (agents/residual/, Eq. RL1;
the default base is ``arc``) and decided every ``--decision-period`` seconds; training covers
the operating envelope (docs/envelope.md): seeded ``random-envelope`` scenarios, J and B drawn
within ±40 % per episode, and the 64 envs split between ideal, realistic, noisier and undelayed
sensors (``--nonidealities envelope``); the residual is held at 0 until the reference first
moves in an episode (``--bumpless-start``, Eq. RL14). ``--scenario random --nonidealities
training --base drc-i --validation-suite validation --timesteps 4000000 --eval-freq 1000000
--hold-rate-limit-per-nm off --hold-change-limit-per-nm off --no-observe-applied
--no-bumpless-start --selection-mean-target 1 --selection-overshoot-margin off`` is the recipe
of the earlier release. Every ``--eval-freq`` decisions the model is validated on the suite
``validation-envelope`` (the envelope's families on scenarios and seeds of their own, never the
sealed ``test``), and the model ranked first by Eq. (RL5″) is kept (no step segment more than 1
pp over the base's overshoot, then the lowest S of Eq. RL5′); control metrics go to TensorBoard
next to the reward. Every file is written atomically, and every model zip carries a record
binding it to its task (docs/residual.md, "Model files"); Ctrl-C or SIGTERM leaves a loadable
``checkpoint.zip`` that ``--resume`` continues, and a failed or refused resume writes nothing.

Resuming trusts the file: ``--resume`` loads the checkpoint with stable-baselines3's full
loader, which unpickles its ``data`` entry and can run code from it. Resume only checkpoints you
trust. Evaluation (``evaluate.py``, ``agents.residual.load_policy``) loads only tensors.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
from pathlib import Path
from typing import Any

from agents.residual.config import BASES, HOLD_CHANGE_ANCHORS
from agents.residual.run import build_model, residual_config, run
from agents.residual.validation import check_mean_target, check_overshoot_margin
from dvsa_gym.scenarios import GENERATORS as SCENARIO_GENERATORS

TRAINING_NONIDEALITIES = ("training", "envelope")
"""Values of ``--nonidealities``: a preset of dvsa_gym/params.py, or a mix of them
(agents/residual/vec_env.py, ``MIXED_NONIDEALITIES``)."""
VALIDATION_SUITES = ("validation", "validation-envelope")
"""Values of ``--validation-suite``: suites of agents/evaluation/suites.py that model selection
may score on (never ``test``)."""

__all__ = ["DEFAULTS", "build_model", "main", "parse_args", "residual_config", "run"]

DEFAULTS: dict[str, Any] = {
    "algo": "ppo",
    "base": "arc",
    "timesteps": 8_000_000,
    "n_envs": 64,
    "seed": 0,
    "logdir": "runs",
    "out": "models/residual",
    "residual_scale": 0.2,
    "level_scales": [],
    "hold_scale": None,
    "hold_scale_per_nm": None,
    "hold_rate_limit": None,
    "hold_rate_limit_per_nm": 1e-4,
    "hold_change_limit_per_nm": 2e-3,
    "hold_change_anchor": "value",
    "deploy_hold_change_anchor": None,
    "observe_applied": True,
    "observe_noise": False,
    "observe_estimates": False,
    "observe_history": False,
    "bumpless_start": True,
    "residual_penalty": 0.02,
    "overshoot_penalty": 0.0,
    "reward_baseline": False,
    "switch_gate": False,
    "residual_highpass": 0.0,
    "overshoot_guard": None,
    "preview": False,
    "decision_period": 1e-4,
    "eval_freq": 500_000,
    "validation_episodes": 16,
    "critic_warmup": 50_000,
    "checkpoint_freq": 500_000,
    "random_duration": 2.0,
    "scenario": "random-envelope",
    "nonidealities": "envelope",
    "n_steps": 128,
    "batch_size": 1024,
    "n_epochs": 5,
    "gamma": 0.99,
    "learning_rate": 1e-3,
    "log_std_init": -2.0,
    "log_std_final": None,
    "lr_schedule": "constant",
    "selection": "families",
    "selection_mean_target": 0.8,
    "selection_overshoot_margin": 1.0,
    "validation_suite": "validation-envelope",
}
PURE_RL_DEFAULTS: dict[str, Any] = {
    "hold_rate_limit_per_nm": None,
    "hold_change_limit_per_nm": None,
    "observe_applied": False,
    "bumpless_start": False,
    "selection_overshoot_margin": None,
}
"""With ``--base none`` these options default to off (each can still be given): the residual is
then the whole command, and a rate limit or a change bound (Eq. RL8) sized for a correction of
``arc``'s would freeze it, and a bumpless start (Eq. RL14) would leave a joint whose reference
never moves without any control.
Eq. (RL5″)'s margin keeps a residual from adding overshoot to its base; pure RL has no base,
and no checkpoint of five pure-RL seeds was within the margin (the least excess: +29.8 pp), so
the key ranked them by the excess alone and kept models with S up to 147 where S alone keeps
S = 2.9-6.2
(docs/residual.md, "Model selection")."""
OFF = "off"
"""The value that turns an option with a default off (``--hold-rate-limit-per-nm off``)."""


def _number(kind: type, minimum: float, strict: bool = False):
    """An argparse type: a finite ``kind`` >= ``minimum`` (> if ``strict``)."""
    relation = ">" if strict else ">="

    def parse(text: str):
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"must be {'an integer' if kind is int else 'a number'} {relation} {minimum}, "
                f"got {text!r}"
            ) from None
        if not (math.isfinite(value) and (value > minimum if strict else value >= minimum)):
            raise argparse.ArgumentTypeError(f"must be {relation} {minimum}, got {text!r}")
        return value

    return parse


POSITIVE_INT = _number(int, 1)
NON_NEGATIVE_INT = _number(int, 0)
POSITIVE_FLOAT = _number(float, 0.0, strict=True)
NON_NEGATIVE_FLOAT = _number(float, 0.0)


def _on_off(key: str) -> str:
    """A boolean option's default as its help says it: "on" or "off"."""
    return "on" if DEFAULTS[key] else "off"


def _or_off(parse):
    """An argparse type: ``parse``, or :data:`OFF` (the option's value becomes None)."""

    def parse_or_off(text: str):
        return OFF if text == OFF else parse(text)

    return parse_or_off


RESUME_HELP = (
    "continue training from a checkpoint or model .zip; the run's task and options carry over "
    "(a task flag that differs is refused unless --override-config). Resuming TRUSTS THE FILE: "
    "SB3's full loader unpickles it and can run code from it; resume only files you trust "
    "(evaluation loads only tensors)"
)


def _ray_flags() -> argparse.ArgumentParser:
    """The flags that hand the run to Ray (agents/residual/sweep.py) instead of training here."""
    parser = argparse.ArgumentParser(add_help=False, allow_abbrev=False)  # --seed is not --seeds
    group = parser.add_argument_group(
        'several seeds on Ray (pip install -e ".[ray]"; docs/distributed.md)'
    )
    group.add_argument("--seeds", type=int, nargs="+", help="training seeds, one Ray trial each")
    group.add_argument(
        "--ray", action="store_true", help="run the seeds on Ray (a local instance by default)"
    )
    group.add_argument(
        "--ray-address", metavar="ADDRESS", help="Ray cluster (default RAY_ADDRESS, else local)"
    )
    group.add_argument(
        "--suite", help="with --ray: suite the kept models are scored on (default test)"
    )
    return parser


RAY_FLAGS = _ray_flags()


def parse_args(argv: list[str] | None = None) -> dict[str, Any]:
    parser = argparse.ArgumentParser(
        parents=[RAY_FLAGS],
        description=__doc__.split("\n\n")[0],
        epilog=__doc__.split("\n\n")[-1],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add = parser.add_argument
    add("--algo", choices=["ppo", "sac"], help=f"RL algorithm (default {DEFAULTS['algo']})")
    add(
        "--base",
        choices=list(BASES),
        help=f"base controller; 'none' is pure RL (default {DEFAULTS['base']})",
    )
    add(
        "--timesteps",
        type=POSITIVE_INT,
        help=f"agent decisions to train for (default {DEFAULTS['timesteps']:,})",
    )
    add(
        "--n-envs",
        type=POSITIVE_INT,
        help=f"parallel envs, stepped in one NumPy call (default {DEFAULTS['n_envs']})",
    )
    add(
        "--seed",
        type=NON_NEGATIVE_INT,
        help=f"training seed; env i uses seed + i (default {DEFAULTS['seed']})",
    )
    add("--logdir", help=f"TensorBoard log folder (default {DEFAULTS['logdir']})")
    add(
        "--out",
        help=f"model folder: model.zip, checkpoint.zip, config.json (default {DEFAULTS['out']})",
    )
    add("--resume", metavar="PATH", help=RESUME_HELP)
    add(
        "--override-config",
        action="store_true",
        help="with --resume: train on with task flags that differ from the checkpoint's "
        "(recorded in config.json under overrides)",
    )
    add("--config", metavar="FILE", help="JSON file with any of these options (flags override it)")
    add(
        "--residual-scale",
        type=POSITIVE_FLOAT,
        help=f"residual bound s, fraction of tau_max (default {DEFAULTS['residual_scale']})",
    )
    add(
        "--level-scales",
        type=POSITIVE_FLOAT,
        nargs="+",
        metavar="S",
        help="residual bound s per stiffness level (one value per level, 0 < s <= 1), chosen by "
        "the measured level; replaces --residual-scale (default: --residual-scale at every level)",
    )
    add(
        "--hold-scale",
        type=POSITIVE_FLOAT,
        metavar="S",
        help="residual bound s while the reference is held after a move (steps, the end of a "
        "ramp), 0 < s <= 1; elsewhere --residual-scale or --level-scales (default: off)",
    )
    add(
        "--hold-scale-per-nm",
        type=POSITIVE_FLOAT,
        metavar="K",
        help="while the reference is held after a move of h Nm, the residual bound s is at most "
        "K h, so a small step gets a small residual (default: off)",
    )
    add(
        "--hold-rate-limit",
        type=POSITIVE_FLOAT,
        metavar="R",
        help="while the reference is held after a move, and in a step's first period, the "
        "applied residual changes by at most R per control period (default: off)",
    )
    add(
        "--hold-rate-limit-per-nm",
        type=_or_off(POSITIVE_FLOAT),
        metavar="K",
        help="the same limit sized to the move: R = K h for a move of h Nm (at most "
        "--hold-rate-limit when both are given); 'off' turns it off (default "
        f"{DEFAULTS['hold_rate_limit_per_nm']}; off with --base none)",
    )
    add(
        "--hold-change-limit-per-nm",
        type=_or_off(POSITIVE_FLOAT),
        metavar="C",
        help="for 50 ms after a move of h Nm ends, the applied residual stays within C h of its "
        "value when the hold began, Eq. RL8; 'off' turns it off (default "
        f"{DEFAULTS['hold_change_limit_per_nm']}; off with --base none)",
    )
    add(
        "--hold-change-anchor",
        choices=list(HOLD_CHANGE_ANCHORS),
        help="where Eq. RL8's band is centred when a hold begins: the applied residual then "
        "('value'), 0 ('zero'), or 0 where the move takes the reference through 0 Nm and the "
        "applied residual otherwise ('zero-on-reversal'), Eq. RL8' (default "
        f"{DEFAULTS['hold_change_anchor']})",
    )
    add(
        "--deploy-hold-change-anchor",
        choices=list(HOLD_CHANGE_ANCHORS),
        help="centre Eq. RL8's band so at inference only (config.json's deploy, docs/residual.md "
        "'Deployment'): the models are trained with --hold-change-anchor and validated and "
        "selected as they will run (default "
        f"{DEFAULTS['deploy_hold_change_anchor'] or 'as trained'})",
    )
    add(
        "--observe-applied",
        action=argparse.BooleanOptionalAction,
        help="show the agent the residual applied in the last period (after the shapers) "
        "instead of its last action, entry 17 of Eq. RL2 (default "
        + _on_off("observe_applied")
        + "; off with --base none)",
    )
    add(
        "--observe-noise",
        action=argparse.BooleanOptionalAction,
        help="end the agent's observation with the sensor noise measured on the deflection "
        "reading, Eq. RL9 (default " + _on_off("observe_noise") + ")",
    )
    add(
        "--observe-estimates",
        action=argparse.BooleanOptionalAction,
        help="end the agent's observation with arc's adapted parameter estimates, Eq. RL12 "
        "(needs --base arc; default " + _on_off("observe_estimates") + ")",
    )
    add(
        "--observe-history",
        action=argparse.BooleanOptionalAction,
        help="end the agent's observation with the torque error and the base command of 1 to "
        "128 control periods ago, Eq. RL13 (default " + _on_off("observe_history") + ")",
    )
    add(
        "--bumpless-start",
        action=argparse.BooleanOptionalAction,
        help="keep the residual at 0 until the reference first moves in the episode, Eq. RL14 "
        "(default " + _on_off("bumpless_start") + "; off with --base none)",
    )
    add(
        "--reward-baseline",
        action=argparse.BooleanOptionalAction,
        help="pay the agent its reward less the base controller's alone on the same scenario, "
        "plant and sensor noise, Eq. RL10 (a training option; doubles the base's cost; default "
        + _on_off("reward_baseline")
        + ")",
    )
    add(
        "--residual-penalty",
        type=NON_NEGATIVE_FLOAT,
        help="weight c_a of the residual penalty -c_a a^2 in the reward "
        f"(default {DEFAULTS['residual_penalty']})",
    )
    add(
        "--overshoot-penalty",
        type=NON_NEGATIVE_FLOAT,
        help="weight c_o of the overshoot cost -c_o o of Eq. (RL6) in the reward: the torque past "
        "a held reference, relative to the reference's last move; 0 = off "
        f"(default {DEFAULTS['overshoot_penalty']})",
    )
    add(
        "--switch-gate",
        action=argparse.BooleanOptionalAction,
        help="freeze the residual while the base supervisor switches the stiffness, Eq. (RL1) "
        f"(default {_on_off('switch_gate')})",
    )
    add(
        "--residual-highpass",
        type=NON_NEGATIVE_FLOAT,
        metavar="TAU_H",
        help="time constant [s] of the high-pass on the residual, Eq. (RL4); 0 = off "
        f"(default {DEFAULTS['residual_highpass']})",
    )
    add(
        "--overshoot-guard",
        type=NON_NEGATIVE_FLOAT,
        metavar="G",
        help="overshoot guard, Eq. (RL7): while the reference is held after a move, a residual "
        "that pushes the measured torque on is 0 once the torque is within G times the move of "
        "the reference (0 <= G <= 1; default off)",
    )
    add(
        "--preview",
        action=argparse.BooleanOptionalAction,
        help="show the agent the reference preview (entries 1-4 of Eq. RL2); --no-preview "
        "sets them to 0 (default " + _on_off("preview") + ")",
    )
    add(
        "--decision-period",
        type=POSITIVE_FLOAT,
        help=f"seconds between agent decisions (default {DEFAULTS['decision_period']})",
    )
    add(
        "--eval-freq",
        type=POSITIVE_INT,
        help=f"decisions between validations (default {DEFAULTS['eval_freq']:,})",
    )
    add(
        "--validation-episodes",
        type=POSITIVE_INT,
        help=f"fixed validation episodes (default {DEFAULTS['validation_episodes']})",
    )
    add(
        "--critic-warmup",
        type=NON_NEGATIVE_INT,
        help=f"decisions with only the critic learning (default {DEFAULTS['critic_warmup']:,})",
    )
    add(
        "--checkpoint-freq",
        type=POSITIVE_INT,
        help=f"decisions between checkpoints (default {DEFAULTS['checkpoint_freq']:,})",
    )
    add(
        "--random-duration",
        type=POSITIVE_FLOAT,
        help=f"length of each random training scenario [s] (default {DEFAULTS['random_duration']})",
    )
    add(
        "--scenario",
        choices=list(SCENARIO_GENERATORS),
        help="training scenario generator: 'random' (docs/scenarios.md) or 'random-envelope', "
        f"the operating envelope (docs/envelope.md) (default {DEFAULTS['scenario']})",
    )
    add(
        "--nonidealities",
        choices=list(TRAINING_NONIDEALITIES),
        help="training non-idealities: 'training' (realistic, J and B within +/-30 %%) or "
        "'envelope' (J and B within +/-40 %%, the envs split over ideal, realistic, noisy and "
        f"undelayed sensors; docs/envelope.md) (default {DEFAULTS['nonidealities']})",
    )
    add(
        "--n-steps",
        type=POSITIVE_INT,
        help=f"PPO: decisions per env per rollout (default {DEFAULTS['n_steps']})",
    )
    add(
        "--batch-size",
        type=POSITIVE_INT,
        help=f"minibatch size of each gradient step (default {DEFAULTS['batch_size']})",
    )
    add(
        "--n-epochs",
        type=POSITIVE_INT,
        help=f"PPO: passes over each rollout (default {DEFAULTS['n_epochs']})",
    )
    add("--gamma", type=float, help=f"discount per decision (default {DEFAULTS['gamma']})")
    add(
        "--learning-rate",
        type=POSITIVE_FLOAT,
        help=f"Adam step size (default {DEFAULTS['learning_rate']})",
    )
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
        "--log-std-final",
        type=_or_off(float),
        help="PPO: do not learn the log std; move it linearly from --log-std-init to this "
        "over --timesteps, Eq. RL11 ('off': learned, the default)",
    )
    add(
        "--selection",
        choices=["families", "reward"],
        help="which validated model to keep: 'families', the lowest worst per-family IAE "
        "ratio to the base controller on the validation suite (the benchmark's families on "
        "other seeds), or 'reward', the highest mean reward on the random validation episodes "
        f"(default {DEFAULTS['selection']})",
    )
    add(
        "--selection-mean-target",
        type=float,
        help="'--selection families' keeps the lowest S = max(worst family ratio, mean ratio to "
        "the best classical / this), in (0, 1]: 1 weighs the mean as a family, 0.8 holds the "
        "mean to issue 14's floor (docs/residual.md, Eq. RL5; default "
        f"{DEFAULTS['selection_mean_target']})",
    )
    add(
        "--selection-overshoot-margin",
        type=_or_off(float),
        metavar="PP",
        help="'--selection families' ranks every model whose worst step segment of the "
        "validation suite overshoots the base's by more than PP percentage points after every "
        "model that does not (issue 14's check; docs/residual.md, Eq. RL5″); 'off' ranks by S "
        f"alone (default {DEFAULTS['selection_overshoot_margin']}; off with --base none)",
    )
    add(
        "--validation-suite",
        choices=list(VALIDATION_SUITES),
        help="the suite '--selection families' scores on: 'validation', the benchmark's "
        "families on other seeds, or 'validation-envelope', the operating envelope's families "
        f"on scenarios and seeds of their own (default {DEFAULTS['validation_suite']})",
    )
    args = vars(parser.parse_args(argv))
    options = dict(DEFAULTS)
    given = {k for k, v in args.items() if v is not None and k in DEFAULTS}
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
        given |= set(from_file)
    options.update({k: v for k, v in args.items() if v is not None and k in DEFAULTS})
    if options["base"] == "none":
        options.update({k: v for k, v in PURE_RL_DEFAULTS.items() if k not in given})
    options.update({k: None for k, v in options.items() if v == OFF})
    options["resume"] = args.get("resume")
    options["override_config"] = bool(args.get("override_config"))
    options["given"] = sorted(given)
    if options["resume"] is not None and not Path(options["resume"]).is_file():
        parser.error(f"--resume {options['resume']}: no such file")
    if options["override_config"] and options["resume"] is None:
        parser.error("--override-config needs --resume (it overrides a resumed run's task)")
    checks = {
        "timesteps": POSITIVE_INT,
        "n_envs": POSITIVE_INT,
        "eval_freq": POSITIVE_INT,
        "validation_episodes": POSITIVE_INT,
        "n_steps": POSITIVE_INT,
        "batch_size": POSITIVE_INT,
        "n_epochs": POSITIVE_INT,
        "checkpoint_freq": POSITIVE_INT,
        "critic_warmup": NON_NEGATIVE_INT,
        "seed": NON_NEGATIVE_INT,
        "random_duration": POSITIVE_FLOAT,
    }
    for key, check in checks.items():  # the values of --config, which argparse did not see
        try:
            if isinstance(options[key], bool) or (
                check in (POSITIVE_INT, NON_NEGATIVE_INT) and not isinstance(options[key], int)
            ):
                raise argparse.ArgumentTypeError(f"must be an integer, got {options[key]!r}")
            check(str(options[key]))
        except argparse.ArgumentTypeError as error:
            parser.error(f"--{key.replace('_', '-')}: {error}")
    try:
        residual_config(options)
    except (TypeError, ValueError) as error:
        parser.error(str(error))
    if not (0.0 < float(options["gamma"]) <= 1.0):
        parser.error(f"--gamma must be in (0, 1], got {options['gamma']}")
    rate = float(options["learning_rate"])
    if not (math.isfinite(rate) and rate > 0):
        parser.error(f"--learning-rate must be > 0, got {options['learning_rate']}")
    if not isinstance(options["reward_baseline"], bool):
        parser.error(f"--reward-baseline must be true or false, got {options['reward_baseline']!r}")
    if options["reward_baseline"] and options["base"] == "none":
        parser.error("--reward-baseline needs a base controller; --base is 'none'")
    final = options["log_std_final"]
    if final is not None:
        number = isinstance(final, int | float) and not isinstance(final, bool)
        if not (number and math.isfinite(final)):
            parser.error(f"--log-std-final must be a finite number or 'off', got {final!r}")
        if options["algo"] != "ppo":
            parser.error("--log-std-final is for PPO (SAC learns its entropy); --algo is sac")
    if options["selection"] not in ("families", "reward"):
        parser.error(f"--selection must be 'families' or 'reward', got {options['selection']!r}")
    try:
        check_mean_target(options["selection_mean_target"], "--selection-mean-target")
    except ValueError as error:
        parser.error(str(error))
    try:
        margin = options["selection_overshoot_margin"]
        check_overshoot_margin(margin, "--selection-overshoot-margin")
    except ValueError as error:
        parser.error(str(error))
    if options["validation_suite"] not in VALIDATION_SUITES:
        parser.error(
            f"--validation-suite must be one of {list(VALIDATION_SUITES)}, "
            f"got {options['validation_suite']!r}"
        )
    if options["lr_schedule"] not in ("constant", "linear"):
        parser.error(
            f"--lr-schedule must be 'constant' or 'linear', got {options['lr_schedule']!r}"
        )
    return options


def main(argv: list[str] | None = None) -> int:
    ray, rest = RAY_FLAGS.parse_known_args(argv)
    if ray.seeds is not None or ray.ray or ray.suite is not None or ray.ray_address:
        return _main_on_ray(ray, rest, argv)
    options = parse_args(argv)
    command = " ".join(["python", "train.py", *(argv if argv is not None else sys.argv[1:])])
    return run(options, command)


def _main_on_ray(ray: argparse.Namespace, rest: list[str], argv: list[str] | None) -> int:
    """``--seeds ... --ray``: every seed a Ray trial into ``<out>/seed-<s>`` (default
    models/seeds), then the per-family IQM table (agents/residual/sweep.py, run_seeds)."""
    from agents.residual.ray_runner import RayMissing, import_ray

    if not ray.ray:
        print(
            "error: --seeds, --suite and --ray-address run on Ray: add --ray "
            "(benchmarks/seeds.py runs seeds as local processes)",
            file=sys.stderr,
        )
        return 2
    try:
        import_ray()
    except RayMissing as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    from agents.evaluation.suites import suite_names
    from agents.residual.sweep import run_seeds

    options = parse_args(rest)
    seeds = ray.seeds if ray.seeds is not None else [options["seed"]]
    ray.suite = ray.suite or "test"
    if len(set(seeds)) != len(seeds) or min(seeds) < 0 or ray.suite not in suite_names():
        print(
            f"error: --seeds must be distinct integers >= 0 (got {seeds}) and --suite one of "
            f"{suite_names()} (got {ray.suite!r})",
            file=sys.stderr,
        )
        return 2
    if options["resume"]:
        print("error: --resume is not supported with --ray", file=sys.stderr)
        return 2
    out = options["out"] if "out" in options["given"] else "models/seeds"
    command = " ".join(["python", "train.py", *(argv if argv is not None else sys.argv[1:])])
    return run_seeds(options, seeds, out, ray.suite, command, address=ray.ray_address)


if __name__ == "__main__":
    sys.exit(main())
