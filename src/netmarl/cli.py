"""The ``netmarl`` command line: ``scenarios``, ``train``, ``evaluate``.

Bad input ends in one line on stderr and exit status 2; ``--debug`` shows the traceback.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence

__all__ = ["main"]


def _cmd_scenarios(args: argparse.Namespace) -> int:
    from rich.console import Console
    from rich.table import Table

    from netmarl.envs import SCENARIOS

    table = Table(title="netmarl scenarios")
    for col in ("scenario", "agents", "obs size", "actions", "episode", "simulator",
                "description"):
        table.add_column(col)
    for name, e in SCENARIOS.items():
        table.add_row(name, e.agents, e.obs_sizes, e.action_sizes, e.episode, e.simulator,
                      e.description)
    Console(width=140).print(table)
    return 0


COMMANDS: dict[str, Callable[[argparse.Namespace], int]] = {"scenarios": _cmd_scenarios}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="netmarl",
        description="Networked multi-agent RL: ImagComm, NeurComm and baselines.")
    parser.add_argument("--debug", action="store_true", help="show full tracebacks on errors")
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("scenarios", help="print the table of scenarios")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return COMMANDS[args.command](args)
    except (ValueError, FileNotFoundError, RuntimeError, OSError) as err:
        if args.debug:
            raise
        print(f"netmarl {args.command}: error: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print(f"netmarl {args.command}: interrupted", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
