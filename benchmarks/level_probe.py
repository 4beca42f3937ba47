"""Ramps and step reversals at every stiffness level, drawn afresh: a learned model against
``arc`` on cases that no suite holds (docs/envelope.md, "Validation at every level").

Usage::

    python benchmarks/level_probe.py models/residual                   # the draw of seed 4242
    python benchmarks/level_probe.py models/residual --draw-seed 4343  # another draw
    python benchmarks/level_probe.py MODEL [MODEL ...] --json out.json

For each level 0-3, ``--per-level`` (default 4) cases of each kind, 1 s long, drawn with
``--draw-seed``:

- ``ramp``: a ramp from 0 to v (|v| uniform in [1, 4.5] Nm, either sign) over d (uniform in
  [0.2, 0.6] s), a 0.15 s hold, then a ramp to w (uniform in [-2, 2] Nm) over 0.15-0.3 s;
- ``step-reversal``: a step to a (|a| uniform in [0.5, 4] Nm, either sign) at 0, then to b of
  the other sign (|b| uniform in [0.5, 4] Nm) at 0.5 s.

``--trace CASE [CASE ...]`` instead prints, for the named cases (first noise seed), the mean |e|
and the mean e [mNm] of ``arc`` and of each model in time windows, and the mean difference of
their motor commands u [mNm]: where a model loses, whether it is a bias or a zero-mean chatter.

Every case runs with realistic sensors on noise seeds 5000 and 5001 (no suite uses 5000-5999).
Printed per model: for each (kind, level), the mean over its cases of IAE(model) / IAE(arc)
(each case's IAE the mean of its two episodes), and the per-case ratios. ``--json`` writes the
same numbers (atomically). Torch runs on one thread (README, "Speed").
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # agents, dvsa_gym

from agents.evaluation import evaluate  # noqa: E402
from agents.evaluation.suites import EvalCase  # noqa: E402
from agents.policies import load_policies  # noqa: E402
from dvsa_gym.files import write_json  # noqa: E402
from dvsa_gym.scenarios import ReferenceSegment, Scenario  # noqa: E402

NOISE_SEEDS = (5000, 5001)
"""Noise seeds of every probe case (no suite uses 5000-5999)."""
KINDS = ("ramp", "step-reversal")


def probe_cases(draw_seed: int, per_level: int = 4, levels: int = 4) -> list[EvalCase]:
    """The probe's cases (module docstring), in the order (level, index, kind)."""
    rng = np.random.default_rng(draw_seed)
    step, ramp = ReferenceSegment.step, ReferenceSegment.ramp
    cases = []
    for level in range(levels):
        for k in range(per_level):
            v = float(rng.uniform(1.0, 4.5) * rng.choice([-1, 1]))
            d = float(rng.uniform(0.2, 0.6))
            w = float(rng.uniform(-1, 1) * 2.0)
            back = ramp(d + 0.15, w, float(rng.uniform(0.15, 0.3)))
            reference = (ramp(0.0, v, d), back)
            a = float(rng.uniform(0.5, 4.0) * rng.choice([-1, 1]))
            b = float(-np.sign(a) * rng.uniform(0.5, 4.0))
            for kind, segments, text in (
                ("ramp", reference, f"ramp to {v:.2f} Nm in {d:.2f} s, then to {w:.2f} Nm"),
                ("step-reversal", (step(0.0, a), step(0.5, b)), f"{a:.2f} Nm, then {b:.2f} Nm"),
            ):
                name = f"probe-{kind}-{level}-{k}"
                scenario = Scenario(
                    name=name,
                    duration=1.0,
                    reference=segments,
                    description=f"{text} at level {level}",
                    initial_level=level,
                )
                cases.append(EvalCase(name=name, scenario=scenario, family=kind, seeds=NOISE_SEEDS))
    return cases


def probe(models: list[str], draw_seed: int, per_level: int = 4) -> dict[str, object]:
    """Every model and ``arc`` on the probe's cases: model -> (kind, level) -> ratios."""
    cases = probe_cases(draw_seed, per_level)
    labels = [f"model-{i}" for i in range(len(models))]
    policies = load_policies([("arc", "arc"), *zip(labels, models, strict=True)])
    records, _, _ = evaluate(policies, cases, show_progress=False, keep={})
    iae: dict[tuple[str, str], list[float]] = {}
    for record in records:
        iae.setdefault((record["case"], record["policy"]), []).append(record["metrics"]["iae_nms"])
    out: dict[str, object] = {
        "draw_seed": draw_seed,
        "noise_seeds": list(NOISE_SEEDS),
        "models": {},
    }
    for label, model in zip(labels, models, strict=True):
        table: dict[str, dict[str, object]] = {}
        for case in cases:
            ratio = float(np.mean(iae[(case.name, label)]) / np.mean(iae[(case.name, "arc")]))
            level = case.name.rsplit("-", 2)[-2]
            row = table.setdefault(f"{case.family} level {level}", {"cases": {}})
            row["cases"][case.name] = ratio
        for row in table.values():
            row["mean"] = float(np.mean(list(row["cases"].values())))
        every = [r for row in table.values() for r in row["cases"].values()]
        out["models"][model] = {"rows": table, "mean": float(np.mean(every))}
    return out


TRACE_WINDOWS = ((0.0, 0.05), (0.05, 0.2), (0.2, 0.4), (0.4, 0.6), (0.6, 0.8), (0.8, 1.0))
"""Time windows [s] of ``--trace``."""


def trace(models: list[str], draw_seed: int, names: list[str], per_level: int = 4) -> None:
    """Print the ``--trace`` table (module docstring) of the probe cases ``names``."""
    every = {c.name: c for c in probe_cases(draw_seed, per_level)}
    unknown = [n for n in names if n not in every]
    if unknown:
        raise ValueError(f"--trace: unknown case(s) {unknown}; choose from {sorted(every)}")
    cases = [every[n] for n in names]
    labels = [f"model-{i}" for i in range(len(models))]
    policies = load_policies([("arc", "arc"), *zip(labels, models, strict=True)])
    _, traces, _ = evaluate(policies, cases, show_progress=False, keep={n: n for n in names})
    for case in cases:
        print(f"{case.name}: {case.scenario.description}")
        base = traces[case.name]["arc"]
        for label, model in zip(labels, models, strict=True):
            ours = traces[case.name][label]
            print(f"  {model}")
            for lo, hi in TRACE_WINDOWS:
                m = (base.time >= lo) & (base.time < hi)
                e_base = (base.torque - base.torque_ref)[m] * 1e3
                e_ours = (ours.torque - ours.torque_ref)[m] * 1e3
                du = (ours.motor_torque - base.motor_torque)[m].mean() * 1e3
                print(
                    f"    [{lo:.2f}, {hi:.2f}) s  |e| arc {np.abs(e_base).mean():6.2f}"
                    f" model {np.abs(e_ours).mean():6.2f}   e arc {e_base.mean():6.2f}"
                    f" model {e_ours.mean():6.2f}   u - u_arc {du:6.2f} mNm"
                )


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("models", nargs="+", help="model folders or files (train.py's out)")
    parser.add_argument("--draw-seed", type=int, default=4242, help="seed of the cases' draw")
    parser.add_argument("--per-level", type=int, default=4, help="cases per kind and level")
    parser.add_argument("--json", metavar="PATH", help="also write the numbers as JSON")
    parser.add_argument("--trace", nargs="+", metavar="CASE", help="time windows of these cases")
    args = parser.parse_args()
    if args.per_level < 1:
        parser.error(f"--per-level must be >= 1, got {args.per_level}")
    import torch

    torch.set_num_threads(1)
    if args.trace:
        trace(args.models, args.draw_seed, args.trace, args.per_level)
        return
    result = probe(args.models, args.draw_seed, args.per_level)
    for model, data in result["models"].items():
        print(f"{model} (draw seed {args.draw_seed}): mean {data['mean']:.3f} over every case")
        for name, row in data["rows"].items():
            cases = " ".join(f"{r:.3f}" for r in row["cases"].values())
            print(f"  {name:22s} {row['mean']:.3f}   ({cases})")
    if args.json:
        write_json(args.json, result)


if __name__ == "__main__":
    main()
