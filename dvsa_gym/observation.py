"""Layout of the env's flat observation vector: one home for the index of every entry.

Controllers read observations through :class:`ObservationLayout` so that the order is written
down exactly once. All entries are SI (Nm, rad, rad/s); levels are stored as floats.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

DEFAULT_PREVIEW_TIMES = (0.001, 0.002, 0.005, 0.02)
"""Reference preview horizons [s]: the torque reference 1, 2, 5 and 20 ms ahead."""


@dataclass(frozen=True)
class ObservationLayout:
    """Index map of the observation for a given preview horizon.

    | index       | entry                | unit  |
    |-------------|----------------------|-------|
    | 0           | torque_ref (now)     | Nm    |
    | 1 .. P      | torque_ref preview   | Nm    |
    | P+1         | measured torque      | Nm    |
    | P+2         | measured deflection  | rad   |
    | P+3         | deflection rate      | rad/s |
    | P+4         | motor velocity       | rad/s |
    | P+5         | load velocity        | rad/s |
    | P+6         | stiffness level      | -     |
    | P+7         | requested level      | -     |
    | P+8         | switch progress      | -     |
    """

    preview_times: tuple[float, ...] = DEFAULT_PREVIEW_TIMES

    @property
    def num_preview(self) -> int:
        return len(self.preview_times)

    @property
    def size(self) -> int:
        return self.num_preview + 9

    @property
    def torque_ref(self) -> int:
        return 0

    @property
    def preview(self) -> slice:
        return slice(1, 1 + self.num_preview)

    @property
    def torque(self) -> int:
        return self.num_preview + 1

    @property
    def deflection(self) -> int:
        return self.num_preview + 2

    @property
    def deflection_rate(self) -> int:
        return self.num_preview + 3

    @property
    def motor_velocity(self) -> int:
        return self.num_preview + 4

    @property
    def load_velocity(self) -> int:
        return self.num_preview + 5

    @property
    def stiffness_level(self) -> int:
        return self.num_preview + 6

    @property
    def requested_level(self) -> int:
        return self.num_preview + 7

    @property
    def switch_progress(self) -> int:
        return self.num_preview + 8

    def reference_columns(self) -> tuple[int, ...]:
        """Columns of the torque reference now and at each preview horizon, in that order."""
        return (self.torque_ref, *range(self.preview.start, self.preview.stop))

    def entry_columns(self) -> tuple[int, ...]:
        """Columns of (torque, deflection, deflection rate, motor velocity, load velocity,
        stiffness level, requested level, switch progress), the order in which the compiled
        :func:`dvsa_gym.kernels.observe_episodes` writes them."""
        return (
            self.torque,
            self.deflection,
            self.deflection_rate,
            self.motor_velocity,
            self.load_velocity,
            self.stiffness_level,
            self.requested_level,
            self.switch_progress,
        )

    def names(self) -> list[str]:
        """Human-readable name of each entry, in order."""
        preview = [f"torque_ref(t+{h * 1000:g} ms)" for h in self.preview_times]
        return [
            "torque_ref",
            *preview,
            "torque",
            "deflection",
            "deflection_rate",
            "motor_velocity",
            "load_velocity",
            "stiffness_level",
            "requested_level",
            "switch_progress",
        ]

    def bounds(self, num_levels: int, torque_bound: float) -> tuple[np.ndarray, np.ndarray]:
        """(low, high) of the observation Box: the reference and its preview within
        +/- ``torque_bound`` (the scenario bound), the levels and the switch progress within
        their ranges, and the sensor readings, which no physics bounds between terminations,
        within the finite float32 range (so ``contains`` refuses inf and NaN)."""
        finite = float(np.finfo(np.float32).max)
        high = np.full(self.size, finite, dtype=np.float64)
        high[self.torque_ref] = torque_bound
        high[self.preview] = torque_bound
        low = -high
        low[self.stiffness_level] = low[self.requested_level] = 0.0
        high[self.stiffness_level] = high[self.requested_level] = num_levels - 1
        low[self.switch_progress], high[self.switch_progress] = 0.0, 1.0
        return low, high


def observe(
    layout: ObservationLayout,
    torque_ref: np.ndarray,
    measurement,
    stiffness_level: np.ndarray,
    requested_level: np.ndarray,
    switch_progress: np.ndarray,
    out: np.ndarray | None = None,
) -> np.ndarray:
    """Assemble the (N, size) observation from what a real controller can know.

    Args:
        layout: the index map.
        torque_ref: (N, 1 + P) torque reference now and at the preview horizons [Nm].
        measurement: a :class:`dvsa_gym.simulator.Measurement` (sensor readings).
        stiffness_level: (N,) current level (the level being left during a switch).
        requested_level: (N,) the scenario's stiffness request.
        switch_progress: (N,) fraction of a running switch, 0 when idle.
        out: optional preallocated (N, size) array to fill.
    """
    n = torque_ref.shape[0]
    obs = np.empty((n, layout.size)) if out is None else out
    obs[:, list(layout.reference_columns())] = torque_ref
    obs[:, layout.torque] = measurement.torque
    obs[:, layout.deflection] = measurement.deflection
    obs[:, layout.deflection_rate] = measurement.deflection_rate
    obs[:, layout.motor_velocity] = measurement.motor_velocity
    obs[:, layout.load_velocity] = measurement.load_velocity
    obs[:, layout.stiffness_level] = stiffness_level
    obs[:, layout.requested_level] = requested_level
    obs[:, layout.switch_progress] = switch_progress
    return obs
