"""The overshoot probe of docs/envelope.md: trained models against their base controller on the
selection suite ``validation-envelope`` (never ``test``): the per-family IAE ratio, the mean
IAE ratio, and issue 14's overshoot check per step segment (E8: the model's overshoot minus the
base's on the same case and seed). A diagnostic, not a result.

    python benchmarks/overshoot_check.py                      # the shipped model, ~1 min
    python benchmarks/overshoot_check.py DIR [DIR ...]        # other model folders

Prints, per model: each family's IAE / the base's, the mean over all episodes, the largest
overshoot excess [percentage points] and how many step segments are more than 1 pp over.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

from agents import make_controller
from agents.residual import load_policy
from agents.residual.seeds import OVERSHOOT_MARGIN_PCT, score

MODEL = Path(__file__).resolve().parents[1] / "models" / "residual"
SUITE = "validation-envelope"


def overshoot_excesses(episodes: list[dict], base: list[dict]) -> list[tuple[float, str]]:
    """Every step segment's overshoot minus the base's on the same case and seed [pp], with
    where it is (``case seed k: mine vs theirs``)."""
    base_by = {(e["case"], e["seed"]): e["step_overshoot_pct"] for e in base}
    out = []
    for e in episodes:
        theirs_all = base_by[(e["case"], e["seed"])]
        for k, (mine, theirs) in enumerate(zip(e["step_overshoot_pct"], theirs_all, strict=True)):
            if mine is not None and theirs is not None:
                where = f"{e['case']} seed {e['seed']} step {k}: {mine:.2f} % vs {theirs:.2f} %"
                out.append((mine - theirs, where))
    return out


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("models", nargs="*", default=[str(MODEL)], help="model folders")
    parser.add_argument("--worst", type=int, default=5, help="segments listed per model")
    args = parser.parse_args()
    policies = {folder: load_policy(folder) for folder in args.models}
    bases = {p.config.base if p.config.base != "none" else "arc" for p in policies.values()}
    if len(bases) != 1:
        raise SystemExit(f"the models must share one base controller, got {sorted(bases)}")
    base = bases.pop()
    scored = score({base: make_controller(base), **policies}, SUITE)
    families = sorted({e["family"] for e in scored[base]})

    def family_iae(episodes: list[dict], family: str | None) -> float:
        return float(np.mean([e["iae"] for e in episodes if family in (None, e["family"])]))

    print(f"suite {SUITE}; ratios to {base}; overshoot excess over {base} per step segment")
    for folder in args.models:
        ratios = {f: family_iae(scored[folder], f) / family_iae(scored[base], f) for f in families}
        mean = family_iae(scored[folder], None) / family_iae(scored[base], None)
        located = sorted(overshoot_excesses(scored[folder], scored[base]), reverse=True)
        excess = [x for x, _ in located]
        over = sum(x > OVERSHOOT_MARGIN_PCT for x in excess)
        print(f"\n{folder}")
        print("  " + ", ".join(f"{f} {r:.3f}" for f, r in ratios.items()))
        print(
            f"  mean {mean:.3f}, worst family {max(ratios.values()):.3f}; overshoot excess "
            f"worst {max(excess):+.2f} pp, {over} of {len(excess)} segments > "
            f"{OVERSHOOT_MARGIN_PCT} pp"
        )
        for x, where in located[: args.worst]:
            print(f"    {x:+6.2f} pp  {where}")


if __name__ == "__main__":
    main()
