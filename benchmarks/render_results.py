"""Make the results tables of benchmarks/README.md (and the docs' performance page) from the
JSON files the benchmarks wrote into benchmarks/results/.

    python benchmarks/render_results.py           # rewrite the tables from the results
    python benchmarks/render_results.py --check   # exit 1 if a table is not the results'

Each table says the command that made it, the commit, the date and the CPU, so a figure is
never read without its machine. The text between the markers is generated; edit the results
(by running a benchmark), not the tables.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
RESULTS = HERE / "results"
README = HERE / "README.md"
DOCS_PAGE = HERE.parent / "docs" / "performance_results.md"
BEGIN, END = "<!-- results:begin (made by benchmarks/render_results.py) -->", "<!-- results:end -->"

# the order a reader meets them in; a result file not named here comes after, by name
ORDER = (
    "tree_predict",
    "rollout_throughput",
    "host_backend",
    "host_vector",
    "cold_start",
    "extractors",
    "quality",
    "gail_run",
    "sweep",
    "train_experts",
    "disc_layouts",
)


def _escape(cell: str) -> str:
    return str(cell).replace("|", "\\|").replace("\n", " ")


def markdown_table(t: dict) -> str:
    lines = [f"**{t['title']}**", ""]
    lines.append("| " + " | ".join(_escape(c) for c in t["columns"]) + " |")
    lines.append("|" + "|".join("---" for _ in t["columns"]) + "|")
    lines += ["| " + " | ".join(_escape(c) for c in row) + " |" for row in t["rows"]]
    if t.get("note"):
        lines += ["", t["note"]]
    return "\n".join(lines)


def _machine(record: dict) -> str:
    machine = record.get("machine", {})
    cpu = machine.get("cpu_model") or machine.get("processor") or "unknown CPU"
    flags = machine.get("cpu_flags") or []
    wide = (
        "AVX-512"
        if any(f.startswith("avx512") for f in flags)
        else ("AVX2" if "avx2" in flags else None)
    )
    jax = machine.get("versions", {}).get("jax", "?")
    cores = machine.get("cpu_count", "?")
    return f"{cpu}{f' ({wide})' if wide else ''}, {cores} cores, jax {jax}"


def section(record: dict) -> str:
    name = record.get("benchmark", "?")
    head = [
        f"### `{name}.py`",
        "",
        f"`{record.get('command', '?')}` at commit `{record.get('commit') or '?'}`, "
        f"{record.get('date_utc', '?')}, on {_machine(record)}.",
    ]
    tables = record.get("tables") or []
    if not tables:
        return "\n".join([*head, "", "(this result file has no tables)"])
    return "\n\n".join(["\n".join(head), *(markdown_table(t) for t in tables)])


def load(results: Path = RESULTS) -> list[dict]:
    records = []
    for path in sorted(results.glob("*.json")):
        record = json.loads(path.read_text())
        if "tables" not in record:  # an older result file, from before results as data
            continue
        record.setdefault("benchmark", path.stem)
        records.append(record)
    rank = {name: i for i, name in enumerate(ORDER)}
    return sorted(records, key=lambda r: (rank.get(r["benchmark"], len(ORDER)), r["benchmark"]))


def render(records: list[dict]) -> str:
    if not records:
        return (
            "No result has been recorded yet: run a benchmark, then "
            "`python benchmarks/render_results.py`."
        )
    return "\n\n".join(section(r) for r in records)


def replaced(text: str, body: str, where: str) -> str:
    if BEGIN not in text or END not in text:
        raise SystemExit(f"{where}: the markers {BEGIN!r} and {END!r} are missing")
    head, rest = text.split(BEGIN, 1)
    _, tail = rest.split(END, 1)
    return f"{head}{BEGIN}\n\n{body}\n\n{END}{tail}"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--check", action="store_true", help="only check that the tables match")
    parser.add_argument("--results", type=Path, default=RESULTS)
    args = parser.parse_args(argv)
    body = render(load(args.results))
    targets = {README: replaced(README.read_text(), body, str(README))}
    if DOCS_PAGE.parent.exists():
        targets[DOCS_PAGE] = (  # included by docs/performance.md, under a heading of its own
            "<!-- made by python benchmarks/render_results.py from benchmarks/results/*.json: "
            "do not edit -->\n\n" + body + "\n"
        )
    stale = [p for p, text in targets.items() if not p.exists() or p.read_text() != text]
    if args.check:
        for p in stale:
            print(f"{p}: not the tables of {args.results}; run python benchmarks/render_results.py")
        return 1 if stale else 0
    for p in stale:
        p.write_text(targets[p])
        print(f"wrote {p}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
