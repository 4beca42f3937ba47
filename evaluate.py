"""Score torque controllers and learned policies on DVSA-Torque-v0 scenarios.

Examples::

    python evaluate.py --policy all                         # the benchmark suite, every policy
    python evaluate.py --policy pid gs --suite paper        # Figs. 7 and 8, ideal model
    python evaluate.py --policy drc --scenario step-2 --episodes 8
    python evaluate.py --policy models/residual.zip --scenario my_scenario.json --ideal

Writes to ``--out``: ``records.json`` (one record per policy, case and seed; metrics defined in
docs/metrics.md) and ``records.csv`` beside it, ``summary.md`` (mean / worst per family),
``cases.md`` (mean / worst per case), ``config.json`` (everything that defines the run) and the
figures ``fig7_step_responses.png`` and ``fig8_paper_application.png`` when their scenarios ran.
The logic lives in :mod:`agents.evaluation`; this file is the command line.
"""

from __future__ import annotations

import argparse
import sys
import time
from datetime import datetime, timezone
from pathlib import Path

from agents import evaluation as ev
from agents import policies as pol
from agents.evaluation import suites
from dvsa_gym.files import write_json
from dvsa_gym.task import CONTROL_PERIOD_RANGE

DEFAULT_OUT = Path("runs/evaluate")
DEFAULT_SUITE = "benchmark"


def _integer(minimum: int):
    """An argparse type: an integer >= ``minimum``."""

    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"must be an integer >= {minimum}, got {text!r}"
            ) from None
        if value < minimum:
            raise argparse.ArgumentTypeError(f"must be >= {minimum}, got {text!r}")
        return value

    return parse


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="python evaluate.py",
        description="Run policies on DVSA-Torque-v0 scenarios (native vector env, one row per "
        "policy and seed), print a table and write records, tables and figures. The "
        "controller always gets the nominal parameters; a case's plant may differ (model "
        "mismatch). Metrics: docs/metrics.md.",
        formatter_class=argparse.ArgumentDefaultsHelpFormatter,
    )
    parser.add_argument(
        "--policy",
        nargs="+",
        default=[pol.ALL_POLICIES],
        metavar="POLICY",
        help=f"one or more of {list(pol.POLICY_NAMES)} or the path of a trained model. 'all' = "
        f"the classical controllers, plus 'residual' if {pol.DEFAULT_MODEL} exists",
    )
    parser.add_argument(
        "--scenario",
        action="append",
        default=[],
        metavar="NAME_OR_JSON",
        help="a registered scenario or a scenario JSON file (docs/scenarios.md), run on the "
        "nominal plant; repeatable. Without --scenario and --suite the suite "
        f"'{DEFAULT_SUITE}' runs",
    )
    parser.add_argument(
        "--suite",
        action="append",
        default=[],
        metavar="NAME",
        help=f"a named set of cases, one of {suites.suite_names()} "
        "(agents/evaluation/suites.py); repeatable",
    )
    seeds = parser.add_mutually_exclusive_group()
    seeds.add_argument(
        "--episodes",
        type=_integer(1),
        metavar="N",
        help="episodes per case, seeds 0 ... N-1 (overrides the suites' seeds; default: the "
        "suite's seeds, 1 episode (seed 0) for --scenario)",
    )
    seeds.add_argument(
        "--seeds",
        type=_integer(0),
        nargs="+",
        metavar="S",
        help="explicit seeds (integers >= 0), one episode each",
    )
    parser.add_argument(
        "--nonidealities",
        choices=("ideal", "realistic", "training"),
        help="non-idealities of every case (overrides the suites'; default: 'realistic' for "
        "--scenario, the suite's choice otherwise)",
    )
    parser.add_argument(
        "--ideal",
        action="store_true",
        help="shorthand for --nonidealities ideal: no noise, delay, friction or saturation",
    )
    parser.add_argument(
        "--out", type=Path, default=DEFAULT_OUT, help="folder for tables, records and figures"
    )
    parser.add_argument(
        "--json",
        type=Path,
        metavar="PATH",
        help="where to write the records (a CSV with the same rows goes beside it; default: "
        "OUT/records.json)",
    )
    parser.add_argument(
        "--model",
        type=Path,
        default=pol.DEFAULT_MODEL,
        help="model of the policy 'residual'",
    )
    parser.add_argument(
        "--gains",
        type=Path,
        metavar="PATH",
        help="gains file of the classical controllers (default: agents/classical/gains.json)",
    )
    parser.add_argument(
        "--control-period",
        type=float,
        default=ev.CONTROL_PERIOD,
        help="control period T [s] of the env and the policies",
    )
    parser.add_argument("--no-plots", action="store_true", help="skip the figures")
    parser.add_argument(
        "--no-progress", action="store_true", help="no progress bar (default: on a terminal)"
    )
    args = parser.parse_args(argv)
    if args.episodes is not None and args.episodes < 1:
        parser.error(f"--episodes must be >= 1, got {args.episodes}")
    if args.ideal:
        if args.nonidealities not in (None, "ideal"):
            parser.error(f"--ideal contradicts --nonidealities {args.nonidealities}")
        args.nonidealities = "ideal"
    low, high = CONTROL_PERIOD_RANGE
    if not (low <= args.control_period <= high):
        parser.error(
            f"--control-period must be in [{low:g}, {high:g}] s, got {args.control_period}"
        )
    return args


def build_cases(args: argparse.Namespace) -> list[suites.EvalCase]:
    """The cases of --suite and --scenario, with the seed and non-ideality overrides."""
    seeds = None
    if args.episodes is not None:
        seeds = tuple(range(args.episodes))
    elif args.seeds is not None:
        seeds = tuple(args.seeds)
    names = args.suite or ([] if args.scenario else [DEFAULT_SUITE])
    cases: list[suites.EvalCase] = []
    for name in names:
        cases += suites.suite(name)
    for scenario in args.scenario:
        cases.append(ev.scenario_case(scenario, args.nonidealities or "realistic", seeds or (0,)))
    unique: dict[str, suites.EvalCase] = {}
    for case in cases:
        if seeds is not None:
            case = case.replace(seeds=seeds)
        if args.nonidealities is not None:
            case = case.replace(nonidealities=args.nonidealities)
        if unique.get(case.name, case) != case:  # same name, other settings: keep both
            case = case.replace(name=f"{case.name} [{case.nonidealities_label}]")
        unique.setdefault(case.name, case)  # the same case from two suites runs once
    return list(unique.values())


def main(argv: list[str] | None = None) -> int:
    args = parse_args(argv)
    from rich.console import Console

    console = Console(stderr=False)
    try:
        cases = build_cases(args)
        for case in cases:
            ev.resolve_scenario(case, args.control_period)
        pairs, notes = pol.resolve_policies(args.policy, args.model)
        for note in notes:
            console.print(f"[yellow]note:[/] {note}")
        policies = pol.load_policies(
            pairs, control_period=args.control_period, gains_path=args.gains
        )
    except (ValueError, FileNotFoundError) as error:
        print(f"evaluate.py: error: {error}", file=sys.stderr)
        return 2
    if "torch" in sys.modules:  # a learned policy was loaded: its inference runs on 1-64 rows
        import torch

        # One thread, chosen by measurement (README, "Speed"): on the shared 2-core machine a
        # 25-64-64-1 MLP on 16 rows took 52-69 us per call with 1 thread, 0.4-6.6 ms with 2.
        torch.set_num_threads(1)
    for label, policy in policies.items():  # e.g. a model whose run was interrupted
        for note in getattr(policy, "notes", ()):
            console.print(f"[yellow]note:[/] {label}: {note}")

    episodes = sum(len(c.seeds) for c in cases) * len(policies)
    console.print(
        f"{len(policies)} policies ({', '.join(policies)}) x {len(cases)} cases = "
        f"{episodes} episodes"
    )
    started = datetime.now(timezone.utc)
    clock = time.perf_counter()
    try:
        records, traces, walls = ev.evaluate(
            policies,
            cases,
            control_period=args.control_period,
            show_progress=False if args.no_progress else None,
        )
    except KeyboardInterrupt:
        print("evaluate.py: interrupted; no output was written", file=sys.stderr)
        return 130
    wall = time.perf_counter() - clock

    out: Path = args.out
    json_path = args.json if args.json is not None else out / "records.json"
    csv_path = ev.write_records(records, json_path)
    ev.write_markdown_table(records, out / "summary.md")
    ev.write_markdown_table(records, out / "cases.md", by=("case",))
    written = [json_path, csv_path, out / "summary.md", out / "cases.md"]
    if not args.no_plots:
        if ev.plot_step_responses(traces, out / "fig7_step_responses.png"):
            written.append(out / "fig7_step_responses.png")
        if ev.plot_application(traces, out / "fig8_paper_application.png"):
            written.append(out / "fig8_paper_application.png")
    config = {
        "command": ["python", "evaluate.py", *(sys.argv[1:] if argv is None else argv)],
        "started_utc": started.isoformat(timespec="seconds"),
        "wall_s": round(wall, 2),
        "control_period": args.control_period,
        "policies": dict(pairs),
        "skipped": notes,
        "controller_params": "nominal (DVSAParams(), the paper preset)",
        "cases": [
            {**ev.case_record(case), "wall_s": round(w, 2)}
            for case, w in zip(cases, walls, strict=True)
        ],
    }
    write_json(out / "config.json", config)
    written.append(out / "config.json")

    if len(cases) <= 12:
        ev.print_table(records, by=("case",), title="per case: mean / worst over seeds")
    ev.print_table(records, title="per family: mean / worst")
    console.print(f"{episodes} episodes in {wall:.1f} s; wrote " + ", ".join(map(str, written)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
