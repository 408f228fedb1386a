"""Sweeps: scenarios x algorithms x grid values x seeds, each point trained then evaluated.

A sweep is described by a YAML file (safe loader) or by the equivalent ``netmarl sweep`` flags::

    root: runs                      # every run folder goes under here
    scenarios: [cacc_catchup, cacc_slowdown]
    algos: [ia2c, neurcomm, commnet, dial, imagcomm, neurcomm_2hop]
    seeds: [0, 1, 2]
    steps: 1000000                  # total_steps of every run (default: the preset's)
    overrides:                      # fixed dotted overrides, as `netmarl train --set`
      num_envs: 1
    grid:                           # dotted key -> values: one point per combination
      protocol.imag_weight: [0.01, 0.1, 1, 10, 100]
    grid_algos: [imagcomm]          # the algorithms the grid applies to (default: all)
    eval_episodes: 50               # or eval_seeds: "2000:2500:10" / [2000, 2010]
    ray_address: local              # optional: Ray tasks instead of worker processes
    ray_listen_all: true            # needed with ray_address: local (open ports)

Every point is one run folder ``<root>/<scenario>/<label>/seed<k>`` where ``label`` is the
algorithm key followed by ``__key=value`` for each grid value that differs from the preset (e.g.
``imagcomm__imag_weight=10``); a grid value equal to the preset's maps to the plain folder, so
the alpha study shares its alpha = 1 runs with Table 1. Before anything starts, every point's
config is validated with :func:`netmarl.runconfig.resolve_config`. A run whose
``eval/summary.json`` covers its training budget and evaluation seeds is skipped; a trained but
unevaluated run is only evaluated; an interrupted run resumes from its checkpoint.
"""

from __future__ import annotations

import math
import re
import time
from dataclasses import dataclass, field
from itertools import product
from pathlib import Path
from typing import Any

from pydantic import Field

from netmarl.config import ConfigError, StrictModel, build, load_yaml

__all__ = ["SweepSpec", "SweepPoint", "load_spec", "check_spec", "expand", "point_state",
           "run_point", "skipped_result", "failed_result", "rebuilt_result", "RESULT_FIELDS"]

#: separator between the algorithm key and each grid value in a run folder's label
LABEL_SEP = "__"
#: the summary.json keys copied into sweep_results.csv (traffic metrics only for ATSC)
SUMMARY_KEYS = ("mean_reward", "std_reward", "collisions", "episodes", "sampled_mean_reward",
                "sampled_collisions", "mixed_mean_reward", "mixed_collisions",
                "avg_queue_length",
                "avg_speed_mps", "avg_intersection_delay_s", "trip_delay_s", "trip_duration_s")
#: columns of sweep_results.csv before the grid columns and after them
RESULT_FIELDS = ("scenario", "algo", "label", "seed")
RESULT_TAIL = ("status", *SUMMARY_KEYS, "trained_steps", "total_steps", "wall_s",
               "train_wall_s", "run_dir", "error")
_UNSAFE = re.compile(r"[^A-Za-z0-9_.=+-]")
_RESERVED = {"scenario", "algo", "seed"}


class SweepSpec(StrictModel):
    """The sweep file schema (unknown keys are one-line errors)."""

    root: str = Field("runs", description="runs root; one folder per point under it")
    preset: str = Field("paper", description="hyper-parameter preset of every point")
    scenarios: list[str] = Field(min_length=1)
    algos: list[str] = Field(min_length=1)
    seeds: list[int] = Field(default_factory=lambda: [0], min_length=1)
    steps: int | None = Field(None, ge=1, description="total_steps of every run")
    overrides: dict[str, Any] = Field(default_factory=dict, description="fixed dotted overrides")
    grid: dict[str, list[Any]] | None = Field(None, description="dotted key -> values")
    grid_algos: list[str] | None = Field(None, description="algorithms the grid applies to")
    eval_seeds: list[int] | str | None = Field(None, description="evaluation seeds")
    eval_episodes: int | None = Field(None, ge=1, description="first N evaluation seeds")
    workers: int = Field(1, ge=1, description="local worker processes")
    ray_address: str | None = Field(None, description="auto, HOST:PORT or local")
    ray_listen_all: bool = Field(
        False, description="accept that ray_address=local starts a Ray cluster whose servers "
        "listen on every network interface, unauthenticated (Ray 2.61 does so even with a "
        "loopback node address); local is refused without it")

    @property
    def evaluation_seeds(self) -> tuple[int, ...]:
        """The evaluation seeds of every point (default: the 50 seeds 2000, 2010, ..., 2490)."""
        from netmarl.evaluate import DEFAULT_SEEDS, check_seeds, parse_seeds

        if isinstance(self.eval_seeds, str):
            seeds = parse_seeds(self.eval_seeds, "sweep: eval_seeds")
        elif self.eval_seeds is not None:
            seeds = check_seeds(self.eval_seeds, "sweep: eval_seeds")
        else:
            seeds = list(DEFAULT_SEEDS)
        return tuple(seeds[: self.eval_episodes] if self.eval_episodes else seeds)

    @property
    def base_overrides(self) -> dict[str, Any]:
        """The fixed overrides of every point, ``steps`` included as ``total_steps``."""
        out = dict(self.overrides)
        if self.steps is not None:
            out["total_steps"] = self.steps
        return out


@dataclass(frozen=True)
class SweepPoint:
    """One training run of a sweep (picklable: it travels to worker processes and Ray tasks).

    Attributes:
        scenario: scenario key.
        algo: algorithm key.
        seed: run seed.
        label: the method folder name, ``algo`` plus non-default grid values.
        grid: this point's value of every grid key (dotted key -> value; empty if no grid).
        overrides: all dotted overrides of the run, seed included.
        run_dir: absolute run folder.
        total_steps: the training budget in control steps.
        eval_seeds: one evaluation episode per seed.
    """

    scenario: str
    algo: str
    seed: int
    label: str
    grid: dict[str, Any]
    overrides: dict[str, Any]
    run_dir: str
    total_steps: int
    eval_seeds: tuple[int, ...] = field(default_factory=tuple)
    preset: str = "paper"

    @property
    def name(self) -> str:
        """``scenario/label/seed<k>``, as in progress lines."""
        return f"{self.scenario}/{self.label}/seed{self.seed}"


# ------------------------------------------------------------------------------ spec checks
def load_spec(path: str | None, **fields: Any) -> SweepSpec:
    """Read a sweep file (or none) and let the non-None ``fields`` (the flags) override it.

    Args:
        path: a YAML sweep file, or None for flags only.
        **fields: :class:`SweepSpec` fields; ``overrides`` and ``grid`` are merged key by key
            into the file's, the others replace the file's value.

    Raises:
        ConfigError: a malformed file, an unknown key or an inconsistent sweep (one line).
    """
    data = load_yaml(path) if path else {}
    for key in ("overrides", "grid"):
        extra = fields.pop(key, None)
        if extra:
            data[key] = {**(data.get(key) or {}), **extra}
    data.update({k: v for k, v in fields.items() if v is not None})
    if "scenarios" not in data or "algos" not in data:
        raise ConfigError("sweep: name scenarios and algos (a sweep file or --scenarios and "
                          "--algos)")
    spec = build(SweepSpec, data, where=f"sweep file {path}" if path else "sweep")
    check_spec(spec)
    return spec


def _duplicates(values: list[Any]) -> list[Any]:
    return sorted({repr(v) for i, v in enumerate(values) if v in values[:i]})


def check_spec(spec: SweepSpec) -> None:
    """The cross-field rules of a sweep; raises a one-line :class:`ConfigError`."""
    for what in ("scenarios", "algos", "seeds"):
        dup = _duplicates(list(getattr(spec, what)))
        if dup:
            raise ConfigError(f"sweep: {what} lists {', '.join(dup)} more than once")
    if min(spec.seeds) < 0:
        raise ConfigError(f"sweep: seeds must be >= 0, got {min(spec.seeds)}")
    fixed = spec.base_overrides
    if spec.steps is not None and "total_steps" in spec.overrides:
        raise ConfigError("sweep: steps and overrides.total_steps both given")
    reserved = _RESERVED & (set(fixed) | set(spec.grid or {}))
    if reserved:
        raise ConfigError(f"sweep: {', '.join(sorted(reserved))} cannot be overridden (use "
                          "scenarios, algos and seeds)")
    _check_grid(spec, fixed)
    if spec.ray_address == "local" and not spec.ray_listen_all:
        raise ConfigError("sweep: ray_address=local starts a Ray cluster that listens on every "
                          "network interface, unauthenticated, for the sweep's whole life; pass "
                          "--ray-listen-all (ray_listen_all: true) to accept that, or use the "
                          "local process pool (--workers N)")
    if not spec.evaluation_seeds:
        raise ConfigError("sweep: no evaluation seeds")


def _check_grid(spec: SweepSpec, fixed: dict[str, Any]) -> None:
    if spec.grid is None:
        if spec.grid_algos is not None:
            raise ConfigError("sweep: grid_algos given without a grid")
        return
    if not spec.grid:
        raise ConfigError("sweep: the grid is empty (give at least one key with values)")
    for key, values in spec.grid.items():
        if not values:
            raise ConfigError(f"sweep: grid key {key!r} has no values")
        if key in fixed:
            raise ConfigError(f"sweep: {key!r} is both a fixed override and a grid key")
        dup = _duplicates(list(values))
        if dup:
            raise ConfigError(f"sweep: grid key {key!r} lists {', '.join(dup)} more than once")
    unknown = sorted(set(spec.grid_algos or []) - set(spec.algos))
    if unknown:
        raise ConfigError(f"sweep: grid_algos {', '.join(unknown)} not among algos")


# ------------------------------------------------------------------------------ expansion
def _format_value(value: Any) -> str:
    """A grid value as a folder-name fragment: ``10``, ``0.01``, ``1e-05``, ``true``."""
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, (int, float)) and math.isfinite(value):
        return str(int(value)) if float(value).is_integer() and abs(value) < 1e15 \
            else repr(float(value))
    return str(value)


def _short_keys(keys: list[str]) -> dict[str, str]:
    """Dotted key -> its last part, or the whole key where two last parts collide."""
    last = [k.rsplit(".", 1)[-1] for k in keys]
    return {k: (s if last.count(s) == 1 else k) for k, s in zip(keys, last)}


def _dotted(data: dict[str, Any], key: str) -> Any:
    node: Any = data
    for part in key.split("."):
        if not isinstance(node, dict) or part not in node:
            return _MISSING
        node = node[part]
    return node


_MISSING = object()


def _label(algo: str, values: dict[str, Any], resolved: dict[str, Any],
           plain: dict[str, Any]) -> str:
    """``algo`` plus ``__key=value`` for every grid value that changes the preset config."""
    short = _short_keys(list(values))
    parts = [algo] + [f"{short[k]}={_format_value(v)}" for k, v in values.items()
                      if _dotted(resolved, k) != _dotted(plain, k)]
    return _UNSAFE.sub("-", LABEL_SEP.join(parts))


def _resolve(scenario: str, algo: str, overrides: dict[str, Any], where: str,
             preset: str = "paper") -> Any:
    from netmarl.runconfig import resolve_config

    try:
        return resolve_config(scenario, algo, overrides, preset=preset)
    except (ValueError, TypeError) as err:
        raise ConfigError(f"sweep point {where}: {_one_line(err)}") from None


def _grid_values(spec: SweepSpec, algo: str) -> list[dict[str, Any]]:
    if not spec.grid or (spec.grid_algos is not None and algo not in spec.grid_algos):
        return [{}]
    keys = list(spec.grid)
    return [dict(zip(keys, combo)) for combo in product(*(spec.grid[k] for k in keys))]


def expand(spec: SweepSpec) -> list[SweepPoint]:
    """All points of ``spec`` (scenario, algorithm, grid values, seed), each config validated.

    Points whose resolved configs are identical (a grid value equal to the preset's) are kept
    once; two different configs that would share a run folder are an error.

    Raises:
        ConfigError: the first invalid point (one line naming it) or a folder clash.
    """
    root = Path(spec.root).expanduser().resolve()
    points: list[SweepPoint] = []
    folders: dict[str, dict[str, Any]] = {}
    plain: dict[tuple[str, str, int], dict[str, Any]] = {}
    for scenario, algo in product(spec.scenarios, spec.algos):
        for values, seed in product(_grid_values(spec, algo), spec.seeds):
            base = {**spec.base_overrides, "seed": seed}
            if (scenario, algo, seed) not in plain:
                plain[scenario, algo, seed] = _resolve(
                    scenario, algo, base, f"{scenario}/{algo}/seed{seed}",
                    spec.preset).model_dump(mode="json")
            plain_data = plain[scenario, algo, seed]
            where = f"{scenario}/{algo}/seed{seed} " + " ".join(
                f"{k}={v!r}" for k, v in values.items())
            cfg = _resolve(scenario, algo, {**base, **values}, where.strip(), spec.preset)
            data = cfg.model_dump(mode="json")
            label = _label(algo, values, data, plain_data)
            run_dir = str(root / scenario / label / f"seed{seed}")
            if run_dir in folders:
                if folders[run_dir] != data:
                    raise ConfigError(f"sweep: two different configs map to {run_dir}")
                continue
            folders[run_dir] = data
            points.append(SweepPoint(scenario, algo, seed, label, values, {**base, **values},
                                     run_dir, cfg.total_steps, spec.evaluation_seeds,
                                     spec.preset))
    return points


def grid_columns(points: list[SweepPoint]) -> list[str]:
    """The grid keys over all points, in first-seen order (columns of sweep_results.csv)."""
    keys: dict[str, None] = {}
    for p in points:
        keys.update(dict.fromkeys(p.grid))
    return list(keys)


# ------------------------------------------------------------------------------ run state
def _read_summary(run_dir: Path) -> dict[str, Any] | None:
    import json

    path = run_dir / "eval" / "summary.json"
    try:
        return json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None


def _checkpoint_steps(run_dir: Path) -> int:
    from netmarl.runs import CHECKPOINT_RE, RunDir

    latest = RunDir(run_dir).latest_checkpoint()
    match = CHECKPOINT_RE.match(latest.name) if latest is not None else None
    return int(match.group(1)) if match else 0


def point_state(point: SweepPoint) -> str:
    """``finished`` (trained and evaluated on the point's seeds), ``trained`` (evaluation
    missing or on other seeds), ``started`` (a run folder to resume) or ``new``."""
    path = Path(point.run_dir)
    summary = _read_summary(path)
    if summary is not None and summary.get("trained_steps", 0) >= point.total_steps and \
            list(summary.get("eval_seeds", [])) == list(point.eval_seeds):
        return "finished"
    if _checkpoint_steps(path) >= point.total_steps:
        return "trained"
    return "started" if (path / "config.yaml").is_file() else "new"


def _check_config(point: SweepPoint, cfg: Any) -> None:
    from netmarl.runconfig import RESUMABLE_KEYS, saved_config
    from netmarl.runs import RunDir

    run = RunDir(point.run_dir)
    if run.exists:
        run.check_config_matches(cfg.model_dump(mode="json"), ignore=RESUMABLE_KEYS,
                                 saved=saved_config(run))


# ------------------------------------------------------------------------------ results
def _one_line(err: BaseException, limit: int = 300) -> str:
    text = " ".join(str(err).split()) or type(err).__name__
    return text if len(text) <= limit else text[: limit - 3] + "..."


def _train_wall_s(run_dir: Path) -> float | None:
    """The ``wall_s`` of the last row of ``train.csv`` (seconds of training), if any."""
    try:
        lines = (run_dir / "train.csv").read_text(encoding="utf-8").splitlines()
    except OSError:
        return None
    if len(lines) < 2:
        return None
    header = lines[0].split(",")
    last = lines[-1].split(",")
    try:
        return float(last[header.index("wall_s")])
    except (ValueError, IndexError):
        return None


def _result(point: SweepPoint, status: str, summary: dict[str, Any] | None, wall_s: float,
            error: str = "") -> dict[str, Any]:
    """One row of ``sweep_results.csv``."""
    summary = summary or {}
    row: dict[str, Any] = {"scenario": point.scenario, "algo": point.algo,
                           "label": point.label, "seed": point.seed, **point.grid,
                           "status": status}
    row.update({k: summary.get(k) for k in SUMMARY_KEYS})
    row.update({"trained_steps": summary.get("trained_steps"), "total_steps": point.total_steps,
                "wall_s": round(wall_s, 2), "train_wall_s": _train_wall_s(Path(point.run_dir)),
                "run_dir": point.run_dir, "error": error})
    return row


def failed_result(point: SweepPoint, err: BaseException, wall_s: float = 0.0) -> dict[str, Any]:
    """The row of a point that raised ``err``."""
    return _result(point, "failed", None, wall_s, f"{type(err).__name__}: {_one_line(err)}")


def skipped_result(point: SweepPoint) -> dict[str, Any] | None:
    """The row of a finished point (its config checked against the run folder), else None."""
    if point_state(point) != "finished":
        return None
    cfg = _resolve(point.scenario, point.algo, point.overrides, point.name, point.preset)
    _check_config(point, cfg)
    return _result(point, "skipped", _read_summary(Path(point.run_dir)), 0.0)


def rebuilt_result(point: SweepPoint, row: dict[str, Any] | None) -> dict[str, Any] | None:
    """A point's final row, read back from its run folder: a finished evaluation there (with
    the point's config) is filed with the numbers of its ``summary.json``, whoever wrote it;
    ``ok`` if this sweep did, else ``skipped``. Any other point keeps ``row``."""
    if row is not None and row["status"] == "ok":
        summary = _read_summary(Path(point.run_dir))
        return _result(point, "ok", summary, row["wall_s"]) if summary else row
    try:
        done = skipped_result(point)  # checks the folder's config too
    except ValueError:
        return row
    return done if done is not None else row


def run_point(point: SweepPoint) -> dict[str, Any]:
    """Train (or resume) and evaluate one point; never raises (errors become a failed row).

    Runs in a worker process or a Ray task; training uses the config's ``torch_threads``.
    """
    import torch

    from netmarl.evaluate import evaluate
    from netmarl.train import train

    t0 = time.perf_counter()
    try:
        done = skipped_result(point)
        if done is not None:
            return done
        cfg = _resolve(point.scenario, point.algo, point.overrides, point.name, point.preset)
        torch.set_num_threads(cfg.torch_threads)
        _check_config(point, cfg)
        if point_state(point) != "trained":
            train(cfg, point.run_dir, progress=False)
        summary = evaluate(point.run_dir, point.eval_seeds)
        return _result(point, "ok", summary, time.perf_counter() - t0)
    except Exception as err:  # noqa: BLE001 - one failed run must not stop the others
        return failed_result(point, err, time.perf_counter() - t0)
