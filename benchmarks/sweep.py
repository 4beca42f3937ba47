"""Train several seeds, a grid of train.py options times seeds, or a Ray Tune search, on Ray:
a local Ray instance with one CPU slot per core by default, a cluster with --ray-address or
RAY_ADDRESS (docs/distributed.md; agents/residual/sweep.py does the work).

    python benchmarks/sweep.py --seeds 0 1 2 3 4                  # train.py's defaults, suite test
    python benchmarks/sweep.py --config sweep.json                # a grid (or a search) x seeds
    python benchmarks/sweep.py --seeds 0 1 --ray-address ray://head:10001 -- --base gs
    RAY_ADDRESS=head:6379 python benchmarks/sweep.py --config sweep.json --out /shared/sweep

Each trial trains into ``<out>[/<group>]/seed-<s>`` (model folder, train.log, result.json) with
TensorBoard logs in ``<out>[/<group>]/runs/seed-<s>``, as benchmarks/seeds.py does; each group
gets its own seeds.md, seeds.json and seeds.png (the per-family IQM table and figure), a grid
also sweep.md and sweep.json. A failed trial is reported in its table and the others go on;
the exit status is then 1. Ray is an optional extra: pip install -e ".[ray]" (exit 2 without).
Flags after -- go to train.py; the sweep file's "train" section is applied before them.
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import train  # noqa: E402
from agents.evaluation.suites import suite_names  # noqa: E402
from agents.residual.ray_runner import RayMissing, import_ray  # noqa: E402
from agents.residual.sweep import expand_grid, load_sweep, run_search, run_seeds  # noqa: E402


def parse_args(argv: list[str] | None) -> tuple[argparse.Namespace, list[str]]:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    add = parser.add_argument
    add("--config", metavar="FILE", help="sweep file (JSON; agents/residual/sweep.py documents it)")
    add("--seeds", type=int, nargs="+", help="training seeds (default: the file's, else 0-4)")
    add(
        "--timesteps",
        type=train.POSITIVE_INT,
        help=f"decisions per trial (default train.py's {train.DEFAULTS['timesteps']:,})",
    )
    add(
        "--suite", help=f"suite each kept model is scored on, one of {suite_names()} (default test)"
    )
    add(
        "--out",
        default="models/sweep",
        help="folder of the trials and tables (default models/sweep)",
    )
    add(
        "--ray-address",
        metavar="ADDRESS",
        help="Ray cluster to join (default: RAY_ADDRESS, else a local instance)",
    )
    add(
        "--num-cpus",
        type=train.POSITIVE_INT,
        help="CPUs of the local Ray instance (default: every core)",
    )
    add(
        "--cpus-per-trial",
        type=train.POSITIVE_INT,
        help="CPUs each trial declares, and its OMP/BLAS/numba threads (default 1)",
    )
    add(
        "--retries",
        type=train.NON_NEGATIVE_INT,
        help="reruns of a trial whose worker died; 0 reports it as failed (default 0)",
    )
    args, rest = parser.parse_known_args(argv)
    if rest and rest[0] == "--":
        rest = rest[1:]
    return args, rest


def _train_options(from_file: dict, flags: list[str]) -> dict:
    """train.py's options: the sweep file's values as its --config, then the flags after --,
    checked as train.py checks them (a bad value exits 2, naming the flag)."""
    if not from_file:
        return train.parse_args(flags)
    with tempfile.TemporaryDirectory() as folder:
        path = Path(folder) / "train.json"
        path.write_text(json.dumps(from_file), encoding="utf-8")
        return train.parse_args(["--config", str(path), *flags])


def main(argv: list[str] | None = None) -> int:
    args, train_flags = parse_args(argv)
    command = " ".join(["python", "benchmarks/sweep.py", *(sys.argv[1:] if argv is None else argv)])
    try:
        import_ray()
    except RayMissing as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    sweep = {}
    if args.config:
        try:
            sweep = load_sweep(args.config, list(train.DEFAULTS))
        except ValueError as error:
            print(f"error: {error}", file=sys.stderr)
            return 2
    seeds = args.seeds or sweep.get("seeds") or [0, 1, 2, 3, 4]
    suite = args.suite or sweep.get("suite") or ("validation" if sweep.get("search") else "test")
    if suite not in suite_names():
        print(f"error: --suite must be one of {suite_names()}, got {suite!r}", file=sys.stderr)
        return 2
    if len(set(seeds)) != len(seeds) or min(seeds) < 0:
        print(f"error: --seeds must be distinct integers >= 0, got {seeds}", file=sys.stderr)
        return 2
    if args.timesteps is not None:
        train_flags = [*train_flags, "--timesteps", str(args.timesteps)]
    base = _train_options(sweep.get("train", {}), train_flags)
    if base["resume"]:
        print("error: --resume is not supported by benchmarks/sweep.py", file=sys.stderr)
        return 2
    for point in expand_grid(sweep.get("grid", {})):  # every grid point is a valid train.py run
        _train_options({**sweep.get("train", {}), **point}, train_flags)
    common = {
        "address": args.ray_address,
        "num_cpus": args.num_cpus,
        "cpus_per_trial": args.cpus_per_trial or sweep.get("cpus_per_trial", 1),
        "retries": args.retries if args.retries is not None else sweep.get("retries", 0),
    }
    if sweep.get("search"):
        return run_search(base, sweep["search"], args.out, suite, command, **common)
    return run_seeds(base, seeds, args.out, suite, command, grid=sweep.get("grid"), **common)


if __name__ == "__main__":
    sys.exit(main())
