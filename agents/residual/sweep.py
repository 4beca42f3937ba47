"""Seeds and sweeps of the residual policy, run on Ray (docs/distributed.md).

A sweep is a grid of train.py options (each point of the grid a *group*) times a list of
training seeds; every (group, seed) is one trial, :func:`agents.residual.seeds.train_seed`, run
as a Ray task by :mod:`agents.residual.ray_runner`. Each group is aggregated as the five-seed
protocol is (:func:`agents.residual.seeds.aggregate`: per family the IQM over seeds of IAE /
best classical IAE, its 95 % bootstrap interval, the worst seed) into its own ``seeds.md``,
``seeds.json`` and ``seeds.png``; a sweep of several groups adds ``sweep.md`` and
``sweep.json``, one line per group. A ``search`` runs Ray Tune instead
(:func:`agents.residual.ray_runner.tune_search`).

The sweep file (JSON), every key optional::

    {
      "seeds": [0, 1, 2, 3, 4],             # training seeds of every group
      "suite": "test",                      # the suite each kept model is scored on
      "train": {"timesteps": 600000},       # train.py options shared by every trial
      "grid": {"residual_scale": [0.1, 0.2], "base": ["drc-i", "gs"]},   # one group per point
      "search": {                           # instead of the grid: a Ray Tune search
        "algorithm": "basic",               # or optuna, hyperopt, bayesopt, ... (their package)
        "num_samples": 8,
        "space": {"residual_scale": {"loguniform": [0.05, 0.5]},
                  "base": {"choice": ["drc-i", "gs"]}}
      },
      "cpus_per_trial": 1, "retries": 0
    }
"""

from __future__ import annotations

import itertools
import json
import os
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from agents.residual.config import yardstick_base

SWEEP_KEYS = ("seeds", "suite", "train", "grid", "search", "cpus_per_trial", "retries")
SEARCH_KEYS = ("algorithm", "num_samples", "space", "max_concurrent", "seed")


def load_sweep(path: str | os.PathLike, allowed_options: Sequence[str]) -> dict[str, Any]:
    """A sweep file, checked: unknown keys, non-list grid values and options train.py does
    not have are refused with the key and what is allowed (:class:`ValueError`)."""
    path = Path(path)
    try:
        sweep = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, json.JSONDecodeError) as error:
        raise ValueError(f"sweep file {path}: {error}") from None
    if not isinstance(sweep, dict):
        raise ValueError(f"sweep file {path}: expected a JSON object, got {type(sweep).__name__}")
    unknown = set(sweep) - set(SWEEP_KEYS)
    if unknown:
        raise ValueError(f"sweep file {path}: unknown keys {sorted(unknown)}; allowed {SWEEP_KEYS}")
    for section in ("train", "grid"):
        bad = set(sweep.get(section, {})) - set(allowed_options)
        if bad:
            raise ValueError(
                f"sweep file {path}: {section} has options train.py does not know "
                f"{sorted(bad)}; allowed {sorted(allowed_options)}"
            )
    for key, values in sweep.get("grid", {}).items():
        if not isinstance(values, list) or not values:
            raise ValueError(
                f"sweep file {path}: grid.{key} must be a non-empty list, got {values!r}"
            )
    search = sweep.get("search")
    if search is not None:
        if sweep.get("grid"):
            raise ValueError(f"sweep file {path}: give either grid or search, not both")
        unknown = set(search) - set(SEARCH_KEYS)
        if unknown:
            raise ValueError(
                f"sweep file {path}: search has unknown keys {sorted(unknown)}; "
                f"allowed {SEARCH_KEYS}"
            )
        bad = set(search.get("space", {})) - set(allowed_options)
        if bad or not search.get("space"):
            raise ValueError(
                f"sweep file {path}: search.space must map train.py options to Tune domains; "
                f"unknown {sorted(bad)}, allowed {sorted(allowed_options)}"
            )
    return sweep


def expand_grid(grid: Mapping[str, Sequence[Any]]) -> list[dict[str, Any]]:
    """Every point of the grid (the Cartesian product, first key slowest); ``[{}]`` for none."""
    keys = list(grid)
    return [dict(zip(keys, values, strict=True)) for values in itertools.product(*grid.values())]


def group_name(point: Mapping[str, Any]) -> str:
    """A folder name for a grid point: ``residual_scale=0.1,base=gs``; ``""`` for no grid."""
    return ",".join(f"{key}={value}" for key, value in point.items())


def run_seeds(
    base: Mapping[str, Any],
    seeds: Sequence[int],
    out: str | os.PathLike,
    suite: str,
    command: str,
    grid: Mapping[str, Sequence[Any]] | None = None,
    address: str | None = None,
    num_cpus: int | None = None,
    cpus_per_trial: int = 1,
    retries: int = 0,
) -> int:
    """Every (grid point, seed) on Ray, then the per-group aggregate; returns 0 when every
    trial finished, 1 when one did not (it is reported in its group's table).

    Args:
        base: train.py's parsed options (``train.parse_args``).
        seeds: training seeds of every group.
        out: the sweep's folder: without a grid the layout of benchmarks/seeds.py
            (``seed-<s>/``, ``runs/seed-<s>/``, ``reference.json``, ``seeds.md|json|png``);
            with one, the same inside ``<out>/<group>/``, and ``sweep.md``, ``sweep.json``.
        suite: the suite each kept model is scored on.
        command: the command line, recorded in each config.json and table.
        grid: train.py option -> values (see :func:`expand_grid`).
        address: a Ray cluster (default ``RAY_ADDRESS``, else a local instance).
        num_cpus: CPUs of a local instance (default every core).
        cpus_per_trial: CPUs each trial declares.
        retries: reruns of a trial whose worker died.
    """
    from agents.classical import CONTROLLER_NAMES
    from agents.residual import ray_runner
    from agents.residual.seeds import (
        aggregate,
        classical_reference,
        seed_options,
        validation_scores,
        write_aggregate,
    )
    from dvsa_gym.files import write_json

    out = Path(out).resolve()
    start = time.perf_counter()
    points = expand_grid(grid or {})
    groups = [(point, out / group_name(point) if point else out) for point in points]
    joined = ray_runner.connect(address, num_cpus=num_cpus, cpus_per_trial=cpus_per_trial)
    where = joined["address"] or "a local Ray instance"
    print(f"Ray: {where}, {joined['nodes']} node(s), {joined['cpus']} CPUs ({joined['init_s']} s)")
    try:
        trials = []
        for point, folder in groups:
            options = {**dict(base), **point}
            options["given"] = sorted({*options.get("given", ()), *point})
            if options["selection"] == "families":  # Eq. RL5's yardstick, once per group
                path = folder / "validation_reference.json"
                if not path.is_file():
                    scores = ray_runner.map_tasks(
                        validation_scores,
                        [(options, name) for name in CONTROLLER_NAMES],
                        cpus_per_trial,
                    )
                    write_json(path, dict(zip(CONTROLLER_NAMES, scores, strict=True)))
                options["validation_reference"] = str(path)
            trials += [(folder, seed_options(options, s, folder, suite, command)) for s in seeds]
        folder_of = {t["out"]: folder for folder, t in trials}
        batch = ray_runner.TrialBatch(
            [t for _, t in trials], cpus_per_trial=cpus_per_trial, retries=retries
        )
        print(f"{len(trials)} trial(s) on Ray; logs in <folder>/seed-*/train.log")
        reference = classical_reference(suite)  # meanwhile, in this process
        for _, folder in groups:
            write_json(folder / "reference.json", reference)
        print(f"classical reference on {suite!r}: {reference['wall_time_s']:.0f} s")
        results: dict[Path, list[dict[str, Any]]] = {folder: [] for _, folder in groups}
        for options, result in batch:
            Path(result["out"]).mkdir(parents=True, exist_ok=True)
            write_json(Path(result["out"]) / "result.json", result)
            results[folder_of[options["out"]]].append(result)
            wall = result.get("wall_time_s")
            print(
                f"{Path(result['out']).relative_to(out)}: {result['status']}"
                + ("" if wall is None else f" in {wall / 60:.1f} min")
                + (f" ({result['error']})" if result.get("error") else "")
            )
    finally:
        ray_runner.shutdown()
    wall = time.perf_counter() - start
    print(f"all trials in {wall / 60:.1f} min")
    summary = []
    for point, folder in groups:
        group = sorted(results[folder], key=lambda r: r["seed"])
        table = aggregate(group, reference, base=yardstick_base({**dict(base), **point}["base"]))
        table["command"] = command
        table["group"] = point
        paths = write_aggregate(table, folder)
        print(paths["markdown"].read_text(encoding="utf-8"))
        print("written: " + ", ".join(str(p) for p in paths.values()))
        summary.append({"group": point, "folder": str(folder), "table": table})
    if grid:
        write_sweep_summary(summary, out, command, wall)
    every = [r for rs in results.values() for r in rs]
    return 0 if every and all(r["status"] == "finished" for r in every) else 1


def write_sweep_summary(
    summary: Sequence[Mapping[str, Any]], out: Path, command: str, wall_s: float
) -> None:
    """``sweep.md`` and ``sweep.json``: per group its IQM (95 % CI) and worst seed on the mean
    over all cases and on each family, and how many of its seeds finished."""
    from agents.residual.seeds import MEAN
    from dvsa_gym.files import atomic_write_text, write_json

    lines = [
        f"`{command}` ({wall_s / 60:.1f} min). IQM over seeds of IAE / best classical IAE "
        "(Eq. E13), its 95 % CI (E14) and the worst seed; per group its own table in "
        "`<group>/seeds.md`.",
        "",
        "| group | seeds finished | all cases: IQM [95 % CI] | worst seed | family IQMs |",
        "|---|---|---|---|---|",
    ]
    for entry in summary:
        table = entry["table"]
        rows = {row["family"]: row for row in table["rows"]}
        mean = rows.get(MEAN, {})
        finished = sum(s["status"] == "finished" for s in table["seeds"])
        iqm = (
            "—"
            if mean.get("iqm") is None
            else (f"{mean['iqm']:.3f} [{mean['ci'][0]:.3f}, {mean['ci'][1]:.3f}]")
        )
        worst = (
            "—"
            if mean.get("worst_seed") is None
            else (f"{mean['worst_seed']} ({mean['worst_ratio']:.3f})")
        )
        families = (
            ", ".join(
                f"{f}: {r['iqm']:.3f}"
                for f, r in rows.items()
                if f != MEAN and r["iqm"] is not None
            )
            or "—"
        )
        lines.append(
            f"| `{group_name(entry['group']) or 'default'}` | {finished}/{len(table['seeds'])} "
            f"| {iqm} | {worst} | {families} |"
        )
    atomic_write_text(out / "sweep.md", "\n".join(lines) + "\n")
    write_json(out / "sweep.json", {"command": command, "wall_time_s": wall_s, "groups": summary})
    print("\n".join(lines))


def run_search(
    base: Mapping[str, Any],
    search: Mapping[str, Any],
    out: str | os.PathLike,
    suite: str,
    command: str,
    address: str | None = None,
    num_cpus: int | None = None,
    cpus_per_trial: int = 1,
    retries: int = 0,
) -> int:
    """A Ray Tune search (the sweep file's ``search``): one trial per sampled point, trained
    with ``search.seed`` (default ``base["seed"]``) into ``<out>/trials/<trial>/`` (TensorBoard
    in ``<out>/runs/<trial>/``), ranked by the validation selection score S (Eq. RL5); the
    kept models are also scored on ``suite``. Writes ``search.md`` and ``search.json``; returns
    0 when every trial finished. Re-run the best points over seeds with a grid."""
    from agents.residual import ray_runner
    from dvsa_gym.files import atomic_write_text, write_json

    if base["selection"] != "families":
        raise ValueError(
            "search ranks trials by the validation selection score S: it needs "
            f"selection 'families', got {base['selection']!r}"
        )
    out = Path(out).resolve()
    seed = int(search.get("seed", base["seed"]))

    def options_of(config: dict[str, Any], trial_id: str) -> dict[str, Any]:
        options = dict(config)
        options.update(
            seed=seed,
            out=str(out / "trials" / trial_id),
            logdir=str(out / "runs" / trial_id),
            suite=suite,
            command=f"{command} [trial {trial_id}]",
        )
        options["given"] = sorted({*options.get("given", ()), *search["space"], "seed"})
        return options

    start = time.perf_counter()
    joined = ray_runner.connect(address, num_cpus=num_cpus, cpus_per_trial=cpus_per_trial)
    print(f"Ray: {joined['address'] or 'a local Ray instance'}, {joined['cpus']} CPUs")
    try:
        results = ray_runner.tune_search(
            base,
            search["space"],
            options_of,
            storage=out / "tune",
            algorithm=search.get("algorithm", "basic"),
            num_samples=int(search.get("num_samples", 8)),
            max_concurrent=search.get("max_concurrent"),
            cpus_per_trial=cpus_per_trial,
            retries=retries,
        )
    finally:
        ray_runner.shutdown()
    wall = time.perf_counter() - start

    def score(r: Mapping[str, Any]) -> float:
        selected = r.get("selected") if isinstance(r.get("selected"), dict) else {}
        value = (selected.get("ratios") or {}).get("worst")
        return float("inf") if value is None else float(value)

    results.sort(key=score)
    lines = [
        f"`{command}` ({wall / 60:.1f} min), Ray Tune `{search.get('algorithm', 'basic')}`, "
        f"seed {seed}; ranked by the validation selection score S (Eq. RL5, lower is better).",
        "",
        f"| trial | params | status | S (validation) | mean IAE on `{suite}` [mNm s] |",
        "|---|---|---|---|---|",
    ]
    for r in results:
        mean = r.get("mean_iae")
        lines.append(
            f"| {r.get('trial_id')} | `{json.dumps(r.get('params'))}` | {r.get('status')} "
            f"| {score(r):.3f} | {'—' if mean is None else f'{1e3 * mean:.2f}'} |"
        )
    atomic_write_text(out / "search.md", "\n".join(lines) + "\n")
    write_json(out / "search.json", {"command": command, "wall_time_s": wall, "trials": results})
    print("\n".join(lines))
    return 0 if results and all(r.get("status") == "finished" for r in results) else 1
