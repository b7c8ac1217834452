"""The bodies of the commands :mod:`gailjax.cli` parses, one module a command (``extract``,
``report``, ``sweep``, ``tables``, ``train_expert``, ``envs``, ``export``), each with
``run(args)``: what the command does, over the library, and what it prints. The CLI imports a
command's module only when that command runs, so ``gailjax --help`` imports none of them."""

from __future__ import annotations

import sys

INTERRUPTED = 130  # the exit code of a command ended by Ctrl-C (128 + SIGINT), as shells use


def indent(text: str) -> str:
    return "\n".join("  " + line for line in text.splitlines())


def say(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


def __getattr__(name: str):
    if name == "export_tree":  # its name before the package: `gailjax export`'s body
        from gailjax.commands import export

        return export.run
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
