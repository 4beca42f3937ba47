"""The switch rule (docs/model.md, decision D7) on the case that motivated it.

    python benchmarks/switch_rule_probe.py [--policy pid] [--seeds 0 1 ... 7]

Runs ``paper-application`` (Fig. 8) under +/-30 % randomized parameters (the ``robustness``
suite's case, ``"training"`` non-idealities) twice per seed: with the supervisor's rule (a
switch is requested only while |z_1| and |z_2| are small) and with the deflection-only rule of
before (``switch_rate_limit`` = inf). Prints per seed the peak true joint torque, the time the
switch completed, whether the episode ended on the 41.4 Nm rating, and the limit-cycle
amplitude of Eq. (E12). About 1 min per policy and rule on 2 cores.
"""

from __future__ import annotations

import argparse

import numpy as np

from agents import evaluation as ev
from agents import make_controller
from agents.classical.controller import Controller
from agents.evaluation.suites import robustness


def run(policy: str, seeds: tuple[int, ...], deflection_only: bool) -> list[dict]:
    case = next(c for c in robustness() if c.name == "paper-application [random +/-30 %]")
    case = case.replace(seeds=seeds)
    controller = make_controller(policy)
    if deflection_only:
        # The rule before decision D7: any rate is accepted.
        controller.__class__ = type(
            "DeflectionOnly",
            (controller.__class__,),
            {"switch_rate_limit": property(lambda self: np.inf)},
        )
    result = ev.run_case(case, {policy: controller})
    rows = []
    for seed, episode, record in zip(
        seeds, result.episodes[policy], ev.records_of(result), strict=True
    ):
        changes = np.flatnonzero(np.diff(episode.stiffness_level.astype(int)))
        rows.append(
            {
                "seed": seed,
                "peak_torque_nm": float(np.max(np.abs(episode.torque))),
                "switch_done_s": float(episode.time[changes[0] + 1]) if changes.size else None,
                "terminated": episode.terminated,
                "limit_cycle_nm": record["metrics"]["limit_cycle_nm"],
            }
        )
    return rows


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--policy", default="pid", help="controller name")
    parser.add_argument("--seeds", type=int, nargs="+", default=list(range(8)), help="seeds")
    args = parser.parse_args()
    assert issubclass(type(make_controller(args.policy)), Controller)
    for label, deflection_only in (("deflection only (before D7)", True), ("D7 rule", False)):
        print(f"{args.policy}, {label}:")
        print("| seed | peak |tau| [Nm] | switch done [s] | terminated | E12 [Nm] |")
        print("|---|---|---|---|---|")
        for r in run(args.policy, tuple(args.seeds), deflection_only):
            done = "never" if r["switch_done_s"] is None else f"{r['switch_done_s']:.3f}"
            print(
                f"| {r['seed']} | {r['peak_torque_nm']:.2f} | {done} | {r['terminated']} | "
                f"{r['limit_cycle_nm']:.3f} |"
            )


if __name__ == "__main__":
    main()
