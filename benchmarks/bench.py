"""netmarl's benchmarks: one command line, a subcommand per question.

    python benchmarks/bench.py throughput cacc|atsc   training and environment steps per second
    python benchmarks/bench.py scaling cacc|atsc      cost per agent-step over graph sizes
    python benchmarks/bench.py floor cacc|atsc        training against its floor (bare compute;
                                                      SUMO alone)
    python benchmarks/bench.py breakdown cacc|atsc    where a training step's time goes
    python benchmarks/bench.py ab ...                 two variants in alternating fresh
                                                      processes, the paired ratio
    python benchmarks/bench.py act-step               the compiled acting step three ways
    python benchmarks/bench.py device --device cuda   training on a GPU, torch platoon
    python benchmarks/bench.py memory ...             RSS over a long netmarl train run
    python benchmarks/bench.py suite [--quick]        everything BENCHMARKS.md shows, then report
    python benchmarks/bench.py report                 BENCHMARKS.md from the stored results

Each measurement writes a JSON file under ``benchmarks/results/`` (named by what it measures),
which holds the command that produced it; ``report`` renders ``BENCHMARKS.md`` from them.
"""

from __future__ import annotations

import argparse
import shlex
import sys
from collections.abc import Sequence

import ab
import act_step
import atsc
import cacc
import device
import memory
import report
import suite

#: subjects measured for both scenario families: ``bench.py SUBJECT cacc|atsc``
SUBJECTS = {
    "throughput": "training and environment steps per second",
    "scaling": "cost per agent-step over graph sizes",
    "floor": "training against its floor: the bare compute (CACC), SUMO alone (ATSC)",
    "breakdown": "where a training step's time goes",
}


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="benchmarks/bench.py", description=__doc__,
                                     formatter_class=argparse.RawDescriptionHelpFormatter)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    for subject, text in SUBJECTS.items():
        families = sub.add_parser(subject, help=text, description=text.capitalize() + ".")
        family = families.add_subparsers(dest="family", required=True, metavar="FAMILY")
        cacc.add_parser(subject, family)
        atsc.add_parser(subject, family)
    for module in (ab, act_step, device, memory, suite, report):
        module.add_parser(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    argv = list(sys.argv[1:] if argv is None else argv)
    args = build_parser().parse_args(argv)
    args.command_line = "python benchmarks/bench.py " + shlex.join(argv)
    return args.run(args) or 0


if __name__ == "__main__":
    sys.exit(main())
