"""A results store that loses nothing: append-only JSON lines, one ``write`` + ``fsync`` per row.

A row is complete iff its line ends in a newline. A process killed mid-write (``kill -9``)
leaves at most a torn last line; opening the store for writing cuts it off, and readers skip it.
Running again into the same folder skips every key already finished, so a sweep resumes with
no lost, duplicated or corrupt rows.
"""

from __future__ import annotations

import json
import os
from pathlib import Path


class Store:
    FILENAME = "runs.jsonl"

    def __init__(self, folder: str | Path):
        self.folder = Path(folder)
        self.path = self.folder / self.FILENAME

    def rows(self) -> list[dict]:
        """Every complete row, in order, the first one per key."""
        if not self.path.exists():
            return []
        data = self.path.read_bytes()
        complete = data[: data.rfind(b"\n") + 1]  # a torn last line has no newline
        rows, seen = [], set()
        for line in complete.splitlines():
            if not line.strip():
                continue
            row = json.loads(line)
            if row["key"] not in seen:
                seen.add(row["key"])
                rows.append(row)
        return rows

    def finished_keys(self) -> set[str]:
        return {row["key"] for row in self.rows()}

    def append(self, row: dict) -> None:
        """Write one row durably: a single ``write`` of the whole line, then ``fsync``."""
        if "key" not in row:
            raise ValueError("row: every row needs a 'key'")
        line = (json.dumps(row, sort_keys=True, allow_nan=False) + "\n").encode()
        self._repair()
        fd = os.open(self.path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
        try:
            written = os.write(fd, line)
            if written != len(line):  # a short write: cut it off again, and say so
                os.ftruncate(fd, os.fstat(fd).st_size - written)
                raise OSError(f"short write to {self.path}: {written} of {len(line)} bytes")
            os.fsync(fd)
        finally:
            os.close(fd)

    def _repair(self) -> None:
        """Cut off a torn last line left by a killed writer (only the unterminated tail)."""
        self.folder.mkdir(parents=True, exist_ok=True)
        if not self.path.exists():
            return
        size = self.path.stat().st_size
        if size == 0:
            return
        with open(self.path, "rb+") as f:
            f.seek(-1, os.SEEK_END)
            if f.read(1) == b"\n":
                return
            f.seek(0)
            data = f.read()
            f.truncate(data.rfind(b"\n") + 1)
            f.flush()
            os.fsync(f.fileno())
