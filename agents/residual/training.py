"""stable-baselines3 callbacks for residual training: validation metrics, atomic saves and the
critic warm-up (docs/residual.md)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
from stable_baselines3.common.callbacks import BaseCallback, EvalCallback

from agents.classical import CONTROLLER_NAMES
from agents.residual.config import ResidualConfig
from agents.residual.engine import CONTROL_METRICS_KEY
from agents.residual.modelfile import save_model
from agents.residual.policy import model_actor
from agents.residual.validation import (
    FamilyScores,
    FamilyValidator,
    check_overshoot_margin,
    overshoot_excess,
    selection_key,
    selection_score,
)

Save = Callable[..., Any]
"""``save(model, path, role, selected=None)``: :meth:`agents.residual.folder.RunFolder.save`,
or :func:`saver` of a config; every model file goes through
:func:`agents.residual.modelfile.save_model` (atomic, with its record)."""


def saver(config: ResidualConfig) -> Save:
    """A ``save`` for callbacks used outside a run folder: the model file alone."""

    def save(model, path, role, selected=None):
        return save_model(model, path, config, role, selected=selected)

    return save


class SaveBestAtomic(BaseCallback):
    """``callback_on_new_best`` of :class:`EvalCallback`: keep the best model, atomically, with
    its mean validation reward (role ``best-reward``)."""

    def __init__(self, path: str | Path, save: Save) -> None:
        super().__init__()
        self.path = Path(path)
        self.save = save

    def _on_step(self) -> bool:
        reward = float(getattr(self.parent, "best_mean_reward", float("nan")))
        selected = {"decisions": int(self.model.num_timesteps), "mean_reward": reward}
        self.save(self.model, self.path, "best-reward", selected)
        return True


class AtomicCheckpoint(BaseCallback):
    """Save a resumable checkpoint every ``save_freq`` calls (one call = one step of all envs)."""

    def __init__(self, path: str | Path, save_freq: int, save: Save) -> None:
        super().__init__()
        if save_freq < 1:
            raise ValueError(f"save_freq must be >= 1 step of all envs, got {save_freq}")
        self.path = Path(path)
        self.save_freq = save_freq
        self.save = save

    def _on_step(self) -> bool:
        if self.n_calls % self.save_freq == 0:
            self.save(self.model, self.path, "checkpoint")
        return True


class StdSchedule(BaseCallback):
    """Eq. (RL11): PPO's exploration noise on a fixed schedule instead of learned, log sigma
    moving linearly from ``start`` to ``final`` over ``total`` decisions (held at ``final``
    after), set at every rollout; after :class:`CriticWarmup` in a callback list, so that the
    warm-up's unfreezing of the actor leaves log sigma frozen."""

    def __init__(self, start: float, final: float, total: int) -> None:
        super().__init__()
        self.start, self.final, self.total = float(start), float(final), int(total)

    def value(self, decisions: int) -> float:
        progress = min(decisions / self.total, 1.0)
        return self.start + (self.final - self.start) * progress

    def _set(self) -> None:
        log_std = self.model.policy.log_std
        log_std.requires_grad_(False)
        log_std.data.fill_(self.value(self.model.num_timesteps))

    def _on_training_start(self) -> None:
        self._set()

    def _on_rollout_start(self) -> None:
        self._set()

    def _on_step(self) -> bool:
        return True


class CriticWarmup(BaseCallback):
    """Freeze the actor for the first ``steps`` decisions so the critic learns the base
    controller's value first; the policy starts as the base controller (zero output layer)."""

    def __init__(self, steps: int) -> None:
        super().__init__()
        self.steps = steps
        self.frozen = False

    def _actor_parameters(self) -> list:
        policy = self.model.policy
        if hasattr(policy, "actor"):  # SAC
            return list(policy.actor.parameters())
        return [
            *policy.action_net.parameters(),
            *policy.mlp_extractor.policy_net.parameters(),
            policy.log_std,
        ]

    def _set(self, frozen: bool) -> None:
        for p in self._actor_parameters():
            p.requires_grad_(not frozen)
        self.frozen = frozen

    def _on_training_start(self) -> None:
        if self.model.num_timesteps < self.steps:
            self._set(True)

    def _on_rollout_start(self) -> None:
        if self.frozen and self.model.num_timesteps >= self.steps:
            self._set(False)

    def _on_step(self) -> bool:
        if (
            self.frozen
            and self.model.num_timesteps >= self.steps
            and hasattr(self.model.policy, "actor")
        ):
            self._set(False)
        self.logger.record("train/actor_frozen", float(self.frozen))
        return True


class ControlEvalCallback(EvalCallback):
    """:class:`EvalCallback` that also logs control metrics of the validation episodes
    (mean IAE, max |error|, refused switches, limit violations) to TensorBoard."""

    def __init__(self, *args: Any, **kwargs: Any) -> None:
        super().__init__(*args, **kwargs)
        self._episodes: list[dict[str, float]] = []
        self._terminated = 0

    def _log_success_callback(self, locals_: dict[str, Any], globals_: dict[str, Any]) -> None:
        super()._log_success_callback(locals_, globals_)
        info = locals_["info"]
        if locals_["done"] and CONTROL_METRICS_KEY in info:
            self._episodes.append(info[CONTROL_METRICS_KEY])
            self._terminated += int(not info.get("TimeLimit.truncated", False))

    def _on_step(self) -> bool:
        evaluating = self.eval_freq > 0 and self.n_calls % self.eval_freq == 0
        if evaluating:
            self._episodes, self._terminated = [], 0
        keep_going = super()._on_step()
        if evaluating and self._episodes:

            def mean(key: str) -> float:
                return float(np.mean([e[key] for e in self._episodes]))

            self.logger.record("eval/iae_Nms", mean("iae"))
            self.logger.record("eval/max_abs_error_Nm", mean("max_abs_error"))
            self.logger.record("eval/refused_switches", mean("refused_switches"))
            self.logger.record("eval/limit_violations", float(self._terminated))
            self.logger.dump(self.num_timesteps)
        return keep_going


class FamilySelection(BaseCallback):
    """``callback_after_eval`` of :class:`EvalCallback`: run the model on the validation suite
    (:class:`agents.residual.validation.FamilyValidator`: the benchmark's families on other
    seeds), log
    its IAE ratio to the base controller per family and its mean IAE's ratio to the best
    classical controller's, and keep the model whose worst ratio is lowest
    (:func:`agents.residual.validation.selection_score`; docs/residual.md, "Model selection").

    Args:
        validator: the suite, built for the training task.
        path: where the kept model is saved (atomically).
        best: the ``best`` record of the run a resumed run continues (its kept model stays
            unless a later one does better).
        keep_dir: if given, every validated model is also saved there as
            ``<decisions>.zip`` (for studies of the learning run).
        save: how a model is written (default :func:`saver` of the validator's config).
        classical: the classical controllers' scores on the validator's suite, if they are
            known already (:func:`agents.residual.validation.classical_scores`; the seeds of
            ``benchmarks/seeds.py`` share one computation); else computed at the first
            validation.
        mean_target: the ``mean_target`` of
            :func:`agents.residual.validation.selection_score` (``--selection-mean-target``).
        overshoot_margin: if given [percentage points], rank the models by Eq. (RL5″)
            (:func:`agents.residual.validation.selection_key`, ``--selection-overshoot-margin``):
            a model with a step segment of the suite that overshoots the base's by more than
            this ranks after every model without one. The validator must measure the overshoot
            (``FamilyValidator(..., overshoot=True)``).
    """

    def __init__(
        self,
        validator: FamilyValidator,
        path: str | Path,
        best: dict[str, Any] | None = None,
        keep_dir: str | Path | None = None,
        save: Save | None = None,
        classical: dict[str, FamilyScores] | None = None,
        mean_target: float = 1.0,
        overshoot_margin: float | None = None,
    ) -> None:
        super().__init__()
        check_overshoot_margin(overshoot_margin)
        if overshoot_margin is not None and not validator.overshoot:
            raise ValueError("overshoot_margin needs a FamilyValidator with overshoot=True")
        self.mean_target = float(mean_target)
        self.overshoot_margin = None if overshoot_margin is None else float(overshoot_margin)
        self.save = saver(validator.config) if save is None else save
        self.validator = validator
        self.path = Path(path)
        self.keep_dir = None if keep_dir is None else Path(keep_dir)
        self.base: FamilyScores | None = None
        self.classical: dict[str, FamilyScores] = dict(classical or {})
        if self.classical:
            self.base = self.classical[validator.base_name]
        if best is not None and not self._same_families(best, validator):
            best = None  # scored on another suite (its families differ): S is not comparable
        self.best = best
        """Decisions and ratios of the kept model."""
        self.best_key = (True, np.inf) if best is None else self._key(best)

    @staticmethod
    def _same_families(record: dict[str, Any], validator: FamilyValidator) -> bool:
        """Whether ``record`` (a kept model's) was scored on the families of ``validator``'s
        suite: a resumed run whose suite has gained or lost a family (``validation-envelope``
        gained ``mismatch-40`` on 2026-12-19) keeps its model until the first validation on
        today's suite replaces it, instead of comparing S across two suites."""
        scored = set(record.get("ratios", {})) - {"best classical", "worst"}
        return scored == set(validator.families)

    def _key(self, record: dict[str, Any]) -> tuple[bool, float]:
        """Eq. (RL5″) of a record under this run's margin (a record kept without the overshoot
        check, from before it was turned on, counts as over the margin)."""
        if self.overshoot_margin is None:
            return selection_key({"ratios": record["ratios"]})
        return selection_key(
            {
                "ratios": record["ratios"],
                "overshoot_margin_pp": self.overshoot_margin,
                "overshoot_excess_pp": record.get("overshoot_excess_pp"),
            }
        )

    def _on_step(self) -> bool:
        if not self.classical:  # the references, once: every classical controller alone
            run = self.validator.run_controller
            self.classical = {name: run(name) for name in CONTROLLER_NAMES}
            self.base = self.classical[self.validator.base_name]
        if self.overshoot_margin is not None and self.base.step_overshoot_pct is None:
            self.base = self.validator.run_base()  # a reference file from before the check
        scores = self.validator.run(model_actor(self.model))
        ratios = selection_score(scores, self.base, self.classical, self.mean_target)
        for name, ratio in ratios.items():
            self.logger.record(f"validation/{name.replace(' ', '_')}_iae_ratio", ratio)
        self.logger.record("validation/refused_switches", scores.refused_switches)
        self.logger.record("validation/limit_violations", scores.terminated)
        record: dict[str, Any] = {"decisions": int(self.num_timesteps), "ratios": ratios}
        if self.overshoot_margin is not None:
            excess = overshoot_excess(scores, self.base)
            self.logger.record("validation/overshoot_excess_pp", excess)
            record.update(overshoot_margin_pp=self.overshoot_margin, overshoot_excess_pp=excess)
        if self.keep_dir is not None:
            self.keep_dir.mkdir(parents=True, exist_ok=True)
            self.save(self.model, self.keep_dir / f"{self.num_timesteps}.zip", "evaluated", record)
        key = self._key(record)
        if key < self.best_key:
            self.best_key = key
            self.best = record
            self.save(self.model, self.path, "selected", self.best)
        return True
