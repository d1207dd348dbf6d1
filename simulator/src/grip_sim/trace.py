"""The per-step CSV trace, streamed to a hidden temporary file beside the
target and renamed over it only when complete."""

from __future__ import annotations

import csv
import os
from pathlib import Path

COLUMNS = (
    "t", "robot", "x", "y", "yaw", "vx", "vy", "wz", "terrain", "friction",
    "cmd_linear", "cmd_angular", "applied_linear", "applied_angular", "collisions",
)  # fmt: skip


class TraceWriter:
    def __init__(self, path: str | os.PathLike):
        self.path = Path(path)
        self.part = self.path.with_name(f".{self.path.name}.part")
        self._file = open(self.part, "w", newline="", encoding="utf-8")
        self._csv = csv.writer(self._file)
        self._csv.writerow(COLUMNS)
        self.rows = 0

    def row(self, *values) -> None:
        self._csv.writerow(values)
        self.rows += 1

    def finish(self) -> None:
        self._file.close()
        os.replace(self.part, self.path)

    def abandon(self) -> None:
        self._file.close()
        self.part.unlink(missing_ok=True)
