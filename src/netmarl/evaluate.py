"""Frozen-policy evaluation on held-out seeds and the paper's metrics (docs/algorithms.md,
"Evaluation").

``evaluate(run_dir)`` loads the run's config and newest checkpoint (refusing a checkpoint of
another scenario, algorithm, protocol setting or model size), plays one test-mode episode
per seed (default 2000, 2010, ..., 2490: the reference's 50 evaluation seeds), CACC with arg-max
actions and ATSC with sampled actions (the reference's on-policy test policy; ``read_out``
chooses another), and writes to ``<run_dir>/eval/``:

* ``episodes.csv``: one row per episode (seed, steps, mean and std of the global reward per step,
  collision flag);
* ``summary.json``: mean and std over episodes of the per-step global reward (Table 1's R-bar)
  and the read-out that gave them (``read_out``); for CACC also the same policy's other
  read-outs on the same seeds (``sampled_*``, ``mixed_*`` beside the arg-max); for ATSC the
  time-averaged queue, speed and intersection delay and the mean trip delay (Table 2); and
  what was evaluated: the checkpoint's path, its step (``trained_steps``) and its SHA-256
  (``checkpoint_sha256``);
* CACC ``traffic.csv``: headway, speed and acceleration of every vehicle at every step; ATSC
  ``traffic.csv`` (per simulated second) and ``trip.csv`` (per finished trip); columns in
  docs/environments.md, "CACC: recorded metrics" and "ATSC: recorded metrics".

``evaluate(run_dir, env_overrides=...)`` plays the same policy under changed environment
settings that keep its agents, spaces and graph, and writes the same files to
``<run_dir>/conditions/<name>/`` (docs/algorithms.md, "Under changed conditions").
"""

from __future__ import annotations

import csv
import hashlib
import json
import platform
import re
import sys
import time
from collections import Counter
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, cast

import numpy as np
import torch

import netmarl
from netmarl.config import build, check_memory
from netmarl.envs import env_config, make, scenario_entry, scenario_family
from netmarl.envs.base import MAX_SEED
from netmarl.envs.hold import HeldActions
from netmarl.rollout import READ_OUTS, EpisodeResult, ReadOut, run_episodes

__all__ = ["evaluate", "parse_seeds", "check_seeds", "DEFAULT_SEEDS", "MAX_EPISODES",
           "write_rows", "check_evaluation", "read_evaluation", "EvaluationError",
           "CONDITIONS_DIR", "condition_name", "condition_dir", "check_same_spaces",
           "read_run_config"]

DEFAULT_SEEDS = tuple(range(2000, 2500, 10))
#: the most episodes one evaluation plays
MAX_EPISODES = 100_000
#: the files of an ``eval/`` folder
RESULT_FILES = ("summary.json", "episodes.csv", "traffic.csv", "trip.csv")
#: the folder, beside ``eval/``, of a run's evaluations under changed conditions
CONDITIONS_DIR = "conditions"
#: a condition's folder name: letters, digits and ``_ . = + -`` only, at most this long
_CONDITION_CHARS = re.compile(r"[^A-Za-z0-9_.=+-]")
_CONDITION_LENGTH = 120


def parse_seeds(text: str, where: str = "--seeds") -> list[int]:
    """``"2000:2500:10"`` (start:stop:step, Python range) or ``"1,2,3"`` -> list of seeds,
    checked by :func:`check_seeds`; errors name ``where`` (the flag or key that gave ``text``)."""
    try:
        if ":" in text:
            parts = [int(p) for p in text.split(":")]
            if len(parts) not in (2, 3):
                raise ValueError
            seeds: Sequence[int] = range(*parts)
        else:
            seeds = [int(p) for p in text.split(",") if p.strip()]
    except ValueError:
        raise ValueError(f"{where} {text!r}: expected START:STOP[:STEP] or a comma list") from None
    return check_seeds(seeds, f"{where} {text!r}")


def check_seeds(seeds: Sequence[int], where: str = "seeds") -> list[int]:
    """``seeds`` as a list, if they are evaluation seeds: 1 to :data:`MAX_EPISODES` of them,
    each in ``0..MAX_SEED``, none twice.

    A repeated seed is refused rather than counted once: it would replay the same episode and
    weigh it twice in the mean and the standard deviation, and counting it once would file
    fewer episodes than were asked for.

    Raises:
        ValueError: one line, naming ``where`` and the offending count or seed.
    """
    try:
        count = len(seeds)
    except OverflowError:  # a range longer than sys.maxsize
        count = sys.maxsize + 1
    if count == 0:
        raise ValueError(f"{where} gives no seeds")
    if count > MAX_EPISODES:
        shown = f"{count:,}" if count <= sys.maxsize else f"more than {sys.maxsize:,}"
        raise ValueError(f"{where} gives {shown} episodes; one evaluation plays at most "
                         f"{MAX_EPISODES:,}")
    out = [int(s) for s in seeds]
    bad = next((s for s in out if not 0 <= s <= MAX_SEED), None)
    if bad is not None:
        raise ValueError(f"{where}: seed {bad} is outside 0..{MAX_SEED:,} (SUMO's --seed is a "
                         "C int)")
    again = next((s for s, n in Counter(out).items() if n > 1), None)
    if again is not None:
        raise ValueError(f"{where} lists seed {again} more than once; each episode needs its "
                         "own seed")
    return out


def write_rows(path: Path, rows: Sequence[dict[str, Any]]) -> None:
    """Write dict rows as CSV (columns in first-seen order)."""
    fields: dict[str, None] = {}
    for row in rows:
        fields.update(dict.fromkeys(row))
    with open(path, "w", newline="", encoding="utf-8") as fh:
        writer = csv.DictWriter(fh, list(fields), lineterminator="\n")
        writer.writeheader()
        writer.writerows(rows)


def _cacc_frame(env: Any) -> dict[str, np.ndarray]:
    m = env.metrics()
    return {"headway": m["headway"], "speed": m["speed"], "accel": m["accel"]}


def _cacc_traffic_rows(results: list[EpisodeResult], dt: float) -> list[dict[str, Any]]:
    rows = []
    for res in results:
        s = res.series
        for t in range(len(s["headway"])):
            row: dict[str, Any] = {"episode_seed": res.seed, "step": t,
                                   "time_sec": round(t * dt, 6)}
            for k in range(s["headway"].shape[1]):
                row[f"headway_{k + 1}_m"] = float(s["headway"][t, k])
                row[f"velocity_{k + 1}_mps"] = float(s["speed"][t, k])
                row[f"accel_{k + 1}_mps2"] = float(s["accel"][t, k])
            rows.append(row)
    return rows


def traffic_summary(traffic: list[dict[str, Any]], trips: list[dict[str, Any]]
                    ) -> dict[str, float]:
    """Table 2 from ATSC records: per-second series averaged over episodes, then over time."""
    out: dict[str, float] = {}
    if traffic:
        by_time: dict[float, list[dict[str, Any]]] = {}
        for row in traffic:
            by_time.setdefault(row["time_sec"], []).append(row)
        for key, name in (("avg_queue", "avg_queue_length"), ("avg_speed_mps", "avg_speed_mps"),
                          ("avg_wait_sec", "avg_intersection_delay_s")):
            series = [np.mean([r[key] for r in rows]) for _, rows in sorted(by_time.items())]
            out[name] = float(np.mean(series))
    if trips:
        out["trip_delay_s"] = float(np.mean([t["wait_sec"] for t in trips]))
        out["trip_duration_s"] = float(np.mean([t["duration_sec"] for t in trips]))
        out["finished_trips"] = len(trips)
    return out


def load_run(run_dir: Path, checkpoint: str | None = None
             ) -> tuple[Any, Any, int, dict[str, Any], Path]:
    """Run folder, config, trained steps, checkpoint state and the checkpoint's path (the
    newest checkpoint that loads unless ``checkpoint`` names one).

    Raises:
        CheckpointError: the checkpoint is not a training state, or it belongs to another run
            (another scenario, algorithm or protocol setting; one line naming the first
            difference; see :func:`check_checkpoint_belongs`).
    """
    from netmarl.runconfig import TrainConfig, upgrade_saved
    from netmarl.runs import CheckpointError, RunDir

    run = RunDir(run_dir)
    if not run.config_path.is_file():
        raise FileNotFoundError(f"{run_dir} is not a run folder (no config.yaml)")
    cfg = build(TrainConfig, upgrade_saved(run.read_config()), where=str(run.config_path))
    if checkpoint is not None:
        state, source = run.load_checkpoint(checkpoint), Path(checkpoint).resolve()
    else:
        loaded = run.load_latest_valid()
        if loaded is None:
            raise FileNotFoundError(f"{run.checkpoint_dir} holds no checkpoint to evaluate")
        state, source = loaded.state, loaded.path
        for path, reason in loaded.skipped:
            print(f"netmarl evaluate: note: skipped unreadable checkpoint {path.name} "
                  f"(newer than the one evaluated): {reason}", file=sys.stderr)
    try:
        steps = int(state["counters"]["env_steps"])
        state["policy"]
    except (KeyError, TypeError, ValueError) as err:
        raise CheckpointError(f"checkpoint {source} is not a netmarl training checkpoint "
                              f"(no {err})") from None
    check_checkpoint_belongs(state, source, cfg, run.path)
    return run, cfg, steps, state, source


def _recorded_run(state: dict[str, Any], source: Path) -> dict[str, Any] | None:
    """The run a checkpoint says it belongs to: its ``run`` record, or for a checkpoint
    written before checkpoints carried one, the ``config.yaml`` of the run folder whose
    ``checkpoints/`` holds it; None if neither says."""
    from netmarl.runconfig import TrainConfig, run_identity
    from netmarl.runs import RunDir

    if isinstance(state.get("run"), dict):
        return state["run"]
    if source.parent.name != "checkpoints":
        return None
    owner = RunDir(source.parent.parent)
    try:
        return run_identity(build(TrainConfig, owner.read_config()))
    except ValueError:  # no config there, or one that no longer validates
        return None


def check_checkpoint_belongs(state: dict[str, Any], source: Path, cfg: Any,
                             run_path: Path) -> None:
    """Refuse a checkpoint of another run: its scenario, algorithm or protocol settings must
    equal the run's, so that its score is never filed under a run it does not belong to
    (docs/reliability.md). The parameter shapes are checked when the policy loads it.

    Raises:
        CheckpointError: one line naming the first difference, or saying the checkpoint
            records no run at all.
    """
    from netmarl.runconfig import run_identity
    from netmarl.runs import CheckpointError

    recorded = _recorded_run(state, source)
    if recorded is None:
        raise CheckpointError(f"checkpoint {source} records no run (no 'run' entry and no "
                              "config.yaml beside its checkpoints/ folder), so it cannot be "
                              f"filed under {run_path}")
    expected = run_identity(cfg)
    diffs = [f"{key} {recorded.get(key)!r} in the checkpoint vs {expected[key]!r} in the run"
             for key in ("scenario", "algo") if recorded.get(key) != expected[key]]
    if not diffs:  # the same algorithm: the same option names
        theirs, ours = recorded.get("protocol") or {}, expected["protocol"]
        diffs = [f"protocol.{key} {theirs.get(key)!r} in the checkpoint vs {ours.get(key)!r} "
                 "in the run" for key in sorted(set(theirs) | set(ours))
                 if theirs.get(key) != ours.get(key)]
    if diffs:
        raise CheckpointError(f"checkpoint {source} belongs to another run than {run_path}: "
                              + "; ".join(diffs))


def network_files(scenario: str, env_overrides: dict[str, Any]) -> dict[str, Any]:
    """``net_file`` and ``route_files`` of an ATSC evaluation, as absolute paths (the
    scenario's own files where not overridden; empty for CACC), for ``summary.json``."""
    if scenario_family(scenario) != "atsc":
        return {}

    cfg = env_config(scenario, **env_overrides)
    out: dict[str, Any] = {}
    if getattr(cfg, "net_file", None):
        out["net_file"] = str(Path(cfg.net_file).expanduser().resolve())
    if getattr(cfg, "route_files", ()):
        out["route_files"] = [str(Path(f).expanduser().resolve()) for f in cfg.route_files]
    return out


def file_sha256(path: Path) -> str:
    """The SHA-256 of a file's bytes, as hex (read in 1 MiB blocks)."""
    digest = hashlib.sha256()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            digest.update(block)
    return digest.hexdigest()


def evaluate(run_dir: str | Path, seeds: Sequence[int] = DEFAULT_SEEDS,
             num_envs: int | None = None, checkpoint: str | None = None,
             record: bool = True, env_overrides: Mapping[str, Any] | None = None,
             name: str | None = None, device: str = "cpu",
             read_out: ReadOut | None = None) -> dict[str, Any]:
    """Evaluate the run in ``run_dir`` on ``seeds``; returns (and writes) the summary.

    Args:
        run_dir: a training run folder.
        seeds: one episode per seed.
        num_envs: copies evaluated together (default: all seeds at once for CACC, 1 for ATSC).
        checkpoint: a checkpoint file (default: the newest that loads).
        record: write the per-step / per-second traffic series.
        env_overrides: scenario keys changed from the run's own (``{"flow_rate": 500}``):
            the trained policy evaluated under other conditions, filed apart in
            ``<run_dir>/conditions/<name>/`` with the overrides in its ``summary.json``;
            refused where they change the agents, spaces or graph (:func:`check_same_spaces`).
        name: the condition's folder name (default: :func:`condition_name` of the overrides).
        device: where the policy acts (``cpu``, ``cuda`` or ``auto``), a torch-native
            simulator too; the sampling stream stays the CPU's, as in training.
        read_out: how the policy acts for ``mean_reward`` (:data:`~netmarl.rollout.ReadOut`;
            default the scenario's, greedy for CACC and sampled for ATSC), recorded as
            ``read_out``. CACC also plays the other two read-outs, as ``<read_out>_*`` keys.

    Raises:
        ConfigError: ``cuda`` without a CUDA device (one line), before anything is read.
        ValueError: an unknown ``read_out``.
    """
    from netmarl.runconfig import make_policy, resolve_device
    from netmarl.train import load_policy_state

    if read_out is not None and read_out not in READ_OUTS:
        raise ValueError(f"unknown read-out {read_out!r}; valid: {', '.join(READ_OUTS)}")
    where = resolve_device(device)
    run, cfg, trained_steps, state, source = load_run(Path(run_dir), checkpoint)
    entry = scenario_entry(cfg.scenario)
    platoon = entry.records == "platoon"
    default_read_out = cast(ReadOut, entry.eval_actions)
    headline = read_out or default_read_out
    settings, eval_dir = cfg.env, run.eval_dir
    condition: dict[str, Any] = {}
    if env_overrides or name is not None or headline != default_read_out:
        settings, eval_dir, condition = _run_condition(run.path, cfg, env_overrides or {}, name,
                                                       headline, default_read_out)

    def frozen_policy(env: Any) -> Any:
        policy = make_policy(cfg, env)
        load_policy_state(policy, state["policy"], source)
        return policy.to(where).eval()

    generator = torch.Generator().manual_seed(0)  # the reference evaluates with torch seed 0
    t0 = time.perf_counter()
    results, traffic, trips = play(frozen_policy, cfg.scenario, settings, seeds, num_envs,
                                   record, generator, headline, cfg.decision_interval, where)
    meta = {"scenario": cfg.scenario, "algo": cfg.algo, "seed": cfg.seed,
            "trained_steps": trained_steps, "checkpoint": str(source),
            "checkpoint_sha256": file_sha256(source), **network_files(cfg.scenario, settings),
            "decision_interval": cfg.decision_interval, "read_out": headline, **condition}
    if platoon:  # the same policy's other read-outs (sampled with torch seed 0) beside it
        for other_read_out in (r for r in READ_OUTS if r != headline):
            other, _, _ = play(frozen_policy, cfg.scenario, settings, seeds, num_envs, False,
                               torch.Generator().manual_seed(0), other_read_out,
                               cfg.decision_interval, where)
            means = np.array([r.mean_reward for r in other])
            meta.update({f"{other_read_out}_mean_reward": float(means.mean()),
                         f"{other_read_out}_std_reward": float(means.std()),
                         f"{other_read_out}_collisions": int(sum(r.collided for r in other))})
    return write_evaluation(eval_dir, meta, settings, results, traffic, trips,
                            platoon and record, time.perf_counter() - t0)


def _run_condition(run_path: Path, cfg: Any, env_overrides: Mapping[str, Any],
                   name: str | None, read_out: ReadOut, default_read_out: ReadOut
                   ) -> tuple[dict[str, Any], Path, dict[str, Any]]:
    """The env settings, folder and summary entries of a run's evaluation under changed
    conditions (see :func:`evaluate`). A read-out other than the scenario's default is a
    condition too, so that its score never takes the place of the run's own in ``eval/``."""
    changed_read_out = read_out != default_read_out
    if not env_overrides and not changed_read_out:
        raise ValueError("--name names an evaluation under changed conditions; give them with "
                         "--set env.KEY=VALUE (or --read-out)")
    overrides = dict(env_overrides)
    settings = check_same_spaces(cfg, overrides) if overrides else dict(cfg.env)
    if name is None:
        parts = [condition_name(overrides)] if overrides else []
        name = "__".join(parts + ([f"read_out={read_out}"] if changed_read_out else []))
    folder = condition_dir(run_path, name, overrides, read_out)
    return settings, folder, {"condition": name, "env_overrides": overrides}


def read_run_config(run_dir: str | Path) -> Any:
    """The :class:`~netmarl.runconfig.TrainConfig` of a run folder, without its checkpoints.

    Raises:
        FileNotFoundError: ``run_dir`` holds no ``config.yaml``.
    """
    from netmarl.runconfig import TrainConfig
    from netmarl.runs import RunDir

    run = RunDir(run_dir)
    if not run.config_path.is_file():
        raise FileNotFoundError(f"{run_dir} is not a run folder (no config.yaml)")
    return build(TrainConfig, run.read_config(), where=str(run.config_path))


def _value_text(value: Any) -> str:
    """One override value as a folder-name fragment: ``500``, ``0.5``, ``true``, a file's
    name for a path, list items joined by ``+``."""
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, float) and value.is_integer():
        return str(int(value))
    if isinstance(value, (list, tuple)):
        return "+".join(_value_text(v) for v in value)
    if isinstance(value, str) and "/" in value:
        return Path(value).name
    return str(value)


def condition_name(env_overrides: Mapping[str, Any]) -> str:
    """The folder name of an evaluation under ``env_overrides``: ``key=value`` per override,
    sorted by key and joined by ``__`` (``episode_seconds=90__initial_low=2.5``), so that a
    run and a controller evaluated with the same ``--set`` share it. Names longer than 120
    characters are cut and end in a hash of the whole."""
    text = "__".join(f"{key}={_value_text(env_overrides[key])}" for key in sorted(env_overrides))
    text = _CONDITION_CHARS.sub("-", text)
    if len(text) > _CONDITION_LENGTH:
        digest = hashlib.sha1(text.encode()).hexdigest()[:10]
        text = f"{text[:_CONDITION_LENGTH - 11]}-{digest}"
    return text


def condition_dir(parent: str | Path, name: str, env_overrides: Mapping[str, Any],
                  read_out: str | None = None) -> Path:
    """``<parent>/conditions/<name>/``, checked: a plain name, and a folder that holds nothing
    or an evaluation under the same overrides (and, given one, the same ``read_out``), which is
    then replaced.

    Raises:
        ValueError: a name with other characters, or a folder of other overrides (one line).
    """
    if not name or name in (".", "..") or _CONDITION_CHARS.search(name):
        raise ValueError(f"--name {name!r}: use letters, digits and _ . = + - only")
    folder = Path(parent) / CONDITIONS_DIR / name
    try:
        held = json.loads((folder / "summary.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return folder
    wanted = json.loads(json.dumps(dict(env_overrides)))  # tuples as lists, as stored
    if held.get("env_overrides") != wanted:
        raise ValueError(f"{folder} holds an evaluation under other overrides "
                         f"({held.get('env_overrides')}); give another --name")
    if read_out is not None and held.get("read_out", read_out) != read_out:
        raise ValueError(f"{folder} holds an evaluation with the {held['read_out']} read-out; "
                         "give another --name")
    return folder


def _env_facts(scenario: str, settings: Mapping[str, Any]) -> dict[str, Any]:
    """What a trained policy is built for: agents, state and action sizes, neighbour graph
    and (ATSC) the green phases behind each action, read from one copy of the env."""
    env = make(scenario, num_envs=1, mode="test", **settings)
    try:
        spec = env.spec
        return {"agents": spec.agent_ids, "observation sizes": spec.obs_sizes,
                "action sizes": spec.action_sizes,
                "neighbour graph": env.graph.listed_neighbors,
                "signal phases": spec.extras.get("phases")}
    finally:
        env.close()


def check_same_spaces(cfg: Any, env_overrides: Mapping[str, Any]) -> dict[str, Any]:
    """The run's env settings with ``env_overrides`` on top, refused where they change the
    trained policy's agents, spaces or graph, or end an episode off a decision boundary.

    Returns:
        The combined env settings.

    Raises:
        ValueError: one line naming the overrides and what they change.
    """
    from netmarl.runconfig import _check_decision_interval, _check_written_paths

    changed = {**cfg.env, **env_overrides}
    _check_written_paths(changed)
    _check_decision_interval(cfg.decision_interval, env_config(cfg.scenario, **changed))
    before, after = _env_facts(cfg.scenario, cfg.env), _env_facts(cfg.scenario, changed)
    differ = [what for what in before if before[what] != after[what]]
    if differ:
        what = ", ".join(f"env.{k}={_value_text(v)}" for k, v in env_overrides.items())
        n_before, n_after = len(before["agents"]), len(after["agents"])
        if n_before != n_after:
            differ[0] = f"agents ({n_before} -> {n_after})"
        raise ValueError(f"{what} changes the run's {', '.join(differ)}: a trained policy is "
                         "evaluated on the graph and spaces it was trained on")
    return changed


def play(actor: Any, scenario: str, env_overrides: dict[str, Any], seeds: Sequence[int],
         num_envs: int | None, record: bool, generator: torch.Generator | None = None,
         read_out: ReadOut | None = None, decision_interval: int = 1,
         device: torch.device | None = None
         ) -> tuple[list[EpisodeResult], list[dict[str, Any]], list[dict[str, Any]]]:
    """Episodes of ``actor`` (a policy, a controller or a factory ``env -> controller``) on
    ``seeds``, chunked over ``num_envs`` copies; returns results and ATSC traffic / trip rows.

    ``read_out``: how a policy acts (:data:`~netmarl.rollout.ReadOut`: ``greedy``, ``sampled``
    or ``mixed``, the last CACC's expected OVM gains); default the reference's choice, the
    arg-max for CACC and sampled for ATSC (docs/algorithms.md, "Evaluation").
    ``decision_interval``: hold every action that many control steps, as the policy was
    trained (:mod:`netmarl.envs.hold`); recorded series then have one frame per decision.
    ``device``: where a torch-native simulator keeps its state (default: the CPU).
    """
    seeds = check_seeds(seeds)
    if num_envs is not None and (not isinstance(num_envs, int) or num_envs < 1):
        raise ValueError(f"--envs must be a positive integer, got {num_envs!r}")
    entry = scenario_entry(scenario)
    platoon = entry.records == "platoon"
    if read_out is None:
        read_out = cast(ReadOut, entry.eval_actions)  # the registry holds greedy or sampled
    # platoons are cheap numpy copies, evaluated all at once; a SUMO copy per seed is not
    B = num_envs or (min(len(seeds), 64) if entry.simulator == "numpy" else 1)
    opts = dict(env_overrides)
    if not platoon and record:
        opts["record_metrics"] = True
    env = make(scenario, num_envs=B, mode="test", device=device, **opts)
    if decision_interval > 1:
        env = HeldActions(env, decision_interval)
    results, traffic, trips = [], [], []
    try:
        if platoon and record:  # traffic.csv: a row of 3 N + 3 numbers per step (~100 B each)
            T, N = env.spec.episode_steps, env.spec.n_agents
            check_memory(len(seeds) * (T + 1) * (3 * N + 3) * 100,
                         f"recording {len(seeds)} episodes of {T} steps of {N} vehicles")
        if callable(actor) and not hasattr(actor, "act"):
            actor = actor(env)
        for i in range(0, len(seeds), B):
            chunk = list(seeds[i:i + B])
            n_real = len(chunk)
            chunk += [chunk[-1]] * (B - n_real)  # pad the last chunk, drop the extras
            res = run_episodes(actor, env, chunk, read_out, generator,
                               record=_cacc_frame if (platoon and record) else None)
            results += res[:n_real]
            if not platoon and record:
                recs = cast(Any, env).pop_records()  # an ATSC env, perhaps held
                traffic += [r for r in recs["traffic"] if r["copy"] < n_real]
                trips += [r for r in recs["trips"] if r["copy"] < n_real]
    finally:
        env.close()
    return results, traffic, trips


def write_evaluation(eval_dir: Path, meta: dict[str, Any], env_overrides: dict[str, Any],
                     results: list[EpisodeResult], traffic: list[dict[str, Any]],
                     trips: list[dict[str, Any]], cacc_traffic: bool, wall_s: float
                     ) -> dict[str, Any]:
    """Write ``episodes.csv``, the traffic series and ``summary.json`` as one new ``eval_dir``.

    The files are written into a folder beside ``eval_dir`` that then replaces it as a whole
    (:func:`netmarl.runs.replaced_folder`): a kill leaves the previous evaluation complete,
    never new files beside old ones. ``summary.json`` records each file's row count
    (``rows``), which :func:`check_evaluation` compares when the folder is read.
    """
    from netmarl.runs import replaced_folder

    scenario = meta["scenario"]
    files: dict[str, list[dict[str, Any]]] = {"episodes.csv": [
        {"episode_seed": r.seed, "steps": r.steps, "mean_reward": r.mean_reward,
         "std_reward": r.std_reward, "collided": r.collided} for r in results]}
    if cacc_traffic:
        # one recorded frame per decision (a held decision spans decision_interval steps)
        dt = make(scenario, **env_overrides).spec.control_interval * meta.get(
            "decision_interval", 1)
        files["traffic.csv"] = _cacc_traffic_rows(results, dt)
    if traffic:
        files["traffic.csv"] = traffic
    if trips:
        files["trip.csv"] = trips
    means = np.array([r.mean_reward for r in results])
    summary = {
        **meta, "episodes": len(results),
        "eval_seeds": [r.seed for r in results],
        "mean_reward": float(means.mean()), "std_reward": float(means.std()),
        "collisions": int(sum(r.collided for r in results)),
        **traffic_summary(traffic, trips),
        "rows": {name: len(rows) for name, rows in files.items()},
        "wall_s": round(wall_s, 2),
        "versions": _versions(),
    }
    with replaced_folder(eval_dir) as new:
        for name, rows in files.items():
            write_rows(new / name, rows)
        (new / "summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


class EvaluationError(ValueError):
    """An ``eval/`` folder whose files disagree with each other (a torn evaluation)."""


def _csv_seeds(path: Path) -> tuple[int, list[int]] | None:
    """``(rows, episode seeds in row order)`` of a results CSV, or None if it is missing.

    Raises:
        EvaluationError: a row with fewer or more cells than the header (a cut last line).
    """
    try:
        fh = open(path, newline="", encoding="utf-8")
    except FileNotFoundError:
        return None
    with fh:
        reader = csv.reader(fh)
        header = next(reader, [])
        column = header.index("episode_seed") if "episode_seed" in header else None
        seeds, rows = [], 0
        for line, row in enumerate(reader, start=2):
            if len(row) != len(header):
                raise EvaluationError(f"{path} line {line} has {len(row)} of {len(header)} "
                                      "cells (a torn write); evaluate the run again")
            rows += 1
            if column is not None:
                seeds.append(int(float(row[column])))
    return rows, seeds


def check_evaluation(eval_dir: Path, summary: dict[str, Any]) -> None:
    """Refuse an ``eval/`` whose files disagree with its ``summary.json``: every file the
    summary counts (``rows``) must be there with that many rows, ``episodes.csv`` must list
    the summary's episodes and seeds (``eval_seeds``), the traffic and trip files no other
    seeds (traffic every one), and no row may be cut short. An evaluation written before the
    counts existed is checked by its seeds.

    Raises:
        EvaluationError: one line naming the file and what disagrees.
    """
    seeds = summary.get("eval_seeds")
    seeds = None if seeds is None else [int(s) for s in seeds]
    counts = summary.get("rows", {})
    where = f"{eval_dir}: "
    again = "; evaluate the run again"
    for name in ("episodes.csv", "traffic.csv", "trip.csv"):
        found = _csv_seeds(eval_dir / name)
        if found is None:
            if name in counts:
                raise EvaluationError(where + f"{name} is missing, summary.json counts "
                                      f"{counts[name]} rows in it" + again)
            continue
        rows, file_seeds = found
        if name in counts and rows != counts[name]:
            raise EvaluationError(where + f"{name} has {rows} rows, summary.json says "
                                  f"{counts[name]}" + again)
        if name == "episodes.csv" and "episodes" in summary and rows != summary["episodes"]:
            raise EvaluationError(where + f"episodes.csv has {rows} episodes, summary.json "
                                  f"{summary['episodes']}" + again)
        if seeds is None:
            continue
        if name == "episodes.csv" and file_seeds != seeds:
            raise EvaluationError(where + f"episodes.csv has the seeds {_seed_span(file_seeds)}"
                                  f", summary.json {_seed_span(seeds)}" + again)
        extra = sorted(set(file_seeds) - set(seeds))
        lacking = sorted(set(seeds) - set(file_seeds)) if name == "traffic.csv" else []
        if extra or lacking:
            what = (f"episode seed {extra[0]}, which summary.json does not list" if extra
                    else f"no rows for episode seed {lacking[0]}")
            raise EvaluationError(where + f"{name} has {what}" + again)


def read_evaluation(eval_dir: Path) -> dict[str, Any] | None:
    """The ``summary.json`` of an ``eval/`` folder after :func:`check_evaluation`; None if the
    folder holds no results (never evaluated).

    Raises:
        EvaluationError: results files without a readable ``summary.json``, or files that
            disagree (one line).
    """
    present = [n for n in RESULT_FILES if (eval_dir / n).is_file()]
    if not present:
        return None
    try:
        summary = json.loads((eval_dir / "summary.json").read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise EvaluationError(f"{eval_dir}: {', '.join(present)} without a summary.json (a "
                              "torn evaluation); evaluate the run again") from None
    except (OSError, ValueError) as err:
        raise EvaluationError(f"{eval_dir}/summary.json is unreadable ({_first_line(err)}); "
                              "evaluate the run again") from None
    if not isinstance(summary, dict):
        raise EvaluationError(f"{eval_dir}/summary.json holds no mapping; evaluate the run "
                              "again")
    check_evaluation(eval_dir, summary)
    return summary


def _first_line(err: BaseException) -> str:
    lines = str(err).strip().splitlines()
    return lines[0] if lines else type(err).__name__


def _seed_span(seeds: list[int]) -> str:
    """``2000..2490 (50)``, a short form of a seed list for messages."""
    if not seeds:
        return "none"
    return f"{seeds[0]}..{seeds[-1]} ({len(seeds)})" if len(seeds) > 1 else str(seeds[0])


def _versions() -> dict[str, str]:
    out = {"netmarl": netmarl.__version__, "torch": torch.__version__,
           "numpy": np.__version__, "python": platform.python_version()}
    try:
        from importlib.metadata import version

        out["sumo"] = version("eclipse-sumo")
    except Exception:  # noqa: BLE001 - SUMO is optional for CACC-only use
        pass
    return out
