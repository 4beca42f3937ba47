"""The switch-gate probe of docs/residual.md: a residual model trained without the gate (the
shipped one by default) on Fig. 8's application scenario, as trained and with ``switch_gate``
turned on at inference only, beside its base controller alone (``drc-i`` for the earlier
release's model that docs/residual.md reports). A diagnostic, not a shipped configuration.

    python benchmarks/switch_gate_probe.py                 # ~3 min on the 2-core machine
    python benchmarks/switch_gate_probe.py --model DIR     # a model folder or .zip

Prints the IAE per noise seed and the mean |error| in the level 0->3 switch window (6.8-6.9 s).
"""

from __future__ import annotations

import argparse
import dataclasses
from pathlib import Path

import numpy as np

from agents import make_controller
from agents.evaluation import run_case, scenario_case, trapezoid
from agents.residual import ResidualPolicy, load_policy

MODEL = Path(__file__).resolve().parents[1] / "models" / "residual"
SEEDS = (0, 1, 2, 3)
WINDOW = (6.8, 6.9)
"""Seconds of Fig. 8 in which the supervisor switches from level 0 to level 3."""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--model", default=str(MODEL), help=f"model (default {MODEL})")
    trained = load_policy(parser.parse_args().model)
    gated = ResidualPolicy(
        trained.model, dataclasses.replace(trained.config, switch_gate=True), trained.params
    )
    base = trained.config.base if trained.config.base != "none" else "drc-i"
    policies = {
        base: make_controller(base),
        "residual (as trained)": trained,
        "residual + switch gate at inference": gated,
    }
    case = scenario_case("paper-application", "realistic", seeds=SEEDS)
    result = run_case(case, policies)
    for label, episodes in result.episodes.items():
        iae = [1e3 * trapezoid(e.time, np.abs(e.torque - e.torque_ref)) for e in episodes]
        first = episodes[0]
        window = (first.time >= WINDOW[0]) & (first.time < WINDOW[1])
        error = 1e3 * np.abs(first.torque - first.torque_ref)[window].mean()
        print(
            f"{label:38s} IAE [mNm s] per seed {', '.join(f'{v:.1f}' for v in iae)}; "
            f"mean |e| in {WINDOW[0]}-{WINDOW[1]} s (seed {SEEDS[0]}): {error:.1f} mNm"
        )


if __name__ == "__main__":
    main()
