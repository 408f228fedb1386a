"""Read a runs root into the small tables that the figures and the report are made from.

A *run* is any folder under the root holding ``config.yaml`` (a training run) or
``eval/summary.json`` (also non-learning controllers evaluated without training). Its *method*
is the name of its parent folder: the algorithm key plus any sweep grid values
(``imagcomm__imag_weight=10``, see :mod:`netmarl.experiments.sweep`).

The tables (lists of flat dict rows, exported by :func:`export_tables` as CSV and read back by
:func:`load_tables`):

* ``runs``: one row per run: evaluation summary, training budget, versions;
* ``curves``: per run, the 100-episode moving average of the learning curve (and of the
  imagination RMSE) at most :data:`CURVE_POINTS` points per run;
* ``atsc_traffic``: per ATSC scenario and method, queue length and intersection delay per
  simulated second, averaged over evaluation episodes and seeds, trailing 60-s rolling mean
  (the reference notebook's ``rolling(60)``), kept every 10 s;
* ``cacc_episode``: per CACC scenario and algorithm (grid variants left out), the headway and
  speed of every vehicle over the first evaluation episode of the lowest seed, at most
  :data:`EPISODE_POINTS` evenly spaced steps;
* ``conditions``: one row per run and evaluation under changed conditions
  (``conditions/<name>/summary.json``, see :mod:`netmarl.evaluate`): the condition's name, its
  env overrides (JSON) and the same summary metrics as ``runs``.
"""

from __future__ import annotations

import csv
import json
import re
from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from netmarl.envs import scenario_family
from netmarl.experiments.stats import moving_average, moving_std, subsample_indices
from netmarl.runs import replaced_file

__all__ = ["Run", "find_runs", "collect_tables", "export_tables", "load_tables", "read_tables",
           "TABLE_NAMES", "SUMMARY_METRICS"]

TABLE_NAMES = ("runs", "curves", "atsc_traffic", "cacc_episode", "conditions")
SUMMARY_METRICS = ("mean_reward", "std_reward", "collisions", "sampled_mean_reward",
                   "sampled_collisions", "mixed_mean_reward", "mixed_collisions",
                   "avg_queue_length",
                   "avg_speed_mps", "avg_intersection_delay_s", "trip_delay_s",
                   "trip_duration_s", "finished_trips")
CURVE_WINDOW = 100      # episodes (paper sec. 5.2; docs/algorithms.md, "Learning curves")
CURVE_POINTS = 300      # points kept per run in curves.csv
TRAFFIC_WINDOW = 60     # seconds (reference notebook's rolling window; docs/algorithms.md,
#                         "Evaluation")
TRAFFIC_EVERY = 10      # seconds between kept points of atsc_traffic.csv
EPISODE_POINTS = 200    # time points kept of the CACC evaluation episode
_SEED_RE = re.compile(r"^seed(\d+)$")

Rows = list[dict[str, Any]]


@dataclass
class Run:
    """One run folder found under a root.

    Attributes:
        path: the folder.
        scenario: scenario key.
        algo: algorithm (or controller) key.
        method: the parent folder name (algorithm plus grid values).
        seed: run seed.
        config: ``config.yaml`` (empty for evaluation-only controllers).
        summary: ``eval/summary.json``, or None if not evaluated.
        conditions: condition name -> its ``conditions/<name>/summary.json``.
    """

    path: Path
    scenario: str
    algo: str
    method: str
    seed: int
    config: dict[str, Any] = field(default_factory=dict)
    summary: dict[str, Any] | None = None
    conditions: dict[str, dict[str, Any]] = field(default_factory=dict)


def _read_yaml(path: Path) -> dict[str, Any]:
    try:
        data = yaml.safe_load(path.read_text(encoding="utf-8"))
    except (OSError, yaml.YAMLError):
        return {}
    return data if isinstance(data, dict) else {}


def _make_run(path: Path) -> Run:
    from netmarl.evaluate import CONDITIONS_DIR, read_evaluation

    config = _read_yaml(path / "config.yaml")
    summary = read_evaluation(path / "eval")  # refuses an eval/ whose files disagree
    conditions = {p.name: s for p in sorted(path.glob(f"{CONDITIONS_DIR}/*"))
                  if p.is_dir() and (s := read_evaluation(p)) is not None}
    known = {**next(iter(conditions.values()), {}), **(summary or {}), **config}
    match = _SEED_RE.match(path.name)
    seed = known.get("seed", int(match.group(1)) if match else 0)
    scenario = str(known.get("scenario", path.parent.parent.name))
    algo = str(known.get("algo", path.parent.name))
    return Run(path, scenario, algo, path.parent.name, int(seed), config, summary, conditions)


def find_runs(root: str | Path) -> list[Run]:
    """Every run folder under ``root``, sorted by (scenario, method, seed)."""
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"{root} is not a folder")
    folders = {p.parent for p in root.rglob("config.yaml")}
    folders |= {p.parent.parent for p in root.rglob("summary.json") if p.parent.name == "eval"}
    folders |= {p.parent.parent.parent for p in root.rglob("summary.json")
                if p.parent.parent.name == "conditions"}
    runs = [_make_run(f.resolve()) for f in folders if "checkpoints" not in f.parts]
    return sorted(runs, key=lambda r: (r.scenario, r.method, r.seed))


#: how a CSV's boolean cells (train.csv's ``collided``) read as numbers
_BOOLS = {"True": 1.0, "False": 0.0}


def _number(text: str | None) -> float:
    if text in ("", None):
        return np.nan
    return _BOOLS[text] if text in _BOOLS else float(text)


def _read_csv_columns(path: Path) -> dict[str, np.ndarray]:
    """A numeric CSV as column arrays (empty cells become NaN, True / False 1 / 0); {} if
    missing."""
    try:
        with open(path, newline="", encoding="utf-8") as fh:
            rows = list(csv.DictReader(fh))
    except OSError:
        return {}
    if not rows:
        return {}
    out = {}
    for key in rows[0]:
        try:
            out[key] = np.array([_number(r[key]) for r in rows])
        except ValueError:
            continue  # a text column
    return out


# ------------------------------------------------------------------------------ tables
def _run_row(run: Run, root: Path) -> dict[str, Any]:
    s = run.summary or {}
    versions = s.get("versions", {})
    protocol = run.config.get("protocol", {}) or {}
    row: dict[str, Any] = {
        "scenario": run.scenario, "method": run.method, "algo": run.algo, "seed": run.seed,
        "preset": run.config.get("preset", "paper" if run.config else None),
        "imag_weight": protocol.get("imag_weight") if run.algo == "imagcomm" else None,
        "total_steps": run.config.get("total_steps"), "trained_steps": s.get("trained_steps"),
        "episodes": s.get("episodes")}
    row.update({k: s.get(k) for k in SUMMARY_METRICS})
    row.update({f"version_{k}": versions.get(k) for k in ("netmarl", "torch", "numpy",
                                                           "python", "sumo")})
    row["path"] = _relative(run.path, root)
    return row


def _relative(path: Path, root: Path) -> str:
    return path.relative_to(root).as_posix() if path.is_relative_to(root) else str(path)


def _condition_rows(run: Run, root: Path) -> Rows:
    """One row per evaluation of ``run`` under changed conditions."""
    rows = []
    for name, s in run.conditions.items():
        row: dict[str, Any] = {
            "scenario": run.scenario, "method": run.method, "algo": run.algo, "seed": run.seed,
            "condition": name, "overrides": json.dumps(s.get("env_overrides", {}),
                                                       sort_keys=True),
            "trained_steps": s.get("trained_steps"), "episodes": s.get("episodes")}
        row.update({k: s.get(k) for k in SUMMARY_METRICS})
        row["path"] = _relative(run.path / "conditions" / name, root)
        rows.append(row)
    return rows


def _curve_rows(run: Run) -> Rows:
    cols = _read_csv_columns(run.path / "train.csv")
    if "env_steps" not in cols or cols["env_steps"].size == 0:
        return []
    # CACC: the greedy test episode after each training episode (the reference's curve), but
    # only when the run logged one for every episode; else the training episodes throughout,
    # so that one curve never switches between the two.
    test = cols.get("test_reward")
    reward = cols["train_reward"].copy()
    if test is not None and np.isfinite(test).all():
        reward = test.copy()
    ma, sd = moving_average(reward, CURVE_WINDOW), moving_std(reward, CURVE_WINDOW)
    imag = cols.get("imag_rmse")
    imag_ma = (moving_average(imag, CURVE_WINDOW)
               if imag is not None and np.isfinite(imag).all() else None)
    rows = []
    for i in subsample_indices(reward.size, CURVE_POINTS):
        rows.append({"scenario": run.scenario, "method": run.method, "algo": run.algo,
                     "seed": run.seed, "env_steps": int(cols["env_steps"][i]),
                     "episode": int(i) + 1, "reward": float(ma[i]), "reward_std": float(sd[i]),
                     "imag_rmse": float(imag_ma[i]) if imag_ma is not None else None})
    return rows


def _run_traffic(run: Run) -> tuple[np.ndarray, dict[str, np.ndarray]] | None:
    """Per-second ATSC queue and delay of one run, averaged over its evaluation episodes."""
    cols = _read_csv_columns(run.path / "eval" / "traffic.csv")
    if "time_sec" not in cols or "avg_queue" not in cols:
        return None
    times, inverse = np.unique(cols["time_sec"], return_inverse=True)
    counts = np.bincount(inverse, minlength=times.size)
    out: dict[str, np.ndarray] = {
        k: np.bincount(inverse, weights=cols[k], minlength=times.size) / counts
        for k in ("avg_queue", "avg_wait_sec") if k in cols}
    return times, out


def _traffic_rows(runs: list[Run]) -> Rows:
    groups: dict[tuple[str, str], list[tuple[np.ndarray, dict[str, np.ndarray]]]] = \
        defaultdict(list)
    for run in runs:
        if scenario_family(run.scenario) == "atsc":
            series = _run_traffic(run)
            if series is not None:
                groups[run.scenario, run.method].append(series)
    rows = []
    for (scenario, method), items in sorted(groups.items()):
        length = min(t.size for t, _ in items)
        times = items[0][0][:length]
        keys = set.intersection(*(set(d) for _, d in items))
        means = {k: moving_average(np.mean([d[k][:length] for _, d in items], axis=0),
                                    TRAFFIC_WINDOW) for k in keys}
        for i in range(0, length, TRAFFIC_EVERY):
            rows.append({"scenario": scenario, "method": method, "time_sec": float(times[i]),
                         "avg_queue": float(means["avg_queue"][i]) if "avg_queue" in means
                         else None, "avg_wait_sec": float(means["avg_wait_sec"][i])
                         if "avg_wait_sec" in means else None, "n_runs": len(items)})
    return rows


def _cacc_rows(runs: list[Run]) -> Rows:
    seen: set[tuple[str, str]] = set()
    rows: Rows = []
    for run in runs:  # sorted by seed within a method: the lowest seed comes first
        key = (run.scenario, run.method)
        if scenario_family(run.scenario) != "cacc" or key in seen or "__" in run.method:
            continue  # grid variants are left out: the figure shows one run per algorithm
        cols = _read_csv_columns(run.path / "eval" / "traffic.csv")
        if "episode_seed" not in cols:
            continue
        seen.add(key)
        first = np.flatnonzero(cols["episode_seed"] == np.nanmin(cols["episode_seed"]))
        n_vehicles = sum(1 for k in cols if re.fullmatch(r"headway_\d+_m", k))
        for i in first[subsample_indices(first.size, EPISODE_POINTS)]:
            for k in range(1, n_vehicles + 1):
                rows.append({"scenario": run.scenario, "method": run.method, "seed": run.seed,
                             "episode_seed": int(cols["episode_seed"][i]),
                             "time_sec": float(cols["time_sec"][i]), "vehicle": k,
                             "headway_m": float(cols[f"headway_{k}_m"][i]),
                             "velocity_mps": float(cols[f"velocity_{k}_mps"][i])})
    return rows


def collect_tables(root: str | Path) -> dict[str, Rows]:
    """All tables of the runs under ``root`` (see the module docstring)."""
    root = Path(root).resolve()
    runs = find_runs(root)
    curves: Rows = []
    for run in runs:
        curves += _curve_rows(run)
    return {"runs": [_run_row(r, root) for r in runs], "curves": curves,
            "atsc_traffic": _traffic_rows(runs), "cacc_episode": _cacc_rows(runs),
            "conditions": [row for r in runs for row in _condition_rows(r, root)]}


# ------------------------------------------------------------------------------ CSV export
def _cell(value: Any) -> str:
    if value is None or (isinstance(value, float) and not np.isfinite(value)):
        return ""
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def export_tables(tables: dict[str, Rows], folder: str | Path) -> list[Path]:
    """Write every non-empty table as ``<folder>/<name>.csv`` (each under a temp name renamed
    into place); returns the files written."""
    folder = Path(folder)
    folder.mkdir(parents=True, exist_ok=True)
    written = []
    for name, rows in tables.items():
        if not rows:
            continue
        fields = list(dict.fromkeys(k for row in rows for k in row))
        path = folder / f"{name}.csv"
        with replaced_file(path) as tmp, open(tmp, "w", newline="", encoding="utf-8") as fh:
            writer = csv.DictWriter(fh, fields, lineterminator="\n")
            writer.writeheader()
            writer.writerows({k: _cell(v) for k, v in row.items()} for row in rows)
        written.append(path)
    return written


_TEXT_COLUMNS = {"scenario", "method", "algo", "path", "condition", "overrides"}


def _parse(key: str, value: str) -> Any:
    if value == "":
        return None
    if key in _TEXT_COLUMNS or key.startswith("version_"):
        return value
    try:
        number = float(value)
    except ValueError:
        return value
    return int(number) if number.is_integer() and key in {"seed", "env_steps", "episode",
                                                          "vehicle", "trained_steps",
                                                          "total_steps", "episodes"} else number


def load_tables(folder: str | Path) -> dict[str, Rows]:
    """Read tables written by :func:`export_tables` (missing files give empty tables)."""
    tables: dict[str, Rows] = {}
    for name in TABLE_NAMES:
        path = Path(folder) / f"{name}.csv"
        rows: Rows = []
        if path.is_file():
            with open(path, newline="", encoding="utf-8") as fh:
                rows = [{k: _parse(k, v) for k, v in row.items()} for row in csv.DictReader(fh)]
        tables[name] = rows
    return tables


def read_tables(root: str | Path) -> dict[str, Rows]:
    """The tables of a runs root, or of an export folder (one holding ``runs.csv`` and no run
    folders)."""
    root = Path(root)
    if not root.is_dir():
        raise FileNotFoundError(f"{root} is not a folder")
    if (root / "runs.csv").is_file() and not find_runs(root):
        return load_tables(root)
    tables = collect_tables(root)
    if not tables["runs"]:
        raise FileNotFoundError(f"{root} holds no runs (no folder with config.yaml or "
                                "eval/summary.json under it)")
    return tables
