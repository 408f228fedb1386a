"""The table of effects of a training study: each variant of a recipe beside the recipe itself.

A study root holds run folders ``<root>/<scenario>/<method>/seed<k>`` as a sweep writes them:
``method`` is the algorithm key alone for the recipe (the *base*) and the key followed by
``__key=value`` for a variant that changes one lever (:mod:`netmarl.experiments.sweep`).
Controllers evaluated into the same root (``ovm_3``, ``greedy``) are the reference lines.

For every (scenario, lever, algorithm) the table gives the mean over seeds of the greedy
(arg-max) evaluation, its difference from the base of the same algorithm, the collided episodes,
the sampled-action and mixed read-out evaluations (CACC), the share of training episodes that
collided and the training entropy at the end (CACC: a policy whose sampled episodes stopped
colliding but whose arg-max still collides is not yet sharp), and, for ImagComm, the variance
of the imagination target over the first and the last episodes (``imag_target_var``; a fall by
orders of magnitude to near zero means the target collapsed). Every number is read
from the runs' ``eval/summary.json`` and ``train.csv``, and only from evaluated runs: a run still
training, or stopped before its budget, is counted as "not evaluated" beside the seeds' scores.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from netmarl.experiments.collect import Run, _read_csv_columns, find_runs
from netmarl.experiments.sweep import LABEL_SEP

__all__ = ["Variant", "study_variants", "effects_markdown", "write_effects"]

#: train.csv rows averaged for the "at the end" columns
END_ROWS = 20


@dataclass
class Variant:
    """The runs of one (scenario, algorithm, lever setting)."""

    scenario: str
    algo: str
    lever: str  # "" for the base, else "key=value[__key=value]"
    runs: list[Run] = field(default_factory=list)

    @property
    def evaluated(self) -> list[Run]:
        """The seeds with an evaluation (``eval/summary.json``)."""
        return [r for r in self.runs if r.summary]

    @property
    def summaries(self) -> list[dict[str, Any]]:
        """The ``eval/summary.json`` of every evaluated seed."""
        return [r.summary for r in self.runs if r.summary]

    def values(self, key: str) -> np.ndarray:
        """``summary[key]`` of every evaluated seed."""
        return np.array([float(s[key]) for s in self.summaries if s.get(key) is not None])

    def mean(self, key: str) -> float | None:
        v = self.values(key)
        return float(v.mean()) if v.size else None

    def collisions(self) -> tuple[int, int]:
        """(collided, evaluated) episodes over every seed."""
        done = self.summaries
        return (sum(int(s.get("collisions", 0)) for s in done),
                sum(int(s.get("episodes", 0)) for s in done))

    def episode_mean(self, column: str, first: bool = False) -> float | None:
        """Mean over evaluated seeds of a train.csv column over the last :data:`END_ROWS`
        episodes (the first ones with ``first=True``)."""
        ends = []
        for run in self.evaluated:
            col = _read_csv_columns(run.path / "train.csv").get(column)
            if col is None:
                continue
            part = col[:END_ROWS] if first else col[-END_ROWS:]
            if np.isfinite(part).any():
                ends.append(float(np.nanmean(part)))
        return float(np.mean(ends)) if ends else None


def study_variants(root: str | Path) -> tuple[list[Variant], dict[tuple[str, str], float]]:
    """The study's variants (sorted: scenario, lever, algorithm; the base first) and the
    controllers' greedy scores ``{(scenario, controller): mean reward}``."""
    groups: dict[tuple[str, str, str], Variant] = {}
    controllers: dict[tuple[str, str], float] = {}
    for run in find_runs(root):
        if not run.config:  # a controller evaluated into the root
            if run.summary:
                controllers[run.scenario, run.method] = float(run.summary["mean_reward"])
            continue
        lever = run.method.split(LABEL_SEP, 1)[1] if LABEL_SEP in run.method else ""
        key = (run.scenario, run.algo, lever)
        groups.setdefault(key, Variant(*key)).runs.append(run)
    ordered = sorted(groups.values(), key=lambda v: (v.scenario, v.lever != "", v.lever,
                                                     v.algo))
    return ordered, controllers


def _num(x: float | None, digits: int = 2) -> str:
    return "—" if x is None else f"{x:,.{digits}f}"


def _sci(x: float | None) -> str:
    """Two significant digits: a collapsed target's variance (1e-7) stays visible."""
    return "—" if x is None else f"{x:.1e}"


def _share(x: float | None) -> str:
    return "—" if x is None else f"{100 * x:.0f} %"


def _target_var(v: Variant) -> str:
    start, end = v.episode_mean("imag_target_var", first=True), v.episode_mean("imag_target_var")
    return "—" if end is None else f"{_sci(start)} → {_sci(end)}"


def _seeds_text(v: Variant) -> str:
    text = " / ".join(f"{x:,.1f}" for x in v.values("mean_reward")) or "—"
    pending = len(v.runs) - len(v.evaluated)
    return text + (f" (+{pending} not evaluated)" if pending else "")


def effects_markdown(variants: list[Variant], controllers: dict[tuple[str, str], float]
                     ) -> str:
    """The table of effects, one section per scenario (see the module docstring)."""
    base = {(v.scenario, v.algo): v.mean("mean_reward") for v in variants if not v.lever}
    lines: list[str] = []
    for scenario in sorted({v.scenario for v in variants}):
        refs = ", ".join(f"`{name}` {score:,.2f}" for (s, name), score in
                         sorted(controllers.items()) if s == scenario)
        lines += ["", f"### {scenario}", ""]
        if refs:
            lines += [f"Controllers on the same episodes: {refs}.", ""]
        lines += ["| lever | algo | greedy, mean over seeds | per seed | Δ vs base | collided | "
                  "sampled | mixed | collided in training, end | entropy at end | "
                  "target var, start → end | steps |",
                  "|---|---|---|---|---|---|---|---|---|---|---|---|"]
        for v in (v for v in variants if v.scenario == scenario):
            mean, ref = v.mean("mean_reward"), base.get((v.scenario, v.algo))
            delta = "—" if v.lever == "" or mean is None or ref is None else \
                f"{mean - ref:+,.2f}"
            hit, total = v.collisions()
            steps = v.mean("trained_steps")
            lines.append(
                f"| {v.lever or '**base**'} | {v.algo} | {_num(mean)} | {_seeds_text(v)} | "
                f"{delta} | {hit} / {total} | {_num(v.mean('sampled_mean_reward'))} | "
                f"{_num(v.mean('mixed_mean_reward'))} | "
                f"{_share(v.episode_mean('collided'))} | "
                f"{_num(v.episode_mean('entropy'), 3)} | {_target_var(v)} | "
                f"{_num(steps, 0)} |")
    return "\n".join(lines).lstrip("\n") + "\n"


def write_effects(root: str | Path, out: str | Path) -> Path:
    """Write the table of effects of ``root`` to ``out`` (markdown); returns ``out``.

    Raises:
        FileNotFoundError: ``root`` holds no training runs.
    """
    variants, controllers = study_variants(root)
    if not variants:
        raise FileNotFoundError(f"{root} holds no training runs")
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_text(effects_markdown(variants, controllers), encoding="utf-8")
    return out
