"""Summary tables of records: per group (family, non-idealities, policy) the mean and worst of
each metric (docs/metrics.md, E11), as Markdown or printed with rich."""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np

from dvsa_gym.files import atomic_write_text

SUMMARY_METRICS = (
    ("rise_time_s", "rise [ms]", 1e3),
    ("settling_time_s", "settle [ms]", 1e3),
    ("overshoot_pct", "OS [%]", 1.0),
    ("steady_state_error", "e_ss [mNm]", 1e3),
    ("iae_nms", "IAE [mNm s]", 1e3),
    ("rmse_nm", "RMSE [mNm]", 1e3),
    ("max_abs_error_nm", "e_max [Nm]", 1.0),
    ("motor_torque_peak_nm", "u_peak [Nm]", 1.0),
    ("saturated_fraction", "sat [%]", 100.0),
)
"""(metric, column title, scale) of the summary tables; each cell is mean / worst."""


def _fmt(value: float | None) -> str:
    if value is None:
        return "–"
    if value == 0.0:
        return "0"
    magnitude = abs(value)
    if magnitude >= 100:
        return f"{value:.0f}"
    if magnitude >= 10:
        return f"{value:.1f}"
    if magnitude >= 0.01:
        return f"{value:.2f}"
    return f"{value:.1e}"


def summarize(
    records: Sequence[Mapping[str, Any]], by: Sequence[str] = ("family", "nonidealities")
) -> list[dict[str, Any]]:
    """Group records by ``by`` + policy; per group, per metric of :data:`SUMMARY_METRICS` the
    mean and worst (largest) value over the episodes that have it (E11), plus counts:
    ``episodes``, ``unsettled`` (step episodes that did not settle), ``refused`` (episodes with
    a refused switch), ``violations`` (limit violations) and mean ``unloads``."""
    groups: dict[tuple, list[Mapping[str, Any]]] = {}
    for record in records:
        key = (*(record[k] for k in by), record["policy"])
        groups.setdefault(key, []).append(record)
    rows = []
    for key, members in groups.items():
        row: dict[str, Any] = dict(zip((*by, "policy"), key, strict=True))
        row["episodes"] = len(members)
        for metric, _, _ in SUMMARY_METRICS:
            values = [m["metrics"][metric] for m in members if m["metrics"][metric] is not None]
            row[metric] = (
                (float(np.mean(values)), float(np.max(values))) if values else (None, None)
            )
        row["unsettled"] = sum(1 for m in members if m["metrics"]["settled"] is False)
        row["refused"] = sum(1 for m in members if m["metrics"]["refused_switch"])
        row["violations"] = sum(1 for m in members if m["metrics"]["limit_violation"])
        row["cycles"] = sum(1 for m in members if m["metrics"].get("limit_cycle"))
        unloads = [m["metrics"]["unloads"] for m in members if m["metrics"]["unloads"] is not None]
        row["unloads"] = float(np.mean(unloads)) if unloads else None
        rows.append(row)
    return rows


def _table(
    records: Sequence[Mapping[str, Any]], by: Sequence[str], separator: str = " / "
) -> tuple[list, list]:
    header = [*by, "policy", "n"]
    header += [title for _, title, _ in SUMMARY_METRICS]
    header += ["unsettled", "refused", "violations", "cycles", "unloads"]
    body = []
    for row in summarize(records, by):
        cells = [str(row[k]) for k in by] + [row["policy"], str(row["episodes"])]
        for metric, _, scale in SUMMARY_METRICS:
            mean, worst = row[metric]
            if mean is None:
                cells.append("–")
            else:
                text = f"{_fmt(mean * scale)}{separator}{_fmt(worst * scale)}"
                if metric == "settling_time_s" and row["unsettled"]:
                    text += " *"
                cells.append(text)
        cells += [str(row["unsettled"]), str(row["refused"]), str(row["violations"])]
        cells.append(str(row["cycles"]))
        cells.append(_fmt(row["unloads"]))
        body.append(cells)
    return header, body


def markdown_table(
    records: Sequence[Mapping[str, Any]], by: Sequence[str] = ("family", "nonidealities")
) -> str:
    """The per-family table (mean / worst of each metric) as Markdown."""
    header, body = _table(records, by)
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(cells) + " |" for cells in body]
    note = (
        "\nEach cell is mean / worst over the group's episodes (docs/metrics.md, E11); "
        "settling time over the episodes that settled, `*` where some did not (`unsettled`)."
    )
    return "\n".join(lines) + "\n" + note + "\n"


def write_markdown_table(
    records: Sequence[Mapping[str, Any]],
    path: str | os.PathLike,
    by: Sequence[str] = ("family", "nonidealities"),
) -> str:
    """Write :func:`markdown_table` to ``path`` atomically; returns the text."""
    text = markdown_table(records, by)
    atomic_write_text(path, text)
    return text


def print_table(
    records: Sequence[Mapping[str, Any]],
    by: Sequence[str] = ("family", "nonidealities"),
    title: str | None = None,
    console: Any = None,
) -> None:
    """Print the summary table with rich: each metric cell is the mean over the worst."""
    from rich.console import Console
    from rich.markup import escape
    from rich.table import Table

    console = console or Console()
    if not console.is_terminal:
        console.width = max(console.width, 200)
    header, body = _table(records, by, separator="\n")
    table = Table(title=title, caption="cells: mean (top) and worst (bottom)")
    for i, name in enumerate(header):
        table.add_column(escape(name), justify="left" if i <= len(by) else "right")
    previous = None
    for cells in body:
        group = tuple(cells[: len(by)])
        if previous is not None and group != previous:
            table.add_section()
        previous = group
        table.add_row(*(escape(cell) for cell in cells))
    console.print(table)
