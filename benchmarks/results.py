"""Regenerate docs/results.md: the paper's claims, the floors, the mismatch study, the benchmark
table with the learned policies, and the learning curves.

    python benchmarks/results.py            # ~25 min on the 2-core machine
    python benchmarks/results.py --quick    # 1 seed per case (smoke run, not for the docs)
    python benchmarks/results.py --learned-only   # after retraining: rerun the learned policies

``--learned-only`` reruns the paper suite (for the figures) and the learned policies on the
benchmark, and reuses the stored classical benchmark and mismatch records (the classical
controllers are deterministic for a given seed, so rerunning them reproduces the same records).

It runs the evaluator (agents/evaluation/) on the suites of agents/evaluation/suites.py, writes the
raw
records to docs/results/*.json (+ CSV), the figures to docs/figures/ and the text to
docs/results.md, every file atomically. Nothing in docs/results.md is typed by hand.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from agents import make_controller
from agents.evaluation import (
    evaluate,
    markdown_table,
    plot_application,
    plot_step_responses,
    write_records,
)
from agents.evaluation.suites import benchmark, mismatch, paper
from agents.residual import load_policy
from dvsa_gym.files import atomic_write_text

ROOT = Path(__file__).resolve().parents[1]
DOCS = ROOT / "docs"
FIGURES = DOCS / "figures"
RECORDS = DOCS / "results"
CLASSICAL = ("pid", "gs", "drc", "drc-i", "arc")
LEARNED = {"residual": ROOT / "models" / "residual", "pure-rl": ROOT / "models" / "pure-rl"}
COMMAND = "python benchmarks/results.py"
STEPS = tuple(f"step-{level}" for level in range(4))


def policies(names: Sequence[str]) -> dict[str, Any]:
    built: dict[str, Any] = {name: make_controller(name) for name in names if name in CLASSICAL}
    for name in names:
        if name in LEARNED and (LEARNED[name] / "model.zip").exists():
            built[name] = load_policy(LEARNED[name])
    return built


def select(records: Sequence[Mapping], **match: Any) -> list[Mapping]:
    return [r for r in records if all(r.get(k) == v for k, v in match.items())]


def metric(records: Sequence[Mapping], name: str) -> list[float]:
    return [r["metrics"][name] for r in records if r["metrics"][name] is not None]


def worst(values: Sequence[float]) -> float:
    return float(np.max(values)) if values else float("nan")


def mean(values: Sequence[float]) -> float:
    return float(np.mean(values)) if values else float("nan")


def settle_ms(records, policy, scenario) -> float:
    chosen = select(records, policy=policy, scenario=scenario)
    if any(r["metrics"]["settled"] is False for r in chosen):
        return float("inf")
    return worst(metric(chosen, "settling_time_s")) * 1e3


def overshoot(records, policy, scenario) -> float:
    return worst(metric(select(records, policy=policy, scenario=scenario), "overshoot_pct"))


def verdict(flag: bool) -> str:
    return "holds" if flag else "does not hold"


def claims_section(records: Sequence[Mapping]) -> str:
    gs0, pid0 = settle_ms(records, "gs", "step-0"), settle_ms(records, "pid", "step-0")
    pid_os = [overshoot(records, "pid", s) for s in STEPS[1:]]
    drc_os = max(overshoot(records, "drc", s) for s in STEPS)
    drc_settle = [settle_ms(records, "drc", s) for s in STEPS]
    gs_settle = [settle_ms(records, "gs", s) for s in STEPS]
    after_switch = {}
    for policy in CLASSICAL:
        segments = [
            seg
            for r in select(records, policy=policy, scenario="paper-application")
            for seg in r["metrics"]["segments"]
            if seg["kind"] == "step" and seg["t_start"] >= 6.9
        ]
        after_switch[policy] = (
            max((s["overshoot_pct"] or 0.0) for s in segments) if segments else float("nan"),
            max((s["steady_state_error"] or 0.0) for s in segments) if segments else float("nan"),
        )
    pid_after, gs_after = after_switch["pid"], after_switch["gs"]
    rows = [
        (
            "Gain scheduling settles faster than PID at the lowest level (0.215 s vs 0.455 s)",
            f"gs {gs0:.1f} ms, pid {pid0:.1f} ms",
            verdict(gs0 < pid0),
        ),
        (
            "PID overshoots 10-20 % at the other levels with fixed gains",
            "pid overshoot at levels 1-3: " + ", ".join(f"{v:.2f} %" for v in pid_os),
            verdict(min(pid_os) >= 10.0),
        ),
        ("DRC has no overshoot", f"worst DRC overshoot {drc_os:.2f} %", verdict(drc_os < 1.0)),
        (
            "DRC settles close to gain scheduling",
            "drc "
            + ", ".join(f"{v:.1f}" for v in drc_settle)
            + " ms; gs "
            + ", ".join(f"{v:.1f}" for v in gs_settle)
            + " ms (levels 0-3)",
            verdict(all(d <= 2.0 * g + 5.0 for d, g in zip(drc_settle, gs_settle, strict=True))),
        ),
        (
            "Application: PID shows steady-state error and overshoot after the switch",
            f"after 7 s, pid: overshoot {pid_after[0]:.2f} %, e_ss {pid_after[1] * 1e3:.1f} mNm; "
            f"gs: {gs_after[0]:.2f} %, {gs_after[1] * 1e3:.1f} mNm",
            # "significant": at least 1 % overshoot and a steady-state error of 1 % of 5 Nm
            verdict(pid_after[0] >= 1.0 and pid_after[1] >= 0.05),
        ),
    ]
    lines = ["| paper's claim | our measurement | verdict |", "|---|---|---|"]
    lines += [f"| {a} | {b} | {c} |" for a, b, c in rows]
    return "\n".join(lines)


def floors_section(records: Sequence[Mapping]) -> str:
    lines = [
        "| controller | floor | worst settling [ms] | worst overshoot [%] | peak motor torque "
        "[Nm] | verdict |",
        "|---|---|---|---|---|---|",
    ]
    for policy, settle_floor, os_floor, strict in (
        ("drc", 50, 1.0, True),
        ("drc-i", 50, 1.0, True),
        ("gs", 20, 2.0, False),
        ("arc", 10, 1.0, True),
    ):
        s = max(settle_ms(records, policy, x) for x in STEPS)
        o = max(overshoot(records, policy, x) for x in STEPS)
        peaks = [
            v
            for x in STEPS
            for v in metric(select(records, policy=policy, scenario=x), "motor_torque_peak_nm")
        ]
        u = worst(peaks)
        ok = s <= settle_floor and (o < os_floor if strict else o <= os_floor) and u < 0.5
        floor = f"settle <= {settle_floor} ms, OS {'<' if strict else '<='} {os_floor:g} %, u < 0.5"
        lines.append(f"| {policy} | {floor} | {s:.1f} | {o:.2f} | {u:.3f} | {verdict(ok)} |")
    return "\n".join(lines)


def mismatch_section(records: Sequence[Mapping]) -> str:
    lines = [
        "| controller | worst overshoot [%] | worst final error [% of 1 Nm] | no limit violation "
        "| floor: OS <= 5 %, final error <= 2 % |",
        "|---|---|---|---|---|",
    ]
    for policy in ("drc", "drc-i", "arc"):
        mine = select(records, policy=policy)
        if not mine:  # stored records from before the policy existed (--learned-only)
            continue
        os_ = worst(metric(mine, "overshoot_pct"))
        final = worst(metric(mine, "steady_state_error")) * 100.0
        stable = not any(r["metrics"]["limit_violation"] for r in mine)
        ok = stable and os_ <= 5.0 and final <= 2.0
        lines.append(f"| {policy} | {os_:.2f} | {final:.2f} | {stable} | {verdict(ok)} |")
    return "\n".join(lines)


def residual_section(records: Sequence[Mapping], base: str) -> str:
    if not select(records, policy="residual"):
        return "No trained model at models/residual: run `python train.py` first."
    families = sorted({r["family"] for r in records})

    def iae(policy: str, family: str | None = None) -> float:
        match = {"policy": policy} if family is None else {"policy": policy, "family": family}
        return mean(metric(select(records, **match), "iae_nms"))

    def count(policy: str, key: str) -> int:
        return sum(bool(r["metrics"][key]) for r in select(records, policy=policy))

    best = min(CLASSICAL, key=iae)
    r_iae, b_iae, c_iae = iae("residual"), iae(base), iae(best)
    ratios = [(f, iae("residual", f) / iae(base, f)) for f in families]
    r_os = worst(metric(select(records, policy="residual"), "overshoot_pct"))
    b_os = worst(metric(select(records, policy=base), "overshoot_pct"))
    lines = [
        f"Base controller: `{base}`; best classical controller by mean IAE here: `{best}`.",
        "",
        "| floor | measured | verdict |",
        "|---|---|---|",
        f"| mean IAE <= 0.7 x base | residual {r_iae * 1e3:.2f} vs base {b_iae * 1e3:.2f} mNm s "
        f"(ratio {r_iae / b_iae:.3f}) | {verdict(r_iae <= 0.7 * b_iae)} |",
        f"| mean IAE <= best classical | residual {r_iae * 1e3:.2f} vs {best} "
        f"{c_iae * 1e3:.2f} mNm s | {verdict(r_iae <= c_iae)} |",
        "| no family worse than base by > 5 % | "
        + ", ".join(f"{f} {ratio:.3f}" for f, ratio in ratios)
        + f" | {verdict(all(ratio <= 1.05 for _, ratio in ratios))} |",
        f"| overshoot <= base + 1 pp | worst {r_os:.2f} % vs {b_os:.2f} % | "
        f"{verdict(r_os <= b_os + 1.0)} |",
    ]
    for key in ("limit_violation", "refused_switch"):
        mine, theirs = count("residual", key), count(base, key)
        lines.append(
            f"| {key.replace('_', ' ')}s <= base | {mine} vs {theirs} | {verdict(mine <= theirs)} |"
        )
    if best != base:
        against_best = ", ".join(f"{f} {iae('residual', f) / iae(best, f):.3f}" for f in families)
        lines += [
            "",
            f"For context, residual / `{best}` (the best classical controller) mean IAE: "
            f"{r_iae / c_iae:.3f} overall; per family {against_best}.",
        ]
    return "\n".join(lines)


def learning_curves(path: Path) -> str:
    """Plot the validation reward and IAE (random episodes) and Eq. (RL5)'s S (suite
    ``validation``) from the TensorBoard logs of the shipped models."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from tensorboard.backend.event_processing.event_accumulator import EventAccumulator

    tags = ("eval/mean_reward", "eval/iae_Nms", "validation/worst_iae_ratio")
    fig, axes = plt.subplots(1, len(tags), figsize=(15, 3.5))
    notes = []
    for label, folder in LEARNED.items():
        config_file = folder / "config.json"
        if not config_file.exists():
            continue
        config = json.loads(config_file.read_text())
        logdir = ROOT / config["options"]["logdir"]
        events = sorted(logdir.glob(f"{config['run_name']}*/events*"))
        if events:
            acc = EventAccumulator(str(events[-1]))
            acc.Reload()
            for ax, tag in zip(axes, tags, strict=True):
                if tag in acc.Tags()["scalars"]:
                    points = acc.Scalars(tag)
                    ax.plot([p.step for p in points], [p.value for p in points], "o-", label=label)
                    ax.set_title(tag)
                    ax.set_xlabel("agent decisions")
        selected = config.get("selected")
        kept = ""
        if selected and selected.get("overshoot_margin_pp") is not None:
            kept = (
                f"; kept: the model at {selected['decisions']:,} decisions by Eq. (RL5″), "
                f"S = {selected['ratios']['worst']:.3f}, worst validation step segment "
                f"{selected['overshoot_excess_pp']:+.2f} pp over the base's overshoot (margin "
                f"{selected['overshoot_margin_pp']:g} pp)"
            )
        elif selected:
            kept = (
                f"; kept: the model at {selected['decisions']:,} decisions, "
                f"Eq. (RL5) S = {selected['ratios']['worst']:.3f}"
            )
        if config.get("reselected"):
            kept += f", re-selected from `{config['reselected']['from']}`"
        notes.append(
            f"`{label}`: {config.get('num_timesteps', 0):,} decisions in "
            f"{config.get('wall_time_s', float('nan')) / 60:.1f} min wall time "
            f"({config.get('status')}), `{config.get('command')}`{kept}"
        )
    axes[-1].set_yscale("log")  # S spans 1 (the residual) to hundreds (pure RL)
    axes[-1].axhline(1.0, color="gray", linestyle="--", linewidth=1)  # S < 1: beats the classics
    for ax in axes:
        ax.grid(alpha=0.3)
        if ax.lines:
            ax.legend()
    fig.tight_layout()
    tmp = path.with_name(f".{path.stem}.tmp.png")
    fig.savefig(tmp, dpi=90)
    tmp.replace(path)
    plt.close(fig)
    return "\n".join(f"- {n}" for n in notes)


def seeds_section() -> str:
    """The stored five-seed sections of the page, one per base (docs/results/seeds-*.md,
    written by ``benchmarks/seeds.py --docs``, which this script does not rerun)."""
    return "".join("\n" + p.read_text(encoding="utf-8") for p in sorted(RECORDS.glob("seeds-*.md")))


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--quick", action="store_true", help="one seed per case (smoke run)")
    parser.add_argument(
        "--reuse",
        action="store_true",
        help="rebuild docs/results.md from the records in docs/results/ without rerunning",
    )
    parser.add_argument(
        "--learned-only",
        action="store_true",
        help="rerun only the learned policies on the benchmark (reuse the classical records)",
    )
    args = parser.parse_args()
    if args.reuse and args.learned_only:
        parser.error("--reuse and --learned-only exclude each other")
    FIGURES.mkdir(parents=True, exist_ok=True)
    RECORDS.mkdir(parents=True, exist_ok=True)
    start = time.time()

    def shrink(cases):
        return tuple(c.replace(seeds=c.seeds[:1]) for c in cases) if args.quick else cases

    if args.reuse:
        paper_records, mismatch_records, bench_records = (
            json.loads((RECORDS / f"{name}.json").read_text())
            for name in ("paper", "mismatch", "benchmark")
        )
    else:
        everyone = policies([*CLASSICAL, *LEARNED])
        paper_records, paper_traces, _ = evaluate(everyone, shrink(paper()), show_progress=True)
        write_records(paper_records, RECORDS / "paper.json")
        plot_step_responses(paper_traces, FIGURES / "fig7_step_responses.png")
        plot_application(paper_traces, FIGURES / "fig8_paper_application.png")

        if args.learned_only:
            mismatch_records = json.loads((RECORDS / "mismatch.json").read_text())
            stored = json.loads((RECORDS / "benchmark.json").read_text())
            classical = [r for r in stored if r["policy"] in CLASSICAL]
            learned = {k: v for k, v in everyone.items() if k not in CLASSICAL}
            fresh, _, _ = evaluate(learned, shrink(benchmark()), show_progress=True, keep={})
            bench_records = classical + list(fresh)
        else:
            step_mismatch = tuple(c for c in mismatch() if c.scenario != "paper-application")
            mismatch_records, _, _ = evaluate(
                policies(["drc", "drc-i", "arc"]),
                shrink(step_mismatch),
                show_progress=True,
                keep={},
            )
            write_records(mismatch_records, RECORDS / "mismatch.json")
            bench_records, _, _ = evaluate(
                everyone, shrink(benchmark()), show_progress=True, keep={}
            )
        write_records(bench_records, RECORDS / "benchmark.json")

    config_file = LEARNED["residual"] / "config.json"
    base = json.loads(config_file.read_text())["residual"]["base"] if config_file.exists() else "gs"
    curves = learning_curves(FIGURES / "learning_curve.png")
    minutes = (time.time() - start) / 60
    run_file = RECORDS / "run.json"
    if args.reuse or args.learned_only:
        minutes = json.loads(run_file.read_text())["minutes"] if run_file.exists() else minutes
    else:
        atomic_write_text(run_file, json.dumps({"minutes": round(minutes, 1)}) + "\n")
    text = f"""# Results

Regenerate everything on this page with `{COMMAND}` ({minutes:.0f} min on
{platform.machine()}, 2 cores; `--reuse` rebuilds the page from the stored records).
Raw records (one per episode, metric names as in
`docs/metrics.md`) are in `docs/results/*.json` and `.csv`. All controllers get the nominal
parameters; the plant may differ (mismatch cases). Control rate 10 kHz.

## The paper's claims (suite `paper`: Fig. 7 steps at every level and Fig. 8, ideal)

{claims_section(paper_records)}

![Fig. 7](figures/fig7_step_responses.png)

![Fig. 8](figures/fig8_paper_application.png)

### Beating the paper: floors on the nominal model (1 Nm step, all four levels)

The paper reports 0.215 s (gain scheduling) and 0.455 s (PID) settling at the lowest level.

{floors_section(paper_records)}

Per case:

{markdown_table(paper_records, by=("case",))}

## Robustness of DRC by design: single-parameter mismatch

J_m, J_l, B_m or B_l of the plant times 0.7 or 1.3, one at a time, at every level (1 Nm steps,
ideal sensors; the controller keeps the nominal model). `drc` is the paper's DRC as specified
(Eqs. 9-19, no integral action); `drc-i` adds integral action on the torque error, a deviation
from the paper (docs/controllers.md).

{mismatch_section(mismatch_records)}

{markdown_table(mismatch_records, by=("plant",))}

The stiffness K is different: the torque is measured as nominal K x measured deflection
(docs/model.md, M10), so a K error becomes the same relative torque error for every controller,
learned ones included; it is not part of the mismatch study.

## Benchmark and robustness (suite `benchmark`, realistic non-idealities)

Every step level, Fig. 8, the disturbance and contact variants, and ±30 % randomized J_m, J_l,
B_m, B_l (8 draws per level), 4 noise seeds per nominal case; mean / worst per family.

{markdown_table(bench_records, by=("family",))}

### The learned residual policy against its floors

{residual_section(bench_records, base)}

`residual` is `models/residual`: base `arc`, `python train.py`'s defaults (the envelope,
docs/envelope.md), the seed of five that `validation-envelope` chose (its run: "Learning
curves" below). `pure-rl` is the earlier
release's `python train.py --base none --out models/pure-rl` (`random` scenarios, the `training`
preset, 4M decisions): no base controller.

### Learning curves

![learning curve](figures/learning_curve.png)

{curves}
{seeds_section()}"""
    atomic_write_text(DOCS / "results.md", text)
    print(f"wrote docs/results.md in {minutes:.1f} min")


if __name__ == "__main__":
    main()
