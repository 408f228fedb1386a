"""The reproduction report: the paper's Tables 1 and 2 beside ours, in markdown.

Every cell aggregates the runs (seeds) of one (scenario, method): the interquartile mean with a
percentile-bootstrap 95% confidence interval over runs (the rliable recipe, see
:mod:`netmarl.experiments.stats`) beside mean ± std, the number of seeds and the training steps
behind it, the paper's number and the difference. Missing cells are "—"; nothing is filled in.
A budget section flags every cell trained for less than the paper's 1M steps or on fewer than 3
seeds.
"""

from __future__ import annotations

import csv
import os
from collections import defaultdict
from pathlib import Path
from typing import Any

import numpy as np

from netmarl.envs import scenario_family
from netmarl.experiments.collect import export_tables, read_tables
from netmarl.experiments.plots import (
    DISPLAY_NAMES,
    FIGURES,
    SCENARIO_TITLES,
    _method_key,
    _scenario_key,
    display_name,
)
from netmarl.experiments.stats import BOOTSTRAP_REPS, BOOTSTRAP_SEED, Aggregate, aggregate
from netmarl.runs import replaced_file

__all__ = ["write_report", "build_report", "PAPER_TABLE1", "PAPER_TABLE2", "PAPER_STEPS"]

# The paper's numbers, transcribed from ../shared/paper/imagcomm-paper.txt section 5.4 (Tables 1
# and 2); what they measure: docs/algorithms.md, "Evaluation". Table 1: "average reward over
# trained models" = mean per-step global reward of the frozen model over 50 evaluation episodes.
PAPER_TABLE1: dict[str, dict[str, float]] = {
    "atsc_grid": {"imagcomm": -240.91, "neurcomm": -302.68, "commnet": -339.16,
                  "dial": -354.52, "ia2c": -615.85},
    "atsc_monaco": {"imagcomm": -168.18, "neurcomm": -318.90, "commnet": -509.26,
                    "dial": -202.91, "ia2c": -385.71},
    "cacc_catchup": {"imagcomm": -196.60, "neurcomm": -170.27, "commnet": -364.16,
                     "dial": -346.85, "ia2c": -449.27},
    "cacc_slowdown": {"imagcomm": -1771.99, "neurcomm": -2109.40, "commnet": -1727.24,
                      "dial": -2483.48, "ia2c": -1732.46},
}
# Table 2: temporal averages of the frozen-model ATSC evaluation (queue: halting vehicles per
# controlled lane; speed: mean over vehicles in the network; trip delay: per trip, most likely
# the tripinfo waiting time: docs/algorithms.md, "Evaluation").
PAPER_TABLE2: dict[str, dict[str, dict[str, float]]] = {
    "atsc_grid": {
        "avg_queue_length": {"imagcomm": 0.88, "neurcomm": 1.17, "commnet": 1.47, "dial": 1.64,
                             "ia2c": 3.84},
        "avg_speed_mps": {"imagcomm": 3.65, "neurcomm": 3.43, "commnet": 3.15, "dial": 2.89,
                          "ia2c": 0.73},
        "trip_delay_s": {"imagcomm": 194, "neurcomm": 215, "commnet": 225, "dial": 262,
                         "ia2c": 950}},
    "atsc_monaco": {
        "avg_queue_length": {"imagcomm": 0.98, "neurcomm": 1.75, "commnet": 2.65, "dial": 1.18,
                             "ia2c": 2.10},
        "avg_speed_mps": {"imagcomm": 0.49, "neurcomm": 0.46, "commnet": 0.75, "dial": 0.86,
                          "ia2c": 1.15},
        "trip_delay_s": {"imagcomm": 594, "neurcomm": 1445, "commnet": 719, "dial": 566,
                         "ia2c": 479}},
}
PAPER_STEPS = 1_000_000   # training steps per run in the paper (sec. 5.2)
MIN_SEEDS = 3
PAPER_EPISODES = 50       # frozen-model evaluation episodes (sec. 5.4)
PAPER_METHODS = ("imagcomm", "neurcomm", "commnet", "dial", "ia2c")
TABLE2_METRICS = {"avg_queue_length": "avg queue length [veh]",
                  "avg_speed_mps": "avg vehicle speed [m/s]", "trip_delay_s": "trip delay [s]"}
DASH = "—"
#: the CACC evaluation's read-outs beside the arg-max (netmarl.evaluate), as columns are headed
READOUTS = {"sampled": "sampled actions", "mixed": "mixed read-out"}
Rows = list[dict[str, Any]]


class Cell:
    """The runs behind one table cell (one scenario, one method, one metric).

    Args:
        runs: the runs' rows of the ``runs`` table.
        metric: the summary key aggregated (e.g. ``mean_reward``).
    """

    def __init__(self, runs: Rows, metric: str) -> None:
        self.runs = [r for r in runs if r.get(metric) is not None]
        self.metric = metric
        values = np.array([float(r[metric]) for r in self.runs])
        self.agg: Aggregate | None = aggregate(values) if values.size else None
        steps = [int(r["trained_steps"]) for r in self.runs if r.get("trained_steps")
                 is not None]
        self.steps_min: int | None = min(steps) if steps else None
        self.steps_max: int | None = max(steps) if steps else None
        episodes = [int(r["episodes"]) for r in self.runs if r.get("episodes") is not None]
        self.episodes = min(episodes) if episodes else None
        collided = [int(r["collisions"]) for r in self.runs if r.get("collisions") is not None]
        self.collisions = (sum(collided), sum(episodes)) if collided and episodes else None

    @property
    def learned(self) -> bool:
        """True for training algorithms (budget checks apply), False for fixed controllers."""
        from netmarl.algos import algorithm_names

        return bool(self.runs) and self.runs[0]["algo"] in algorithm_names()

    def steps_text(self) -> str:
        if not self.runs:
            return DASH
        if not self.learned:
            return "no training"
        if self.steps_min is None:
            return DASH
        if self.steps_min == self.steps_max:
            return f"{self.steps_min:,}"
        return f"{self.steps_min:,}–{self.steps_max:,}"


# ------------------------------------------------------------------------------ formatting
def _num(x: float | None, digits: int = 2) -> str:
    return DASH if x is None or not np.isfinite(x) else f"{x:.{digits}f}"


def _iqm_text(cell: Cell) -> str:
    a = cell.agg
    return DASH if a is None else f"{_num(a.iqm)} [{_num(a.ci_low)}, {_num(a.ci_high)}]"


def _mean_text(cell: Cell) -> str:
    a = cell.agg
    if a is None:
        return DASH
    return f"{_num(a.mean)} ± {_num(a.std)}" if a.n > 1 else f"{_num(a.mean)} (1 seed)"


def _diff_text(cell: Cell, paper: float | None) -> str:
    if cell.agg is None or paper is None:
        return DASH
    diff = cell.agg.iqm - paper
    rel = f" ({100 * diff / abs(paper):+.0f}%)" if paper else ""
    return f"{diff:+.2f}{rel}"


def _table(header: list[str], rows: list[list[str]]) -> list[str]:
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    return lines + ["| " + " | ".join(r) + " |" for r in rows]


def _title(scenario: str) -> str:
    return SCENARIO_TITLES.get(scenario, scenario)


# ------------------------------------------------------------------------------ cells
def _cells(runs: Rows) -> dict[tuple[str, str], Rows]:
    """(scenario, method) -> its runs."""
    out: dict[tuple[str, str], Rows] = defaultdict(list)
    for r in runs:
        out[r["scenario"], r["method"]].append(r)
    return out


def _table1_methods(cells: dict[tuple[str, str], Rows], scenario: str) -> list[str]:
    """Paper methods first (even without runs), then every other plain method found."""
    found = {m for s, m in cells if s == scenario and "__" not in m}
    methods = list(PAPER_METHODS) if scenario in PAPER_TABLE1 else []
    return methods + sorted(found - set(methods), key=_method_key)


def _scenarios(cells: dict[tuple[str, str], Rows]) -> list[str]:
    return sorted({s for s, _ in cells} | set(PAPER_TABLE1), key=_scenario_key)


def _table1_overview(cells: dict[tuple[str, str], Rows]) -> list[str]:
    extra = sorted({m for _, m in cells if "__" not in m} - set(PAPER_METHODS), key=_method_key)
    methods = list(PAPER_METHODS) + extra
    rows = []
    for scenario in _scenarios(cells):
        row = [_title(scenario)]
        for m in methods:
            cell = Cell(cells.get((scenario, m), []), "mean_reward")
            paper = PAPER_TABLE1.get(scenario, {}).get(m)
            ours = _num(cell.agg.iqm) if cell.agg else DASH
            row.append(ours + (f" ({paper:.2f})" if paper is not None else ""))
        rows.append(row)
    return _table(["scenario"] + [display_name(m) for m in methods], rows)


def _table1_details(cells: dict[tuple[str, str], Rows]) -> list[str]:
    lines: list[str] = []
    header = ["method", "IQM [95% CI]", "mean ± std", "seeds", "training steps",
              "eval episodes per seed", "collided episodes", "paper", "Δ IQM − paper"]
    for scenario in _scenarios(cells):
        rows = []
        methods = _table1_methods(cells, scenario)
        # the same policies' other read-outs (CACC evaluations record them), if any run has
        readouts = [name for name in READOUTS if any(
            r.get(f"{name}_mean_reward") is not None
            for m in methods for r in cells.get((scenario, m), []))]
        for m in methods:
            cell = Cell(cells.get((scenario, m), []), "mean_reward")
            paper = PAPER_TABLE1.get(scenario, {}).get(m)
            row = [display_name(m), _iqm_text(cell), _mean_text(cell),
                   str(len(cell.runs)) if cell.runs else DASH, cell.steps_text(),
                   str(cell.episodes) if cell.episodes else DASH,
                   f"{cell.collisions[0]} / {cell.collisions[1]}" if cell.collisions
                   else DASH, _num(paper), _diff_text(cell, paper)]
            row += [_readout_text(cells.get((scenario, m), []), name) for name in readouts]
            rows.append(row)
        if rows:
            cols = header + [f"{READOUTS[name]}: IQM [95% CI] (collided)" for name in readouts]
            lines += ["", f"#### {_title(scenario)}", ""] + _table(cols, rows)
    return lines


def _readout_text(runs: Rows, name: str) -> str:
    """IQM and CI of one other read-out's evaluations (``sampled``, ``mixed``), and their
    collided episodes."""
    cell = Cell(runs, f"{name}_mean_reward")
    if cell.agg is None:
        return DASH
    hits = sum(int(r[f"{name}_collisions"]) for r in cell.runs
               if r.get(f"{name}_collisions") is not None)
    total = sum(int(r["episodes"]) for r in cell.runs if r.get("episodes") is not None)
    return f"{_iqm_text(cell)} ({hits} / {total})"


def _table2(cells: dict[tuple[str, str], Rows]) -> list[str]:
    lines: list[str] = []
    header = ["metric", "method", "IQM [95% CI]", "mean ± std", "seeds", "training steps",
              "paper", "Δ IQM − paper"]
    for scenario in [s for s in _scenarios(cells) if scenario_family(s) == "atsc"]:
        rows = []
        for metric, label in TABLE2_METRICS.items():
            for m in _table1_methods(cells, scenario):
                cell = Cell(cells.get((scenario, m), []), metric)
                paper = PAPER_TABLE2.get(scenario, {}).get(metric, {}).get(m)
                rows.append([label, display_name(m), _iqm_text(cell), _mean_text(cell),
                             str(len(cell.runs)) if cell.runs else DASH, cell.steps_text(),
                             _num(paper), _diff_text(cell, paper)])
        lines += ["", f"#### {_title(scenario)}", ""] + _table(header, rows)
    return lines


def _conditions(cells: dict[tuple[str, str], Rows], conditions: Rows) -> list[str]:
    """Per scenario, every method's score as evaluated by default beside its scores under each
    changed condition (``netmarl evaluate ... --set env.KEY=VALUE``), IQM over seeds with the
    collided episodes where any collided."""
    if not conditions:
        return ["", "No evaluations under changed conditions under this root (`netmarl "
                    "evaluate RUN --set env.KEY=VALUE`)."]
    lines: list[str] = []
    by_cell: dict[tuple[str, str, str], Rows] = defaultdict(list)
    for r in conditions:
        by_cell[r["scenario"], r["method"], r["condition"]].append(r)
    for scenario in sorted({r["scenario"] for r in conditions}, key=_scenario_key):
        names = sorted({c for s, _, c in by_cell if s == scenario})
        methods = sorted({m for s, m, _ in by_cell if s == scenario}, key=_method_key)
        rows = []
        for m in methods:
            default = Cell(cells.get((scenario, m), []), "mean_reward")
            seeds = {r["seed"] for c in names for r in by_cell.get((scenario, m, c), [])}
            rows.append([display_name(m), str(len(seeds)), _score_text(default)] + [
                _score_text(Cell(by_cell.get((scenario, m, c), []), "mean_reward"))
                for c in names])
        lines += ["", f"#### {_title(scenario)}", ""] + _table(
            ["method", "seeds", "default"] + [f"`{c}`" for c in names], rows)
        lines += [""] + [f"- `{c}`: " + "; ".join(sorted(
            {r["overrides"] for m in methods for r in by_cell.get((scenario, m, c), [])}))
            for c in names]
    return lines


def _score_text(cell: Cell) -> str:
    """IQM over seeds, and the collided episodes where any collided."""
    if cell.agg is None:
        return DASH
    hits = f" ({cell.collisions[0]} / {cell.collisions[1]} collided)" \
        if cell.collisions and cell.collisions[0] else ""
    return _num(cell.agg.iqm) + hits


def _variants(cells: dict[tuple[str, str], Rows]) -> list[str]:
    """Sweep grid variants (e.g. the alpha study), one row per (scenario, method)."""
    rows = []
    keys = sorted(((s, m) for s, m in cells if "__" in m or (
        m == "imagcomm" and any("__" in m2 for s2, m2 in cells if s2 == s))),
        key=lambda k: (_scenario_key(k[0]), _alpha_key(cells[k]), k[1]))
    for scenario, m in keys:
        cell = Cell(cells[scenario, m], "mean_reward")
        alpha = cells[scenario, m][0].get("imag_weight")
        rows.append([_title(scenario), display_name(m), _num(alpha, 3) if alpha is not None
                     else DASH, _iqm_text(cell), _mean_text(cell),
                     str(len(cell.runs)) if cell.runs else DASH, cell.steps_text()])
    if not rows:
        return ["", "No sweep grid variants under this root."]
    return [""] + _table(["scenario", "method", "α (imag_weight)", "IQM [95% CI]",
                          "mean ± std", "seeds", "training steps"], rows)


def _alpha_key(runs: Rows) -> float:
    alpha = runs[0].get("imag_weight") if runs else None
    return float(alpha) if alpha is not None else float("inf")


# ------------------------------------------------------------------------------ other sections
def _versions(runs: Rows) -> list[str]:
    keys = ("netmarl", "torch", "numpy", "python", "sumo")
    combos: dict[tuple[str, ...], int] = defaultdict(int)
    for r in runs:
        if r.get("mean_reward") is not None:
            combos[tuple(str(r.get(f"version_{k}") or DASH) for k in keys)] += 1
    if not combos:
        return ["", "No evaluated runs, so no versions to report."]
    rows = [list(c) + [str(n)] for c, n in sorted(combos.items())]
    return [""] + _table(["netmarl", "torch", "numpy", "python", "SUMO (eclipse-sumo)",
                          "evaluated runs"], rows)


def _rel(path: Path, out: Path) -> str:
    return Path(os.path.relpath(path, out.parent)).as_posix()


def _figures(figures: Path | None, out: Path) -> list[str]:
    if figures is None or not figures.is_dir():
        where = figures if figures is not None else "a figures folder"
        return ["", f"No figures found in {where} (make them with `netmarl plot ROOT --out "
                    "DIR` and pass `--figures DIR`)."]
    lines = []
    for name in FIGURES:
        for path in sorted(figures.glob(f"{name}*.png")):
            vector = [p for p in (path.with_suffix(".svg"), path.with_suffix(".pdf"))
                      if p.is_file()]
            extra = "".join(f" ([{p.suffix[1:]}]({_rel(p, out)}))" for p in vector)
            lines += ["", f"**{path.stem}**{extra}", "", f"![{path.stem}]({_rel(path, out)})"]
    return lines or ["", f"No figures found in {figures}."]


def _budget_lines(cells: dict[tuple[str, str], Rows]) -> list[str]:
    short, few = [], []
    for (scenario, m), runs in sorted(cells.items(), key=lambda kv: (_scenario_key(kv[0][0]),
                                                                     _method_key(kv[0][1]))):
        cell = Cell(runs, "mean_reward")
        name = f"{_title(scenario)} / {display_name(m)}"
        if cell.learned and cell.steps_min is not None and cell.steps_min < PAPER_STEPS:
            short.append(f"- {name}: {cell.steps_text()} training steps = "
                         f"{_fraction(cell.steps_min)} of the paper's {PAPER_STEPS:,}")
        if 0 < len(cell.runs) < MIN_SEEDS:
            few.append(f"- {name}: {len(cell.runs)} seed{'s' if len(cell.runs) > 1 else ''}")
    lines = ["", f"Cells trained for fewer than the paper's {PAPER_STEPS:,} steps "
                 f"({len(short)}):", ""] + (short or ["- none"])
    lines += _episode_lines(cells)
    lines += ["", f"Cells with fewer than {MIN_SEEDS} seeds ({len(few)}; the IQM and its "
                  "interval are then barely more than the runs themselves):", ""]
    lines += few or ["- none"]
    missing = []
    for scenario, methods in PAPER_TABLE1.items():
        names = [DISPLAY_NAMES[m] for m in methods if not cells.get((scenario, m))]
        if names:
            missing.append(f"- {_title(scenario)}: {', '.join(names)}")
    lines += ["", "Paper cells (Table 1) without any evaluated run of ours:", ""]
    return lines + (missing or ["- none"])


def _episode_lines(cells: dict[tuple[str, str], Rows]) -> list[str]:
    """Cells evaluated on fewer than the paper's 50 episodes per run."""
    low = []
    for (scenario, m), runs in sorted(cells.items()):
        cell = Cell(runs, "mean_reward")
        if cell.episodes is not None and cell.episodes < PAPER_EPISODES:
            low.append(f"- {_title(scenario)} / {display_name(m)}: {cell.episodes} episodes")
    return ["", f"Cells evaluated on fewer than the paper's {PAPER_EPISODES} episodes per run "
                f"({len(low)}):", ""] + (low or ["- none"])


def _fraction(steps: int) -> str:
    frac = steps / PAPER_STEPS
    return f"{100 * frac:.3g}%"


def _run_problems(runs: Rows, root: Path) -> list[str]:
    """Runs without an evaluation, and the last sweep's failed points that are still missing
    (a point that failed there, for example on another process's lock, and was evaluated since
    is in the tables, so it is not listed)."""
    lines = [f"- not evaluated (no eval/summary.json): {r['path']}" for r in runs
             if r.get("mean_reward") is None]
    evaluated = {(root / r["path"]).resolve() for r in runs if r.get("mean_reward") is not None}
    path = root / "sweep_results.csv"
    if path.is_file():
        with open(path, newline="", encoding="utf-8") as fh:
            lines += [f"- failed in the last sweep: {r['scenario']}/{r['label']}/seed{r['seed']}"
                      f": {r['error']}" for r in csv.DictReader(fh)
                      if r["status"] == "failed" and Path(r["run_dir"]).resolve() not in evaluated]
    return ["", "Runs that are missing from the tables:", ""] + (lines or ["- none"])


DIFFERENCES = """\
Where a cell differs from the paper, the Δ column gives the size (IQM − paper, and relative to
the paper). Causes we cannot rule out from the numbers alone, none of them measured here:

- **Budget and seeds**: cells trained below 1M steps, or on fewer seeds than the paper, are listed
  above; an RL result on 1–3 seeds has a wide spread (see the CIs), and the paper does not state
  its number of trained models per cell.
- **Simulator**: the paper does not state its SUMO version; ours is listed under Versions, and
  SUMO's car-following, lane-changing and teleport behaviour change between releases, which
  moves every ATSC number.
- **Reference quirks**: netmarl keeps or fixes the reference code's quirks as documented in
  the "Reference quirks" sections of `docs/algorithms.md` and `docs/environments.md` (for example
  the double LSTM step in the rollout value call); each changes the learning dynamics relative
  to the paper's code.
- **Evaluation details**: evaluation seeds 2000–2490 (50 episodes), arg-max actions on CACC,
  sampled actions on ATSC, as `docs/algorithms.md` ("Evaluation") describes; the paper's trip
  delay is most likely the tripinfo waiting time, which is what `trip_delay_s` measures.
- **Collisions on CACC**: one collision costs -1000 per vehicle per step for the rest of its
  60-step block, so a single collided evaluation episode moves a per-step mean by hundreds;
  compare the collision counts in `runs.csv`.
"""


def build_report(root: str | Path, out: str | Path, figures: str | Path | None = None,
                 tables: dict[str, Rows] | None = None) -> str:
    """The markdown report of the runs under ``root`` (see the module docstring).

    Args:
        root: a runs root or a folder written by ``--export-csv``.
        out: where the report will be written (figure links are relative to its folder).
        figures: the figures folder (default ``<out folder>/figures``).
        tables: the tables, if already read from ``root``.
    """
    root, out = Path(root), Path(out)
    tables = tables if tables is not None else read_tables(root)
    runs = tables["runs"]
    fig_dir = Path(figures) if figures is not None else out.parent / "figures"
    cells = _cells([r for r in runs if r.get("mean_reward") is not None])
    presets = sorted({str(r["preset"]) for r in runs if r.get("preset")})
    lines = ["# netmarl report", "",
             f"Generated by `netmarl report` from `{root}`: {len(runs)} runs, "
             f"{sum(r.get('mean_reward') is not None for r in runs)} evaluated"
             + (f"; presets: {', '.join(presets)}" if presets else "") + ".", "",
             _how_to_read(), "", "## Table 1: average per-step evaluation reward", "",
             "Overview: IQM over seeds, the paper's number in parentheses.", ""]
    lines += _table1_overview(cells) + _table1_details(cells)
    lines += ["", "## Table 2: ATSC temporal averages"] + (
        _table2(cells) or ["", "No ATSC scenario in this root."])
    lines += ["", "## Under changed conditions", "",
              "Each method's mean reward per step (IQM over seeds) as evaluated by default "
              "and under each condition: the env overrides of "
              "`netmarl evaluate ... --set env.KEY=VALUE`, listed below each table."]
    lines += _conditions(cells, tables.get("conditions", []))
    lines += ["", "## Sweep variants (imagination weight α and other grid values)"]
    lines += _variants(cells)
    lines += ["", "## Figures"] + _figures(fig_dir, out)
    lines += ["", "## Versions"] + _versions(runs)
    lines += ["", "## Budget and coverage"] + _budget_lines(cells) + _run_problems(runs, root)
    lines += ["", "## Where our numbers may differ from the paper's", "", DIFFERENCES]
    return "\n".join(lines).rstrip() + "\n"


def _how_to_read() -> str:
    return (
        "Each cell aggregates the runs (seeds) of one scenario and method: **IQM [95% CI]** is "
        "the interquartile mean over runs (mean of the middle 50%, floor(n/4) runs cut at each "
        f"end, so it equals the mean below 4 runs) with a percentile-bootstrap interval over "
        f"runs ({BOOTSTRAP_REPS} resamples, seed {BOOTSTRAP_SEED}); **mean ± std** is over runs "
        "(std with ddof 1). A run's value is its frozen-policy evaluation on the held-out "
        "seeds (`eval/summary.json`). **paper** is the ImagComm paper's Table 1 / Table 2; "
        "**Δ** is IQM − paper. “—” marks a cell without data; nothing is filled in.")


def write_report(root: str | Path, out: str | Path = "report.md",
                 figures: str | Path | None = None,
                 export_csv: str | Path | None = None) -> Path:
    """Write the report (and, with ``export_csv``, the tables as small CSVs); returns ``out``."""
    tables = read_tables(root)
    if export_csv is not None:
        export_tables(tables, export_csv)
    text = build_report(root, out, figures, tables)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    with replaced_file(out) as tmp:  # a kill leaves no empty report under its name
        tmp.write_text(text, encoding="utf-8")
    return out
