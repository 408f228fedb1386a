"""The ``netmarl`` command line: ``scenarios``, ``algorithms``, ``train``, ``evaluate`` (here)
and ``sweep``, ``plot``, ``report`` (:mod:`netmarl.experiments.cli`).

Bad input ends in one line on stderr and exit status 2; ``--debug`` shows the traceback.
"""

from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable, Sequence
from pathlib import Path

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
    from netmarl.evaluate import DEFAULT_SEEDS, evaluate, parse_seeds

    seeds = parse_seeds(args.seeds) if args.seeds else list(DEFAULT_SEEDS)
    if args.episodes is not None:
        if args.episodes < 1:
            raise ValueError(f"--episodes must be >= 1, got {args.episodes}")
        seeds = seeds[: args.episodes] if args.seeds else [2000 + 10 * k
                                                            for k in range(args.episodes)]
    if args.controller:
        from netmarl.baselines import evaluate_controller

        if not args.scenario or args.run_dir:
            raise ValueError("--controller needs --scenario and no RUN_DIR")
        if args.device is not None:
            raise ValueError("--device places a trained run's networks; a --controller has none")
        summary = evaluate_controller(args.scenario, args.controller, args.root, seeds,
                                      num_envs=args.envs, env_overrides=_overrides(args.set))
        args.run_dir = str(Path(args.root) / args.scenario / args.controller / "seed0")
    elif not args.run_dir:
        raise ValueError("give a RUN_DIR, or --controller with --scenario")
    else:
        summary = evaluate(args.run_dir, seeds, num_envs=args.envs, checkpoint=args.checkpoint,
                           device=args.device or "cpu")
    extra = "".join(f", {k} {summary[k]:.2f}" for k in
                    ("avg_queue_length", "avg_speed_mps", "trip_delay_s") if k in summary)
    if "sampled_mean_reward" in summary:
        extra += f" (sampled actions: {summary['sampled_mean_reward']:.2f}"
        if "mixed_mean_reward" in summary:
            extra += f", mixed: {summary['mixed_mean_reward']:.2f}"
        extra += ")"
    where = (f" of {summary['checkpoint']} (step {summary['trained_steps']:,})"
             if "checkpoint" in summary else "")
    if args.controller:
        from netmarl.baselines import CONTROLLER_NOTES

        where = f" ({CONTROLLER_NOTES[args.controller]})"
    print(f"{summary['scenario']} {summary['algo']}{where}: mean reward per step "
          f"{summary['mean_reward']:.2f} +- {summary['std_reward']:.2f} over "
          f"{summary['episodes']} episodes{extra} -> {Path(args.run_dir) / 'eval'}")
    return 0


COMMANDS: dict[str, Callable[[argparse.Namespace], int]] = {
    "scenarios": _cmd_scenarios, "algorithms": _cmd_algorithms, "train": _cmd_train,
    "evaluate": _cmd_evaluate}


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
                    help="override a config key, dotted: a2c.lr=0.001, protocol.imag_weight=10, "
                    "env.n_vehicles=16 (repeatable)")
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
                    "actions. Writes RUN_DIR/eval/ (summary.json, episodes.csv, traffic.csv).")
    ev.add_argument("run_dir", nargs="?", help="a run folder written by `netmarl train`")
    ev.add_argument("--episodes", type=int, help="number of episodes (default 50)")
    ev.add_argument("--seeds", help="START:STOP[:STEP] or a comma list (default 2000:2500:10)")
    ev.add_argument("--envs", type=int, help="copies evaluated together")
    ev.add_argument("--checkpoint", help="checkpoint file (default: the newest)")
    ev.add_argument("--device", choices=DEVICES,
                    help="where the trained policy acts: cpu (default), cuda or auto; CACC with "
                    "env.backend=torch runs its platoons there too")
    ev.add_argument("--controller", help="evaluate a non-learning baseline instead of a run: "
                    "greedy, fixed_time (ATSC), ovm_0..ovm_3 (CACC constant OVM level)")
    ev.add_argument("--scenario", help="scenario of --controller")
    ev.add_argument("--root", default="runs", help="runs root for --controller results")
    ev.add_argument("--set", action="append", default=[], metavar="KEY=VALUE",
                    help="scenario override for --controller, e.g. episode_seconds=900")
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
    from netmarl.train import TrainingInterrupted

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
