"""A results store that loses nothing: append-only JSON lines, one ``write`` + ``fsync`` per row.

A row is complete iff its line ends in a newline. A process killed mid-write (``kill -9``)
leaves at most a torn last line; opening the store for writing cuts it off, and readers skip it.
A line in the middle that is not a row (a disk or editor accident) is reported with its file
and line number and skipped by readers; a writer (:meth:`Store.repair`) moves it to
``runs.quarantine.jsonl``, never dropping it, and the run it belonged to is simply not
finished, so the next sweep recomputes it. Running again into the same folder skips every key
already finished, so a sweep resumes with no lost, duplicated or corrupt rows. A sweep holds
:meth:`Store.lock` for its lifetime: a second sweep into the same folder is refused.

Runs whose task raised are recorded, the same way (one fsync'd line each, append-only), in
``errors.jsonl`` beside the rows (:meth:`Store.append_error`): the task's key, its runs' keys,
its configuration and the traceback. A failed run has no row, so the next sweep retries it;
:meth:`Store.failed` lists the runs whose latest attempt failed and that have no row yet.
"""

from __future__ import annotations

import contextlib
import fcntl
import json
import os
from pathlib import Path

from gailjax.errors import GailjaxError
from gailjax.settings import PROTOCOL_VERSION


class Store:
    FILENAME = "runs.jsonl"
    QUARANTINE = "runs.quarantine.jsonl"
    ERRORS = "errors.jsonl"
    LOCKFILE = ".lock"

    def __init__(self, folder: str | Path):
        self.folder = Path(folder)
        self.path = self.folder / self.FILENAME
        self.errors_path = self.folder / self.ERRORS
        if self.folder.exists() and not self.folder.is_dir():
            raise GailjaxError(f"{self.folder}: exists and is not a folder; choose another --out")

    def _read(self) -> tuple[list[tuple[int, dict]], list[tuple[int, str, bytes]]]:
        """(rows as (line number, row), bad lines as (line number, reason, raw bytes)) of the
        complete lines."""
        if not self.path.exists():
            return [], []
        data = self.path.read_bytes()
        complete = data[: data.rfind(b"\n") + 1]  # a torn last line has no newline
        rows, bad, seen = [], [], set()
        for number, line in enumerate(complete.split(b"\n")[:-1], start=1):
            if not line.strip():
                continue
            try:
                row = json.loads(line)
            except (json.JSONDecodeError, UnicodeDecodeError) as err:
                bad.append((number, f"not JSON ({err.msg if hasattr(err, 'msg') else err})", line))
                continue
            if not isinstance(row, dict) or not isinstance(row.get("key"), str):
                bad.append((number, "not a row (no 'key')", line))
                continue
            if row["key"] not in seen:
                seen.add(row["key"])
                rows.append((number, row))
        return rows, bad

    def rows(self) -> list[dict]:
        """Every complete row, in order, the first one per key (bad lines: :meth:`bad_lines`)."""
        return [row for _, row in self._read()[0]]

    def numbered_rows(self) -> list[tuple[int, dict]]:
        """:meth:`rows` with the line number of each, for messages that name the line."""
        return self._read()[0]

    def bad_lines(self) -> list[str]:
        """One message per line in the middle that is not a row: file, line number, why."""
        return [f"{self.path}:{n}: {why}" for n, why, _ in self._read()[1]]

    def finished_keys(self) -> set[str]:
        return {row["key"] for row in self.rows()}

    def append(self, row: dict) -> None:
        """Write one row durably: a single ``write`` of the whole line, then ``fsync``."""
        if "key" not in row:
            raise GailjaxError("row: every row needs a 'key'")
        _append_line(self.path, json.dumps(row, sort_keys=True, allow_nan=False))

    def append_error(self, record: dict) -> None:
        """Record a failed task durably in the error log: ``record`` has the task's ``key``,
        its runs' ``keys``, its ``config`` and the ``traceback`` (see :func:`error_record`)."""
        if not isinstance(record.get("keys"), list):
            raise GailjaxError("error record: needs the 'keys' of the runs that failed")
        _append_line(self.errors_path, json.dumps(record, sort_keys=True, default=str))

    def errors(self) -> list[dict]:
        """Every complete record of the error log, in order (a torn last line is skipped)."""
        if not self.errors_path.exists():
            return []
        records = []
        for line in self.errors_path.read_bytes().split(b"\n")[:-1]:
            try:
                record = json.loads(line)
            except (json.JSONDecodeError, UnicodeDecodeError):
                continue
            if isinstance(record, dict) and isinstance(record.get("keys"), list):
                records.append(record)
        return records

    def failed(self) -> dict[str, dict]:
        """``run key -> its latest error record``, for the runs that failed and have no row
        (a later sweep that finished a run removes it from here)."""
        finished = self.finished_keys()
        latest = {key: r for r in self.errors() for key in r["keys"]}
        return {key: r for key, r in latest.items() if key not in finished}

    def repair(self) -> list[str]:
        """Cut a torn last line, and move every bad middle line to the quarantine file (kept,
        not dropped); returns the messages of the lines moved. For writers (a sweep)."""
        self._cut_torn_tail()
        _, bad = self._read()
        if not bad:
            return []
        numbers = {n for n, _, _ in bad}
        lines = self.path.read_bytes().split(b"\n")[:-1]
        keep = b"".join(line + b"\n" for i, line in enumerate(lines, start=1) if i not in numbers)
        quarantine = self.folder / self.QUARANTINE
        with open(quarantine, "ab") as f:
            for n, why, line in bad:
                record = {"file": str(self.path), "line": n, "why": why}
                f.write(json.dumps(record).encode() + b"\n" + line + b"\n")
            f.flush()
            os.fsync(f.fileno())
        tmp = self.path.with_name(self.path.name + ".tmp")
        with open(tmp, "wb") as f:
            f.write(keep)
            f.flush()
            os.fsync(f.fileno())
        tmp.replace(self.path)
        return [f"{self.path}:{n}: {why}; moved to {quarantine}" for n, why, _ in bad]

    @contextlib.contextmanager
    def lock(self):
        """Hold the folder for one sweep: an OS lock, released when the process ends, however
        it ends. A second holder is refused with a clear error."""
        self.folder.mkdir(parents=True, exist_ok=True)
        fd = os.open(self.folder / self.LOCKFILE, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except BlockingIOError:
                holder = os.pread(fd, 32, 0).decode(errors="replace").strip() or "?"
                raise GailjaxError(
                    f"{self.folder}: another sweep (pid {holder}) is writing into this folder; "
                    "wait for it to finish, or sweep into another --out"
                ) from None
            os.ftruncate(fd, 0)
            os.pwrite(fd, str(os.getpid()).encode(), 0)
            yield self
        finally:
            os.close(fd)  # releases the lock

    def _cut_torn_tail(self) -> None:
        """Cut off a torn last line left by a killed writer (only the unterminated tail)."""
        self.folder.mkdir(parents=True, exist_ok=True)
        _cut_torn_tail(self.path)


def _append_line(path: Path, text: str) -> None:
    """Append ``text`` as one line durably: a torn tail cut off first, then a single
    ``write`` of the whole line and ``fsync``."""
    line = (text + "\n").encode()
    path.parent.mkdir(parents=True, exist_ok=True)
    _cut_torn_tail(path)
    fd = os.open(path, os.O_WRONLY | os.O_APPEND | os.O_CREAT, 0o644)
    try:
        written = os.write(fd, line)
        if written != len(line):  # a short write: cut it off again, and say so
            os.ftruncate(fd, os.fstat(fd).st_size - written)
            raise OSError(f"short write to {path}: {written} of {len(line)} bytes")
        os.fsync(fd)
    finally:
        os.close(fd)


def _cut_torn_tail(path: Path) -> None:
    """Cut off a torn last line of ``path`` (only the unterminated tail)."""
    if not path.exists() or path.stat().st_size == 0:
        return
    with open(path, "rb+") as f:
        f.seek(-1, os.SEEK_END)
        if f.read(1) == b"\n":
            return
        f.seek(0)
        data = f.read()
        f.truncate(data.rfind(b"\n") + 1)
        f.flush()
        os.fsync(f.fileno())


# --- the store's checks: rows of one protocol and one set of settings per folder ------------


def check_protocol(store: Store) -> None:
    """A store's rows must all come from this evaluation protocol: numbers measured under
    another are not comparable, and resuming would mix them."""
    old = [r["key"] for r in store.rows() if r.get("protocol") != PROTOCOL_VERSION]
    if old:
        raise GailjaxError(
            f"{store.path}: {len(old)} rows (e.g. {old[0]!r}) were measured under another "
            f"evaluation protocol than this gailjax's (version {PROTOCOL_VERSION}); "
            "sweep into a new folder, or delete the old runs.jsonl"
        )


def settings_difference(theirs, ours, *, them: str = "the rows", us: str = "this grid") -> str:
    """``"n_eval_episodes: 3 in the rows, 6 in this grid; [gail] epochs: ..."``: each setting
    where two :func:`sweep_settings` differ (``None``: settings not recorded)."""

    def flat(settings) -> dict:
        if not isinstance(settings, dict):
            return {"settings": "not recorded" if settings is None else settings}
        out = {}
        for name, value in settings.items():
            if name == "gail" and isinstance(value, dict):
                out.update({f"[gail] {k}": v for k, v in value.items()})
            else:
                out[name] = value
        return out

    a, b = flat(theirs), flat(ours)
    missing = "(not set)"
    return "; ".join(
        f"{name}: {a.get(name, missing)!r} in {them}, {b.get(name, missing)!r} in {us}"
        for name in sorted(set(a) | set(b))
        if a.get(name, missing) != b.get(name, missing)
    )


def check_settings(store: Store, settings: dict) -> None:
    """Every row of ``store`` must have been made with ``settings`` (:func:`sweep_settings`):
    a run key names a run's spec only, so a resume with other settings would keep rows made
    the old way beside rows made the new way. A folder holds the rows of one set of settings;
    rows an earlier gailjax wrote do not record theirs, and are refused too."""
    rows = store.rows()
    unrecorded = [r["key"] for r in rows if "sweep_settings" not in r]
    if unrecorded:
        raise GailjaxError(
            f"{store.path}: {len(unrecorded)} rows (e.g. {unrecorded[0]!r}) do not record the "
            "settings they were made with (an earlier gailjax wrote them: its run keys left out "
            "n_eval_episodes and the [gail] settings), so a resume could mix them with rows "
            "made otherwise; sweep into a new --out (`gailjax tables` still reads this folder)"
        )
    other = [r for r in rows if r["sweep_settings"] != settings]
    if other:
        difference = settings_difference(other[0]["sweep_settings"], settings)
        raise GailjaxError(
            f"{store.path}: {len(other)} rows (e.g. {other[0]['key']!r}) were made with other "
            f"settings than this grid's ({difference}); a resume would mix the two: sweep into "
            "a new --out, or give the grid the folder's settings"
        )


def check_same_settings(path, rows: list[dict]) -> None:
    """The rows of one table must share their settings (:func:`sweep_settings`; rows of an
    earlier gailjax, which recorded none, go together): other numbers are not comparable."""
    first = rows[0].get("sweep_settings") if rows else None
    other = next((r for r in rows if r.get("sweep_settings") != first), None)
    if other is not None:
        difference = settings_difference(
            first, other.get("sweep_settings"), them=repr(rows[0]["key"]), us=repr(other["key"])
        )
        raise GailjaxError(
            f"{path}: its rows were made with different settings ({difference}); tables of "
            "them would mix numbers that are not comparable: keep each set of settings in its "
            "own folder"
        )
