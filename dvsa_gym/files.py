"""Files written atomically: a run that is interrupted never leaves half a file (the lowest
layer: the env package writes scenarios with it, the agents their models, records and figures).

Every model, config, record, table and figure that dvsa-gym writes goes through
:func:`atomic_write` (a temporary file in the same folder, then ``os.replace``).
"""

from __future__ import annotations

import json
import os
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any


def atomic_write(path: str | os.PathLike, write: Callable[[str], None]) -> None:
    """Call ``write(temporary_path)``, then move the temporary file onto ``path`` in one step
    (os.replace, same folder), so that an interrupted run never leaves half a file."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    descriptor, temporary = tempfile.mkstemp(
        dir=path.parent, prefix=f".{path.stem}.", suffix=path.suffix or ".tmp"
    )
    os.close(descriptor)
    try:
        write(temporary)
        os.chmod(temporary, 0o644)  # mkstemp creates 0600; results and models are for sharing
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    def write(temporary: str) -> None:
        with open(temporary, "w", encoding="utf-8", newline="") as file:
            file.write(text)
            file.flush()
            os.fsync(file.fileno())

    atomic_write(path, write)


def write_json(path: str | os.PathLike, data: Any) -> None:
    """JSON (no NaN or inf: a missing value is null) written atomically."""
    atomic_write_text(path, json.dumps(data, indent=1, allow_nan=False) + "\n")
