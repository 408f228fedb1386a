"""Heat maps of the linear controller's search: validation score of every shared (alpha, beta).

Reads ``data/<scenario>/linear_<region>/grid.csv`` and ``gains.json`` (copied from the runs
root, README.md) and writes ``grid.png``: one panel per scenario and region, the mean reward
per step on the 50 validation episodes (colour, clipped below at the panel's 10th percentile so
that the good region keeps its contrast), a cross on every pair with a collided episode and a
star on the pair of ``gains.json``::

    PYTHONPATH=src python results/linear/grid_plot.py
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402

HERE = Path(__file__).resolve().parent
PANELS = [(scenario, region) for scenario in ("cacc_catchup", "cacc_slowdown")
          for region in ("hull", "free")]
TITLES = {"cacc_catchup": "Catch-up", "cacc_slowdown": "Slow-down", "hull": "in hull",
          "free": "unrestricted"}


def read_grid(path: Path) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The shared pairs of a ``grid.csv``: alpha values ``[A]``, beta values ``[Bv]``, mean
    reward ``[Bv, A]`` and collided episodes ``[Bv, A]``."""
    with open(path, newline="", encoding="utf-8") as fh:
        rows = [r for r in csv.DictReader(fh) if r["follower"] == "all"]
    alphas = np.unique([float(r["alpha"]) for r in rows])
    betas = np.unique([float(r["beta"]) for r in rows])
    reward = np.full((len(betas), len(alphas)), np.nan)
    collided = np.zeros_like(reward)
    for r in rows:
        i, j = np.searchsorted(betas, float(r["beta"])), np.searchsorted(alphas, float(r["alpha"]))
        reward[i, j], collided[i, j] = float(r["mean_reward"]), float(r["collisions"])
    return alphas, betas, reward, collided


def main() -> None:
    fig, axes = plt.subplots(2, 2, figsize=(10, 8.5))
    for ax, (scenario, region) in zip(axes.ravel(), PANELS):
        alphas, betas, reward, collided = read_grid(
            HERE / "data" / scenario / f"linear_{region}" / "grid.csv")
        low = np.nanpercentile(reward, 10)
        mesh = ax.pcolormesh(alphas, betas, np.maximum(reward, low), shading="nearest",
                             cmap="viridis")
        fig.colorbar(mesh, ax=ax, label="mean reward per step (validation)")
        hit_b, hit_a = np.nonzero(collided > 0)
        ax.scatter(alphas[hit_a], betas[hit_b], marker="x", s=10, color="white", linewidths=0.6,
                   label="a collided episode")
        folder = HERE / "data" / scenario / f"linear_{region}"
        alpha, beta = json.loads((folder / "gains.json").read_text(encoding="utf-8"))["gains"][0]
        ax.scatter([alpha], [beta], marker="*", s=160, color="red",
                   label=f"chosen ({alpha:g}, {beta:g})")
        ax.set_title(f"{TITLES[scenario]}, {TITLES[region]}")
        ax.set_xlabel("alpha (gain on V(h) - v)")
        ax.set_ylabel("beta (gain on v_pred - v)")
        ax.legend(loc="lower right", fontsize=7)
    fig.tight_layout()
    fig.savefig(HERE / "grid.png", dpi=110)


if __name__ == "__main__":
    main()
