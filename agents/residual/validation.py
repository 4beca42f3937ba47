"""Training-time validation on the benchmark's scenario families (docs/residual.md, "Model
selection").

:class:`FamilyValidator` runs a policy on every case of a suite (by default
:func:`agents.evaluation.suites.validation`: the benchmark's cases on other seeds) with the
residual task's
own batched engine: one :class:`agents.residual.ResidualEngine` per non-ideality preset and
episode length, every case-seed pair one row, so the whole suite costs one 10 s rollout of a few
rows and two 1 s rollouts of a few hundred. It scores
the first episode of each row by its IAE and averages per family; :func:`selection_score`
compares a policy's scores with the classical controllers'.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np

from agents.evaluation.cases import resolve_scenario
from agents.evaluation.metrics import STEP_KINDS, split_segments, step_response
from agents.evaluation.suites import NOMINAL, EvalCase, validation
from agents.residual.config import ResidualConfig, yardstick_base
from agents.residual.engine import CONTROL_METRICS_KEY, REFERENCE_ROW, TORQUE_ROW, ResidualEngine
from dvsa_gym.params import DVSAParams
from dvsa_gym.task import TRUTH_KEYS

TIME_ROW = TRUTH_KEYS.index("time_s")

Actor = Callable[[np.ndarray], np.ndarray]
"""Agent observation (N, d) -> residual action (N,)."""


@dataclass(frozen=True)
class FamilyScores:
    """Per-family results of one validation run.

    Attributes:
        iae: family -> mean IAE over its episodes [N m s].
        episodes: family -> number of episodes.
        refused_switches: total stiffness requests refused under load.
        terminated: episodes ended at the deflection limit.
        step_overshoot_pct: per episode (the validator's rows, in order), the overshoot [%] of
            each of its step segments (Eq. E8 of docs/metrics.md), in time order (an episode
            that ended at a limit has fewer); None unless the validator measured it
            (``FamilyValidator(..., overshoot=True)``).
    """

    iae: dict[str, float]
    episodes: dict[str, int]
    refused_switches: int
    terminated: int
    step_overshoot_pct: list[list[float]] | None = None

    @property
    def mean_iae(self) -> float:
        """Mean IAE over every episode of the suite [N m s]."""
        return float(np.average(list(self.iae.values()), weights=list(self.episodes.values())))


def check_mean_target(value: Any, name: str = "mean_target") -> None:
    """Raise ValueError, naming ``name``, unless ``value`` is a number in (0, 1] (Eq. RL5′'s m)."""
    if isinstance(value, bool) or not (
        isinstance(value, (int, float)) and math.isfinite(value) and 0.0 < value <= 1.0
    ):
        raise ValueError(f"{name} must be in (0, 1], got {value!r}")


def check_overshoot_margin(value: Any, name: str = "overshoot_margin") -> None:
    """Raise ValueError, naming ``name``, unless ``value`` is None or a finite number >= 0 (the
    margin of Eq. RL5″ [percentage points])."""
    if value is None:
        return
    if isinstance(value, bool) or not (
        isinstance(value, (int, float)) and math.isfinite(value) and value >= 0.0
    ):
        raise ValueError(f"{name} must be a number >= 0 [percentage points], got {value!r}")


def overshoot_excess(scores: FamilyScores, base: FamilyScores) -> float:
    """The largest overshoot minus the base's on the same step segment [percentage points]
    (issue 14's overshoot check, on the validation suite, as ``agents.residual.seeds`` does it
    on a scored suite: episode by episode, over the segments both have); -inf without step
    segments."""
    return max(overshoot_excesses(scores, base), default=-math.inf)


def overshoot_excesses(scores: FamilyScores, base: FamilyScores) -> list[float]:
    """Every step segment's overshoot minus the base's on the same episode and segment [pp]."""
    mine, theirs = scores.step_overshoot_pct, base.step_overshoot_pct
    if mine is None or theirs is None:
        raise ValueError("overshoot_excess needs scores measured with overshoot=True")
    if len(mine) != len(theirs):
        raise ValueError(f"{len(mine)} episodes against the base's {len(theirs)}")
    return [
        a - b
        for row, base_row in zip(mine, theirs, strict=True)
        for a, b in zip(row, base_row, strict=False)
    ]


def selection_key(record: dict[str, Any]) -> tuple[bool, float]:
    """Eq. (RL5″): how model selection ranks a validated model's ``record`` (its ``ratios`` of
    :func:`selection_score`, and, when selection checks the overshoot, ``overshoot_margin_pp``
    and ``overshoot_excess_pp``); lower is better. Without a margin the key is S. With one, a
    model whose worst step segment overshoots the base's by more than the margin ranks after
    every model that does not, and among such models the smaller excess ranks first."""
    worst = float(record["ratios"]["worst"])
    margin = record.get("overshoot_margin_pp")
    if margin is None:
        return (False, worst)
    excess = record.get("overshoot_excess_pp")
    excess = math.inf if excess is None else float(excess)
    if excess > float(margin):
        return (True, excess)
    return (False, worst)


def selection_score(
    scores: FamilyScores,
    base: FamilyScores,
    classical: dict[str, FamilyScores],
    mean_target: float = 1.0,
) -> dict[str, float]:
    """Eq. (RL5), the ratios model selection compares (docs/residual.md, "Model selection"):
    the IAE ratio to the base in every family, and the mean IAE's ratio to the best classical
    controller's (``best classical``); ``worst`` is S, the largest of the family ratios and
    ``best classical / mean_target`` (lower is better; ``mean_target`` = 1 is Eq. RL5 as
    first written, < 1 asks the mean for that much more than the families)."""
    check_mean_target(mean_target)
    ratios = {family: scores.iae[family] / base.iae[family] for family in base.iae}
    ratios["best classical"] = scores.mean_iae / min(c.mean_iae for c in classical.values())
    ratios["worst"] = max(max(ratios.values()), ratios["best classical"] / mean_target)
    return ratios


class FamilyValidator:
    """Run residual policies of one :class:`ResidualConfig` on a fixed suite of cases.

    Args:
        config: the residual task the policies were trained for; its base controller runs
            under the agent, as in training.
        cases: the cases, default :func:`agents.evaluation.suites.validation`; the controller's
            model is :data:`agents.evaluation.suites.NOMINAL` in every case, and a case whose
            plant differs (``mismatch-40``) runs on an engine of its own with that plant.
        overshoot: also measure the overshoot of every step segment
            (:attr:`FamilyScores.step_overshoot_pct`), from the true torque of every control
            period (:class:`StepTrace`).
    """

    def __init__(
        self,
        config: ResidualConfig,
        cases: Sequence[EvalCase] | None = None,
        overshoot: bool = False,
    ) -> None:
        cases = tuple(validation() if cases is None else cases)
        if not cases:
            raise ValueError("FamilyValidator needs at least one case")
        # One engine per (sensor preset, duration): short episodes do not wait for long, and a
        # mismatch case's plant is a row's own (Task's ``plants``), since one engine's cost per
        # period hardly depends on its rows. The scores are reported in the order of one group
        # per (preset, duration, plant), the order of the reference files written before.
        groups: dict[tuple[str, float], list[tuple[str, str, int, DVSAParams | None]]] = {}
        order: dict[tuple[str, float, DVSAParams], list[tuple[int, int]]] = {}
        for case in cases:
            if not isinstance(case.nonidealities, str):
                raise ValueError(f"validation case {case.name!r} needs a non-ideality preset name")
            duration = resolve_scenario(case).duration
            key = (case.nonidealities, duration)
            rows = groups.setdefault(key, [])
            mismatch = None if case.plant == NOMINAL else case.plant  # the controller keeps NOMINAL
            places = order.setdefault((*key, case.plant), [])
            for seed in case.seeds:
                places.append((list(groups).index(key), len(rows)))
                rows.append((case.family, case.scenario, seed, mismatch))
        self.config = config
        self.cases = cases
        self.overshoot = overshoot
        self.families = self.families_of(cases)
        self._order = [place for places in order.values() for place in places]
        """(engine, row) of every score, in the reported order."""
        self._groups = []
        for (nonidealities, _), rows in groups.items():
            task = dataclasses.replace(
                config,
                scenario=tuple(scenario for _, scenario, _, _ in rows),
                nonidealities=nonidealities,
            )
            seeds = [seed for _, _, seed, _ in rows]
            plants = [plant for _, _, _, plant in rows]
            engine = ResidualEngine(task, len(rows), seeds=seeds, fixed_seeds=True, plant=plants)
            self._groups.append((engine, np.array([family for family, _, _, _ in rows])))

    @property
    def batch_sizes(self) -> tuple[int, ...]:
        """The rows of each engine the suite runs on, in the order they are stepped."""
        return tuple(engine.num_envs for engine, _ in self._groups)

    @staticmethod
    def families_of(cases: Sequence[EvalCase]) -> tuple[str, ...]:
        """The families of ``cases``, in order of first appearance."""
        return tuple(dict.fromkeys(case.family for case in cases))

    def run(self, actor: Actor) -> FamilyScores:
        """Every case once with ``actor`` choosing the residual (a zero actor gives the base)."""
        iae: dict[str, list[float]] = {family: [] for family in self.families}
        refused = terminated = 0
        firsts: list[np.ndarray] = []
        traced: list[list[list[float]]] = []
        for engine, _ in self._groups:
            n = engine.num_envs
            first = np.full(n, np.nan)
            steps = np.zeros(n, dtype=np.int64)
            obs = engine.reset()
            trace = StepTrace(engine) if self.overshoot else None
            engine.recorder = None if trace is None else trace.record
            try:
                while np.isnan(first).any():
                    obs, _, term, _, infos = engine.step(actor(obs))
                    for i, info in enumerate(infos):
                        if CONTROL_METRICS_KEY in info and np.isnan(first[i]):
                            metrics = info[CONTROL_METRICS_KEY]
                            first[i] = metrics["iae"]
                            steps[i] = int(metrics["steps"])
                            refused += int(metrics["refused_switches"])
                            terminated += int(term[i])
            finally:
                engine.recorder = None
            firsts.append(first)
            if trace is not None:
                traced.append(trace.step_overshoots(steps))
        for group, row in self._order:
            iae[str(self._groups[group][1][row])].append(float(firsts[group][row]))
        overshoots = [traced[g][row] for g, row in self._order] if self.overshoot else None
        return FamilyScores(
            iae={family: float(np.mean(values)) for family, values in iae.items()},
            episodes={family: len(values) for family, values in iae.items()},
            refused_switches=refused,
            terminated=terminated,
            step_overshoot_pct=overshoots,
        )

    @property
    def base_name(self) -> str:
        """The controller the ratios of Eq. (RL5) divide by: the base (for ``base="none"``,
        DRC-I, the default base, as the yardstick)."""
        return yardstick_base(self.config.base)

    def run_controller(self, name: str) -> FamilyScores:
        """The classical controller ``name`` alone on the suite (a zero residual over it)."""
        if name == self.config.base:
            return self.run(zero_actor)
        # a zero residual reads no observation entry, so Eq. (RL12)'s (arc's own) is dropped
        other = dataclasses.replace(self.config, base=name, observe_estimates=False)
        return FamilyValidator(other, self.cases, self.overshoot).run(zero_actor)

    def run_base(self) -> FamilyScores:
        """:attr:`base_name` alone on the suite."""
        return self.run_controller(self.base_name)


class StepTrace:
    """The true torque, reference and stiffness level of every row of one validation rollout,
    per control period from the reset on (the samples the evaluator's ``Episode`` holds), for
    the step segments' overshoot (Eq. E8, with the evaluator's own segment split, E10).

    Args:
        engine: a freshly reset engine; record with ``engine.recorder = trace.record``.
    """

    def __init__(self, engine: ResidualEngine) -> None:
        self._engine = engine
        truth = engine.task.truth()
        self._rows: list[tuple[np.ndarray, ...]] = []
        self.record(truth, engine.task.sim.level)

    def record(self, truth: np.ndarray, level: np.ndarray) -> None:
        """One sample of every row (the engine's ``recorder``)."""
        self._rows.append(
            (
                truth[TIME_ROW].copy(),
                truth[TORQUE_ROW].copy(),
                truth[REFERENCE_ROW].copy(),
                np.asarray(level).copy(),
            )
        )

    def step_overshoots(self, steps: np.ndarray) -> list[list[float]]:
        """Per row, the overshoot [%] of every step segment of its first episode, which lasted
        ``steps`` (N,) control periods, in time order."""
        time, torque, reference, level = (np.stack(c) for c in zip(*self._rows, strict=True))
        out: list[list[float]] = []
        for i, count in enumerate(np.asarray(steps).tolist()):
            k = int(count) + 1  # the reset's sample and one per control period
            if k > time.shape[0]:
                raise ValueError(f"row {i}: {count} periods, {time.shape[0] - 1} recorded")
            t, tau, r = time[:k, i], torque[:k, i], reference[:k, i]
            scenario = self._engine.task.scenario_of(i)
            out.append([])
            for s in split_segments(t, r, level[:k, i], scenario):
                if s["kind"] in STEP_KINDS:
                    lo, hi = s["start"], s["stop"]
                    response = step_response(t[lo:hi], tau[lo:hi], s["r_before"], s["r_after"])
                    out[-1].append(float(response["overshoot_pct"]))
        return out


def zero_actor(obs: np.ndarray) -> np.ndarray:
    """No residual: the base controller alone."""
    return np.zeros(len(obs))


def classical_scores(
    config: ResidualConfig,
    names: Sequence[str],
    path: str | None = None,
    cases: Sequence[EvalCase] | None = None,
) -> dict[str, FamilyScores]:
    """Every classical controller of ``names`` alone on the validation suite ``cases`` (default
    :func:`agents.evaluation.suites.validation`), read from the JSON file ``path`` when it
    exists, else computed (and written there atomically when ``path`` is given). The scores do
    not depend on the training seed, nor on the residual's options: a zero residual leaves the
    base alone. A file written for another suite is refused (its families differ)."""
    import json
    from pathlib import Path

    from dvsa_gym.files import write_json

    if path is not None and Path(path).is_file():
        data = json.loads(Path(path).read_text(encoding="utf-8"))
        missing = sorted(set(names) - set(data))
        if missing:
            raise ValueError(f"validation reference {path!r} lacks the controllers {missing}")
        scores = {name: FamilyScores(**data[name]) for name in names}
        families = set(FamilyValidator.families_of(validation() if cases is None else cases))
        for name, found in scores.items():
            if set(found.iae) != families:
                raise ValueError(
                    f"validation reference {path!r} was written for other families "
                    f"({sorted(found.iae)} for {name!r}), not the suite's {sorted(families)}"
                )
        return scores
    validator = FamilyValidator(config, cases, overshoot=True)
    scores = {name: validator.run_controller(name) for name in names}
    if path is not None:
        write_json(path, {name: dataclasses.asdict(s) for name, s in scores.items()})
    return scores
