"""``gailjax export``: the tree of an extract's folder as Python, C or JSON."""

from __future__ import annotations

import json

from gailjax import export
from gailjax.errors import GailjaxError
from gailjax.files import write_atomic
from gailjax.settings import EXPORT_FORMATS


def run(args) -> int:
    """``gailjax export``: the tree of an extract's folder (or a tree file) as Python, C or
    JSON (the one tree file format, with the names), written atomically."""
    tree, env_name, feature_names, action_names = export.read_results_tree(args.results_dir)
    if args.format == "python":
        text = export.to_python(
            tree, feature_names, action_names, env_name=env_name, function_name=args.name
        )
    elif args.format == "c":
        text = export.to_c(
            tree, feature_names, action_names, env_name=env_name, function_name=args.name
        )
    else:
        data = export.to_json(tree, feature_names, action_names, env_name=env_name)
        text = json.dumps(data, indent=2) + "\n"
    base = args.results_dir if args.results_dir.is_dir() else args.results_dir.parent
    out = args.out or base / EXPORT_FORMATS[args.format]
    try:
        is_folder, parent_missing = out.is_dir(), not out.parent.exists()
    except OSError as err:  # a name too long, a path through a file...
        raise GailjaxError(f"--out: cannot write {out} ({err.strerror})") from err
    if is_folder:
        raise GailjaxError(
            f"--out: {out} is a folder; give the file to write, e.g. "
            f"{out / EXPORT_FORMATS[args.format]}"
        )
    if parent_missing:
        raise GailjaxError(f"--out: the folder {out.parent} does not exist")
    try:
        write_atomic(out, text.encode())
    except OSError as err:
        raise GailjaxError(f"--out: cannot write {out} ({err.strerror})") from err
    print(f"wrote {out}")
    return 0
