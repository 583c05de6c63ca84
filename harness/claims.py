"""Claims on trainings: two grids on one store never train the same model at once.

A grid holds an exclusive ``fcntl.flock`` on a file named after a task's training key while it trains
and logs that task. Another grid that reaches the same training (the same command run twice, or an
overlapping one) finds the claim taken and runs its other tasks first; when only claimed tasks are
left it waits for them, then reads the store again: jobs the first grid finished are skipped, and a
model it stored is loaded instead of trained. The lock files sit beside a SQLite store
(``<store>.claims/``), so every grid writing to that file shares them; for a server URI they sit under
the grid's staging directory and only grids on that machine see each other (see docs/faults.md,
"Two grids on one store at once"). A lock dies with its process: a killed grid leaves no stale claim.
"""

from __future__ import annotations

import fcntl
import os
from pathlib import Path
from typing import IO

from harness.tracking import sqlite_path


class Claims:
    """Non-blocking exclusive claims, one lock file per key under ``root``; re-entrant in one process."""

    def __init__(self, root: Path) -> None:
        self.root = root
        self._held: dict[str, IO] = {}

    def acquire(self, key: str) -> bool:
        """Take the claim on ``key``; False when another process holds it."""
        if key in self._held:
            return True
        self.root.mkdir(parents=True, exist_ok=True)
        f = (self.root / f"{key}.lock").open("a")
        try:
            fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            f.close()
            return False
        f.truncate(0)
        f.write(f"{os.getpid()}\n")  # who holds it, for a person looking at the folder
        f.flush()
        self._held[key] = f
        return True

    def release(self, key: str) -> None:
        f = self._held.pop(key, None)
        if f is not None:
            fcntl.flock(f, fcntl.LOCK_UN)
            f.close()

    def release_all(self) -> None:
        for key in list(self._held):
            self.release(key)


def claims_root(tracking_uri: str, staging_root: Path) -> Path:
    """Where a grid's claims live: beside a SQLite store, else under the staging directory."""
    db = sqlite_path(tracking_uri)
    return staging_root / "_claims" if db is None else db.with_name(db.name + ".claims")
