"""The paper's figures (section 5 and appendix C) from a runs root or its exported tables.

Each figure is drawn only where its data exists (:func:`plot_all` says which were skipped):

* ``fig3_learning_curves``: learning curves, x = training control steps, y = per-step global
  reward (CACC: the greedy test episode after each training episode; ATSC: the training episode;
  docs/algorithms.md, "Learning curves"), 100-episode trailing moving average per run, mean over
  seeds with a band (+-1 std over seeds, as the reference; a single seed shows its rolling std),
  one panel per scenario;
* ``fig4_alpha_study``: final evaluation reward against ImagComm's imagination weight alpha (log
  x axis), per scenario;
* ``fig5_atsc_traffic``: average queue length and average intersection delay over simulated
  time, per ATSC scenario and method (evaluation episodes averaged, 60-s rolling mean);
* ``fig7_imagination_loss``: the imagination RMSE during training (100-episode moving average;
  the same RMSE on every scenario, where the paper's Fig. 7b plots an unnormalised sum of
  squared errors for Monaco, sec. C);
* ``fig8_imagcomm_vs_neurcomm_2hop``: ImagComm against NeurComm-2Hop on CACC;
* ``cacc_trajectories_<scenario>``: headway and speed of each vehicle over one evaluation episode.

Figures are built on :class:`matplotlib.figure.Figure` with the Agg canvas: no pyplot, no global
backend state.
"""

from __future__ import annotations

import zlib
from collections import defaultdict
from collections.abc import Callable, Iterable
from pathlib import Path
from typing import Any

import numpy as np

from netmarl.envs import scenario_family
from netmarl.experiments.collect import read_tables

__all__ = ["plot_all", "PALETTE", "DISPLAY_NAMES", "SCENARIO_TITLES", "method_color",
           "display_name", "FIGURES"]

#: one fixed colour per algorithm / controller, in every figure
PALETTE: dict[str, str] = {
    "imagcomm": "#d62728", "neurcomm": "#1f77b4", "commnet": "#2ca02c", "dial": "#9467bd",
    "ia2c": "#ff7f0e", "ia2c_fp": "#8c564b", "ia2c_cu": "#e377c2", "neurcomm_2hop": "#17becf",
    "greedy": "#7f7f7f", "fixed_time": "#bcbd22"}
_EXTRA_COLORS = ("#393b79", "#637939", "#8c6d31", "#843c39", "#7b4173", "#3182bd", "#e6550d")
DISPLAY_NAMES: dict[str, str] = {
    "imagcomm": "ImagComm", "neurcomm": "NeurComm", "commnet": "CommNet", "dial": "DIAL",
    "ia2c": "IA2C", "ia2c_fp": "IA2C-FP", "ia2c_cu": "IA2C-CU", "neurcomm_2hop": "NeurComm-2Hop",
    "greedy": "Greedy", "fixed_time": "Fixed-time", "linear_hull": "linear (in hull)",
    "linear_free": "linear (unrestricted)",
    "linear_hull_per_follower": "linear (in hull, per follower)",
    "linear_free_per_follower": "linear (unrestricted, per follower)"}
SCENARIO_TITLES: dict[str, str] = {
    "atsc_grid": "ATSC Grid", "atsc_monaco": "ATSC Monaco", "cacc_catchup": "CACC Catch-up",
    "cacc_slowdown": "CACC Slow-down"}
#: the order of methods in legends and tables: the paper's five first
METHOD_ORDER = ("imagcomm", "neurcomm", "commnet", "dial", "ia2c", "ia2c_fp", "ia2c_cu",
                "neurcomm_2hop", "greedy", "fixed_time")
STEPS_LABEL = "training steps (control steps, all env copies)"
REWARD_LABEL = "average global reward per control step"
Rows = list[dict[str, Any]]


def method_color(method: str) -> str:
    """The colour of a method: its algorithm's palette entry, or a stable extra colour."""
    algo = method.split("__")[0]
    if algo in PALETTE and algo == method:
        return PALETTE[algo]
    return _EXTRA_COLORS[zlib.crc32(method.encode()) % len(_EXTRA_COLORS)]


def display_name(method: str) -> str:
    """``imagcomm__imag_weight=10`` -> ``ImagComm (imag_weight=10)``."""
    algo, *grid = method.split("__")
    name = DISPLAY_NAMES.get(algo, algo)
    return f"{name} ({', '.join(grid)})" if grid else name


def _method_key(method: str) -> tuple[int, str]:
    algo = method.split("__")[0]
    return (METHOD_ORDER.index(algo) if algo in METHOD_ORDER else len(METHOD_ORDER), method)


def _scenario_key(scenario: str) -> tuple[int, str]:
    order = list(SCENARIO_TITLES)
    return (order.index(scenario) if scenario in order else len(order), scenario)


def _group(rows: Iterable[dict[str, Any]], *keys: str) -> dict[tuple[Any, ...], Rows]:
    out: dict[tuple[Any, ...], Rows] = defaultdict(list)
    for row in rows:
        out[tuple(row[k] for k in keys)].append(row)
    return out


# ------------------------------------------------------------------------------ figure plumbing
def _figure(n_panels: int, rows: int = 1, width: float = 4.6, height: float = 3.4) -> Any:
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure

    cols = max(1, -(-n_panels // rows))
    fig = Figure(figsize=(max(width * cols, 7.0), height * rows), layout="constrained")
    FigureCanvasAgg(fig)
    axes = fig.subplots(rows, cols, squeeze=False)
    return fig, axes


def _save(fig: Any, out: Path, name: str, formats: tuple[str, ...]) -> list[Path]:
    """Save ``fig`` in each format, each under a temp name renamed into place (a kill leaves
    no empty or cut figure under the final name)."""
    from netmarl.runs import replaced_file

    out.mkdir(parents=True, exist_ok=True)
    paths = []
    for fmt in formats:
        path = out / f"{name}.{fmt}"
        with replaced_file(path) as tmp:
            fig.savefig(tmp, format=fmt, dpi=150,
                        metadata={"Date": None} if fmt in ("svg", "pdf") else None)
        paths.append(path)
    return paths


def _hide_unused(axes: np.ndarray, used: int) -> None:
    for ax in axes.flat[used:]:
        ax.set_visible(False)


# ------------------------------------------------------------------------------ curves over seeds
def _seed_curves(rows: Rows, y: str) -> list[tuple[np.ndarray, np.ndarray, np.ndarray]]:
    """Per seed: (env_steps [E], y [E], rolling std [E]) sorted by steps."""
    out = []
    for (_,), seed_rows in sorted(_group(rows, "seed").items()):
        seed_rows = sorted((r for r in seed_rows if r.get(y) is not None),
                           key=lambda r: r["env_steps"])
        if seed_rows:
            out.append((np.array([r["env_steps"] for r in seed_rows], dtype=float),
                        np.array([r[y] for r in seed_rows], dtype=float),
                        np.array([r.get("reward_std") or 0.0 for r in seed_rows], dtype=float)))
    return out


def mean_band(curves: list[tuple[np.ndarray, np.ndarray, np.ndarray]], band: str = "std",
              points: int = 200) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Mean curve over seeds and its band, on a common step grid.

    Each seed's curve is linearly interpolated onto ``points`` steps spanning the range all
    seeds cover. ``band="std"``: mean +- 1 std over seeds (ddof = 1); ``"ci95"``: percentile
    bootstrap 95% CI of the mean over seeds. A single seed shows its own rolling std.

    Returns:
        ``(steps [G], mean [G], low [G], high [G])``.
    """
    if len(curves) == 1:
        x, y, sd = curves[0]
        return x, y, y - sd, y + sd
    lo, hi = max(c[0][0] for c in curves), min(c[0][-1] for c in curves)
    grid = np.linspace(lo, hi, points) if hi > lo else np.array([hi])
    ys = np.stack([np.interp(grid, x, y) for x, y, _ in curves])  # [S, G]
    mean = ys.mean(axis=0)
    if band == "ci95":
        rng = np.random.default_rng(0)
        boot = ys[rng.integers(0, len(curves), size=(2000, len(curves)))].mean(axis=1)
        low, high = np.percentile(boot, [2.5, 97.5], axis=0)
        return grid, mean, low, high
    sd = ys.std(axis=0, ddof=1)
    return grid, mean, mean - sd, mean + sd


def _curve_panel(ax: Any, rows: Rows, y: str, band: str,
                 color: Callable[[str], str] = method_color) -> None:
    for (method,), method_rows in sorted(_group(rows, "method").items(),
                                         key=lambda kv: _method_key(kv[0][0])):
        curves = _seed_curves(method_rows, y)
        if not curves:
            continue
        x, mean, low, high = mean_band(curves, band)
        c = color(method)
        ax.plot(x, mean, color=c, lw=1.6, label=f"{display_name(method)} (n={len(curves)})")
        ax.fill_between(x, low, high, color=c, alpha=0.18, lw=0)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)


def _band_note(band: str) -> str:
    return ("shaded: bootstrap 95% CI of the mean over seeds" if band == "ci95"
            else "shaded: ±1 std over seeds (one seed: rolling std)")


# ------------------------------------------------------------------------------ the figures
def _curves_figure(rows: Rows, out: Path, name: str, title: str, y: str, ylabel: str,
                   formats: tuple[str, ...], band: str) -> list[Path]:
    panels = sorted(_group(rows, "scenario").items(), key=lambda kv: _scenario_key(kv[0][0]))
    fig, axes = _figure(len(panels), rows=2 if len(panels) == 4 else 1)
    for ax, ((scenario,), scenario_rows) in zip(axes.flat, panels):
        _curve_panel(ax, scenario_rows, y, band)
        ax.set_title(SCENARIO_TITLES.get(scenario, scenario))
        ax.set_xlabel(STEPS_LABEL)
        ax.set_ylabel(ylabel)
    _hide_unused(axes, len(panels))
    fig.suptitle(f"{title}\n{_band_note(band)}", fontsize=10)
    return _save(fig, out, name, formats)


def fig3(tables: dict[str, Rows], out: Path, formats: tuple[str, ...], band: str) -> list[Path]:
    """Figure 3: learning curves of every algorithm (plain methods, no grid variants)."""
    rows = [r for r in tables["curves"] if r["method"] == r["algo"]]
    if not rows:
        return []
    return _curves_figure(rows, out, "fig3_learning_curves",
                          "Learning curves, 100-episode moving average", "reward",
                          REWARD_LABEL, formats, band)


def fig8(tables: dict[str, Rows], out: Path, formats: tuple[str, ...], band: str) -> list[Path]:
    """Figure 8: ImagComm against NeurComm-2Hop on CACC (scenarios holding both)."""
    rows = [r for r in tables["curves"] if scenario_family(r["scenario"]) == "cacc"
            and r["method"] in ("imagcomm", "neurcomm_2hop")]
    both = {s for (s,), g in _group(rows, "scenario").items()
            if {r["method"] for r in g} == {"imagcomm", "neurcomm_2hop"}}
    rows = [r for r in rows if r["scenario"] in both]
    if not rows:
        return []
    return _curves_figure(rows, out, "fig8_imagcomm_vs_neurcomm_2hop",
                          "ImagComm vs NeurComm-2Hop on CACC", "reward", REWARD_LABEL,
                          formats, band)


def fig7(tables: dict[str, Rows], out: Path, formats: tuple[str, ...], band: str) -> list[Path]:
    """Figure 7: the imagination loss (RMSE of the imagined next state) during training."""
    rows = [r for r in tables["curves"] if r["algo"] == "imagcomm"
            and r.get("imag_rmse") is not None]
    if not rows:
        return []
    return _curves_figure(rows, out, "fig7_imagination_loss",
                          "Imagination module: RMSE of the predicted next state, 100-episode "
                          "moving average", "imag_rmse",
                          "imagination RMSE, mean over agents (state units)", formats, band)


def _alpha_points(tables: dict[str, Rows]) -> dict[str, dict[float, list[float]]]:
    """scenario -> alpha -> final evaluation rewards of ImagComm runs varying only alpha."""
    out: dict[str, dict[float, list[float]]] = defaultdict(lambda: defaultdict(list))
    for r in tables["runs"]:
        grid = r["method"].split("__")[1:]
        if r["algo"] != "imagcomm" or r.get("mean_reward") is None or r.get("imag_weight") \
                is None or any(not g.startswith("imag_weight=") for g in grid):
            continue
        out[r["scenario"]][float(r["imag_weight"])].append(float(r["mean_reward"]))
    return {s: dict(a) for s, a in out.items() if len(a) >= 2}


def fig4(tables: dict[str, Rows], out: Path, formats: tuple[str, ...], band: str) -> list[Path]:
    """Figure 4: final evaluation reward against the imagination weight alpha (log x)."""
    data = _alpha_points(tables)
    if not data:
        return []
    scenarios = sorted(data, key=_scenario_key)
    fig, axes = _figure(len(scenarios))
    for ax, scenario in zip(axes.flat, scenarios):
        alphas = sorted(data[scenario])
        for a in alphas:
            ax.scatter([a] * len(data[scenario][a]), data[scenario][a], s=12, alpha=0.5,
                       color=PALETTE["imagcomm"], lw=0)
        means = [np.mean(data[scenario][a]) for a in alphas]
        sds = [np.std(data[scenario][a], ddof=1) if len(data[scenario][a]) > 1 else 0.0
               for a in alphas]
        ax.errorbar(alphas, means, yerr=sds, color=PALETTE["imagcomm"], marker="o",
                    capsize=3, label="ImagComm: mean ± std over seeds (dots: seeds)")
        ax.set_xscale("log")
        ax.set_title(SCENARIO_TITLES.get(scenario, scenario))
        ax.set_xlabel("imagination weight α (log scale)")
        ax.set_ylabel("evaluation reward per control step")
        ax.grid(alpha=0.3, which="both")
        ax.legend(fontsize=7)
    fig.suptitle("Imagination-weight study: frozen-policy evaluation reward", fontsize=10)
    return _save(fig, out, "fig4_alpha_study", formats)


def fig5(tables: dict[str, Rows], out: Path, formats: tuple[str, ...], band: str) -> list[Path]:
    """Figure 5: ATSC queue length and intersection delay over simulated time."""
    by_scenario = sorted(_group(tables["atsc_traffic"], "scenario").items(),
                         key=lambda kv: _scenario_key(kv[0][0]))
    if not by_scenario:
        return []
    fig, axes = _figure(2 * len(by_scenario), rows=2)
    metrics = (("avg_queue", "average queue length [veh]"),
               ("avg_wait_sec", "average intersection delay [s]"))
    for col, ((scenario,), rows) in enumerate(by_scenario):
        for row, (key, label) in enumerate(metrics):
            ax = axes[row, col]
            for (method,), m_rows in sorted(_group(rows, "method").items(),
                                            key=lambda kv: _method_key(kv[0][0])):
                pts = [(r["time_sec"], r[key]) for r in m_rows if r.get(key) is not None]
                if pts:
                    t, v = np.array(pts).T
                    ax.plot(t, v, color=method_color(method), lw=1.4,
                            label=f"{display_name(method)} (n={m_rows[0]['n_runs']})")
            ax.set_title(SCENARIO_TITLES.get(scenario, scenario))
            ax.set_xlabel("simulated time [s]")
            ax.set_ylabel(label)
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7)
    fig.suptitle("ATSC evaluation: episodes and seeds averaged, 60-s rolling mean", fontsize=10)
    return _save(fig, out, "fig5_atsc_traffic", formats)


def cacc_trajectories(tables: dict[str, Rows], out: Path, formats: tuple[str, ...],
                      band: str) -> list[Path]:
    """Headway and speed of every vehicle over one evaluation episode, per CACC scenario."""
    paths: list[Path] = []
    plain = [r for r in tables["cacc_episode"] if "__" not in r["method"]]  # no grid variants
    for (scenario,), rows in sorted(_group(plain, "scenario").items()):
        methods = sorted(_group(rows, "method").items(), key=lambda kv: _method_key(kv[0][0]))
        fig, axes = _figure(2 * len(methods), rows=2, width=4.0, height=3.0)
        for col, ((method,), m_rows) in enumerate(methods):
            _trajectory_column(axes[:, col], m_rows)
            axes[0, col].set_title(f"{display_name(method)}: seed {m_rows[0]['seed']}, "
                                   f"episode {m_rows[0]['episode_seed']}", fontsize=9)
        fig.suptitle(f"{SCENARIO_TITLES.get(scenario, scenario)}: one evaluation episode",
                     fontsize=10)
        paths += _save(fig, out, f"cacc_trajectories_{scenario}", formats)
    return paths


def _trajectory_column(axes: np.ndarray, rows: Rows) -> None:
    from matplotlib import colormaps

    vehicles = sorted({r["vehicle"] for r in rows})
    cmap = colormaps["viridis"]
    for k in vehicles:
        pts = sorted((r["time_sec"], r["headway_m"], r["velocity_mps"]) for r in rows
                     if r["vehicle"] == k)
        t, h, v = np.array(pts).T
        c = cmap(k / max(len(vehicles), 1))
        axes[0].plot(t, h, color=c, lw=1.0, label=f"vehicle {k}")
        axes[1].plot(t, v, color=c, lw=1.0)
    axes[0].set_ylabel("headway [m]")
    axes[1].set_ylabel("speed [m/s]")
    for ax in axes:
        ax.set_xlabel("time [s]")
        ax.grid(alpha=0.3)
    axes[0].legend(fontsize=6, ncol=2)


#: figure name -> (function, what its data needs)
FIGURES: dict[str, tuple[Callable[..., list[Path]], str]] = {
    "fig3_learning_curves": (fig3, "no train.csv learning curves"),
    "fig4_alpha_study": (fig4, "no evaluated ImagComm runs with 2+ imagination weights"),
    "fig5_atsc_traffic": (fig5, "no ATSC evaluation traffic (eval/traffic.csv)"),
    "fig7_imagination_loss": (fig7, "no ImagComm imag_rmse in train.csv"),
    "fig8_imagcomm_vs_neurcomm_2hop": (fig8, "no CACC scenario with both ImagComm and "
                                       "NeurComm-2Hop curves"),
    "cacc_trajectories": (cacc_trajectories, "no CACC evaluation traffic (eval/traffic.csv)"),
}


def plot_all(root: str | Path, out: str | Path, formats: tuple[str, ...] = ("png", "svg"),
             band: str = "std") -> tuple[list[Path], dict[str, str]]:
    """Draw every figure whose data exists under ``root``.

    Args:
        root: a runs root, or a folder written by ``netmarl report --export-csv``.
        out: the output folder.
        formats: file formats, e.g. ``("png", "svg")`` or ``("png", "pdf")``.
        band: learning-curve band over seeds, ``"std"`` or ``"ci95"``.

    Returns:
        The files written, and ``figure name -> why it was skipped``.
    """
    formats = tuple(formats) or ("png", "svg")
    if band not in ("std", "ci95"):
        raise ValueError(f"band must be std or ci95, got {band!r}")
    tables = read_tables(root)
    made: list[Path] = []
    skipped: dict[str, str] = {}
    for name, (draw, missing) in FIGURES.items():
        paths = draw(tables, Path(out), formats, band)
        if paths:
            made += paths
        else:
            skipped[name] = missing
    return made, skipped
