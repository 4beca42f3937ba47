"""Records ``{policy, scenario, seed, family, case, plant, nonidealities, metrics}``: built
from a case's episodes, written as JSON and CSV (atomically)."""

from __future__ import annotations

import csv
import io
import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING, Any

from agents.evaluation.metrics import EPISODE_KEYS, episode_metrics
from dvsa_gym.files import atomic_write_text, write_json

if TYPE_CHECKING:
    from agents.evaluation.runner import CaseResult


def records_of(result: CaseResult) -> list[dict[str, Any]]:
    """One record per (policy, seed) of a case: ``{"policy", "scenario", "seed", "family",
    "case", "plant", "nonidealities", "metrics"}``."""
    case = result.case
    limit = case.plant.motor_torque_limit
    records = []
    for label, episodes in result.episodes.items():
        for seed, episode in zip(case.seeds, episodes, strict=True):
            records.append(
                {
                    "policy": label,
                    "scenario": result.scenario.name,
                    "seed": seed,
                    "family": case.family,
                    "case": case.name,
                    "plant": case.plant_label,
                    "nonidealities": case.nonidealities_label,
                    "metrics": episode_metrics(episode, result.scenario, limit),
                }
            )
    return records


def csv_text(records: Sequence[Mapping[str, Any]]) -> str:
    """The records as CSV: one row each, the scalar metrics as columns, ``segments`` as JSON."""
    fields = ["policy", "scenario", "seed", "family", "case", "plant", "nonidealities"]
    columns = [*fields, *EPISODE_KEYS, "segments"]
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(columns)
    for record in records:
        metrics = record["metrics"]
        row = [record[k] for k in fields]
        row += ["" if metrics[k] is None else metrics[k] for k in EPISODE_KEYS]
        row.append(json.dumps(metrics["segments"], allow_nan=False))
        writer.writerow(row)
    return buffer.getvalue()


def write_records(records: Sequence[Mapping[str, Any]], json_path: str | os.PathLike) -> Path:
    """Write the records as JSON at ``json_path`` and as CSV beside it; returns the CSV path."""
    json_path = Path(json_path)
    csv_path = json_path.with_suffix(".csv")
    write_json(json_path, list(records))
    atomic_write_text(csv_path, csv_text(records))
    return csv_path
