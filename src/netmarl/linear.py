"""The linear CACC controller: constant OVM gains, chosen by a grid search on validation episodes.

Every follower applies the OVM law of docs/environments.md ("CACC: dynamics"),
``u = alpha (V(h) - v) + beta (v_pred - v)``, with constant gains: one (alpha, beta) pair for the
whole platoon, or one per follower. It is a control engineer's first platoon controller, the
yardstick a learned controller has to beat, and needs no training: ``netmarl tune-linear``
scores a grid of gain pairs on the validation episodes (:data:`VALIDATION_SEEDS`, disjoint from
the evaluation seeds 2000..2490 and from the trainer's seeds) and keeps the best;
``netmarl evaluate --controller linear`` then plays it on the held-out seeds like ``ovm_0..3``.

Two search regions (:data:`REGIONS`):

* ``hull``: gains inside the convex hull of the four action levels :data:`ACTION_GAINS`. The
  levels are the four corners of the square ``[0, 0.5]^2``, so their hull is that square, and
  every point of it is reached by the bilinear mixture of the corners (:func:`hull_mixture`):
  these gains are what the mixed read-out of a policy over the four levels can apply, so a
  learned controller that mixes the levels can in principle match them.
* ``free``: the OVM law with larger gains, the box ``[0, gain_limit(dt)]^2`` (``[0, 5]^2`` at the
  default 0.1 s step; :func:`~netmarl.envs.cacc.gain_limit` says why the bound).

Results go under ``<root>/<scenario>/linear_<region>/`` (``linear_<region>_per_follower/`` for
gains tuned per follower): ``gains.json`` and ``grid.csv`` from the search, ``seed0/eval/`` from
the evaluation, so that ``netmarl report`` shows "linear (in hull)" and "linear (unrestricted)"
beside the other methods.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from pathlib import Path
from typing import Any, Literal

import numpy as np
from pydantic import Field

from netmarl.config import StrictModel, build
from netmarl.envs import env_config, make, scenario_family
from netmarl.envs.base import BatchedEnv
from netmarl.envs.cacc import ACTION_GAINS, action_gains, gain_limit
from netmarl.evaluate import DEFAULT_SEEDS, write_rows
from netmarl.rollout import run_episodes

__all__ = ["VALIDATION_SEEDS", "REGIONS", "LinearGains", "LinearController", "hull_mixture",
           "in_hull", "gain_box", "default_grid", "parse_grid_values", "score_gains",
           "tune_linear", "read_gains", "method_name"]

#: the validation episodes: 50 seeds disjoint from the evaluation seeds (``DEFAULT_SEEDS``)
VALIDATION_SEEDS = tuple(range(5000, 5500, 10))

#: search region -> how tables label it
REGIONS = {"hull": "in hull", "free": "unrestricted"}

#: env copies stepped together by the search (grid points x episodes, in chunks of at most this)
MAX_COPIES = 8192

HULL_LOW, HULL_HIGH = ACTION_GAINS.min(axis=0), ACTION_GAINS.max(axis=0)  # [2] each
#: which corner of the box ``[HULL_LOW, HULL_HIGH]`` each level is, per gain (0 low, 1 high)
_CORNERS = (ACTION_GAINS == HULL_HIGH).astype(np.float64)  # [4, 2]


def method_name(region: str, per_follower: bool = False) -> str:
    """The method folder of a search region: ``linear_hull`` or ``linear_free``, with
    ``_per_follower`` for gains tuned per follower."""
    return f"linear_{region}" + ("_per_follower" if per_follower else "")


def hull_mixture(gains: Any) -> np.ndarray:
    """The mixture ``p [..., 4]`` of the four levels whose expected gains ``p @ ACTION_GAINS``
    are ``gains [..., 2]``: the bilinear weights of the corners of the levels' square.

    With ``x, y`` the gains scaled to ``[0, 1]`` inside the square, level (low, low) gets
    ``(1-x)(1-y)``, (high, low) ``x (1-y)``, (low, high) ``(1-x) y``, (high, high) ``x y``. The
    weights always sum to 1 and reproduce the gains (bilinear interpolation is exact for linear
    functions); they are all non-negative, a probability, exactly when the gains lie inside the
    square (:func:`in_hull`).
    """
    g = np.asarray(gains, dtype=np.float64)
    scaled = (g - HULL_LOW) / (HULL_HIGH - HULL_LOW)  # [..., 2]
    per_gain = np.where(_CORNERS == 1.0, scaled[..., None, :], 1.0 - scaled[..., None, :])
    return per_gain.prod(axis=-1)  # [..., 4]


def in_hull(gains: Any, tol: float = 1e-12) -> np.ndarray:
    """Whether each pair of ``gains [..., 2]`` is a convex combination of the four levels."""
    return np.all(hull_mixture(gains) >= -tol, axis=-1)


def gain_box(region: str, control_interval: float) -> tuple[float, float]:
    """The (low, high) bound of both gains in a search region (``hull`` or ``free``)."""
    if region not in REGIONS:
        raise ValueError(f"unknown search region {region!r}; valid: {', '.join(REGIONS)}")
    if region == "hull":
        return float(HULL_LOW.min()), float(HULL_HIGH.max())
    return 0.0, gain_limit(control_interval)


def default_grid(region: str, control_interval: float) -> np.ndarray:
    """21 evenly spaced values over the region's box, for each gain (step 0.025 in the hull,
    0.25 unrestricted at a 0.1 s step)."""
    low, high = gain_box(region, control_interval)
    return np.linspace(low, high, 21)


def parse_grid_values(text: str) -> np.ndarray:
    """``"0,0.1,0.5"`` or ``"START:STOP:STEP"`` (STOP included when a whole number of steps
    away) -> the sorted grid values of one gain."""
    try:
        if ":" in text:
            start, stop, step = (float(p) for p in text.split(":"))
            if not step > 0 or stop < start:
                raise ValueError
            count = int(np.floor((stop - start) / step + 1e-9)) + 1
            values = start + step * np.arange(count)
        else:
            values = np.array([float(p) for p in text.split(",") if p.strip()])
    except ValueError:
        raise ValueError(f"grid values {text!r}: expected V1,V2,... or START:STOP:STEP with "
                         "STEP > 0 and STOP >= START") from None
    if values.size == 0 or not np.all(np.isfinite(values)):
        raise ValueError(f"grid values {text!r} give no finite value")
    return np.unique(np.round(values, 12))


class LinearGains(StrictModel):
    """A ``gains.json``: the gains of a linear controller and the search that chose them."""

    scenario: str
    region: Literal["hull", "free"]
    gains: list[tuple[float, float]] = Field(
        min_length=1, description="one (alpha, beta) for every follower, or one per follower")
    env: dict[str, Any] = Field(default_factory=dict, description="scenario overrides")
    validation_seeds: list[int] = Field(default_factory=list)
    validation_mean_reward: float | None = None
    validation_collisions: int | None = None
    grid_alpha: list[float] = Field(default_factory=list)
    grid_beta: list[float] = Field(default_factory=list)

    @property
    def per_follower(self) -> bool:
        """True when the file holds one pair per follower."""
        return len(self.gains) > 1


def read_gains(path: str | Path) -> LinearGains:
    """Read and check a ``gains.json`` (one-line errors: missing, malformed, a hull file with
    gains outside the hull)."""
    path = Path(path)
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise FileNotFoundError(f"{path}: no gains file (write one with `netmarl tune-linear`)"
                                ) from None
    except ValueError:
        raise ValueError(f"{path}: not a JSON gains file") from None
    if not isinstance(data, dict):
        raise ValueError(f"{path}: expected a JSON object")
    gains = build(LinearGains, data, where=str(path))
    if gains.region == "hull" and not in_hull(np.array(gains.gains)).all():
        raise ValueError(f"{path}: region 'hull' but gains {gains.gains} lie outside the hull "
                         "of the four action levels ([0, 0.5] each)")
    return gains


class LinearController:
    """Every follower applies constant OVM gains, as a gains action ``[B, N, 2]``.

    Args:
        env: a CACC env (numpy or torch backend).
        gains: ``[2]`` (one pair for all followers), ``[N, 2]`` (one per follower) or
            ``[B, N, 2]`` (one per copy and follower, as the search plays a grid); checked
            against the env's bounds here, before any episode starts.
    """

    def __init__(self, env: BatchedEnv, gains: Any):
        if scenario_family(env.spec.name) != "cacc":
            raise ValueError(f"the linear controller is for CACC scenarios, not "
                             f"{env.spec.name!r}")
        g = np.asarray(gains, dtype=np.float64)
        shape = (env.num_envs, env.spec.n_agents, 2)
        if g.shape not in (shape[2:], shape[1:], shape):
            raise ValueError(f"linear gains must have shape (2,), (n_agents={shape[1]}, 2) or "
                             f"(num_envs={shape[0]}, n_agents={shape[1]}, 2), got {g.shape}")
        # [B, N, 2]; a torch env moves it to its device itself
        self.actions = action_gains(np.broadcast_to(g, shape).copy(), env.spec, env.num_envs)

    def reset(self) -> None:
        """Stateless."""

    def act(self, obs: Any) -> np.ndarray:
        return self.actions


def score_gains(scenario: str, gains: Any, seeds: Sequence[int],
                env_overrides: dict[str, Any] | None = None, max_copies: int = MAX_COPIES
                ) -> tuple[np.ndarray, np.ndarray]:
    """Mean per-step reward and collided episodes of each gain setting on ``seeds`` (test mode,
    as the evaluation scores them).

    Args:
        gains: ``[P, 2]`` (a shared pair per setting) or ``[P, N, 2]`` (per follower).
        seeds: the episodes, played by every setting.
        max_copies: env copies per batch; settings x episodes are played in chunks of whole
            settings.

    Returns:
        ``mean_reward [P]`` (the mean over episodes of each episode's mean global reward per
        step) and ``collisions [P]``.
    """
    settings = np.asarray(gains, dtype=np.float64)
    S = len(seeds)
    per_chunk = max(1, max_copies // S)
    means, collided = [], []
    for i in range(0, len(settings), per_chunk):
        chunk = settings[i:i + per_chunk]  # [P', 2] or [P', N, 2]
        env = make(scenario, num_envs=len(chunk) * S, mode="test", **(env_overrides or {}))
        try:
            n = env.spec.n_agents
            per_copy = np.repeat(np.broadcast_to(
                chunk[:, None, :] if chunk.ndim == 2 else chunk, (len(chunk), n, 2)), S, axis=0)
            results = run_episodes(LinearController(env, per_copy), env, list(seeds) * len(chunk))
        finally:
            env.close()
        reward = np.array([r.mean_reward for r in results]).reshape(len(chunk), S)
        hits = np.array([r.collided for r in results]).reshape(len(chunk), S)
        means.append(reward.mean(axis=1))
        collided.append(hits.sum(axis=1))
    return np.concatenate(means), np.concatenate(collided)


def tune_linear(scenario: str, region: str = "hull", grid_alpha: Any = None,
                grid_beta: Any = None, seeds: Sequence[int] = VALIDATION_SEEDS,
                env_overrides: dict[str, Any] | None = None, root: str | Path = "runs",
                out: str | Path | None = None, per_follower: bool = False) -> LinearGains:
    """Search the grid ``grid_alpha x grid_beta`` for the best shared gains on ``seeds``.

    The best pair has the highest mean per-step reward over the episodes (collided episodes
    count as the env scores them); ties go to the smallest alpha, then the smallest beta.
    With ``per_follower``, one pass of coordinate search follows: follower 0, 1, ... in turn
    tries every pair of the grid while the others keep theirs, and takes the best if it scores
    strictly better (N times the shared search's episodes).

    Writes ``gains.json`` (:class:`LinearGains`) to ``out`` (default
    ``<root>/<scenario>/<method_name(region, per_follower)>/gains.json``) and every scored
    setting to ``grid.csv`` beside it (``follower`` "all" for the shared pairs, else the
    follower that moved).

    Raises:
        ValueError: a scenario that is not CACC, grid values outside the region's box, or seeds
            that overlap the evaluation seeds.
    """
    overrides = dict(env_overrides or {})
    cfg = env_config(scenario, **overrides)
    if scenario_family(scenario) != "cacc":
        raise ValueError(f"the linear controller is for CACC scenarios, not {scenario!r}")
    low, high = gain_box(region, cfg.control_interval)
    grids = {}
    for name, values in (("alpha", grid_alpha), ("beta", grid_beta)):
        grid = default_grid(region, cfg.control_interval) if values is None else \
            np.unique(np.asarray(values, dtype=np.float64))  # sorted
        if grid.size == 0 or grid.min() < low - 1e-12 or grid.max() > high + 1e-12:
            raise ValueError(f"{name} grid {grid.tolist()} leaves the {region} region "
                             f"[{low:g}, {high:g}]")
        grids[name] = np.clip(grid, low, high)
    overlap = sorted(set(seeds) & set(DEFAULT_SEEDS))
    if overlap:
        raise ValueError(f"validation seeds must avoid the evaluation seeds 2000..2490; "
                         f"{len(overlap)} overlap (first {overlap[0]})")
    pairs = np.stack(np.meshgrid(grids["alpha"], grids["beta"], indexing="ij"),
                     axis=-1).reshape(-1, 2)  # [P, 2], alpha-major
    means, collisions = score_gains(scenario, pairs, seeds, overrides)
    rows = _grid_rows("all", pairs, means, collisions)
    best = int(np.argmax(means))
    gains = pairs[best][None]  # [1, 2]: shared by every follower
    score, hits = float(means[best]), int(collisions[best])
    if per_follower:
        gains = np.repeat(gains, cfg.n_vehicles, axis=0)  # [N, 2]
        for i in range(cfg.n_vehicles):
            candidates = np.repeat(gains[None], len(pairs), axis=0)  # [P, N, 2]
            candidates[:, i] = pairs
            means, collisions = score_gains(scenario, candidates, seeds, overrides)
            rows += _grid_rows(str(i), pairs, means, collisions)
            best = int(np.argmax(means))
            if means[best] > score:
                gains[i] = pairs[best]
                score, hits = float(means[best]), int(collisions[best])
    result = build(LinearGains, {
        "scenario": scenario, "region": region, "gains": gains.tolist(), "env": overrides,
        "validation_seeds": list(seeds), "validation_mean_reward": score,
        "validation_collisions": hits, "grid_alpha": grids["alpha"].tolist(),
        "grid_beta": grids["beta"].tolist()}, where="tune_linear")
    path = Path(out) if out is not None else \
        Path(root) / scenario / method_name(region, per_follower) / "gains.json"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(result.model_dump_json(indent=2) + "\n", encoding="utf-8")
    write_rows(path.with_name("grid.csv"), rows)
    return result


def _grid_rows(follower: str, pairs: np.ndarray, means: np.ndarray, collisions: np.ndarray
               ) -> list[dict[str, Any]]:
    """``grid.csv`` rows: each pair's score when ``follower`` (or "all") applies it."""
    return [{"follower": follower, "alpha": float(a), "beta": float(b),
             "mean_reward": float(m), "collisions": int(c)}
            for (a, b), m, c in zip(pairs, means, collisions)]
