"""Agents for the DVSA torque task, in three packages whose dependencies point one way:

- :mod:`agents.classical`: the classical controllers (PID, gain-scheduled PID, DRC, DRC-I) and
  their design tools; they know nothing of Gymnasium, SB3 or torch.
- :mod:`agents.evaluation`: the evaluation harness (cases and suites, the episode runner,
  metrics, records, tables, figures); it scores anything with SB3's ``predict()``.
- :mod:`agents.residual`: the learned residual policy on top of a classical controller (its
  task engine, Gymnasium and SB3 envs, training callbacks and model selection).

:mod:`agents.policies` turns a policy name or a model path into a ``predict()`` object for the
CLIs. :func:`make_controller` is re-exported here, where the docs name it.
"""

from __future__ import annotations

from agents.classical import (
    ARC,
    CONTROLLER_NAMES,
    DRC,
    PID,
    Controller,
    GainScheduledPID,
    make_controller,
)

__all__ = [
    "ARC",
    "CONTROLLER_NAMES",
    "Controller",
    "DRC",
    "GainScheduledPID",
    "PID",
    "make_controller",
]
