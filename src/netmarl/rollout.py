"""Acting with a frozen policy: whole episodes over a batch of env copies.

Used by evaluation (algo_spec 4.2) and by the trainer's per-episode deterministic test runs
(the reference's CACC learning curve, algo_spec 4.1).
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field

import numpy as np
import torch

from netmarl.algos.policy import NetworkedPolicy
from netmarl.envs.base import BatchedEnv, EnvSpec

__all__ = ["EpisodeResult", "run_episodes", "uniform_fingerprints"]


def uniform_fingerprints(spec: EnvSpec, num_envs: int) -> torch.Tensor:
    """Episode-start fingerprints ``[B, N, A]``: uniform over each agent's valid actions."""
    mask = torch.as_tensor(spec.action_mask, dtype=torch.float32)  # [N, A]
    fp = mask / mask.sum(dim=1, keepdim=True)
    return fp.expand(num_envs, *fp.shape).clone()


@dataclass
class EpisodeResult:
    """One finished episode of one copy."""

    seed: int
    steps: int
    mean_reward: float  # mean over steps of the global reward (the paper's R-bar per episode)
    std_reward: float
    collided: bool = False
    series: dict[str, np.ndarray] = field(default_factory=dict)  # per-step recordings [T+1, ...]


def run_episodes(policy: NetworkedPolicy, env: BatchedEnv, seeds: Sequence[int], greedy: bool,
                 generator: torch.Generator | None = None,
                 record: Callable[[BatchedEnv], dict[str, np.ndarray]] | None = None
                 ) -> list[EpisodeResult]:
    """Run one episode per copy with the given seeds (``len(seeds) == env.num_envs``).

    Copies that finish early keep being stepped (auto-reset) but only their first episode is
    kept. ``record(env)``, if given, is called at the start and after every step and its arrays
    (each ``[B, ...]``) are stacked per copy into ``EpisodeResult.series``.
    """
    B = env.num_envs
    if len(seeds) != B:
        raise ValueError(f"run_episodes needs {B} seeds, got {len(seeds)}")
    obs = torch.from_numpy(env.reset(seed=list(seeds)))
    fp = uniform_fingerprints(env.spec, B)
    first = torch.ones(B, dtype=torch.bool)
    state = policy.initial_state(B)
    rewards: list[np.ndarray] = []
    finished = np.zeros(B, dtype=bool)
    length = np.zeros(B, dtype=np.int64)
    collided = np.zeros(B, dtype=bool)
    frames = [record(env)] if record else []
    while not finished.all():
        out = policy.act(obs, fp, first, state, generator, greedy=greedy)
        obs_np, _, done, info = env.step(out.actions.numpy())
        rewards.append(np.where(finished, np.nan, info["global_reward"]))
        length += ~finished
        collided |= ~finished & info.get("collided", np.zeros(B, dtype=bool))
        if record:
            frames.append(record(env) if not done.any() else _final_frame(record, env, done))
        finished |= done
        obs, first, state = torch.from_numpy(obs_np), torch.from_numpy(done), out.state
        fp = torch.where(first[:, None, None], uniform_fingerprints(env.spec, B), out.probs)
    r = np.stack(rewards)  # [T_max, B], NaN after each copy's end
    return [EpisodeResult(int(seeds[b]), int(length[b]), float(np.nanmean(r[:, b])),
                          float(np.nanstd(r[:, b])), bool(collided[b]),
                          _series(frames, b, int(length[b]))) for b in range(B)]


def _final_frame(record, env: BatchedEnv, done: np.ndarray) -> dict[str, np.ndarray]:
    """A frame after a step where some copies ended: auto-reset copies report their terminal
    state through ``env.terminal_metrics()`` where the env provides it."""
    frame = record(env)
    terminal = getattr(env, "terminal_metrics", None)
    if terminal is not None:
        for k, v in terminal().items():
            if k in frame:
                frame[k] = np.where(_expand(done, v), v, frame[k])
    return frame


def _expand(mask: np.ndarray, like: np.ndarray) -> np.ndarray:
    return mask.reshape(mask.shape + (1,) * (np.ndim(like) - 1))


def _series(frames: list[dict[str, np.ndarray]], b: int, steps: int) -> dict[str, np.ndarray]:
    if not frames:
        return {}
    return {k: np.stack([f[k][b] for f in frames[: steps + 1]]) for k in frames[0]}
