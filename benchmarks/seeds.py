"""Train the default configuration with several seeds in parallel processes, score each kept
model on a suite that neither training nor selection saw, and aggregate over seeds
(docs/results.md, "Five seeds"; agents/residual/seeds.py does the work).

    python benchmarks/seeds.py --seeds 0 1 2 3 4                 # train.py's defaults, suite test
    python benchmarks/seeds.py --seeds 0 1 --timesteps 600000 --jobs 2 --out models/seeds
    python benchmarks/seeds.py --out models/seeds --aggregate-only    # re-read result.json files
    python benchmarks/seeds.py --seeds 0 1 2 3 4 -- --base none   # flags after -- go to train.py

Each seed trains into ``<out>/seed-<s>`` (model folder, ``train.log``, ``result.json``) with
TensorBoard logs in ``<out>/runs/seed-<s>``; every classical controller runs once on the suite
(``<out>/reference.json``); the aggregate is ``<out>/seeds.md``, ``seeds.json``, ``seeds.png``.
Every file is written atomically. Each process trains with one torch thread.
"""

from __future__ import annotations

import argparse
import concurrent.futures
import multiprocessing
import os
import re
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

import train  # noqa: E402
from agents.classical import CONTROLLER_NAMES  # noqa: E402
from agents.evaluation.suites import suite_names  # noqa: E402
from agents.residual.config import yardstick_base  # noqa: E402
from agents.residual.run import validation_suite_of  # noqa: E402
from agents.residual.seeds import (  # noqa: E402
    aggregate,
    classical_reference,
    markdown,
    seed_options,
    train_seed,
    validation_curve,
    validation_scores,
    write_aggregate,
)
from dvsa_gym.files import write_json  # noqa: E402


def parse_args(argv: list[str] | None) -> tuple[argparse.Namespace, list[str]]:
    parser = argparse.ArgumentParser(
        description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    parser.add_argument(
        "--seeds", type=int, nargs="+", default=[0, 1, 2, 3, 4], help="training seeds (default 0-4)"
    )
    parser.add_argument(
        "--timesteps",
        type=train.POSITIVE_INT,
        help=f"decisions per seed (default train.py's {train.DEFAULTS['timesteps']:,})",
    )
    parser.add_argument(
        "--suite",
        default="test",
        help=f"the suite each kept model is scored on, one of {suite_names()} (default test)",
    )
    parser.add_argument(
        "--jobs", type=train.POSITIVE_INT, default=2, help="parallel processes (default 2)"
    )
    parser.add_argument(
        "--out", default="models/seeds", help="folder of the runs and tables (default models/seeds)"
    )
    parser.add_argument(
        "--docs",
        action="store_true",
        help="also write the aggregate as the section 'Five seeds' of docs/results.md "
        "(docs/results/seeds.md, .json, docs/figures/seeds.png)",
    )
    parser.add_argument(
        "--docs-label",
        help="with --docs: add this label to the section's title and files (e.g. '8M decisions'), "
        "so that the section of an earlier run with the same base stays",
    )
    parser.add_argument(
        "--aggregate-only",
        action="store_true",
        help="train nothing: aggregate the seeds' result.json and reference.json in --out",
    )
    args, rest = parser.parse_known_args(argv)
    if rest and rest[0] == "--":
        rest = rest[1:]
    if not args.aggregate_only and args.suite not in suite_names():
        parser.error(f"--suite must be one of {suite_names()}, got {args.suite!r}")
    if len(set(args.seeds)) != len(args.seeds) or min(args.seeds) < 0:
        parser.error(f"--seeds must be distinct integers >= 0, got {args.seeds}")
    return args, rest


def main(argv: list[str] | None = None) -> int:
    args, train_flags = parse_args(argv)
    command = " ".join(["python", "benchmarks/seeds.py", *(sys.argv[1:] if argv is None else argv)])
    out = Path(args.out)
    import json

    if args.aggregate_only:
        results = [
            json.loads(p.read_text(encoding="utf-8"))
            for p in sorted(out.glob("seed-*/result.json"))
        ]
        reference = json.loads((out / "reference.json").read_text(encoding="utf-8"))
        for result in results:  # runs from before results named it: their config.json does
            config = Path(result["out"]) / "config.json"
            if "validation_suite" not in result and config.is_file():
                options = json.loads(config.read_text(encoding="utf-8")).get("options", {})
                result["validation_suite"] = validation_suite_of(options)
    else:
        if args.timesteps is not None:
            train_flags = [*train_flags, "--timesteps", str(args.timesteps)]
        base = train.parse_args(train_flags)
        if base["resume"]:
            print("error: --resume is not supported by benchmarks/seeds.py", file=sys.stderr)
            return 2
        os.environ.setdefault("OMP_NUM_THREADS", "1")  # inherited by the spawned workers
        os.environ.setdefault("MKL_NUM_THREADS", "1")
        start = time.perf_counter()
        context = multiprocessing.get_context("spawn")
        results = []
        with concurrent.futures.ProcessPoolExecutor(args.jobs, mp_context=context) as pool:
            if base["selection"] == "families":  # Eq. RL5's yardstick, once for every seed
                path = out / "validation_reference.json"
                if not path.is_file():
                    jobs = {n: pool.submit(validation_scores, base, n) for n in CONTROLLER_NAMES}
                    write_json(path, {n: job.result() for n, job in jobs.items()})
                    print(f"validation reference: {(time.perf_counter() - start) / 60:.1f} min")
                base = {**base, "validation_reference": str(path)}
            futures = {
                pool.submit(train_seed, seed_options(base, s, out, args.suite, command)): s
                for s in args.seeds
            }
            print(f"training seeds {args.seeds} in {args.jobs} processes; logs in {out}/seed-*/")
            reference = _stored_reference(out / "reference.json", args.suite)
            if reference is None:
                reference = classical_reference(args.suite)  # meanwhile, in this process
                write_json(out / "reference.json", reference)
                print(f"classical reference on {args.suite!r}: {reference['wall_time_s']:.0f} s")
            for future in concurrent.futures.as_completed(futures):
                result = future.result()
                write_json(Path(result["out"]) / "result.json", result)
                results.append(result)
                print(
                    f"seed {result['seed']}: {result['status']} in "
                    f"{result['wall_time_s'] / 60:.1f} min"
                    + (f" ({result['error']})" if result["error"] else "")
                )
        print(f"all seeds in {(time.perf_counter() - start) / 60:.1f} min")
    results.sort(key=lambda r: r["seed"])
    for result in results:  # the learning curve of each seed, from its TensorBoard folder
        logdir = result.get("logdir")  # None for a folder scored without one: no curve
        if not result.get("curve") and logdir and Path(logdir).is_dir():
            result["curve"] = validation_curve(logdir)
    table = aggregate(results, reference, base="drc-i" if not results else _base(results))
    if args.aggregate_only and (out / "seeds.json").is_file():  # the command that trained them
        command = json.loads((out / "seeds.json").read_text(encoding="utf-8"))["command"]
    table["command"] = command
    paths = write_aggregate(table, out)
    print(paths["markdown"].read_text(encoding="utf-8"))
    print("written: " + ", ".join(str(p) for p in paths.values()))
    if args.docs:
        base = results[0].get("base", "drc-i") if results else "drc-i"
        write_docs(table, paths, base, args.docs_label)
    return 0 if all(r["status"] == "finished" for r in results) else 1


SECTION_TITLE = "## Five seeds on the envelope (suite `test`, base `{base}`{label})"
"""One section of docs/results.md per base controller of the residual (and label)."""


def write_docs(table: dict, paths: dict, base: str, label: str | None = None) -> None:
    """The aggregate as a section of docs/results.md (the one of the same base and label is
    replaced, others stay; docs/results/seeds-<label or base>.md, .json and
    docs/figures/seeds-<label or base>.png beside the page's other records), every file
    atomically."""
    import shutil

    from dvsa_gym.files import atomic_write, atomic_write_text

    docs = ROOT / "docs"
    title = SECTION_TITLE.format(base=base, label=f", {label}" if label else "")
    name = re.sub(r"[^a-z0-9]+", "-", f"{base} {label}".lower()).strip("-") if label else base
    figure = f"figures/seeds-{name}.png"
    atomic_write(docs / figure, lambda t: shutil.copyfile(paths["figure"], t))
    write_json(docs / "results" / f"seeds-{name}.json", table)
    section = "\n".join(
        [
            title,
            "",
            f"`{table['command']}` (written by `benchmarks/seeds.py --docs`; each seed's model",
            f"chosen by the suite `{validation_suite_of(table)}`, scored once "
            "on the sealed suite `test`,",
            "docs/envelope.md).",
            "",
            markdown(table),
            f"![five seeds, base {base}]({figure})",
            "",
        ]
    )
    if "curves" in paths:  # the seeds' learning curves on the validation suite
        curves = f"figures/seeds-{name}-curves.png"
        atomic_write(docs / curves, lambda t: shutil.copyfile(paths["curves"], t))
        section += (
            "\nLearning curves (every validation of every seed; the kept model is each seed's "
            f"first by the key of Eq. RL5″):\n\n![learning curves, base {base}]({curves})\n"
        )
    atomic_write_text(docs / "results" / f"seeds-{name}.md", section)
    page = docs / "results.md"
    text = page.read_text(encoding="utf-8")
    begin = text.find(title)
    if begin >= 0:  # replace this base's section, up to the next section or the end
        after = text.find("\n## ", begin + len(title))
        text = text[:begin] + (text[after + 1 :] if after >= 0 else "")
    text = text.rstrip("\n") + "\n\n" + section
    atomic_write_text(page, text)
    print(f"wrote the section {title!r} of {page}")


def _stored_reference(path: Path, suite_name: str) -> dict | None:
    """The classical reference of an earlier run in the same folder, if it is of the same
    suite with the same cases (the controllers are deterministic for given seeds)."""
    import json

    from agents.evaluation.suites import suite

    if not path.is_file():
        return None
    stored = json.loads(path.read_text(encoding="utf-8"))
    if stored.get("suite") != suite_name or stored.get("cases") != [
        c.name for c in suite(suite_name)
    ]:
        return None
    print(f"classical reference: reusing {path}")
    return stored


def _base(results: list[dict]) -> str:
    """The yardstick base of the runs (``drc-i`` for pure RL, as in Eq. RL5)."""
    return yardstick_base(results[0].get("base", "drc-i"))


if __name__ == "__main__":
    sys.exit(main())
