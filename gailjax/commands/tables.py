"""``gailjax tables``: a sweep folder's rows as the paper's tables (Markdown and CSV)."""

from __future__ import annotations

from gailjax.commands import say
from gailjax.errors import GailjaxError
from gailjax.files import write_atomic


def run(args) -> int:
    from gailjax.sweep import Store, comparison_table, paper_table
    from gailjax.sweep.store import check_protocol, check_same_settings
    from gailjax.sweep.tables import check_rows, to_csv, to_markdown

    store = Store(args.dir)
    for message in store.bad_lines():
        say(f"warning: {message}; skipped (the next sweep into {args.dir} quarantines it)")
    check_protocol(store)
    rows = check_rows(store.numbered_rows(), store.path)
    check_same_settings(store.path, rows)
    failed = store.failed()
    if failed:
        say(
            f"tables: {len(failed)} runs failed and have no row (see {store.errors_path}); "
            "the tables leave them out"
        )
    if not rows:
        raise GailjaxError(f"DIR: no finished runs in {Store(args.dir).path}")
    out = args.dir / "tables"
    out.mkdir(parents=True, exist_ok=True)
    envs_seen = sorted({r["config"]["env"] for r in rows})
    tables = {f"paper_{env}": paper_table(rows, env) for env in envs_seen}
    tables["comparison"] = comparison_table(rows)
    for name, table in tables.items():
        write_atomic(out / f"{name}.md", to_markdown(table).encode())
        write_atomic(out / f"{name}.csv", to_csv(table).encode())
        print(f"\n## {name}\n")
        print(to_markdown(table), end="")
    print(f"\nwrote {len(tables)} tables (Markdown and CSV) into {out}")
    return 0
