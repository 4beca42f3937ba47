"""Policies by name for the CLIs: a classical controller's name or a trained model's path ->
a ``predict()`` object for :mod:`agents.evaluation`.

This module sits above both the classical controllers and the residual policy; the evaluation
harness itself depends on neither (only on :class:`agents.evaluation.protocol.Policy`).
"""

from __future__ import annotations

import os
import pickle
import zipfile
from collections.abc import Sequence
from pathlib import Path

from agents.evaluation.protocol import Policy
from agents.evaluation.runner import CONTROL_PERIOD
from agents.evaluation.suites import NOMINAL
from dvsa_gym.params import DVSAParams

CLASSICAL_POLICIES = ("pid", "gs", "drc", "drc-i", "arc")
"""Names of the classical controllers (:data:`agents.CONTROLLER_NAMES`)."""
RESIDUAL_POLICY = "residual"
"""Name of the learned residual policy, loaded from :data:`DEFAULT_MODEL`."""
ALL_POLICIES = "all"
"""Every classical controller, plus the residual policy when its model exists."""
POLICY_NAMES = (*CLASSICAL_POLICIES, RESIDUAL_POLICY, ALL_POLICIES)
"""Names ``--policy`` accepts besides a model path."""
DEFAULT_MODEL = Path("models/residual")
"""Where ``python train.py`` saves the residual policy (SB3 may add ``.zip``)."""
GENERIC_MODEL_NAMES = ("model", "final", "checkpoint")
"""File names train.py gives every model; such a policy is labelled by its folder instead."""


def model_exists(path: str | os.PathLike) -> bool:
    """True if ``path`` or ``path`` + ``.zip`` (SB3's suffix) exists."""
    path = Path(path)
    return path.exists() or Path(f"{path}.zip").exists()


def resolve_policies(
    requested: Sequence[str], model_path: str | os.PathLike = DEFAULT_MODEL
) -> tuple[list[tuple[str, str]], list[str]]:
    """Expand ``--policy`` values into (label, source) pairs, in order and without repeats.

    ``source`` is a classical controller's name, or a model path. ``"all"`` is the classical
    controllers plus ``"residual"`` when ``model_path`` exists. Returns (pairs, notes), where
    the notes say what was skipped and why.

    Raises:
        ValueError: a value that is neither a policy name nor the path of an existing file,
            listing the choices.
        FileNotFoundError: ``"residual"`` without a model at ``model_path``.
    """
    pairs: dict[str, str] = {}
    notes: list[str] = []
    for value in requested:
        if value == ALL_POLICIES:
            for name in CLASSICAL_POLICIES:
                pairs.setdefault(name, name)
            if model_exists(model_path):
                pairs.setdefault(RESIDUAL_POLICY, str(model_path))
            else:
                notes.append(
                    f"skipped {RESIDUAL_POLICY!r}: no model at {model_path} (train one with "
                    "`python train.py`)"
                )
        elif value in CLASSICAL_POLICIES:
            pairs.setdefault(value, value)
        elif value == RESIDUAL_POLICY:
            if not model_exists(model_path):
                raise FileNotFoundError(
                    f"policy 'residual': no model at {model_path} (nor {model_path}.zip); train "
                    "one with `python train.py` or pass the path of a model file"
                )
            pairs.setdefault(RESIDUAL_POLICY, str(model_path))
        else:
            looks_like_path = any(c in value for c in "/\\.") or Path(value).exists()
            if not looks_like_path:
                raise ValueError(
                    f"unknown policy {value!r}; choose one of {list(POLICY_NAMES)} or give the "
                    "path of a trained model"
                )
            if not model_exists(value):
                raise FileNotFoundError(f"model file {value!r} does not exist")
            path = Path(value)
            label = path.name.removesuffix(".zip") or value
            if label in GENERIC_MODEL_NAMES and path.parent.name:
                label = path.parent.name  # models/run3/model.zip -> "run3"
            while label in pairs and pairs[label] != value:
                label += "'"
            pairs.setdefault(label, value)
    return list(pairs.items()), notes


def load_model(
    path: str | os.PathLike, params: DVSAParams = NOMINAL, control_period: float = CONTROL_PERIOD
) -> Policy:
    """A learned policy from ``agents.residual.load_policy`` (imported only when needed).

    Raises ValueError naming the file when it cannot be loaded: missing loader, corrupt file,
    or trained for another env configuration (the loader's own ValueError).
    """
    if not model_exists(path):
        raise FileNotFoundError(f"model file {os.fspath(path)!r} does not exist")
    try:
        from agents.residual import load_policy
    except ImportError as error:
        raise ValueError(
            f"cannot load model {os.fspath(path)!r}: agents.residual.load_policy is not "
            f"available ({error})"
        ) from None
    try:
        return load_policy(os.fspath(path), params=params, control_period=control_period)
    except (zipfile.BadZipFile, EOFError, pickle.UnpicklingError, KeyError) as error:
        raise ValueError(
            f"model file {os.fspath(path)!r} is corrupt or not a model: "
            f"{type(error).__name__}: {error}"
        ) from None


def load_policies(
    pairs: Sequence[tuple[str, str]],
    params: DVSAParams = NOMINAL,
    control_period: float = CONTROL_PERIOD,
    gains_path: str | os.PathLike | None = None,
) -> dict[str, Policy]:
    """Build each (label, source) of :func:`resolve_policies` with the nominal ``params``."""
    from agents.classical import make_controller

    policies: dict[str, Policy] = {}
    for label, source in pairs:
        if source in CLASSICAL_POLICIES:
            policies[label] = make_controller(
                source, params=params, control_period=control_period, gains_path=gains_path
            )
        else:
            policies[label] = load_model(source, params=params, control_period=control_period)
    return policies
