"""The model file: a stable-baselines3 zip bound to the residual task it was trained for
(docs/residual.md, "Model files").

Every model zip that dvsa-gym writes holds, besides SB3's own entries, a JSON entry
``dvsa_gym.json`` (:data:`RECORD_ENTRY`), its *record*:

- ``residual`` and ``signature``: the :class:`ResidualConfig` it was trained for and its env
  signature, and ``task_sha256``, the fingerprint of both (:func:`fingerprint`);
- ``policy``: the network, enough to rebuild it from JSON (:func:`policy_spec`);
- ``weights_sha256``: the sha256 of the weights entry ``policy.pth``;
- ``role`` (:data:`ROLES`), ``num_timesteps``, ``run_name`` and, for a kept model, ``selected``
  (what validation kept it for).

:func:`save_model` is the one function that writes a model (to a temporary file, then
``os.replace``). :func:`read_record` reads the record and checks the weights against it (JSON and
bytes only). :func:`build_policy` rebuilds the network from the record and loads only tensors
(``torch.load(weights_only=True)``): loading a model for evaluation runs nothing from the file.
SB3's pickled ``data`` entry is read only by ``train.py --resume``, which trusts the file.

``python -m agents.residual.modelfile rebind FOLDER`` binds a model folder written before the
record existed (model format 1) without changing its weights; it loads the file with SB3, so it
too trusts the file.
"""

from __future__ import annotations

import dataclasses
import hashlib
import io
import json
import math
import os
import zipfile
import zlib
from pathlib import Path
from typing import Any

from agents.residual.config import (
    FIELDS_ADDED_LATER,
    ResidualConfig,
    describe_differences,
    differences,
    json_value,
)
from dvsa_gym.files import atomic_write

FORMAT = 2
"""Model format: 2 = SB3 zip + ``dvsa_gym.json`` record; 1 (before) had no record."""
RECORD_ENTRY = "dvsa_gym.json"
WEIGHTS_ENTRY = "policy.pth"
ROLES = {
    "selected": "kept by model selection (Eq. RL5, RL5′ or RL5″) on its validation suite",
    "best-reward": "kept for the best mean reward on the validation episodes",
    "last": "the last weights of the run, not validated",
    "checkpoint": "a checkpoint to resume",
    "final": "the weights at the end of a session",
    "evaluated": "a validated model (every validation writes one)",
}
"""What a model file is, by the ``role`` of its record."""
ACTIVATIONS = ("Tanh", "ReLU", "ELU", "LeakyReLU", "GELU", "SiLU")
"""Activation functions (``torch.nn`` names) a record may name."""
MAX_LAYER_WIDTH = 4096
MAX_LAYERS = 8
POLICIES = {"PPO": "ActorCriticPolicy", "SAC": "SACPolicy"}


def task_record(config: ResidualConfig) -> dict[str, Any]:
    """The task a model is trained for, as JSON: ``residual`` (the config, without the fields
    of :data:`~agents.residual.config.FIELDS_ADDED_LATER` at their earlier value) and
    ``signature``."""
    residual = {
        key: value
        for key, value in dataclasses.asdict(config).items()
        if not (key in FIELDS_ADDED_LATER and json_value(value) == FIELDS_ADDED_LATER[key])
    }
    data = {"residual": residual, "signature": config.env_signature()}
    return json.loads(json.dumps(data))


def fingerprint(value: Any) -> str:
    """sha256 of ``value``'s canonical JSON (sorted keys, no spaces)."""
    text = json.dumps(value, sort_keys=True, separators=(",", ":"), allow_nan=False)
    return hashlib.sha256(text.encode("utf-8")).hexdigest()


# ------------------------------------------------------------------ the policy as JSON
def policy_spec(model: Any) -> dict[str, Any]:
    """The network of an SB3 PPO or SAC ``model`` as JSON: what :func:`build_policy` needs.

    Raises ValueError for what the rebuild does not support (gSDE, a non-flat features
    extractor, another algorithm)."""
    from stable_baselines3.common.torch_layers import FlattenExtractor

    algo = type(model).__name__.upper()
    if algo not in POLICIES:
        raise ValueError(f"algo must be one of {sorted(POLICIES)}, got {type(model).__name__!r}")
    policy = model.policy
    params = policy._get_constructor_parameters()
    if params.get("use_sde"):
        raise ValueError("use_sde must be False: gSDE policies are not supported")
    if params.get("features_extractor_class", FlattenExtractor) is not FlattenExtractor:
        raise ValueError("features_extractor_class must be FlattenExtractor")
    spec: dict[str, Any] = {
        "algo": algo,
        "policy": type(policy).__name__,
        "observation_dim": int(policy.observation_space.shape[0]),
        "action_dim": int(policy.action_space.shape[0]),
        "net_arch": json.loads(json.dumps(params["net_arch"])),
        "activation_fn": params["activation_fn"].__name__,
        "log_std_init": float(params["log_std_init"]),
        "share_features_extractor": bool(policy.share_features_extractor),
    }
    if algo == "PPO":
        spec["ortho_init"] = bool(params["ortho_init"])
    else:
        spec["n_critics"] = int(params["n_critics"])
        spec["clip_mean"] = float(params["clip_mean"])
    _check_spec(spec)
    return spec


def _check_spec(spec: Any, where: str = "policy") -> None:
    """ValueError naming the field of a policy record outside what :func:`build_policy` builds."""
    if not isinstance(spec, dict):
        raise ValueError(f"{where} must be a JSON object, got {type(spec).__name__}")
    algo = spec.get("algo")
    if algo not in POLICIES:
        raise ValueError(f"{where}.algo must be one of {sorted(POLICIES)}, got {algo!r}")
    if spec.get("policy") != POLICIES[algo]:
        raise ValueError(f"{where}.policy must be {POLICIES[algo]!r}, got {spec.get('policy')!r}")
    if spec.get("activation_fn") not in ACTIVATIONS:
        raise ValueError(
            f"{where}.activation_fn must be one of {list(ACTIVATIONS)}, "
            f"got {spec.get('activation_fn')!r}"
        )
    arch = spec.get("net_arch")
    layers = list(arch.values()) if isinstance(arch, dict) else [arch]
    for layer in layers:
        if not (
            isinstance(layer, list)
            and len(layer) <= MAX_LAYERS
            and all(isinstance(w, int) and 1 <= w <= MAX_LAYER_WIDTH for w in layer)
        ):
            raise ValueError(
                f"{where}.net_arch must be a list (or a dict of lists) of at most {MAX_LAYERS} "
                f"layer widths in [1, {MAX_LAYER_WIDTH}], got {arch!r}"
            )
    log_std = spec.get("log_std_init")
    if not (isinstance(log_std, (int, float)) and math.isfinite(log_std)):
        raise ValueError(f"{where}.log_std_init must be a finite number, got {log_std!r}")
    for key in ("observation_dim", "action_dim"):
        if not (isinstance(spec.get(key), int) and 1 <= spec[key] <= 1024):
            raise ValueError(
                f"{where}.{key} must be an integer in [1, 1024], got {spec.get(key)!r}"
            )


def build_policy(spec: dict[str, Any], config: ResidualConfig, weights: bytes):
    """The SB3 policy of ``spec``, for the spaces of ``config``, with the tensors of
    ``weights`` (a ``policy.pth``), loaded with ``torch.load(weights_only=True)``; in eval mode.

    Raises ValueError naming what does not fit (a field of ``spec``, a tensor)."""
    import torch
    from stable_baselines3.common.policies import ActorCriticPolicy
    from stable_baselines3.sac.policies import SACPolicy

    from agents.residual.env import action_space, observation_space

    _check_spec(spec)
    obs_space, act_space = observation_space(config), action_space()
    for key, space in (("observation_dim", obs_space), ("action_dim", act_space)):
        if spec[key] != space.shape[0]:
            raise ValueError(
                f"policy.{key} is {spec[key]}, the residual task of this config has "
                f"{space.shape[0]}"
            )
    kwargs = {
        "net_arch": spec["net_arch"],
        "activation_fn": getattr(torch.nn, spec["activation_fn"]),
        "log_std_init": float(spec["log_std_init"]),
        "share_features_extractor": bool(spec["share_features_extractor"]),
    }
    if spec["algo"] == "PPO":
        policy = ActorCriticPolicy(
            obs_space, act_space, _zero_rate, ortho_init=bool(spec["ortho_init"]), **kwargs
        )
    else:
        policy = SACPolicy(
            obs_space,
            act_space,
            _zero_rate,
            n_critics=int(spec["n_critics"]),
            clip_mean=float(spec["clip_mean"]),
            **kwargs,
        )
    try:
        state = torch.load(io.BytesIO(weights), map_location="cpu", weights_only=True)
        policy.load_state_dict(state, strict=True)
    except Exception as error:  # unpickling refused, missing/extra tensors, wrong shapes
        raise ValueError(f"{WEIGHTS_ENTRY} does not fit the policy record: {error}") from None
    policy.set_training_mode(False)
    return policy


def _zero_rate(_: float) -> float:
    return 0.0


@dataclasses.dataclass
class InferenceModel:
    """A policy rebuilt by :func:`build_policy`, with the ``predict`` of an SB3 model (the same
    call: ``BaseAlgorithm.predict`` is ``policy.predict``)."""

    policy: Any
    record: dict[str, Any]

    @property
    def observation_space(self):
        return self.policy.observation_space

    def predict(self, observation, state=None, episode_start=None, deterministic=False):
        return self.policy.predict(observation, state, episode_start, deterministic)


# ------------------------------------------------------------------ writing and reading
def save_model(
    model: Any,
    path: str | os.PathLike,
    config: ResidualConfig,
    role: str,
    *,
    run_name: str | None = None,
    selected: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Write ``model`` (SB3 ``save``) with its record to ``path``, atomically; returns the
    record. The one function that writes a model file."""
    fields = _record_fields(config, policy_spec(model), role, int(model.num_timesteps))
    fields.update(run_name=run_name, selected=selected)
    record: dict[str, Any] = {}

    def write(temporary: str) -> None:
        model.save(temporary)
        with zipfile.ZipFile(temporary, "a") as archive:
            record.update(fields, weights_sha256=_sha256(archive.read(WEIGHTS_ENTRY)))
            archive.writestr(RECORD_ENTRY, json.dumps(record, indent=1, allow_nan=False))

    atomic_write(path, write)
    return record


def _record_fields(config: ResidualConfig, spec: dict, role: str, num_timesteps: int) -> dict:
    if role not in ROLES:
        raise ValueError(f"role must be one of {sorted(ROLES)}, got {role!r}")
    task = task_record(config)
    return {
        "format": FORMAT,
        **task,
        "task_sha256": fingerprint(task),
        "policy": spec,
        "role": role,
        "num_timesteps": num_timesteps,
    }


def _sha256(data: bytes) -> str:
    return hashlib.sha256(data).hexdigest()


def _open(path: Path) -> tuple[dict[str, Any] | None, bytes]:
    """(record or None for a format-1 file, the ``policy.pth`` bytes); ValueError naming the
    file if it is not a readable SB3 zip."""
    try:
        with zipfile.ZipFile(path) as archive:
            names = archive.namelist()
            if WEIGHTS_ENTRY not in names:
                raise ValueError(f"it has no {WEIGHTS_ENTRY} entry (entries: {names})")
            weights = archive.read(WEIGHTS_ENTRY)
            record = json.loads(archive.read(RECORD_ENTRY)) if RECORD_ENTRY in names else None
    except (OSError, EOFError, zipfile.BadZipFile, zlib.error, ValueError) as error:
        raise ValueError(
            f"model file {str(path)!r} is corrupt or not a model: {type(error).__name__}: {error}"
        ) from None
    return record, weights


def read_record(path: str | os.PathLike, missing_ok: bool = False) -> dict[str, Any] | None:
    """The record of the model file ``path``, checked against its weights (nothing unpickled);
    None for a file without one (model format 1) if ``missing_ok``.

    Raises ValueError naming the file: not a readable zip, no record (model format 1, written
    before the record existed), a record of another format, or weights that are not the ones
    the record was written with (``weights_sha256``)."""
    return _read(Path(path), missing_ok)[0]


def _read(path: Path, missing_ok: bool = False) -> tuple[dict[str, Any] | None, bytes]:
    record, weights = _open(path)
    if record is None and missing_ok:
        return None, weights
    if record is None:
        raise ValueError(
            f"model file {str(path)!r} is corrupt or not a dvsa-gym model of format {FORMAT}: it "
            f"has no {RECORD_ENTRY} entry binding its weights to a config (files written before "
            "it can be bound with `python -m agents.residual.modelfile rebind FOLDER`, which "
            "trusts the file)"
        )
    if not isinstance(record, dict) or record.get("format") != FORMAT:
        found = record.get("format") if isinstance(record, dict) else record
        raise ValueError(
            f"model file {str(path)!r}: {RECORD_ENTRY} field format must be {FORMAT}, got {found!r}"
        )
    for key in ("residual", "signature", "policy", "weights_sha256", "role", "num_timesteps"):
        if key not in record:
            raise ValueError(f"model file {str(path)!r}: {RECORD_ENTRY} has no field {key!r}")
    actual = _sha256(weights)
    if record["weights_sha256"] != actual:
        raise ValueError(
            f"model file {str(path)!r}: field weights_sha256 is {record['weights_sha256']!r} in "
            f"{RECORD_ENTRY}, but {WEIGHTS_ENTRY} has sha256 {actual!r}: the weights were "
            "changed after the file was written"
        )
    return record, weights


def check_task(record: dict[str, Any], config: ResidualConfig, where: str) -> None:
    """ValueError naming every field where ``record``'s task differs from ``config``'s."""
    diffs = differences(task_record(config), {k: record[k] for k in ("residual", "signature")})
    if diffs:
        raise ValueError(
            f"{where} was trained for another task: "
            + describe_differences(diffs, "the config", "the model file")
        )


def load_model_file(path: str | os.PathLike, config: ResidualConfig) -> InferenceModel:
    """The model of ``path`` for inference, for the task ``config``: the record is checked, the
    network rebuilt from it and only its tensors loaded (nothing from the file is executed).

    Raises ValueError naming the file and the differing field."""
    path = Path(path)
    record, weights = _read(path)
    check_task(record, config, f"model file {str(path)!r}")
    try:
        policy = build_policy(record["policy"], config, weights)
    except ValueError as error:
        raise ValueError(f"model file {str(path)!r}: {error}") from None
    return InferenceModel(policy, record)


def bind(
    path: str | os.PathLike,
    config: ResidualConfig,
    spec: dict[str, Any],
    role: str,
    num_timesteps: int,
    *,
    run_name: str | None = None,
    selected: dict[str, Any] | None = None,
) -> dict[str, Any]:
    """Give the existing model file ``path`` its record (replacing one it has), atomically and
    without touching any other entry: the weights stay byte for byte; returns the record."""
    path = Path(path)
    _, weights = _open(path)
    _check_spec(spec)
    record = _record_fields(config, spec, role, int(num_timesteps))
    record.update(run_name=run_name, selected=selected, weights_sha256=_sha256(weights))

    def write(temporary: str) -> None:
        with zipfile.ZipFile(path) as source, zipfile.ZipFile(temporary, "w") as target:
            for info in source.infolist():
                if info.filename != RECORD_ENTRY:
                    target.writestr(info, source.read(info.filename))
            target.writestr(RECORD_ENTRY, json.dumps(record, indent=1, allow_nan=False))

    atomic_write(path, write)
    return record


def file_entry(record: dict[str, Any]) -> dict[str, Any]:
    """What ``config.json`` keeps of a model file's record (under ``files``)."""
    return {
        "sha256": record["weights_sha256"],
        "role": record["role"],
        "num_timesteps": record["num_timesteps"],
    }


def describe(record: dict[str, Any]) -> str:
    """One line saying what a model file is."""
    n = f"at {record['num_timesteps']:,} decisions"
    selected = record.get("selected") or {}
    if record["role"] == "selected" and "ratios" in selected:
        return f"{ROLES['selected']}, {n} (S = {selected['ratios']['worst']:.3f})"
    if record["role"] == "best-reward" and "mean_reward" in selected:
        return f"{ROLES['best-reward']} ({selected['mean_reward']:.1f}), {n}"
    return f"{ROLES[record['role']]}, {n}"


def temporary_files(folder: str | os.PathLike) -> list[Path]:
    """Temporary files :func:`dvsa_gym.files.atomic_write` leaves in a model folder when a
    run is killed mid-write (``.checkpoint.<random>.zip``, ...)."""
    folder = Path(folder)
    found: list[Path] = []
    for name in ("model.zip", "checkpoint.zip", "final.zip", "config.json"):
        stem, suffix = os.path.splitext(name)
        found += folder.glob(f".{stem}.*{suffix}")
    found += (folder / "evaluated").glob(".*.zip")
    return sorted(p for p in found if p.is_file())


# ------------------------------------------------------------------ format 1 -> 2
def rebind(folder: str | os.PathLike) -> dict[str, Any]:
    """Bind a model folder of format 1 (``model.zip`` + ``config.json``, no record) to format
    2, without changing its weights: the record is appended to ``model.zip`` and
    ``config.json`` gets the fingerprints. Loads ``model.zip`` with SB3 (it trusts the file: run
    it only on files you trust). Returns the record."""
    from stable_baselines3 import PPO, SAC

    from agents.residual.config import CONFIG_FILE, MODEL_FILE, load_config, save_config

    folder = Path(folder)
    data = load_config(folder)
    config: ResidualConfig = data.pop("config")
    algo = {"PPO": PPO, "SAC": SAC}[str(data.get("algo", "PPO")).upper()]
    model = algo.load(folder / MODEL_FILE, device="cpu")
    spec = policy_spec(model)
    selected = data.get("selected")
    role = "selected" if selected else "last"
    record = bind(
        folder / MODEL_FILE,
        config,
        spec,
        role,
        int(model.num_timesteps),
        run_name=data.get("run_name"),
        selected=selected,
    )
    for key in ("residual", "signature"):
        data.pop(key, None)
    data.update(
        format=FORMAT,
        task_sha256=record["task_sha256"],
        policy=spec,
        files={MODEL_FILE: file_entry(record)},
        model=describe(record),
    )
    save_config(folder, config, data)
    assert (folder / CONFIG_FILE).is_file()
    return record


def _main(argv: list[str] | None = None) -> int:
    import argparse

    parser = argparse.ArgumentParser(
        prog="python -m agents.residual.modelfile",
        description="Bind model folders of format 1 to format 2 (weights unchanged). It loads "
        "each model.zip with stable-baselines3, which unpickles it: run it only on files you "
        "trust.",
    )
    parser.add_argument("command", choices=["rebind"])
    parser.add_argument("folders", nargs="+", type=Path)
    args = parser.parse_args(argv)
    for folder in args.folders:
        record = rebind(folder)
        print(f"{folder}: model.zip is {describe(record)}")
    return 0


if __name__ == "__main__":
    raise SystemExit(_main())
