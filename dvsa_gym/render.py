"""Matplotlib rendering of an episode: torque, reference and stiffness level over time."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np


def render_history(
    history: Sequence[tuple[float, float, float, int]], num_levels: int
) -> np.ndarray:
    """RGB image (H, W, 3) uint8 of (time_s, torque, torque_ref, level) samples."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    data = np.asarray(history, dtype=float).reshape(-1, 4)
    fig = Figure(figsize=(6.4, 4.0), dpi=80)
    canvas = FigureCanvasAgg(fig)
    ax_torque, ax_level = fig.subplots(2, 1, sharex=True, height_ratios=[3, 1])
    ax_torque.plot(data[:, 0], data[:, 2], "k--", lw=1.0, label="reference")
    ax_torque.plot(data[:, 0], data[:, 1], "C0", lw=1.2, label="torque")
    ax_torque.set_ylabel("torque [Nm]")
    ax_torque.legend(loc="upper right", fontsize=8)
    ax_level.step(data[:, 0], data[:, 3], "C1", where="post")
    ax_level.set_ylim(-0.5, num_levels - 0.5)
    ax_level.set_ylabel("level")
    ax_level.set_xlabel("time [s]")
    fig.tight_layout()
    canvas.draw()
    return np.asarray(canvas.buffer_rgba())[..., :3].copy()
