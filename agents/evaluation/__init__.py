"""The evaluation harness: score any policy with SB3's ``predict()`` on ``DVSA-Torque-v0``.

One module per concept:

- :mod:`~agents.evaluation.protocol`: :class:`Policy`, all the harness needs of a policy;
- :mod:`~agents.evaluation.suites`: :class:`EvalCase` and the named suites, as data;
- :mod:`~agents.evaluation.cases`: a case's scenario, ``--scenario`` cases, case records;
- :mod:`~agents.evaluation.runner`: the episode runner on the native vector env;
- :mod:`~agents.evaluation.metrics`: step response, segments and episode metrics
  (docs/metrics.md);
- :mod:`~agents.evaluation.records`: records as JSON and CSV;
- :mod:`~agents.evaluation.tables`: per-family summary tables;
- :mod:`~agents.evaluation.figures`: Figs. 7 and 8.

The harness knows no concrete policy: :mod:`agents.policies` builds them by name for the CLIs.
The names below are re-exported so that ``agents.evaluation.evaluate`` and friends stay where
the docs name them.
"""

from __future__ import annotations

from agents.evaluation.cases import case_record, resolve_scenario, scenario_case
from agents.evaluation.figures import plot_application, plot_step_responses
from agents.evaluation.metrics import (
    CONSTANT_KINDS,
    EPISODE_KEYS,
    LIMIT_CYCLE_MIN_SEGMENT,
    LIMIT_CYCLE_THRESHOLD,
    SATURATION_FRACTION,
    SEGMENT_KEYS,
    SETTLING_BAND,
    STEADY_STATE_TAIL,
    STEP_KINDS,
    Breakpoint,
    episode_metrics,
    limit_cycle_amplitude,
    reference_breakpoints,
    split_segments,
    steady_state_error,
    step_response,
    trapezoid,
)
from agents.evaluation.protocol import Policy
from agents.evaluation.records import csv_text, records_of, write_records
from agents.evaluation.runner import (
    CONTROL_PERIOD,
    CaseResult,
    Episode,
    Trace,
    evaluate,
    figure_cases,
    run_case,
)
from agents.evaluation.tables import (
    SUMMARY_METRICS,
    markdown_table,
    print_table,
    summarize,
    write_markdown_table,
)

__all__ = [
    "Breakpoint",
    "CONSTANT_KINDS",
    "CONTROL_PERIOD",
    "CaseResult",
    "EPISODE_KEYS",
    "Episode",
    "LIMIT_CYCLE_MIN_SEGMENT",
    "LIMIT_CYCLE_THRESHOLD",
    "Policy",
    "SATURATION_FRACTION",
    "SEGMENT_KEYS",
    "SETTLING_BAND",
    "STEADY_STATE_TAIL",
    "STEP_KINDS",
    "SUMMARY_METRICS",
    "Trace",
    "case_record",
    "csv_text",
    "episode_metrics",
    "evaluate",
    "figure_cases",
    "limit_cycle_amplitude",
    "markdown_table",
    "plot_application",
    "plot_step_responses",
    "print_table",
    "records_of",
    "reference_breakpoints",
    "resolve_scenario",
    "run_case",
    "scenario_case",
    "split_segments",
    "steady_state_error",
    "step_response",
    "summarize",
    "trapezoid",
    "write_markdown_table",
    "write_records",
]
