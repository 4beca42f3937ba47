"""A trained residual model with its base controller, as a ``predict()`` policy; loading it."""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from agents.classical import make_controller
from agents.residual.config import MODEL_FILE, ResidualConfig, load_config
from agents.residual.features import NoiseEstimate, ReadingHistory, base_estimates, features
from agents.residual.shaping import AppliedResidual
from dvsa_gym.observation import ObservationLayout
from dvsa_gym.params import DVSAParams


@dataclass
class ResidualPolicy:
    """A trained residual model plus its base controller, as a ``predict()`` policy on the
    native env's observation (N, 13) -> Dict action; it reproduces the training-time decision
    rate (the residual is held for ``substeps`` calls)."""

    model: Any
    config: ResidualConfig
    params: DVSAParams
    layout: ObservationLayout = field(default_factory=ObservationLayout)
    name: str = "residual"
    notes: tuple[str, ...] = ()
    """What a reader should know about the model's run (an interrupted run, say)."""

    def __post_init__(self) -> None:
        self._actors = {d: model_actor(self.model, d) for d in (True, False)}
        self.base = (
            None
            if self.config.base == "none"
            else make_controller(
                self.config.base, self.params, self.config.control_period, self.layout
            )
        )
        self.reset(1)

    @property
    def unload_events(self) -> np.ndarray | None:
        """The base controller's unload counter (N,), None for pure RL."""
        return None if self.base is None else self.base.unload_events

    def reset(self, num_envs: int) -> None:
        self.num_envs = num_envs
        self._count = np.zeros(num_envs, dtype=np.int64)
        self._action = np.zeros(num_envs)
        self._applied = AppliedResidual(self.config, num_envs, self.layout)
        self._noise = (
            NoiseEstimate(num_envs, self.config.control_period, self.layout.deflection)
            if self.config.observe_noise
            else None
        )
        self._history = (
            ReadingHistory(num_envs, self.layout, self.params.motor_torque_limit)
            if self.config.observe_history
            else None
        )
        if self.base is not None:
            self.base.reset(num_envs)

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        obs = np.asarray(observation, dtype=np.float64)
        single = obs.ndim == 1
        obs = obs[None] if single else obs
        n = obs.shape[0]
        if n != self.num_envs:
            self.reset(n)
        if episode_start is not None:
            start = np.asarray(episode_start, dtype=bool).reshape(n)
            if start.any():
                self._count[start] = 0
                self._action[start] = 0.0
                self._applied.reset_rows(start)
                if self._noise is not None:
                    self._noise.reset_rows(start)
                if self._history is not None:
                    self._history.reset_rows(start)
                if self.base is not None:
                    self.base.reset_rows(start)
        if not np.isfinite(obs).all():
            raise ValueError("observation must be finite")
        if self._noise is not None:  # Eq. (RL9) takes every period's reading
            self._noise.update(obs)
        if self.base is None:
            u_base = np.zeros(n)
            level = np.rint(obs[:, self.layout.requested_level]).astype(np.int64)
        else:
            u_base, level = self.base.act(obs)
        if self._history is not None:  # Eq. (RL13) takes every period's reading
            self._history.update(obs, u_base)
        decide = self._count % self.config.substeps == 0
        if decide.any():
            agent_obs = features(
                obs,
                u_base,
                self._applied.observed_previous(self._action),
                self.params,
                self.layout,
                self.base,
                self._applied.observed_lowpass,
                preview=self.config.preview,
                noise=None if self._noise is None else self._noise.value,
                estimates=base_estimates(self.base) if self.config.observe_estimates else None,
                history=None if self._history is None else self._history.value,
            )
            act = self._actors[bool(deterministic)](agent_obs)
            self._action = np.where(decide, act, self._action)
        self._count += 1
        tau_max = self.params.motor_torque_limit
        applied = self._applied(self._action, self.base, obs)
        rho = self._applied.torque_fraction(applied, obs[:, self.layout.stiffness_level])
        u = u_base + tau_max * rho  # Eq. (RL1)
        motor = np.clip(u / tau_max, -1.0, 1.0).astype(np.float32)[:, None]
        action = {"motor": motor, "stiffness": level.astype(np.int64)}
        if single:
            action = {"motor": motor[0], "stiffness": action["stiffness"][0]}
        return action, state


def model_actor(model: Any, deterministic: bool = True) -> Callable[[np.ndarray], np.ndarray]:
    """``obs (N, d) -> a (N,)``: the model's action, clipped to [-1, 1].

    Deterministic for PPO, it is the same computation as ``model.predict(obs,
    deterministic=True)`` (the Gaussian's mean, ``action_net`` of the actor's latent, then the
    clip), without SB3's per-call overhead (about 0.4 ms, most of a 10 kHz rollout's time);
    otherwise (other algorithms, or ``deterministic=False``: a sampled action) it goes through
    ``model.predict``. ``tests/test_residual.py`` checks that the two agree exactly.
    """
    import torch
    from stable_baselines3.common.policies import ActorCriticPolicy

    policy = getattr(model, "policy", None)
    if not (deterministic and isinstance(policy, ActorCriticPolicy)):

        def predict(obs: np.ndarray) -> np.ndarray:
            act, _ = model.predict(obs, deterministic=deterministic)
            return np.clip(np.asarray(act, dtype=np.float64).reshape(len(obs)), -1.0, 1.0)

        return predict

    def forward(obs: np.ndarray) -> np.ndarray:
        with torch.no_grad():
            tensor = torch.as_tensor(obs, dtype=torch.float32)
            features = policy.extract_features(tensor, policy.pi_features_extractor)
            mean = policy.action_net(policy.mlp_extractor.forward_actor(features))
        act = np.clip(mean.numpy().reshape(len(obs)), -1.0, 1.0)
        return act.astype(np.float64)

    return forward


def load_policy(
    path: str | Path,
    params: DVSAParams | None = None,
    control_period: float = 1e-4,
    deploy: dict[str, Any] | None = None,
) -> ResidualPolicy:
    """Load a trained residual model folder (``model.zip`` + ``config.json``) for inference.

    Nothing from the file is executed: the network is rebuilt from the JSON record inside the
    zip (``dvsa_gym.json``, :mod:`agents.residual.modelfile`) and only its tensors are loaded
    (``torch.load(weights_only=True)``); SB3's pickled ``data`` entry is never read.

    Raises ValueError naming the file and the field if the folder or file is missing or
    corrupt, if the weights are not the ones config.json records (``files``), or if the model
    was trained for another task or env configuration than config.json says (the record's
    ``residual``, ``signature``, ``policy``, ``run_name``) or than the env runs at
    (``control_period``).

    The policy runs with the trained config, except for the inference-only fields
    (:data:`agents.residual.config.DEPLOY_FIELDS`) that config.json's ``deploy`` sets, and then
    those of ``deploy`` (docs/residual.md, "Deployment"); ValueError names a field that cannot
    be set apart from training or a value out of range.
    """
    from agents.residual.config import deployed, describe_differences, differences
    from agents.residual.folder import RUNNING, run_notes
    from agents.residual.modelfile import FORMAT, load_model_file

    path = Path(path)
    model_file = path / MODEL_FILE if path.is_dir() else path
    if not model_file.is_file():
        raise ValueError(f"model file {str(model_file)!r} does not exist")
    data = load_config(model_file.parent)
    config_file = str(model_file.parent / "config.json")
    config: ResidualConfig = data["config"]
    if data.get("format") != FORMAT:
        raise ValueError(
            f"model config {config_file!r}: field format must be {FORMAT}, got "
            f"{data.get('format')!r} (a folder written before model files were bound to their "
            "config: `python -m agents.residual.modelfile rebind FOLDER` binds it, trusting it)"
        )
    if not math.isclose(config.control_period, control_period):
        raise ValueError(
            f"model {str(model_file)!r} was trained at control_period {config.control_period} s, "
            f"the env runs at {control_period} s"
        )
    model = load_model_file(model_file, config)
    record = model.record
    expected = {
        "policy": data.get("policy"),
        "task_sha256": data.get("task_sha256"),
        "run_name": data.get("run_name"),
    }
    diffs = differences(expected, {key: record.get(key) for key in expected})
    entry = data.get("files", {}).get(model_file.name)
    if entry is None and data.get("status") != RUNNING:
        diffs.append((f"files.{model_file.name}", "<missing>", record["weights_sha256"]))
    elif entry is not None and entry.get("sha256") != record["weights_sha256"]:
        if data.get("status") != RUNNING:  # while training, the zip is written first
            diffs.append(
                (f"files.{model_file.name}.sha256", entry.get("sha256"), record["weights_sha256"])
            )
    if diffs:
        raise ValueError(
            f"model file {str(model_file)!r} is not the model {config_file!r} describes: "
            + describe_differences(diffs, config_file, "the model file")
        )
    stored = data.get("deploy")
    deployed(config, stored, config_file)  # the folder's own entry, checked under its name
    overrides = {**(stored or {}), **(deploy or {})}
    inference = deployed(config, overrides, "deploy")
    policy = ResidualPolicy(model, inference, params if params is not None else DVSAParams())
    notes = run_notes(data, model_file.parent)
    notes += [
        f"{model_file}: deployed with {name} = {getattr(inference, name)!r} (trained with "
        f"{getattr(config, name)!r})"
        for name in sorted(overrides)
        if getattr(inference, name) != getattr(config, name)
    ]
    policy.notes = tuple(notes)
    return policy
