"""What the evaluation harness needs of a policy: SB3's ``predict()``.

The classical controllers of :mod:`agents.classical` and the learned policies of
:mod:`agents.residual` both have it, so one evaluator scores them alike; the harness imports
neither.
"""

from __future__ import annotations

from typing import Any, Protocol

import numpy as np


class Policy(Protocol):
    """What the evaluator needs of a policy (SB3's ``predict``)."""

    def predict(
        self,
        observation: np.ndarray,
        state: Any = None,
        episode_start: np.ndarray | None = None,
        deterministic: bool = True,
    ) -> tuple[dict[str, np.ndarray], Any]: ...
