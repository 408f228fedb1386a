"""The ``netmarl`` command line: ``scenarios``, ``algorithms``, ``train``, ``evaluate``,
``tune-linear`` (here) and ``sweep``, ``plot``, ``report`` (:mod:`netmarl.experiments.cli`).

Bad input ends in one line on stderr and exit status 2; ``--debug`` shows the traceback.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path
from typing import Any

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
        agents, obs, actions = _network_sizes(name) or (e.agents, e.obs_sizes, e.action_sizes)
        table.add_row(name, agents, obs, actions, e.episode, e.simulator, e.description)
    Console(width=140).print(table)
    return 0


def _network_sizes(name: str) -> tuple[str, str, str] | None:
    """Agents, state and action sizes of a RESCO map read from its network file, or None
    (another scenario, or sumo-rl not installed)."""
    from netmarl.envs.atsc.custom import custom_layout, resco_files
    from netmarl.envs.atsc.netfile import read_net
    from netmarl.envs.resco import RESCO_MAPS

    if name not in RESCO_MAPS:
        return None
    try:
        net, _ = resco_files(name)
    except ValueError:
        return None
    layout = custom_layout(read_net(net, any_network=True), dedupe=False)

    def span(values: tuple[int, ...]) -> str:
        return str(min(values)) if min(values) == max(values) else f"{min(values)}-{max(values)}"

    return str(layout.n_agents), span(layout.obs_sizes), span(layout.action_sizes)


def _cmd_algorithms(args: argparse.Namespace) -> int:
    import importlib

    from netmarl.algos import ALGORITHMS, protocol_class
    from netmarl.envs import scenario_names
    from netmarl.presets import preset_names

    for key in ALGORITHMS:
        doc = importlib.import_module(protocol_class(key).__module__).__doc__ or ""
        print(f"{key:15s} {doc.strip().splitlines()[0] if doc.strip() else ''}")
    print("\npresets (`netmarl train --preset NAME`):")
    for scenario in scenario_names():
        print(f"  {scenario:18s} {', '.join(preset_names(scenario))}")
    return 0


def _overrides(pairs: Sequence[str]) -> dict[str, object]:
    from netmarl.config import parse_value

    out: dict[str, object] = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key:
            raise ValueError(f"--set {pair!r}: expected KEY=VALUE (e.g. a2c.lr=0.001)")
        out[key.strip()] = parse_value(value)
    return out


def _plain_path(flag: str, text: str) -> Path:
    """``text`` as a path with no ``..`` component (no escaping a folder via ``..``;
    docs/reliability.md).

    Raises:
        ValueError: naming the flag, if ``text`` is empty or has a ``..`` component.
    """
    path = Path(text)
    if not text.strip() or ".." in path.parts:
        raise ValueError(f"{flag} {text!r}: give a plain folder path without '..' components")
    return path


def _cmd_train(args: argparse.Namespace) -> int:
    from netmarl.runconfig import default_run_dir, resolve_config
    from netmarl.train import train

    run_dir = _plain_path("--run-dir", args.run_dir) if args.run_dir is not None else None
    overrides = _overrides(args.set)
    for flag, key in ((args.steps, "total_steps"), (args.seed, "seed"), (args.envs, "num_envs")):
        if flag is not None:
            overrides[key] = flag
    if args.compile:
        overrides["compile"] = True
    if args.device is not None:
        overrides["device"] = args.device
    cfg = resolve_config(args.scenario, args.algo, overrides, preset=args.preset)
    run_dir = run_dir or default_run_dir(cfg, _plain_path("--root", args.root))
    path = train(cfg, run_dir, fresh=args.fresh, progress=not args.no_progress)
    print(f"run folder: {path}")
    return 0


def _cmd_evaluate(args: argparse.Namespace) -> int:
    from netmarl.evaluate import DEFAULT_SEEDS, check_seeds, parse_seeds

    seeds = parse_seeds(args.seeds) if args.seeds else list(DEFAULT_SEEDS)
    if args.episodes is not None:
        if args.episodes < 1:
            raise ValueError(f"--episodes must be >= 1, got {args.episodes}")
        seeds = seeds[: args.episodes] if args.seeds else check_seeds(
            range(2000, 2000 + 10 * args.episodes, 10), f"--episodes {args.episodes}")
    if args.envs is not None and args.envs < 1:
        raise ValueError(f"--envs must be >= 1, got {args.envs}")
    summary, folder = _evaluation(args, seeds)
    extra = "".join(f", {k} {summary[k]:.2f}" for k in
                    ("avg_queue_length", "avg_speed_mps", "trip_delay_s") if k in summary)
    others = [f"{r} {summary[f'{r}_mean_reward']:.2f}" for r in READ_OUT_CHOICES
              if f"{r}_mean_reward" in summary]
    if others:
        extra += f" (other read-outs: {', '.join(others)})"
    where = (f" of {Path(summary['checkpoint']).name} (step {summary['trained_steps']:,})"
             if "checkpoint" in summary else "")
    if args.controller:
        from netmarl.baselines import CONTROLLER_NOTES

        where = f" ({CONTROLLER_NOTES[args.controller]})"
        if "region" in summary:
            from netmarl.linear import REGIONS

            where = (f" ({REGIONS[summary['region']]}, (alpha, beta) = "
                     f"{_pairs_text(summary['gains'])})")
    if "read_out" in summary:
        where += f", {summary['read_out']}"
    print(f"{summary['scenario']} {summary['algo']}{where}: mean reward per step "
          f"{summary['mean_reward']:.2f} +- {summary['std_reward']:.2f} over "
          f"{summary['episodes']} episodes{extra} -> {folder}")
    return 0


def _evaluation(args: argparse.Namespace, seeds: list[int]) -> tuple[dict[str, Any], Path]:
    """Run the evaluation ``netmarl evaluate`` asks for; its summary and its folder.

    ``--set`` takes ``env.KEY=VALUE`` as every command does and changes the conditions from
    a base: a RUN_DIR's own settings (for the run, or with ``--controller`` for a controller),
    else the scenario's defaults. Without ``--set`` the evaluation goes to ``eval/``, with it
    to ``conditions/<name>/``, so that a run and a controller evaluated with the same
    ``--set`` on the same base share a condition.
    """
    from netmarl.evaluate import CONDITIONS_DIR, evaluate, read_run_config
    from netmarl.runconfig import env_overrides

    pairs = _overrides(args.set)
    if args.controller and args.device is not None:
        raise ValueError("--device places a trained run's networks; a --controller has none")
    if args.controller and args.read_out is not None:
        raise ValueError("--read-out chooses how a trained policy acts; a --controller has none")
    if args.gains and not args.controller:
        raise ValueError("--gains is for --controller linear")
    if args.run_dir and args.scenario:
        raise ValueError("give a RUN_DIR or --scenario, not both (a run knows its scenario)")
    if args.run_dir:
        cfg = read_run_config(args.run_dir)
        scenario, base = cfg.scenario, cfg.env
    elif args.controller and args.scenario:
        scenario, base = args.scenario, {}
    else:
        raise ValueError("give a RUN_DIR, or --controller with --scenario")
    changes = env_overrides(pairs, scenario)
    if args.controller:
        from netmarl.baselines import NETWORK_KEYS, controller_run_dir, evaluate_controller

        if not args.run_dir:  # a network of the user's own is the scenario, not a condition
            base = {k: changes.pop(k) for k in list(changes) if k in NETWORK_KEYS}
        summary = evaluate_controller(scenario, args.controller, args.root, seeds,
                                      num_envs=args.envs, env_overrides=base,
                                      conditions=changes, name=args.name, gains=args.gains)
        method = str(summary.get("method", args.controller))  # linear: its region's folder
        parent = controller_run_dir(args.root, scenario, method, base)
    else:
        summary = evaluate(args.run_dir, seeds, num_envs=args.envs, checkpoint=args.checkpoint,
                           env_overrides=changes, name=args.name, device=args.device or "cpu",
                           read_out=args.read_out)
        parent = Path(args.run_dir)
    condition = summary.get("condition")
    folder = parent / CONDITIONS_DIR / str(condition) if condition else parent / "eval"
    return summary, folder


def _pairs_text(pairs: Sequence[Sequence[float]]) -> str:
    return ", ".join(f"({a:g}, {b:g})" for a, b in pairs)


def _cmd_tune_linear(args: argparse.Namespace) -> int:
    from netmarl.evaluate import parse_seeds
    from netmarl.linear import (
        REGIONS,
        VALIDATION_SEEDS,
        method_name,
        parse_grid_values,
        tune_linear,
    )
    from netmarl.runconfig import env_overrides

    grid: dict[str, object] = {}
    for pair in args.grid:
        key, sep, values = pair.partition("=")
        if not sep or key.strip() not in ("alpha", "beta"):
            raise ValueError(f"--grid {pair!r}: expected alpha=VALUES or beta=VALUES")
        grid[key.strip()] = parse_grid_values(values)
    seeds = parse_seeds(args.seeds) if args.seeds else list(VALIDATION_SEEDS)
    region = "free" if args.unrestricted else "hull"
    out = _plain_path("--out", args.out) if args.out is not None else None
    tuned = tune_linear(args.scenario, region, grid.get("alpha"), grid.get("beta"), seeds,
                        env_overrides(_overrides(args.set), args.scenario, "tune-linear"),
                        _plain_path("--root", args.root), out,
                        per_follower=args.per_follower)
    path = out or Path(args.root) / args.scenario / method_name(
        region, args.per_follower) / "gains.json"
    how = ", per follower" if args.per_follower else ""
    print(f"{args.scenario} linear ({REGIONS[region]}{how}): (alpha, beta) = "
          f"{_pairs_text(tuned.gains)}, the best of {len(tuned.grid_alpha)} x "
          f"{len(tuned.grid_beta)} pairs: mean reward per step "
          f"{tuned.validation_mean_reward:.2f} on {len(seeds)} validation episodes "
          f"({tuned.validation_collisions} collided) -> {path}")
    return 0


COMMANDS: dict[str, Callable[[argparse.Namespace], int]] = {
    "scenarios": _cmd_scenarios, "algorithms": _cmd_algorithms, "train": _cmd_train,
    "evaluate": _cmd_evaluate, "tune-linear": _cmd_tune_linear}


#: the choices of ``evaluate --read-out`` (netmarl.rollout.READ_OUTS, without importing torch)
READ_OUT_CHOICES = ("greedy", "sampled", "mixed")

#: the choices of ``--device`` (the ``device`` key of a run config)
DEVICES = ("cpu", "cuda", "auto")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="netmarl",
        description="Networked multi-agent RL: ImagComm, NeurComm and baselines.")
    parser.add_argument("--debug", action="store_true", help="show full tracebacks on errors")
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("scenarios", help="print the table of scenarios")
    sub.add_parser("algorithms", help="list the algorithms")
    tr = sub.add_parser("train", help="train one run (resumes an existing run folder)",
                        description="Train one (scenario, algorithm, seed) run from its preset. "
                        "Re-running the same command resumes from the last checkpoint.")
    tr.add_argument("--scenario", required=True, help="scenario key (see `netmarl scenarios`)")
    tr.add_argument("--algo", required=True, help="algorithm key (see `netmarl algorithms`)")
    tr.add_argument("--preset", default="paper",
                    help="hyper-parameter preset: paper (the reference settings, default) or "
                    "tuned (netmarl's recipe; see `netmarl algorithms`)")
    tr.add_argument("--steps", type=int, help="total control steps (preset: 1,000,000)")
    tr.add_argument("--seed", type=int, help="run seed (default 0)")
    tr.add_argument("--envs", type=int, help="env copies B stepped together (default 1)")
    tr.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="override a config key: top-level keys bare (seed=1), the others "
                    "dotted: a2c.lr=0.001, protocol.imag_weight=10, env.n_vehicles=16; the same "
                    "keys as sweep and (env. alone) evaluate (repeatable)")
    tr.add_argument("--run-dir", help="run folder (default ROOT/<scenario>/<algo>/seed<k>)")
    tr.add_argument("--root", default="runs", help="runs root for the default folder")
    tr.add_argument("--fresh", action="store_true", help="wipe the run folder and start over")
    tr.add_argument("--compile", action="store_true",
                    help="compile the rollout step, the update and the optimiser step "
                    "(faster at small B; about a minute of compilation first; needs a C++ "
                    "compiler)")
    tr.add_argument("--device", choices=DEVICES,
                    help="where the networks train: cpu, cuda or auto (a GPU if torch sees one); "
                    "CACC with env.backend=torch runs its platoons there too (preset: cpu)")
    tr.add_argument("--no-progress", action="store_true", help="no progress bar")
    ev = sub.add_parser(
        "evaluate", help="evaluate a trained run on held-out seeds",
        description="Evaluate a trained run (or a baseline controller) on held-out seeds. CACC: "
                    "the arg-max policy (Table 1), beside the same policy sampled and its "
                    "mixed read-out (each follower's expected OVM gains); ATSC: sampled "
                    "actions. Writes RUN_DIR/eval/ (summary.json, episodes.csv, traffic.csv). "
                    "With --set env.KEY=VALUE a run is evaluated under changed conditions "
                    "(demand, route files, episode length, CACC starts) that keep its agents, "
                    "spaces and graph, filed in RUN_DIR/conditions/<name>/; a controller with "
                    "the same --set (on the same RUN_DIR, or the scenario's defaults) lands in "
                    "the same <name>, and `netmarl report` sets them side by side.")
    ev.add_argument("run_dir", nargs="?", help="a run folder written by `netmarl train`; with "
                    "--controller, the controller is evaluated under this run's settings (the "
                    "way to a controller on an atsc_custom network)")
    ev.add_argument("--episodes", type=int, help="number of episodes (default 50)")
    ev.add_argument("--seeds", help="START:STOP[:STEP] or a comma list of distinct seeds in "
                    "0..2147483647 (default 2000:2500:10)")
    ev.add_argument("--envs", type=int, help="copies evaluated together")
    ev.add_argument("--checkpoint", help="checkpoint file (default: the newest)")
    ev.add_argument("--device", choices=DEVICES,
                    help="where the trained policy acts: cpu (default), cuda or auto; CACC with "
                    "env.backend=torch runs its platoons there too")
    ev.add_argument("--read-out", choices=READ_OUT_CHOICES,
                    help="how the trained policy acts for mean_reward: greedy (the arg-max, "
                    "CACC's default), sampled (ATSC's default) or mixed (its distribution as "
                    "expected OVM gains, CACC only); summary.json records it as read_out, and "
                    "CACC plays the other two beside it (<read_out>_mean_reward); another than "
                    "the scenario's default is filed in conditions/read_out=<read-out>/")
    ev.add_argument("--controller", help="evaluate a non-learning baseline instead of a run: "
                    "greedy, fixed_time, max_pressure (ATSC), ovm_0..ovm_3 (CACC constant OVM "
                    "level), linear (CACC constant gains from `netmarl tune-linear`)")
    ev.add_argument("--gains", help="gains file of --controller linear (default "
                    "ROOT/<scenario>/linear_hull/gains.json); results go to "
                    "ROOT/<scenario>/linear_hull or linear_free, the file's search region")
    ev.add_argument("--scenario", help="scenario of --controller (or give a RUN_DIR)")
    ev.add_argument("--root", default="runs", help="runs root for --controller results")
    ev.add_argument("--set", action="append", default=[], metavar="env.KEY=VALUE",
                    help="a changed environment setting, dotted as for train and sweep "
                    "(env.flow_rate=500, env.initial_low=2.5); the bare form (flow_rate=500) "
                    "is refused, since train and sweep read bare keys as top-level ones. A "
                    "run refuses one that changes its agents, spaces or graph (repeatable)")
    ev.add_argument("--name", help="folder name of the evaluation under --set "
                    "(default: key=value of each override, joined by __)")
    tl = sub.add_parser(
        "tune-linear", help="tune a CACC linear controller's constant gains on validation "
        "episodes",
        description="Score every (alpha, beta) of a grid, the same OVM gains for every "
        "follower, on the validation episodes (default 5000:5500:10, disjoint from the "
        "evaluation seeds) and keep the best mean reward per step. Writes "
        "ROOT/<scenario>/linear_hull (or linear_free)/gains.json and grid.csv; evaluate it "
        "with `netmarl evaluate --controller linear --gains FILE`.")
    tl.add_argument("--scenario", required=True, choices=("cacc_catchup", "cacc_slowdown"))
    region = tl.add_mutually_exclusive_group()
    region.add_argument("--hull", action="store_true",
                        help="gains inside the hull of the four action levels, [0, 0.5] each "
                        "(the default)")
    region.add_argument("--unrestricted", action="store_true",
                        help="larger gains, [0, 1 / (2 control_interval)] each (5 at 0.1 s)")
    tl.add_argument("--grid", action="append", default=[], metavar="GAIN=VALUES",
                    help="alpha=V1,V2,... or beta=START:STOP:STEP (STOP included); default 21 "
                    "values over the region, for each gain")
    tl.add_argument("--per-follower", action="store_true",
                    help="then one pass over the followers, each trying every pair of the grid "
                    "while the others keep theirs (N times the episodes); writes "
                    "linear_<region>_per_follower/")
    tl.add_argument("--seeds", help="validation episodes, START:STOP[:STEP] or a comma list "
                    "(default 5000:5500:10)")
    tl.add_argument("--root", default="runs", help="runs root of the default gains file")
    tl.add_argument("--out", help="gains file to write (grid.csv goes beside it)")
    tl.add_argument("--set", action="append", default=[], metavar="env.KEY=VALUE",
                    help="a scenario setting, dotted as for train and sweep "
                    "(env.n_vehicles=16); evaluate with the same (repeatable)")
    try:  # sweep / plot / report live with the experiment tooling
        from netmarl.experiments.cli import register
    except ImportError:
        pass
    else:
        COMMANDS.update(register(sub))
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    from netmarl.stopping import TrainingInterrupted

    try:
        return COMMANDS[args.command](args)
    except TrainingInterrupted as stop:
        print(f"netmarl {args.command}: {stop}", file=sys.stderr)
        return 128 + stop.signum
    except BrokenPipeError:  # output piped into e.g. `head`, which closed early
        sys.stdout = open(os.devnull, "w")  # noqa: SIM115 - silence the interpreter's flush
        return 0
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
