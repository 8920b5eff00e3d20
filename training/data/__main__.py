"""``python -m training.data <command> ...``: the dataset tools, one small dispatcher.

    stats   the dataset table of episode stores (Markdown, --json)        training.data.stats_table
    export  episode stores -> LeRobot dataset v3.0                          training.data.lerobot_export

A new command (``generate``, ``curate``, ...) is one import and one line in ``COMMANDS``: a ``main(argv) -> int``
that parses its own arguments.
"""

from __future__ import annotations

import sys
from collections.abc import Callable

from training.data import lerobot_export, stats_table

COMMANDS: dict[str, Callable[[list[str]], int]] = {
    "stats": stats_table.main,
    "export": lerobot_export.main,
}


def main(argv: list[str] | None = None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if not argv or argv[0] in ("-h", "--help"):
        print(__doc__.strip())
        print(f"\ncommands: {', '.join(COMMANDS)}")
        return 0 if argv else 2
    name, rest = argv[0], argv[1:]
    if name not in COMMANDS:
        print(f"unknown command {name!r}; valid: {', '.join(COMMANDS)}", file=sys.stderr)
        return 2
    return COMMANDS[name](rest)


if __name__ == "__main__":
    sys.exit(main())
