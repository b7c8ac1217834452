"""Benchmark results as data.

Every benchmark writes one JSON file into ``benchmarks/results/`` with :func:`save`: its raw
figures (the script's own fields), where they came from (the command, the commit, the date,
the machine with its CPU model, the package versions) and the table a reader wants
(``tables``: a title, column names and rows of formatted cells). ``render_results.py`` turns
those files into the tables of ``benchmarks/README.md`` and of the docs' performance page, so
the tables a user reads are the last run's and say which command and CPU made them.

A table's cells are strings formatted by the benchmark that measured them; the renderer only
lays them out, so one renderer serves every benchmark.
"""

from __future__ import annotations

import datetime as dt
import json
import shlex
import subprocess
import sys
from pathlib import Path

from gailjax.provenance import machine_info

RESULTS = Path(__file__).resolve().parent / "results"


def _git(*args: str) -> str | None:
    try:
        run = subprocess.run(
            ["git", *args],
            cwd=Path(__file__).resolve().parent,
            capture_output=True,
            text=True,
            timeout=10,
            check=False,
        )
    except (OSError, subprocess.TimeoutExpired):
        return None
    return run.stdout.strip() if run.returncode == 0 else None


def _commit() -> str | None:
    commit = _git("rev-parse", "--short", "HEAD")
    if commit and _git("status", "--porcelain", "--untracked-files=no"):
        commit += "-dirty"
    return commit


# the commit the benchmark's code came from: read when the script starts (it imports this),
# not when it saves, so a long run is not credited to commits made while it ran
STARTED_AT = _commit()


def provenance(script: str, argv: list[str] | None) -> dict:
    """What made a result: the command as one would type it (without an ``--out`` elsewhere:
    the result is where it was written), the commit the run started from (``-dirty`` when the
    working tree had changes), the UTC date and the machine."""
    args = sys.argv[1:] if argv is None else list(argv)
    args = _without_out(args)
    return {
        "command": shlex.join(["python", f"benchmarks/{script}.py", *args]),
        "commit": STARTED_AT,
        "date_utc": dt.datetime.now(dt.UTC).isoformat(timespec="seconds"),
        "machine": machine_info(),
    }


def _without_out(args: list[str]) -> list[str]:
    out, skip = [], False
    for a in args:
        if skip:
            skip = False
        elif a == "--out":
            skip = True
        elif not a.startswith("--out="):
            out.append(a)
    return out


def table(title: str, columns: list[str], rows: list[list], note: str | None = None) -> dict:
    """One table of a result: ``rows`` of cells (formatted here with ``str`` if not already)."""
    if any(len(row) != len(columns) for row in rows):
        raise ValueError(f"table {title!r}: every row needs {len(columns)} cells")
    out = {"title": title, "columns": list(columns), "rows": [[str(c) for c in r] for r in rows]}
    if note:
        out["note"] = note
    return out


def save(
    out: Path, script: str, payload: dict, tables: list[dict], argv: list[str] | None = None
) -> Path:
    """Write ``payload`` (the raw figures) with its provenance and ``tables`` to ``out``."""
    record = {"benchmark": script, **provenance(script, argv), "tables": tables, **payload}
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(json.dumps(record, indent=2, default=_plain) + "\n")
    print(f"wrote {out}")
    return out


def _plain(value):
    if isinstance(value, Path):
        return str(value)
    try:
        import numpy as np

        if isinstance(value, np.generic):
            return value.item()
        if isinstance(value, np.ndarray):
            return value.tolist()
    except ImportError:  # pragma: no cover
        pass
    raise TypeError(f"not JSON data: {type(value).__name__}")
