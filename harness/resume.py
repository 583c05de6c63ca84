"""Resume files: a training run killed part way (a session's end, a dead worker) goes on where it was."""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

#: a training run with a resume file writes it after the first step that ends this many seconds after the last
#: ($HARNESS_RESUME_EVERY_S overrides it; 0 writes after every step)
RESUME_EVERY_S = 300.0
#: the staging root a grid uses unless told otherwise; its resume files are under ``RESUME_DIR``
STAGING_ROOT = Path("results") / "staging"
RESUME_DIR = "_resume"


def saved_step(path: Path) -> int | None:
    """The training step a resume file was written after (None: not a resume file this harness reads)."""
    import torch

    try:
        return int(torch.load(path, map_location="cpu", weights_only=True)["state"]["step"])
    except Exception:  # noqa: BLE001  (unreadable, truncated or of another layout)
        return None


class ResumeFile:
    """Where a training run keeps what it needs to go on after being killed: the weights, the optimiser
    and schedule, the generator, the step, the fitted statistics, and ``extra`` (the caller's learning
    curves so far, restored into the same dict). Written after a training step to a temporary name and
    moved into place, so a kill mid-write leaves the previous file whole."""

    def __init__(self, path: Path, extra: dict[str, Any] | None = None, every_s: float | None = None) -> None:
        self.path = Path(path)
        self.extra = extra if extra is not None else {}
        if every_s is None:
            every_s = float(os.environ.get("HARNESS_RESUME_EVERY_S", RESUME_EVERY_S))
        self.every_s = every_s
        #: the step training went on from (0: from the start)
        self.resumed_step = 0

    def load(self, shape: dict[str, int]) -> dict[str, Any] | None:
        if not self.path.exists():
            return None
        import torch

        try:
            saved = torch.load(self.path, map_location="cpu", weights_only=True)
        except Exception:  # noqa: BLE001  (an unreadable file is not a reason to fail: train afresh)
            return None
        if saved.get("shape") != shape:  # another dataset size or budget: not this run's
            return None
        self.extra.update(saved["extra"])  # a job added to the task since keeps its (empty) entry
        self.resumed_step = int(saved["state"]["step"])
        return saved["state"]

    def save(self, shape: dict[str, int], state: dict[str, Any]) -> None:
        import torch

        tmp = self.path.with_name(f".{self.path.name}.{os.getpid()}.tmp")
        for last in (False, True):  # the folder may go between the two (``remove`` of another task)
            self.path.parent.mkdir(parents=True, exist_ok=True)
            try:
                torch.save({"shape": shape, "state": state, "extra": self.extra}, tmp)
                os.replace(tmp, self.path)
                return
            except (FileNotFoundError, RuntimeError):  # torch: "Parent directory ... does not exist"
                if last or self.path.parent.is_dir():
                    raise

    def remove(self) -> None:
        """Remove the file, and its folder once empty (a finished grid leaves no staging behind)."""
        self.path.unlink(missing_ok=True)
        try:
            self.path.parent.rmdir()
        except OSError:  # another training's file is there
            pass
