"""Measure everything ``BENCHMARKS.md`` shows, then render it (``make bench``, ``make
bench-quick``).

Every step is a ``bench.py`` subcommand in a process of its own; a failing step is reported and
the others still run. The full suite takes about two hours on the 2-core machine and should
run alone; ``--quick`` (a few minutes: fewer CACC cases, short ATSC episodes, no compiled ATSC
training, no floors, pairs or scaling of ATSC) writes to ``benchmarks/results/quick/`` and
renders ``BENCHMARKS.md`` there, leaving the full results alone.
"""

from __future__ import annotations

import argparse
import subprocess
import sys
from pathlib import Path

from common import HERE, JEMALLOC, RESULTS, ROOT

#: B = 1, both SUMO scenarios, compiled: the setting every ATSC question is asked in
ATSC_B1 = ["--scenario", "atsc_grid", "--scenario", "atsc_monaco", "--set", "compile=true"]

#: (output file, subcommand and arguments, a file the step needs or None)
CACC_STEPS = [(f"cacc_{s}.json", [s, "cacc"], None)
              for s in ("throughput", "floor", "breakdown", "scaling")]
ATSC_STEPS = [
    ("atsc_throughput.json", ["throughput", "atsc"], None),
    ("atsc_floor_worker.json", ["floor", "atsc", "--compiled-only"], None),
    ("atsc_floor_in_process.json", ["floor", "atsc", "--in-process"], None),
    ("atsc_floor_in_process_static.json", ["floor", "atsc", "--in-process", "--static-signals"],
     None),
    ("atsc_breakdown.json", ["breakdown", "atsc"], None),
    ("atsc_scaling.json", ["scaling", "atsc"], None),
    ("ab_sumo_worker.json", [
        "ab", "--name", "sumo_worker", "--title", "SUMO in its worker process against SUMO in "
        "the training process", *ATSC_B1, "--a-name", "in_process", "--a-set",
        "env.in_process=true", "--b-name", "worker", "--pairs", "2"], None),
    ("ab_sumo_jemalloc.json", [
        "ab", "--name", "sumo_jemalloc", "--title", "SUMO's worker with jemalloc "
        "(env.sumo_preload) against glibc's allocator", *ATSC_B1, "--a-name", "glibc",
        "--b-name", "jemalloc", "--b-set", f"env.sumo_preload={JEMALLOC}", "--floor",
        "--pairs", "2", "--episodes", "3"], JEMALLOC),
    ("ab_in_process_jemalloc.json", [
        "ab", "--name", "in_process_jemalloc", "--title", "The training process with "
        "jemalloc preloaded (SUMO in it) against glibc's allocator", *ATSC_B1, "--set",
        "env.in_process=true", "--a-name", "glibc", "--b-name", "jemalloc", "--b-env",
        f"LD_PRELOAD={JEMALLOC}", "--floor", "--pairs", "2"], JEMALLOC),
    ("ab_update_threads.json", [
        "ab", "--name", "update_threads", "--title", "The update on two threads against one "
        "thread throughout (SUMO in its worker)", *ATSC_B1, "--a-name", "one_thread",
        "--b-name", "update_threads_2", "--b-set", "update_threads=2", "--metric", "netmarl",
        "--pairs", "3"], None),
]
QUICK_STEPS = [(f"cacc_{s}.json", [s, "cacc", "--quick"], None)
               for s in ("throughput", "floor", "breakdown", "scaling")]
QUICK_ATSC_STEPS = [("atsc_throughput.json", ["throughput", "atsc", "--short", "--no-compiled"],
                     None)]


def steps(quick: bool, atsc: bool) -> list[tuple[str, list[str], str | None]]:
    if quick:
        return QUICK_STEPS + (QUICK_ATSC_STEPS if atsc else [])
    return CACC_STEPS + (ATSC_STEPS if atsc else [])


def run_step(out: Path, argv: list[str], needs: str | None) -> bool:
    """One step in its own process, writing ``out``; False if it failed (it is reported, not
    raised)."""
    if needs and not Path(needs).exists():
        print(f"skipped {' '.join(argv[:2])} ({out.name}): {needs} not installed "
              "(Debian: apt install libjemalloc2)")
        return True
    print(f"== bench.py {' '.join(argv)}", flush=True)
    try:
        where = [] if out.parent == RESULTS else ["--out", str(out)]  # else the default
        subprocess.run([sys.executable, str(HERE / "bench.py"), *argv, *where], check=True,
                       cwd=ROOT, timeout=3 * 3600)
    except (subprocess.SubprocessError, OSError) as err:
        print(f"{out.name} failed: {err}")
        return False
    return True


def run(args: argparse.Namespace) -> int:
    import report

    results = args.results or (RESULTS / "quick" if args.quick else RESULTS)
    results.mkdir(parents=True, exist_ok=True)
    failed = [name for name, argv, needs in steps(args.quick, not args.no_atsc)
              if not run_step(results / name, argv, needs)]
    page = results / "BENCHMARKS.md" if args.quick else ROOT / "BENCHMARKS.md"
    report.render(results, page, results / "scaling.png" if args.quick else HERE / "scaling.png",
                  with_analysis=not args.quick)
    if failed:
        print(f"failed: {', '.join(failed)}")
    return 1 if failed else 0


def add_parser(sub: argparse._SubParsersAction) -> None:
    """``bench.py suite``."""
    p = sub.add_parser("suite", help="every measurement of BENCHMARKS.md, then the report",
                       description=__doc__)
    p.add_argument("--quick", action="store_true",
                   help="a few minutes instead of about two hours (to benchmarks/results/quick/)")
    p.add_argument("--no-atsc", action="store_true", help="skip the SUMO measurements")
    p.add_argument("--results", type=Path, default=None,
                   help="write the result files here instead")
    p.set_defaults(run=run)
