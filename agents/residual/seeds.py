"""Training seeds as units of work: one function per seed with its config in and its result out,
the classical yardstick, and the aggregate over seeds (docs/results.md, "Five seeds";
``benchmarks/seeds.py`` is the command line).

- :func:`train_seed` runs one :func:`agents.residual.run.run` into the seed's own model folder
  and TensorBoard folder, then scores the kept ``model.zip`` on a named suite. Its argument and
  its result are plain JSON values, so a process pool, a subprocess or a cluster engine can run
  it as it is.
- :func:`classical_reference` runs every classical controller (``CONTROLLER_NAMES``) once on
  the same suite: per family the best of them.
- :func:`aggregate` divides each seed's family IAE by the best classical one and reports, per
  family and for the mean over all cases, the IQM over seeds with its 95 % bootstrap interval
  (Eqs. E13, E14, :mod:`agents.evaluation.intervals`) and the worst seed, with the checks of
  issue 14's floors; :func:`write_aggregate` writes it as Markdown, JSON and a figure.

Model selection stays what ``train.py`` does (the ``validation`` suite); the suite scored here
is never seen by training or selection. Which seed to ship is chosen by validation alone
(:func:`chosen_by_validation`).
"""

from __future__ import annotations

import contextlib
import os
import time
import traceback
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from agents.evaluation.intervals import bootstrap_interval, iqm
from agents.evaluation.suites import suite
from agents.residual.run import validation_suite_of

IQM_FLOOR = 1.0
"""Issue 14: the IQM over seeds of IAE / best classical IAE, per family, at most this."""
WORST_SEED_FLOOR = 1.15
"""Issue 14: the worst seed's ratio, per family, at most this."""
MEAN_FLOOR = 0.8
"""Issue 14: the IQM ratio of the mean IAE over all cases, at most this."""
OVERSHOOT_MARGIN_PCT = 1.0
"""Issue 14: overshoot on each step segment at most the base's + 1 percentage point."""
MEAN = "all cases"
"""The row of the mean over every episode of the suite."""


def seed_options(
    base: Mapping[str, Any], seed: int, folder: str | os.PathLike, suite: str, command: str
) -> dict[str, Any]:
    """:func:`train_seed`'s options for one seed: its model folder ``<folder>/seed-<s>`` and its
    TensorBoard folder ``<folder>/runs/seed-<s>``, absolute (a Ray worker or a spawned process
    may have its own working directory)."""
    folder = Path(folder).resolve()
    options = dict(base)
    options.update(
        seed=int(seed),
        out=str(folder / f"seed-{seed}"),
        logdir=str(folder / "runs" / f"seed-{seed}"),
        suite=suite,
        command=f"{command} [seed {seed}]",
    )
    options["given"] = sorted({*options.get("given", ()), "seed", "out", "logdir"})
    return options


def _episode_summary(record: Mapping[str, Any]) -> dict[str, Any]:
    """What the aggregate needs of one record: IAE, the step overshoots, the E12 and limit
    counters."""
    metrics = record["metrics"]
    return {
        "case": record["case"],
        "family": record["family"],
        "seed": int(record["seed"]),
        "iae": float(metrics["iae_nms"]),
        "step_overshoot_pct": [
            None if s["overshoot_pct"] is None else float(s["overshoot_pct"])
            for s in metrics["segments"]
            if s["kind"] == "step" and s.get("step_size_nm")
        ],
        "limit_cycle": bool(metrics["limit_cycle"]),
        "limit_violation": bool(metrics["limit_violation"]),
        "refused_switch": bool(metrics["refused_switch"]),
    }


def _family_iae(episodes: Sequence[Mapping[str, Any]]) -> dict[str, float]:
    families: dict[str, list[float]] = {}
    for e in episodes:
        families.setdefault(e["family"], []).append(e["iae"])
    return {family: float(np.mean(values)) for family, values in families.items()}


def scored(episodes: list[dict[str, Any]]) -> dict[str, Any]:
    """What a seed's ``result.json`` keeps of its scored ``episodes``: the episodes, each
    family's mean IAE and the mean over all [N m s]."""
    return {
        "episodes": episodes,
        "family_iae": _family_iae(episodes),
        "mean_iae": float(np.mean([e["iae"] for e in episodes])),
    }


def score_folder(folder: str | os.PathLike, suite_name: str, **fields: Any) -> dict[str, Any]:
    """A ``result.json`` like :func:`train_seed`'s for a model folder that is already trained
    (an exported or re-selected model, or a run of ``python train.py``): ``fields`` (seed,
    base, ...), the kept model's ``selected`` record from its ``config.json``, the folder's
    model scored on ``suite_name`` (:func:`scored`) and ``wall_time_s`` of the scoring."""
    import json

    from agents.residual import load_policy

    folder = Path(folder)
    start = time.perf_counter()
    episodes = score({"residual": load_policy(folder)}, suite_name)["residual"]
    data = json.loads((folder / "config.json").read_text(encoding="utf-8"))
    return {
        **fields,
        "out": str(folder),
        "suite": suite_name,
        "status": data.get("status", "finished"),
        "error": None,
        "selected": data.get("selected"),
        **scored(episodes),
        "wall_time_s": round(time.perf_counter() - start, 1),
    }


def score(policies: Mapping[str, Any], suite_name: str) -> dict[str, list[dict[str, Any]]]:
    """Every policy on every case of the named suite: label -> episode summaries."""
    from agents.evaluation import evaluate

    records, _, _ = evaluate(policies, suite(suite_name), show_progress=False, keep={})
    out: dict[str, list[dict[str, Any]]] = {label: [] for label in policies}
    for record in records:
        out[record["policy"]].append(_episode_summary(record))
    return out


def train_seed(options: dict[str, Any]) -> dict[str, Any]:
    """Train one seed and score its kept model; never raises for a failed run.

    Args:
        options: ``train.py``'s parsed options (``train.parse_args``) with this seed's
            ``seed``, ``out`` (its own model folder) and ``logdir`` (its own TensorBoard
            folder), plus ``suite``: the suite to score on (a name of
            :data:`agents.evaluation.suites.SUITES`). Training's output goes to
            ``<out>/train.log``.

    Returns:
        JSON values: ``seed``, ``out``, ``logdir``, ``suite``, ``base``, ``status`` (``finished``,
        ``interrupted``, ``failed``), ``error``, ``wall_time_s`` (training and scoring),
        ``train_wall_time_s``, ``num_timesteps``, ``selected`` (the validation record of the
        kept model: decisions and the ratios of Eq. RL5), ``family_iae`` [N m s], ``mean_iae``
        [N m s] and ``episodes`` (one summary per scored episode).
    """
    import json

    import torch

    from agents.residual import load_policy
    from agents.residual.run import run

    options = dict(options)
    suite_name = options.pop("suite")
    suite(suite_name)  # an unknown suite fails before any training
    torch.set_num_threads(1)
    out = Path(options["out"])
    out.mkdir(parents=True, exist_ok=True)
    result: dict[str, Any] = {
        "seed": int(options["seed"]),
        "out": str(out),
        "logdir": str(options["logdir"]),
        "suite": suite_name,
        "base": options["base"],
        "validation_suite": validation_suite_of(options),
        "status": "failed",
        "error": None,
    }
    start = time.perf_counter()
    command = options.pop("command", f"agents.residual.seeds.train_seed(seed={options['seed']})")
    try:
        with (
            open(out / "train.log", "a", encoding="utf-8") as log,
            contextlib.redirect_stdout(log),
            contextlib.redirect_stderr(log),
        ):
            code = run(options, command)
        config = json.loads((out / "config.json").read_text(encoding="utf-8"))
        result["status"] = config.get("status") if code == 0 else f"refused (exit {code})"
        result["train_wall_time_s"] = config.get("wall_time_s")
        result["num_timesteps"] = config.get("num_timesteps")
        result["selected"] = config.get("selected")
        if code == 0:
            episodes = score({"residual": load_policy(out)}, suite_name)["residual"]
            result.update(scored(episodes))
    except Exception as error:  # a failed seed is a result, not the end of the others
        result["status"] = "failed"
        result["error"] = f"{type(error).__name__}: {error}"
        result["traceback"] = traceback.format_exc()
    result["wall_time_s"] = round(time.perf_counter() - start, 1)
    return result


def validation_scores(options: dict[str, Any], name: str) -> dict[str, Any]:
    """The classical controller ``name`` alone on the validation suite of ``options``
    (``validation_suite``, default ``validation``), for the task of
    ``options`` (train.py's), as JSON values: what model selection (Eq. RL5) divides by. The
    seeds of one protocol share it (``options["validation_reference"]``, read by
    :func:`agents.residual.validation.classical_scores`); it does not depend on the seed."""
    import dataclasses

    import torch

    from agents.residual.run import residual_config
    from agents.residual.validation import FamilyValidator

    torch.set_num_threads(1)
    cases = suite(validation_suite_of(options))
    validator = FamilyValidator(residual_config(options), cases)
    return dataclasses.asdict(validator.run_controller(name))


def classical_reference(suite_name: str, names: Sequence[str] | None = None) -> dict[str, Any]:
    """Every classical controller alone on the suite, once (they do not depend on the seed).

    Returns JSON values: ``suite``, ``cases`` (their names); ``controllers``: name ->
    ``family_iae``, ``mean_iae`` and ``episodes``; ``best``: family ->
    ``{"controller", "iae"}``, the lowest family IAE of any of them, and under :data:`MEAN`
    the lowest mean IAE over all episodes; ``wall_time_s``.
    """
    from agents.classical import CONTROLLER_NAMES, make_controller

    start = time.perf_counter()
    names = tuple(CONTROLLER_NAMES if names is None else names)
    scored = score({name: make_controller(name) for name in names}, suite_name)
    controllers = {
        name: {
            "family_iae": _family_iae(episodes),
            "mean_iae": float(np.mean([e["iae"] for e in episodes])),
            "episodes": episodes,
        }
        for name, episodes in scored.items()
    }
    families = list(dict.fromkeys(e["family"] for e in scored[names[0]]))
    best = {}
    for family in families:
        name = min(names, key=lambda n: controllers[n]["family_iae"][family])
        best[family] = {"controller": name, "iae": controllers[name]["family_iae"][family]}
    name = min(names, key=lambda n: controllers[n]["mean_iae"])
    best[MEAN] = {"controller": name, "iae": controllers[name]["mean_iae"]}
    return {
        "suite": suite_name,
        "cases": [case.name for case in suite(suite_name)],
        "controllers": controllers,
        "best": best,
        "wall_time_s": round(time.perf_counter() - start, 1),
    }


def _counts(episodes: Sequence[Mapping[str, Any]]) -> dict[str, int]:
    return {
        key: int(sum(bool(e[key]) for e in episodes))
        for key in ("limit_cycle", "limit_violation", "refused_switch")
    }


def _overshoot_excess(
    episodes: Sequence[Mapping[str, Any]], base: Sequence[Mapping[str, Any]]
) -> float:
    """The largest (overshoot - base's overshoot) over the step segments of the same episodes
    [percentage points]; -inf without step segments."""
    base_by = {(e["case"], e["seed"]): e["step_overshoot_pct"] for e in base}
    worst = -np.inf
    for e in episodes:
        for mine, theirs in zip(
            e["step_overshoot_pct"], base_by.get((e["case"], e["seed"]), []), strict=False
        ):
            if mine is not None and theirs is not None:
                worst = max(worst, mine - theirs)
    return float(worst)


def chosen_by_validation(results: Sequence[Mapping[str, Any]]) -> int | None:
    """The seed whose kept model ranks first by the key of its own selection (Eq. RL5″,
    :func:`agents.residual.validation.selection_key`: S, and the overshoot check where the run
    used it; the validation suite), among finished seeds; None when no seed was selected on the
    families."""
    from agents.residual.validation import selection_key

    scored = [
        (selection_key(r["selected"]), r["seed"])
        for r in results
        if r.get("status") == "finished"
        and isinstance(r.get("selected"), dict)
        and "ratios" in r["selected"]
    ]
    return min(scored)[1] if scored else None


def aggregate(
    results: Sequence[Mapping[str, Any]], reference: Mapping[str, Any], base: str = "drc-i"
) -> dict[str, Any]:
    """Per family of the suite, and for the mean over all its episodes (:data:`MEAN`): each
    finished seed's IAE / the best classical IAE, their IQM (E13) with a 95 % bootstrap interval
    (E14), the worst seed; and the checks of issue 14's floors against ``base`` (overshoot per
    step segment, limit cycles, limit violations, refused switches).

    Returns JSON values: ``rows`` (one per family, then :data:`MEAN`), ``seeds`` (per seed: its
    ratios, wall times, status and the base checks), ``chosen_seed``
    (:func:`chosen_by_validation`), ``floors``.
    """
    finished = [r for r in results if r.get("status") == "finished" and "family_iae" in r]
    base_episodes = reference["controllers"][base]["episodes"]
    base_counts = _counts(base_episodes)
    rows = []
    base_scores = reference["controllers"][base]
    for family, best in reference["best"].items():
        base_iae = base_scores["mean_iae"] if family == MEAN else base_scores["family_iae"][family]
        ratios = {
            r["seed"]: (r["mean_iae"] if family == MEAN else r["family_iae"][family]) / best["iae"]
            for r in finished
        }
        row: dict[str, Any] = {
            "family": family,
            "best_classical": best["controller"],
            "best_classical_iae": best["iae"],
            "base_ratio": base_iae / best["iae"],
            "ratios": {str(seed): ratio for seed, ratio in ratios.items()},
            "iqm": None,
            "ci": None,
            "worst_seed": None,
            "worst_ratio": None,
        }
        if ratios:
            values = list(ratios.values())
            worst = max(ratios, key=ratios.get)
            row.update(
                iqm=iqm(values),
                ci=list(bootstrap_interval(values)),
                worst_seed=worst,
                worst_ratio=ratios[worst],
            )
            floor = MEAN_FLOOR if family == MEAN else IQM_FLOOR
            row["meets_iqm_floor"] = row["iqm"] <= floor
            row["meets_worst_floor"] = (
                True if family == MEAN else row["worst_ratio"] <= (WORST_SEED_FLOOR)
            )
        rows.append(row)
    seeds = []
    for r in results:
        entry = {
            key: r.get(key)
            for key in ("seed", "status", "error", "wall_time_s", "train_wall_time_s")
        }
        entry["num_timesteps"] = r.get("num_timesteps")
        entry["curve"] = r.get("curve")
        entry["selection_score"] = (
            r["selected"]["ratios"]["worst"]
            if isinstance(r.get("selected"), dict) and "ratios" in r["selected"]
            else None
        )
        if r in finished:
            counts = _counts(r["episodes"])
            entry["counts"] = counts
            entry["overshoot_excess_pp"] = _overshoot_excess(r["episodes"], base_episodes)
            entry["meets_base_checks"] = bool(
                entry["overshoot_excess_pp"] <= OVERSHOOT_MARGIN_PCT
                and all(counts[k] <= base_counts[k] for k in counts)
            )
            if not np.isfinite(entry["overshoot_excess_pp"]):
                entry["overshoot_excess_pp"] = None
        seeds.append(entry)
    return {
        "suite": reference["suite"],
        "base": base,
        "validation_suite": validation_suite_of(results[0] if results else {}),
        "base_counts": base_counts,
        "rows": rows,
        "seeds": seeds,
        "chosen_seed": chosen_by_validation(results),
        "floors": {
            "iqm": IQM_FLOOR,
            "worst_seed": WORST_SEED_FLOOR,
            "mean_iqm": MEAN_FLOOR,
            "overshoot_margin_pp": OVERSHOOT_MARGIN_PCT,
        },
    }


def _fmt(value: Any, digits: int = 3) -> str:
    if value is None:
        return "—"
    if isinstance(value, bool):
        return "yes" if value else "**no**"
    if isinstance(value, float):
        return f"{value:.{digits}f}"
    return str(value)


def markdown(table: Mapping[str, Any]) -> str:
    """The aggregate as Markdown: the per-family table, then one line per seed."""
    lines = [
        f"Suite `{table['suite']}`; ratio = residual IAE / best classical IAE of the family "
        f"(IQM over seeds, Eq. E13; 95 % bootstrap CI, Eq. E14). Floors: IQM ≤ "
        f"{table['floors']['iqm']}, worst seed ≤ {table['floors']['worst_seed']}, mean over "
        f"all cases IQM ≤ {table['floors']['mean_iqm']}.",
        "",
        f"| family | best classical | its IAE [mNm s] | base `{table['base']}` alone | IQM "
        "| 95 % CI | worst seed (ratio) | per seed | IQM floor | worst floor |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for row in table["rows"]:
        ci = "—" if row["ci"] is None else f"[{row['ci'][0]:.3f}, {row['ci'][1]:.3f}]"
        worst = (
            "—" if row["worst_seed"] is None else f"{row['worst_seed']} ({row['worst_ratio']:.3f})"
        )
        per_seed = ", ".join(f"{s}: {v:.3f}" for s, v in row["ratios"].items()) or "—"
        lines.append(
            f"| {row['family']} | `{row['best_classical']}` "
            f"| {1e3 * row['best_classical_iae']:.2f} | {_fmt(row.get('base_ratio'))} "
            f"| {_fmt(row['iqm'])} | {ci} | {worst} | {per_seed} "
            f"| {_fmt(row.get('meets_iqm_floor'))} | {_fmt(row.get('meets_worst_floor'))} |"
        )
    lines += [
        "",
        f"Against the base `{table['base']}` (episodes with limit cycles, limit violations, "
        f"refused switches: {table['base_counts']}):",
        "",
        "| seed | status | decisions | selection S (validation) | train wall [min] "
        "| total wall [min] | overshoot − base, worst step [pp] | counts | base checks |",
        "|---|---|---|---|---|---|---|---|---|",
    ]
    for s in table["seeds"]:
        train_wall = s.get("train_wall_time_s")
        lines.append(
            f"| {s['seed']} | {s['status']} | {_fmt(s.get('num_timesteps'))} "
            f"| {_fmt(s.get('selection_score'))} "
            f"| {_fmt(None if train_wall is None else train_wall / 60, 1)} "
            f"| {_fmt(None if s.get('wall_time_s') is None else s['wall_time_s'] / 60, 1)} "
            f"| {_fmt(s.get('overshoot_excess_pp'), 2)} | {s.get('counts', '—')} "
            f"| {_fmt(s.get('meets_base_checks'))} |"
        )
    chosen = _fmt(table["chosen_seed"])
    lines += [
        "",
        f"Chosen by validation (the key of Eq. RL5″, S where unchecked): seed {chosen}.",
        "",
    ]
    return "\n".join(lines)


def plot(table: Mapping[str, Any], path: str | os.PathLike) -> None:
    """Per-family ratios: one dot per seed, the IQM as a bar with its 95 % interval, the floors
    as lines; written atomically."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dvsa_gym.files import atomic_write

    rows = table["rows"]
    figure, axes = plt.subplots(figsize=(max(6.0, 0.8 * len(rows) + 2.0), 4.0))
    x = np.arange(len(rows))
    for i, row in enumerate(rows):
        values = list(row["ratios"].values())
        if not values:
            continue
        axes.scatter(np.full(len(values), i), values, color="0.4", s=14, zorder=3)
        low, high = row["ci"]
        axes.errorbar(
            i,
            row["iqm"],
            yerr=[[row["iqm"] - low], [high - row["iqm"]]],
            fmt="o",
            color="tab:blue",
            capsize=4,
            zorder=4,
        )
    axes.scatter(
        x,
        [row.get("base_ratio", np.nan) for row in rows],
        marker="x",
        color="tab:orange",
        zorder=5,
        label=f"base {table['base']} alone",
    )
    axes.axhline(table["floors"]["iqm"], color="tab:green", lw=1, label="IQM floor")
    axes.axhline(table["floors"]["worst_seed"], color="tab:red", lw=1, ls="--", label="worst floor")
    axes.set_xticks(x, [row["family"] for row in rows], rotation=45, ha="right")
    axes.set_yscale("log")
    axes.set_ylabel("IAE / best classical IAE")
    axes.set_title(f"suite {table['suite']}: seeds (dots), their IQM and 95 % CI (blue)")
    axes.legend(loc="best", fontsize=8)
    figure.tight_layout()
    atomic_write(path, lambda temporary: figure.savefig(temporary, dpi=130))
    plt.close(figure)


CURVE_TAGS = ("validation/worst_iae_ratio", "validation/best_classical_iae_ratio")
"""TensorBoard scalars of :func:`validation_curve`: S of Eq. (RL5) and its mean-IAE term."""


def validation_curve(logdir: str | os.PathLike) -> list[list[float]]:
    """The learning curve of one seed from its TensorBoard folder: ``[decisions, S, mean IAE /
    best classical mean IAE]`` at every validation (:data:`CURVE_TAGS`), in order; empty when
    the folder holds no such scalars."""
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    points: dict[int, dict[str, float]] = {}
    for events in sorted(Path(logdir).glob("*/events.out.tfevents.*")):
        accumulator = EventAccumulator(str(events))
        accumulator.Reload()
        for tag in CURVE_TAGS:
            if tag in accumulator.Tags()["scalars"]:
                for point in accumulator.Scalars(tag):
                    points.setdefault(int(point.step), {})[tag] = float(point.value)
    return [
        [step, values[CURVE_TAGS[0]], values[CURVE_TAGS[1]]]
        for step, values in sorted(points.items())
        if all(tag in values for tag in CURVE_TAGS)
    ]


def plot_curves(table: Mapping[str, Any], path: str | os.PathLike) -> bool:
    """S of Eq. (RL5) and the mean-IAE ratio on the validation suite over decisions, one line
    per seed (``curves`` of the table's seeds); written atomically. False if no seed has one."""
    seeds = [s for s in table["seeds"] if s.get("curve")]
    if not seeds:
        return False
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from dvsa_gym.files import atomic_write

    figure, axes = plt.subplots(1, 2, figsize=(11.0, 3.8))
    for entry in seeds:
        curve = np.asarray(entry["curve"])
        for ax, column in zip(axes, (1, 2), strict=True):
            ax.plot(curve[:, 0], curve[:, column], "o-", ms=3, label=f"seed {entry['seed']}")
    suite_name = validation_suite_of(table)
    titles = (f"S, Eq. (RL5), on {suite_name}", f"mean IAE / best classical, {suite_name}")
    for ax, title in zip(axes, titles, strict=True):
        ax.axhline(1.0, color="gray", lw=1, ls="--")
        ax.set_title(title)
        ax.set_xlabel("agent decisions")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=8)
    figure.tight_layout()
    atomic_write(path, lambda temporary: figure.savefig(temporary, dpi=110))
    plt.close(figure)
    return True


def write_aggregate(table: Mapping[str, Any], folder: str | os.PathLike) -> dict[str, Path]:
    """``seeds.md``, ``seeds.json``, ``seeds.png`` and, when the seeds have learning curves,
    ``seeds-curves.png`` in ``folder``, each written atomically."""
    from dvsa_gym.files import atomic_write_text, write_json

    folder = Path(folder)
    paths = {
        "markdown": folder / "seeds.md",
        "json": folder / "seeds.json",
        "figure": folder / "seeds.png",
    }
    atomic_write_text(paths["markdown"], markdown(table))
    write_json(paths["json"], table)
    plot(table, paths["figure"])
    if plot_curves(table, folder / "seeds-curves.png"):
        paths["curves"] = folder / "seeds-curves.png"
    return paths
