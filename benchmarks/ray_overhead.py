"""What Ray costs locally: the same seeds, at the same per-seed budget, as plain parallel
processes (benchmarks/seeds.py) and through a local Ray instance (benchmarks/sweep.py), and one
seed alone, back to back, each command timed end to end as a user runs it (Python start-up,
imports, Ray's start and stop, the classical reference, the tables) (docs/distributed.md). The
plain processes run twice: as benchmarks/seeds.py runs them, and with one BLAS thread in its
driver as well (``ONE_THREAD``), the thread counts Ray's trials get.

    python benchmarks/ray_overhead.py                           # 2 seeds, 3 repeats
    python benchmarks/ray_overhead.py --repeats 1 --timesteps 65536 --out runs/ray-overhead

The order of the commands turns round from one repeat to the next, so a drift of the
machine's load does not fall on one of them only; ``uptime``'s load average is recorded before
and after each. Writes ``overhead.md`` and ``overhead.json`` in --out.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from dvsa_gym.files import atomic_write_text, write_json  # noqa: E402

SMALL_BUDGET = [
    "--eval-freq",
    "65536",
    "--validation-episodes",
    "4",
    "--checkpoint-freq",
    "65536",
    "--selection",
    "reward",
]
"""train.py flags of the measured runs besides --timesteps: the default task and PPO recipe,
with validations every 65,536 decisions (one at the end of a 131,072-decision run, with the
default 64 envs x 128 steps per rollout) and the model kept by validation reward."""


def load() -> list[float]:
    """The 1, 5 and 15 minute load averages."""
    return [round(value, 2) for value in os.getloadavg()]


ONE_THREAD = {name: "1" for name in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS")}
"""The environment of the "1 thread" variant: benchmarks/seeds.py sets OMP_NUM_THREADS only for
its workers, after its own NumPy is loaded; here the driver (which computes the classical
reference meanwhile) starts with one BLAS thread too, as Ray's trials do (ray_runner)."""


def timed(command: list[str], log: Path, env: dict[str, str] | None = None) -> float:
    """Wall time [s] of ``command`` (with ``env`` added to the environment); its output in
    ``log``; a failure stops the benchmark."""
    start = time.perf_counter()
    with open(log, "w", encoding="utf-8") as stream:
        code = subprocess.call(
            command,
            cwd=ROOT,
            stdout=stream,
            stderr=subprocess.STDOUT,
            env={**os.environ, **(env or {})},
        )
    wall = time.perf_counter() - start
    if code != 0:
        raise SystemExit(f"{' '.join(command)} exited {code}; see {log}")
    return wall


def seed_times(folder: Path) -> dict[str, dict[str, float | None]]:
    """Each seed's own wall time [s] (training and scoring), its training wall time and, for a
    Ray trial, the CPU time of its worker process [s] (result.json)."""
    times = {}
    for path in sorted(folder.glob("seed-*/result.json")):
        result = json.loads(path.read_text(encoding="utf-8"))
        times[path.parent.name] = {
            key: result.get(key) for key in ("wall_time_s", "train_wall_time_s", "cpu_s")
        }
    return times


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0], formatter_class=argparse.RawDescriptionHelpFormatter
    )
    parser.add_argument("--seeds", type=int, nargs="+", default=[0, 1], help="(default 0 1)")
    parser.add_argument("--timesteps", type=int, default=131_072, help="per seed (default 131072)")
    parser.add_argument("--suite", default="smoke", help="suite each model is scored on (smoke)")
    parser.add_argument("--repeats", type=int, default=3, help="(default 3)")
    parser.add_argument("--out", default="runs/ray-overhead", help="(default runs/ray-overhead)")
    args = parser.parse_args(argv)
    out = Path(args.out).resolve()
    flags = ["--timesteps", str(args.timesteps), *SMALL_BUDGET]
    seeds = [str(s) for s in args.seeds]
    jobs = str(len(seeds))
    python = sys.executable
    commands = {
        "one seed alone": lambda d: [python, "benchmarks/seeds.py", "--seeds", seeds[0], "--jobs",
                                     "1", "--suite", args.suite, "--out", str(d), "--", *flags],
        "plain processes": lambda d: [python, "benchmarks/seeds.py", "--seeds", *seeds, "--jobs",
                                      jobs, "--suite", args.suite, "--out", str(d), "--", *flags],
        "plain processes, 1 thread": lambda d: [python, "benchmarks/seeds.py", "--seeds",
                                      *seeds, "--jobs", jobs, "--suite", args.suite, "--out",
                                      str(d), "--", *flags],
        "ray": lambda d: [python, "benchmarks/sweep.py", "--seeds", *seeds, "--suite", args.suite,
                          "--out", str(d), "--", *flags],
    }  # fmt: skip
    names = list(commands)
    runs = []
    for repeat in range(args.repeats):
        order = names[repeat % len(names) :] + names[: repeat % len(names)]
        for name in order:
            folder = out / f"repeat-{repeat}" / name.replace(" ", "-").replace(",", "")
            shutil.rmtree(folder, ignore_errors=True)
            folder.mkdir(parents=True)
            before = load()
            env = ONE_THREAD if name.endswith("1 thread") else None
            wall = timed(commands[name](folder), folder.with_suffix(".log"), env)
            entry = {
                "repeat": repeat,
                "command": name,
                "wall_s": round(wall, 1),
                "seeds": seed_times(folder),
                "load_before": before,
                "load_after": load(),
            }
            runs.append(entry)
            print(json.dumps(entry), flush=True)
            write_summary(runs, args, flags, out, argv)
    return 0


def write_summary(
    runs: list[dict], args: argparse.Namespace, flags: list[str], out: Path, argv: list[str] | None
) -> None:
    """``overhead.md`` and ``overhead.json`` of the runs so far (written after each one)."""
    ratios = []
    for repeat in sorted({r["repeat"] for r in runs}):
        wall = {r["command"]: r["wall_s"] for r in runs if r["repeat"] == repeat}
        ratios.append(
            {
                f"ray / {name}": round(wall["ray"] / wall[name], 3)
                for name in ("plain processes", "plain processes, 1 thread")
                if "ray" in wall and name in wall
            }
        )
    lines = [
        f"`python benchmarks/ray_overhead.py {' '.join(sys.argv[1:] if argv is None else argv)}`"
        f": seeds {args.seeds}, {args.timesteps:,} decisions per seed (train.py flags "
        f"`{' '.join(flags)}`), suite `{args.suite}`; {os.cpu_count()} cores. Wall time of "
        "each command end to end; per seed its own training + scoring time (result.json); "
        "load = 1-minute load average before / after.",
        "",
        "| repeat | command | wall [s] | per seed: total (training, CPU) [s] "
        "| load before / after |",
        "|---|---|---|---|---|",
    ]
    for r in runs:
        per_seed = "; ".join(
            f"{k}: {v['wall_time_s']:.1f} (training {v['train_wall_time_s']:.1f}"
            + ("" if v["cpu_s"] is None else f", CPU {v['cpu_s']:.1f}")
            + ")"
            for k, v in r["seeds"].items()
        )
        lines.append(
            f"| {r['repeat']} | {r['command']} | {r['wall_s']:.1f} | {per_seed} "
            f"| {r['load_before'][0]} / {r['load_after'][0]} |"
        )
    lines += ["", f"Wall-time ratios, per repeat: {ratios} (floor: ray / plain <= 1.1).", ""]
    atomic_write_text(out / "overhead.md", "\n".join(lines))
    write_json(out / "overhead.json", {"runs": runs, "ratios": ratios, "flags": flags})
    print("\n".join(lines), flush=True)


if __name__ == "__main__":
    sys.exit(main())
