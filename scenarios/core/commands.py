"""The entry scripts' dispatch: ``scenarios/bench.py NAME [options]`` runs ``main(options)`` of
the module that NAME stands for (a module of a sub-package, never another script).

A missing or unknown NAME is one line on stderr and exit status 2; ``--help`` lists the names.
"""

from __future__ import annotations

import importlib
import sys
from collections.abc import Mapping, Sequence


def dispatch(commands: Mapping[str, str], doc: str, argv: Sequence[str] | None = None) -> int:
    """Run the command named by ``argv[0]`` (``commands``: name → module with ``main(argv)``)."""
    argv = sys.argv[1:] if argv is None else list(argv)
    prog = sys.argv[0].rsplit("/", 1)[-1] or "scenarios"
    if not argv:
        print(f"{prog}: error: name one of {list(commands)} (see --help)", file=sys.stderr)
        return 2
    if argv[0] in ("-h", "--help"):
        names = "\n".join(f"  {name:<16} ({module})" for name, module in commands.items())
        print(f"{doc.strip()}\n\nusage: {prog} NAME [options]  (NAME --help: its options)\n{names}")
        return 0
    name, rest = argv[0], argv[1:]
    if name not in commands:
        print(
            f"{prog}: error: unknown NAME {name!r}; choose one of {sorted(commands)}",
            file=sys.stderr,
        )
        return 2
    sys.argv[0] = f"{prog} {name}"
    status = importlib.import_module(commands[name]).main(rest)
    return 0 if status is None else int(status)
