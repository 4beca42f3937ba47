"""The paper's figures from evaluation traces: Fig. 7 (steps per level) and Fig. 8 (application),
saved atomically with matplotlib."""

from __future__ import annotations

import os
from collections.abc import Iterable, Mapping
from typing import Any

import numpy as np

from agents.evaluation.metrics import SETTLING_BAND
from agents.evaluation.runner import Trace
from agents.evaluation.suites import APPLICATION_SCENARIO, STEP_SCENARIOS
from dvsa_gym.files import atomic_write


def _save_figure(figure: Any, path: str | os.PathLike) -> None:
    atomic_write(path, lambda temporary: figure.savefig(temporary, dpi=130))


def _colors(labels: Iterable[str]) -> dict[str, Any]:
    import matplotlib

    palette = matplotlib.colormaps["tab10"]
    return {label: palette(i % 10) for i, label in enumerate(labels)}


def plot_step_responses(
    traces: Mapping[str, Mapping[str, Trace]], path: str | os.PathLike, zoom_s: float = 0.1
) -> bool:
    """Fig. 7: the 1 Nm step at each level, every policy overlaid. Top row: torque and
    reference over the first ``zoom_s`` seconds; bottom row: the error tau - r over the whole
    episode, with the 2 % settling band dotted. Returns False if no step trace exists."""
    levels = [name for name in STEP_SCENARIOS if name in traces]
    if not levels:
        return False
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = list(dict.fromkeys(label for name in levels for label in traces[name]))
    colors = _colors(labels)
    figure, axes = plt.subplots(
        2, len(levels), figsize=(3.6 * len(levels), 6.0), squeeze=False, sharey="row"
    )
    for column, name in enumerate(levels):
        first = next(iter(traces[name].values()))
        top, bottom = axes[0, column], axes[1, column]
        top.plot(first.time, first.torque_ref, "k--", lw=1.0, label="reference")
        step = float(np.max(np.abs(first.torque_ref))) or 1.0
        for offset in (-SETTLING_BAND * step, SETTLING_BAND * step):
            bottom.axhline(offset, color="k", ls=":", lw=0.8)
        for label, trace in traces[name].items():
            top.plot(trace.time, trace.torque, color=colors[label], lw=1.2, label=label)
            bottom.plot(trace.time, trace.torque - trace.torque_ref, color=colors[label], lw=1.0)
        top.set_xlim(0.0, min(zoom_s, first.time[-1]))
        bottom.set_xlim(0.0, first.time[-1])
        bottom.set_ylim(-5 * SETTLING_BAND * step, 5 * SETTLING_BAND * step)
        top.set_title(f"{name} (level {name.rsplit('-', 1)[1]})")
        for ax in (top, bottom):
            ax.grid(alpha=0.3)
            ax.set_xlabel("time [s]")
    axes[0, 0].set_ylabel(f"joint torque [Nm], first {zoom_s:g} s")
    axes[1, 0].set_ylabel("error tau - r [Nm], whole episode")
    axes[0, 0].legend(fontsize=8, loc="lower right")
    figure.suptitle("1 Nm step response at each stiffness level (cf. paper Fig. 7)")
    figure.tight_layout()
    _save_figure(figure, path)
    plt.close(figure)
    return True


def plot_application(
    traces: Mapping[str, Mapping[str, Trace]],
    path: str | os.PathLike,
    zoom_s: tuple[float, float] = (6.99, 7.04),
) -> bool:
    """Fig. 8: ``paper-application``, one column per policy; rows: torque and reference,
    stiffness level, motor torque on a shared time axis, and the torque over ``zoom_s`` (the
    5 Nm step at the stiffest level, just after the switch). False if there is no trace."""
    if APPLICATION_SCENARIO not in traces:
        return False
    import matplotlib
    import matplotlib.ticker

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    policy_traces = traces[APPLICATION_SCENARIO]
    labels = list(policy_traces)
    colors = _colors(labels)
    figure, axes = plt.subplots(
        4,
        len(labels),
        figsize=(3.8 * len(labels), 9.0),
        squeeze=False,
        sharey="row",
        gridspec_kw={"height_ratios": (3, 1, 2, 2.5)},
    )
    for column, label in enumerate(labels):
        trace = policy_traces[label]
        ax = axes[0, column]
        ax.plot(trace.time, trace.torque_ref, "k--", lw=1.0, label="reference")
        ax.plot(trace.time, trace.torque, color=colors[label], lw=1.0, label="torque")
        ax.set_title(label)
        ax.legend(fontsize=8, loc="upper left")
        axes[1, column].step(trace.time, trace.stiffness_level, where="post", color="0.3")
        axes[2, column].plot(trace.time, trace.motor_torque, color=colors[label], lw=0.8)
        axes[2, column].set_xlabel("time [s]")
        for row in (1, 2):
            axes[row, column].sharex(axes[0, column])
        zoom = axes[3, column]
        inside = (trace.time >= zoom_s[0]) & (trace.time <= zoom_s[1])
        zoom.plot(trace.time[inside], trace.torque_ref[inside], "k--", lw=1.0)
        zoom.plot(trace.time[inside], trace.torque[inside], color=colors[label], lw=1.0)
        zoom.set_xlim(*zoom_s)
        zoom.xaxis.set_major_locator(matplotlib.ticker.MaxNLocator(4))
        zoom.set_xlabel("time [s]")
        for ax in axes[:, column]:
            ax.grid(alpha=0.3)
    axes[0, 0].set_ylabel("joint torque [Nm]")
    axes[1, 0].set_ylabel("level")
    axes[2, 0].set_ylabel("motor torque [Nm]")
    axes[3, 0].set_ylabel(f"joint torque [Nm],\n{zoom_s[0]:g}-{zoom_s[1]:g} s")
    figure.suptitle("paper-application: steps, ramp and a stiffness switch (cf. paper Fig. 8)")
    figure.tight_layout()
    _save_figure(figure, path)
    plt.close(figure)
    return True
