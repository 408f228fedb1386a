"""``netmarl sweep | plot | report | effects``: registered into the main parser by
:mod:`netmarl.cli`.

Errors are raised as ``ValueError`` / ``FileNotFoundError`` / ``RuntimeError`` / ``OSError``,
which the main CLI turns into one line on stderr and exit status 2.
"""

from __future__ import annotations

import argparse
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

__all__ = ["register"]

Handler = Callable[[argparse.Namespace], int]


def _split(text: str | None) -> list[str] | None:
    return None if text is None else [t.strip() for t in text.split(",") if t.strip()]


def _seeds(text: str | None) -> list[int] | None:
    if text is None:
        return None
    from netmarl.evaluate import parse_seeds

    return parse_seeds(text)


def _value(text: str) -> Any:
    """YAML scalar rules, plus ``1e-5`` as a float (YAML 1.1 reads it as a string)."""
    from netmarl.config import parse_value

    value = parse_value(text)
    if isinstance(value, str):
        try:
            return float(value)
        except ValueError:
            return value
    return value


def _pairs(pairs: Sequence[str], flag: str, as_list: bool) -> dict[str, Any]:
    """``KEY=VALUE`` (or ``KEY=V1,V2`` for ``--grid``) -> dict, values YAML-parsed."""
    out: dict[str, Any] = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"{flag} {pair!r}: expected KEY=VALUE"
                             + (",VALUE..." if as_list else ""))
        parsed = [_value(v) for v in value.split(",") if v.strip()] if as_list \
            else _value(value)
        out[key.strip()] = parsed
    return out


def _spec_from_args(args: argparse.Namespace) -> Any:
    from netmarl.experiments.sweep import load_spec

    return load_spec(
        args.file, root=args.root, scenarios=_split(args.scenarios), algos=_split(args.algos),
        seeds=_seeds(args.seeds), steps=args.steps,
        overrides=_pairs(args.set, "--set", as_list=False),
        grid=_pairs(args.grid, "--grid", as_list=True), grid_algos=_split(args.grid_algos),
        eval_seeds=args.eval_seeds, eval_episodes=args.eval_episodes, workers=args.workers,
        ray_address=args.ray_address, ray_listen_all=args.ray_listen_all or None)


def cmd_sweep(args: argparse.Namespace) -> int:
    """``netmarl sweep``: 0 if every run finished, 1 if any failed."""
    from netmarl.experiments.runner import run_sweep
    from netmarl.experiments.sweep import expand, point_state

    spec = _spec_from_args(args)
    points = expand(spec)
    if args.dry_run:
        for p in points:
            print(f"{point_state(p):9s} {p.name}  ({p.total_steps} steps, "
                  f"{len(p.eval_seeds)} eval episodes)")
        print(f"sweep: {len(points)} runs under {Path(spec.root).resolve()}")
        return 0
    rows = run_sweep(spec, points, progress=not args.no_progress)
    failed = [r for r in rows if r["status"] == "failed"]
    print(f"sweep: {len(rows) - len(failed)} of {len(rows)} runs finished, {len(failed)} failed"
          f"; results in {Path(spec.root).resolve() / 'sweep_results.csv'}")
    return 1 if failed else 0


def cmd_plot(args: argparse.Namespace) -> int:
    """``netmarl plot ROOT --out DIR``."""
    from netmarl.experiments.plots import plot_all

    made, skipped = plot_all(args.root, args.out, formats=tuple(_split(args.formats) or ()),
                             band=args.band)
    for path in made:
        print(f"wrote {path}")
    for name, why in skipped.items():
        print(f"skipped {name}: {why}")
    return 0


def cmd_report(args: argparse.Namespace) -> int:
    """``netmarl report ROOT --out report.md [--figures DIR] [--export-csv DIR]``."""
    from netmarl.experiments.report import write_report

    out = write_report(args.root, args.out, figures=args.figures, export_csv=args.export_csv)
    print(f"wrote {out}")
    if args.export_csv:
        print(f"wrote the figure and table data to {args.export_csv}")
    return 0


def cmd_effects(args: argparse.Namespace) -> int:
    """``netmarl effects ROOT --out effects.md``."""
    from netmarl.experiments.effects import write_effects

    print(f"wrote {write_effects(args.root, args.out)}")
    return 0


def _add_sweep(sub: Any) -> None:
    sw = sub.add_parser(
        "sweep", help="train and evaluate scenarios x algorithms x seeds x grid values",
        description="Each point trains (or resumes) one run folder under ROOT and evaluates it; "
        "finished runs are skipped. Flags override the sweep file's fields.")
    sw.add_argument("file", nargs="?", help="YAML sweep file (see netmarl.experiments.sweep)")
    sw.add_argument("--root", help="runs root (default: runs)")
    sw.add_argument("--scenarios", help="comma list, e.g. cacc_catchup,cacc_slowdown")
    sw.add_argument("--algos", help="comma list, e.g. ia2c,neurcomm,imagcomm")
    sw.add_argument("--seeds", help="comma list or START:STOP[:STEP] (default 0)")
    sw.add_argument("--steps", type=int, help="total control steps per run (preset: 1M)")
    sw.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="fixed override for every run, the keys of `netmarl train --set` "
                    "(a2c.lr=0.001, env.n_vehicles=16; repeatable)")
    sw.add_argument("--grid", action="append", default=[], metavar="KEY=V1,V2",
                    help="grid key and values, e.g. protocol.imag_weight=0.01,0.1,1,10,100")
    sw.add_argument("--grid-algos", help="comma list of algorithms the grid applies to")
    sw.add_argument("--eval-episodes", type=int, help="evaluation episodes (default 50)")
    sw.add_argument("--eval-seeds", help="START:STOP[:STEP] or comma list (default 2000:2500:10)")
    sw.add_argument("--workers", type=int, help="local worker processes (default 1)")
    sw.add_argument("--ray-address", help="run on Ray: auto, HOST:PORT, or local (start one; "
                    "needs --ray-listen-all)")
    sw.add_argument("--ray-listen-all", action="store_true",
                    help="accept that --ray-address local starts a Ray cluster listening on "
                    "every network interface, unauthenticated (Ray offers no loopback-only "
                    "mode); refused without it")
    sw.add_argument("--dry-run", action="store_true", help="list the runs and their state only")
    sw.add_argument("--no-progress", action="store_true", help="no overall progress bar")


def _add_plot_report(sub: Any) -> None:
    pl = sub.add_parser("plot", help="the paper's figures from a runs root",
                        description="Figures 3, 4, 5, 7, 8 and the CACC trajectories, each "
                        "where its data exists. ROOT is a runs root or a --export-csv folder.")
    pl.add_argument("root", help="runs root (or a folder written by report --export-csv)")
    pl.add_argument("--out", required=True, help="output folder for the figures")
    pl.add_argument("--formats", default="png,svg", help="comma list (default png,svg)")
    pl.add_argument("--band", choices=("std", "ci95"), default="std",
                    help="learning-curve band over seeds: +-1 std (paper) or bootstrap 95%% CI")
    rp = sub.add_parser("report", help="Tables 1 and 2 beside the paper's numbers (markdown)")
    rp.add_argument("root", help="runs root (or a folder written by --export-csv)")
    rp.add_argument("--out", default="report.md", help="markdown file (default report.md)")
    rp.add_argument("--figures", help="figures folder to link (default: <out folder>/figures)")
    rp.add_argument("--export-csv", metavar="DIR",
                    help="also write the small CSVs the figures and tables are made from")
    ef = sub.add_parser("effects", help="a training study's table of effects (markdown)",
                        description="Each variant of a study root (a sweep's method folders "
                        "<algo>__<key>=<value>) beside its base (<algo>): greedy and sampled "
                        "scores, collisions, the entropy at the end and the imagination target's "
                        "variance at the start and the end.")
    ef.add_argument("root", help="the study's runs root")
    ef.add_argument("--out", default="effects.md", help="markdown file (default effects.md)")


def register(sub: Any) -> dict[str, Handler]:
    """Add ``sweep``, ``plot``, ``report`` and ``effects`` to the main CLI's subparsers.

    Args:
        sub: the ``argparse`` subparsers object of ``netmarl``.

    Returns:
        Subcommand name -> handler returning the exit status.
    """
    _add_sweep(sub)
    _add_plot_report(sub)
    return {"sweep": cmd_sweep, "plot": cmd_plot, "report": cmd_report, "effects": cmd_effects}
