"""One residual training run: the SB3 model of the recipe, its envs and callbacks, and the
model folder it writes (docs/residual.md). ``train.py`` is its command line."""

from __future__ import annotations

import dataclasses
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
        level_scales=tuple(options.get("level_scales", ())),
        hold_scale=options.get("hold_scale"),
        hold_scale_per_nm=options.get("hold_scale_per_nm"),
        hold_rate_limit=options.get("hold_rate_limit"),
        hold_rate_limit_per_nm=options.get("hold_rate_limit_per_nm"),
        hold_change_limit_per_nm=options.get("hold_change_limit_per_nm"),
        hold_change_anchor=options.get("hold_change_anchor", "value"),
        observe_applied=bool(options.get("observe_applied", False)),
        observe_noise=bool(options.get("observe_noise", False)),
        observe_estimates=bool(options.get("observe_estimates", False)),
        observe_history=bool(options.get("observe_history", False)),
        bumpless_start=bool(options.get("bumpless_start", False)),
        residual_penalty=float(options["residual_penalty"]),
        overshoot_penalty=float(options.get("overshoot_penalty", 0.0)),
        switch_gate=options["switch_gate"],
        residual_highpass=float(options["residual_highpass"]),
        overshoot_guard=options.get("overshoot_guard"),
        preview=options["preview"],
        decision_period=float(options["decision_period"]),
        random_duration=float(options["random_duration"]),
        scenario=options.get("scenario", "random"),
        nonidealities=options.get("nonidealities", "training"),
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


TASK_OPTIONS = (
    "base",
    "residual_scale",
    "level_scales",
    "hold_scale",
    "hold_scale_per_nm",
    "hold_rate_limit",
    "hold_rate_limit_per_nm",
    "hold_change_limit_per_nm",
    "hold_change_anchor",
    "observe_applied",
    "observe_noise",
    "observe_estimates",
    "observe_history",
    "bumpless_start",
    "residual_penalty",
    "overshoot_penalty",
    "switch_gate",
    "residual_highpass",
    "overshoot_guard",
    "preview",
    "decision_period",
    "random_duration",
    "scenario",
    "nonidealities",
)
"""train.py's options that are fields of the :class:`ResidualConfig` (the task)."""
OPTIONS_BEFORE_THEY_EXISTED = {
    "validation_suite": "validation",
    "deploy_hold_change_anchor": None,
    "selection_mean_target": 1.0,
    "selection_overshoot_margin": None,
    "reward_baseline": False,
    "log_std_final": None,
}
"""The value an option had, in effect, in run folders written before it was an option: such a
folder is read, and resumed, as what it was (its kept model's S was computed on ``validation``)."""


def machine_record() -> dict[str, str]:
    """What a run's numbers depend on besides the package versions: the CPU and the instruction
    set torch's kernels dispatch to (NumPy's BLAS and numba also pick kernels by it), with
    numba's and SciPy's versions. Training is bit-reproducible on one machine, not across CPUs
    (README, "Results in brief"), so config.json records them."""
    import numba
    import scipy
    import torch

    cpu = platform.processor() or platform.machine()
    try:  # Linux: the first CPU's entry of /proc/cpuinfo
        first = Path("/proc/cpuinfo").read_text().split("\n\n")[0]
        pairs = (line.partition(":") for line in first.splitlines())
        fields = {key.strip(): value.strip() for key, _, value in pairs}
        cpu = f"{fields['model name']} (family {fields['cpu family']}, model {fields['model']})"
    except (OSError, KeyError):
        pass
    return {
        "numba": numba.__version__,
        "scipy": scipy.__version__,
        "cpu": cpu,
        "torch_cpu_capability": str(torch.backends.cpu.get_cpu_capability()),
    }


def deploy_of(options: dict[str, Any]) -> dict[str, Any] | None:
    """config.json's ``deploy`` of a run (docs/residual.md, "Deployment"): the inference-only
    fields that ``--deploy-hold-change-anchor`` sets, or None (the policy runs as trained)."""
    anchor = options.get("deploy_hold_change_anchor")
    return None if anchor is None else {"hold_change_anchor": anchor}


def validation_suite_of(options: dict[str, Any]) -> str:
    """The suite a run's model selection scores on (``validation_suite``; a run folder from
    before the option: :data:`OPTIONS_BEFORE_THEY_EXISTED`)."""
    return options.get("validation_suite", OPTIONS_BEFORE_THEY_EXISTED["validation_suite"])


class Refused(ValueError):
    """A run refused before it wrote anything (train.py exits with status 2)."""


def _resume_plan(options: dict[str, Any], out: Path) -> dict[str, Any]:
    """Everything a resume needs that can refuse it, read before anything is written: the
    checkpoint's record, the folder's ``config.json`` and ``model.zip``; fills the task options
    that were not given from the checkpoint's, and lists the overrides.

    Raises :class:`Refused` naming the file and the field."""
    from agents.residual import CONFIG_FILE, MODEL_FILE, load_config
    from agents.residual.config import FIELDS_ADDED_LATER, describe_differences, differences
    from agents.residual.modelfile import read_record, task_record

    checkpoint = Path(options["resume"])
    previous = None
    if (out / CONFIG_FILE).is_file():
        try:
            previous = load_config(out)
        except ValueError as error:
            raise Refused(f"cannot resume into {str(out)!r}: {error}") from None
    try:
        record = read_record(checkpoint, missing_ok=True)
    except ValueError as error:
        raise Refused(f"cannot resume from {str(checkpoint)!r}: {error}") from None
    if record is not None:
        trained = dict(record["residual"])
        source = f"the checkpoint {str(checkpoint)!r}"
        algo = record["policy"]["algo"].lower()
    elif previous is not None:  # a format-1 checkpoint: its run's config.json says the task
        trained = dataclasses.asdict(previous["config"])
        source = f"{str(out / CONFIG_FILE)!r}"
        algo = str(previous.get("algo", options["algo"])).lower()
    else:
        raise Refused(
            f"cannot resume from {str(checkpoint)!r}: it has no dvsa_gym.json record and "
            f"{str(out / CONFIG_FILE)!r} does not exist, so nothing says which task it was "
            "trained for"
        )
    given = set(options.get("given", ()))
    if previous is not None:  # the run's other options carry over unless a flag changes them
        carried = {**OPTIONS_BEFORE_THEY_EXISTED, **previous.get("options", {})}
        for key, value in carried.items():
            if key in options and key not in given and key not in (*TASK_OPTIONS, "out"):
                options[key] = value
    if "algo" in given and options["algo"] != algo:
        raise Refused(
            f"cannot resume from {str(checkpoint)!r}: it is a {algo.upper()} model, --algo asks "
            f"for {options['algo']!r} (field algo; allowed: {algo!r})"
        )
    options["algo"] = algo
    overrides, refused = [], []
    trained = {**FIELDS_ADDED_LATER, **trained}
    for key in TASK_OPTIONS:
        if key not in given:
            options[key] = trained[key]
        elif options[key] != trained[key]:
            change = {"field": f"residual.{key}", "from": trained[key], "to": options[key]}
            (overrides if options.get("override_config") else refused).append(change)
    if refused:
        listed = "; ".join(
            f"{c['field']} is {c['from']!r} in {source}, {c['to']!r} in the flags" for c in refused
        )
        raise Refused(
            f"cannot resume from {str(checkpoint)!r} with another task: {listed}. Leave the "
            "flag out to keep the run's task, or pass --override-config to train on with the "
            "new one (recorded in config.json under overrides)"
        )
    config = residual_config(options)
    expected = task_record(config)
    for where, other in (
        (source, None if record is None else {k: record[k] for k in ("residual", "signature")}),
        (str(out / CONFIG_FILE), None if previous is None else task_record(previous["config"])),
    ):
        diffs = [] if other is None else differences(expected, other)
        overridden = {c["field"] for c in overrides}
        diffs = [
            d
            for d in diffs
            if d[0] not in overridden and not (overrides and d[0].startswith("signature."))
        ]
        if diffs:
            raise Refused(
                f"cannot resume from {str(checkpoint)!r} into {str(out)!r}: "
                + describe_differences(diffs, "the resumed task", where)
            )
    kept = None
    if (out / MODEL_FILE).is_file():
        try:
            kept = read_record(out / MODEL_FILE)
        except ValueError as error:
            raise Refused(
                f"cannot resume into {str(out)!r}: its kept model is unusable ({error}); move "
                "it away to resume without it"
            ) from None
        if differences(expected, {k: kept[k] for k in ("residual", "signature")}):
            if not overrides:
                raise Refused(
                    f"cannot resume into {str(out)!r}: its model.zip was trained for another "
                    "task: "
                    + describe_differences(
                        differences(expected, {k: kept[k] for k in ("residual", "signature")}),
                        "the resumed task",
                        "model.zip",
                    )
                )
            kept = None  # kept for the old task: the new one's validations start afresh
    return {"previous": previous, "kept": kept, "overrides": overrides, "config": config}


def _files_on_disk(out: Path, config) -> dict[str, Any]:
    """``files`` of config.json from the records of the model files in ``out`` (their truth,
    also after a kill between writing a file and writing config.json)."""
    from agents.residual.modelfile import file_entry, read_record, task_record

    files = {}
    for name in ("model.zip", "checkpoint.zip", "final.zip"):
        try:
            record = read_record(out / name) if (out / name).is_file() else None
        except ValueError:
            record = None
        if record is not None and record["residual"] == task_record(config)["residual"]:
            files[name] = file_entry(record)
    return files


def run(options: dict[str, Any], command: str) -> int:
    """One training run of ``options`` (train.py's parsed flags); returns the exit status.

    Writes the model folder ``options["out"]`` (``model.zip``, ``checkpoint.zip``,
    ``final.zip``, ``config.json``, every file atomically, every model file through
    :func:`agents.residual.modelfile.save_model` and recorded in ``config.json`` by
    :class:`agents.residual.folder.RunFolder`) and TensorBoard logs under
    ``options["logdir"]``. ``command`` is recorded in ``config.json``.

    A resume (``options["resume"]``) reads and checks everything first (the checkpoint's
    record, the folder's config.json and model.zip, then SB3's full load of the checkpoint,
    which trusts the file) and writes nothing when any of it is refused (status 2). An
    exception in training records ``status: failed`` and is raised again.
    """
    import gymnasium
    import stable_baselines3
    import torch
    from stable_baselines3 import PPO, SAC
    from stable_baselines3.common.callbacks import CallbackList
    from stable_baselines3.common.vec_env import VecMonitor

    from agents.classical import CONTROLLER_NAMES
    from agents.evaluation.suites import suite
    from agents.residual import MODEL_FILE, ResidualVecEnv
    from agents.residual.config import deployed
    from agents.residual.folder import KILLED, RUNNING, RunFolder, process_record
    from agents.residual.modelfile import (
        FORMAT,
        describe,
        fingerprint,
        policy_spec,
        task_record,
        temporary_files,
    )
    from agents.residual.training import (
        AtomicCheckpoint,
        ControlEvalCallback,
        CriticWarmup,
        FamilySelection,
        SaveBestAtomic,
        StdSchedule,
    )
    from agents.residual.validation import FamilyValidator, classical_scores
    from agents.residual.vec_env import training_vec_env

    # One thread for rollout inference (64 rows) and for the updates (batches of 1024), chosen
    # by measurement (README, "Speed"): on the shared 2-core machine an Adam step of the
    # 64-64 MLP on 1024 rows took 2.4 ms with 1 thread and 13-19 ms with 2.
    torch.set_num_threads(1)
    out = Path(options["out"])
    plan: dict[str, Any] = {"previous": None, "kept": None, "overrides": []}
    try:
        if options["resume"]:
            plan = _resume_plan(options, out)
    except Refused as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    config = residual_config(options)
    env = VecMonitor(
        training_vec_env(
            config,
            options["n_envs"],
            seed=options["seed"],
            reward_baseline=bool(options.get("reward_baseline", False)),
        )
    )
    eval_env = VecMonitor(
        ResidualVecEnv(
            config, options["validation_episodes"], seed=VALIDATION_SEED, fixed_seeds=True
        )
    )
    if options["resume"]:
        algo = PPO if options["algo"] == "ppo" else SAC
        try:  # SB3's full load: it unpickles the file's data (resuming trusts the file)
            model = algo.load(
                options["resume"], env=env, device="cpu", tensorboard_log=options["logdir"]
            )
        except Exception as error:
            print(f"error: cannot resume from {options['resume']!r}: {error}", file=sys.stderr)
            return 2
        print(f"resuming from {options['resume']} at {model.num_timesteps:,} decisions")
    else:
        model = build_model(options, env, options["logdir"])

    # Nothing was written up to here; from here on every write is atomic.
    previous = plan["previous"] or {}
    stamp = time.strftime("%Y%m%d-%H%M%S")
    run_name = (
        previous.get("run_name")
        or f"{options['algo']}-{options['base']}-seed{options['seed']}-{stamp}"
    )
    sessions = [dict(s) for s in previous.get("sessions", [])]
    if previous and not sessions:  # a folder of format 1: its one session so far
        sessions = [
            {
                "command": previous.get("command"),
                "status": previous.get("status"),
                "num_timesteps": previous.get("num_timesteps"),
            }
        ]
    if sessions and sessions[-1].get("status") == RUNNING:
        sessions[-1]["status"] = KILLED
        print(f"note: the previous session in {out} was {KILLED}")
    removed = temporary_files(out)
    for path in removed:
        path.unlink(missing_ok=True)
    if removed:
        print(
            f"removed {len(removed)} temporary file(s) a killed run left: "
            + ", ".join(p.name for p in removed)
        )
    sessions.append(
        {
            "command": command,
            "started_utc": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
            "status": RUNNING,
            "num_timesteps_start": int(model.num_timesteps),
        }
    )
    overrides = [
        *previous.get("overrides", []),
        *(
            {**o, "at_decisions": int(model.num_timesteps), "command": command}
            for o in plan["overrides"]
        ),
    ]
    kept = plan["kept"]
    folder = RunFolder(
        out,
        config,
        {
            "format": FORMAT,
            "algo": options["algo"].upper(),
            "options": {
                k: v for k, v in options.items() if k not in ("resume", "given", "override_config")
            },
            "run_name": run_name,
            "versions": {
                "python": platform.python_version(),
                "numpy": np.__version__,
                "torch": torch.__version__,
                "gymnasium": gymnasium.__version__,
                "stable_baselines3": stable_baselines3.__version__,
                **machine_record(),
            },
            "command": command,
            "status": RUNNING,
            "process": process_record(),
            "task_sha256": fingerprint(task_record(config)),
            "policy": policy_spec(model),
            "files": _files_on_disk(out, config) if options["resume"] else {},
            "model": None if kept is None else describe(kept),
            "selected": None if kept is None else kept.get("selected"),
            "overrides": overrides,
            "sessions": sessions,
            **({"deploy": deploy} if (deploy := deploy_of(options)) else {}),
        },
    )
    if kept is None:
        folder.data["files"].pop(MODEL_FILE, None)
    out.mkdir(parents=True, exist_ok=True)
    folder.write()
    remaining = max(0, int(options["timesteps"]) - int(model.num_timesteps))

    per_env = lambda steps: max(1, int(steps) // options["n_envs"])  # noqa: E731
    selection = None
    if options["selection"] == "families":
        previous_best = kept["selected"] if kept and kept["role"] == "selected" else None
        reference = options.get("validation_reference")
        cases = suite(validation_suite_of(options))
        margin = options.get(
            "selection_overshoot_margin", OPTIONS_BEFORE_THEY_EXISTED["selection_overshoot_margin"]
        )
        # the models are scored as they will run (config.json's deploy) and saved as trained
        deployed_config = deployed(config, deploy_of(options), "--deploy-hold-change-anchor")
        selection = FamilySelection(
            FamilyValidator(deployed_config, cases, overshoot=margin is not None),
            out / MODEL_FILE,
            previous_best,
            out / "evaluated",
            save=folder.save,
            classical=(
                None
                if reference is None
                else classical_scores(config, CONTROLLER_NAMES, reference, cases)
            ),
            mean_target=float(
                options.get(
                    "selection_mean_target", OPTIONS_BEFORE_THEY_EXISTED["selection_mean_target"]
                )
            ),
            overshoot_margin=None if margin is None else float(margin),
        )
    eval_callback = ControlEvalCallback(
        eval_env,
        n_eval_episodes=options["validation_episodes"],
        eval_freq=per_env(options["eval_freq"]),
        callback_on_new_best=(
            SaveBestAtomic(out / MODEL_FILE, folder.save) if selection is None else None
        ),
        callback_after_eval=selection,
        deterministic=True,
        verbose=0,
    )
    if selection is None and kept and kept["role"] == "best-reward":
        eval_callback.best_mean_reward = float(kept["selected"]["mean_reward"])
    schedule = []
    if options.get("log_std_final") is not None:  # Eq. (RL11)
        final = float(options["log_std_final"])
        schedule = [StdSchedule(options["log_std_init"], final, options["timesteps"])]
    callbacks = CallbackList(
        [
            CriticWarmup(options["critic_warmup"]),
            *schedule,
            eval_callback,
            AtomicCheckpoint(
                out / "checkpoint.zip", per_env(options["checkpoint_freq"]), folder.save
            ),
        ]
    )
    start = time.perf_counter()
    status = "finished"
    previous_handler = _interrupt_on_sigterm()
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
    except Exception as error:
        folder.finish(
            "failed",
            num_timesteps=int(model.num_timesteps),
            error=f"{type(error).__name__}: {error}",
        )
        raise
    finally:
        _restore_sigterm(previous_handler)
    wall = time.perf_counter() - start
    folder.save(model, out / "checkpoint.zip", "checkpoint")
    folder.save(model, out / "final.zip", "final")
    if folder.role(MODEL_FILE) not in ("selected", "best-reward"):  # nothing validated yet
        folder.save(model, out / MODEL_FILE, "last")
    best_reward = float(eval_callback.best_mean_reward)
    folder.finish(
        status,
        num_timesteps=int(model.num_timesteps),
        wall_time_s=round(wall, 1),
        best_validation_reward=best_reward if np.isfinite(best_reward) else None,
    )
    print(
        f"{status}: {model.num_timesteps:,} decisions in {wall / 60:.1f} min; "
        f"{out / MODEL_FILE}: {folder.data['model']}; "
        f"TensorBoard: tensorboard --logdir {options['logdir']}"
    )
    if status == "interrupted":
        print(f"continue with: python train.py --resume {out / 'checkpoint.zip'} --out {out}")
    return 0


def _interrupt_on_sigterm():
    """SIGTERM ends training as Ctrl-C does (status ``interrupted``, a checkpoint saved)."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        return None

    def handler(signum, frame):
        raise KeyboardInterrupt

    return signal.signal(signal.SIGTERM, handler)


def _restore_sigterm(previous) -> None:
    import signal
    import threading

    if previous is not None and threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, previous)
