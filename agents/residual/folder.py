"""The model folder of a training run: ``config.json`` kept in step with every model file the
run saves (docs/residual.md, "Model files").

``config.json`` holds the residual task, the run's options and versions, the fingerprints of
the task (``task_sha256``) and of every model file of the folder (``files``: the sha256 of each
one's ``policy.pth``, its role and decisions), what ``model.zip`` is (``model``), the kept
model's validation record (``selected``), the overrides of a resume (``overrides``), one entry
per session (``sessions``) and the run's ``status``: ``training`` while it runs (with its
``process``), then ``finished``, ``interrupted`` (Ctrl-C, SIGTERM) or ``failed`` (an exception,
under ``error``). A folder left at ``training`` by a process that is gone was killed
(:func:`run_notes` says so; the next resume records it as ``interrupted``).
"""

from __future__ import annotations

import os
import socket
import time
from pathlib import Path
from typing import Any

from agents.residual.config import MODEL_FILE, ResidualConfig, save_config
from agents.residual.modelfile import describe, file_entry, save_model

RUNNING = "training"
KILLED = "interrupted (killed: its process ended without writing a status)"


def process_record() -> dict[str, Any]:
    return {"pid": os.getpid(), "host": socket.gethostname()}


def process_alive(process: Any) -> bool:
    """True if ``process`` (``{"pid", "host"}`` of ``config.json``) is a live process here."""
    if not isinstance(process, dict) or process.get("host") != socket.gethostname():
        return False
    pid = process.get("pid")
    if not isinstance(pid, int) or pid <= 0:
        return False
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def run_notes(data: dict[str, Any], folder: str | os.PathLike) -> list[str]:
    """What a reader of the folder should know about its run (an interrupted or live run)."""
    status = data.get("status")
    if status == RUNNING:
        if process_alive(data.get("process")):
            return [f"{folder}: the run is still training (pid {data['process']['pid']})"]
        return [
            f"{folder}: the run was {KILLED}; its files are its last complete saves "
            f"(python train.py --resume {Path(folder) / 'checkpoint.zip'} --out {folder})"
        ]
    if status in ("interrupted", "failed"):
        return [f"{folder}: the run {status} at {data.get('num_timesteps')} decisions"]
    return []


class RunFolder:
    """``config.json`` of a run in memory, written (atomically) after every model saved.

    Args:
        out: the model folder.
        config: the residual task.
        data: every field of ``config.json`` but ``residual`` and ``signature``.
    """

    def __init__(self, out: str | os.PathLike, config: ResidualConfig, data: dict[str, Any]):
        self.out = Path(out)
        self.config = config
        self.data = data
        self.data.setdefault("files", {})

    def save(
        self, model: Any, path: str | os.PathLike, role: str, selected: dict | None = None
    ) -> dict[str, Any]:
        """:func:`agents.residual.modelfile.save_model`, then ``config.json`` records it."""
        path = Path(path)
        record = save_model(
            model, path, self.config, role, run_name=self.data.get("run_name"), selected=selected
        )
        if path.parent == self.out:
            self.data["files"][path.name] = file_entry(record)
            if path.name == MODEL_FILE:
                self.data["model"] = describe(record)
                self.data["selected"] = selected
        self.data["policy"] = record["policy"]
        self.write()
        return record

    def role(self, name: str) -> str | None:
        entry = self.data["files"].get(name)
        return None if entry is None else entry["role"]

    def write(self) -> None:
        save_config(self.out, self.config, self.data)

    def finish(self, status: str, **fields: Any) -> None:
        """The session's end: ``status`` and ``fields`` recorded, the process entry removed."""
        self.data.pop("process", None)
        self.data.update(status=status, **fields)
        session = self.data["sessions"][-1]
        session.update(
            status=status,
            num_timesteps=fields.get("num_timesteps"),
            ended_utc=time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        )
        self.write()
