"""Acting with a frozen policy: whole episodes over a batch of env copies.

Used by evaluation (docs/algorithms.md, "Evaluation") and by the trainer's per-episode
deterministic test runs (the reference's CACC learning curve: docs/algorithms.md,
"Learning curves").
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol, get_args

import numpy as np
import torch

from netmarl.algos.policy import NetworkedPolicy
from netmarl.envs.base import Array, BatchedEnv, EnvSpec

__all__ = ["ReadOut", "READ_OUTS", "EpisodeResult", "Controller", "PolicyController",
           "run_episodes", "uniform_fingerprints"]

#: How a trained policy turns its distribution into actions: ``greedy`` the arg-max, ``sampled``
#: a draw from it, ``mixed`` the whole distribution ``[B, N, A]`` as a mixed action, for an env
#: that applies its expected effect (CACC: :func:`netmarl.envs.cacc.action_gains`).
ReadOut = Literal["greedy", "sampled", "mixed"]
READ_OUTS: tuple[ReadOut, ...] = get_args(ReadOut)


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


class Controller(Protocol):
    """A non-learning controller: ``act(obs [B, N, S_max]) -> actions [B, N]``, taking the
    env's arrays (tensors from a torch-native env)."""

    def reset(self) -> None: ...

    def act(self, obs: Array) -> Array: ...


class PolicyController:
    """A trained policy behind the :class:`Controller` interface: keeps each copy's LSTM state
    and fingerprints, and restarts them where an episode ends.

    ``read_out`` (:data:`ReadOut`): the arg-max, a sampled action (drawn with ``generator``),
    or the policy's whole distribution as a mixed action, deterministic like the arg-max.

    Raises:
        ValueError: ``read_out`` is none of :data:`READ_OUTS`.
    """

    def __init__(self, policy: NetworkedPolicy, spec: EnvSpec, num_envs: int,
                 read_out: ReadOut = "greedy", generator: torch.Generator | None = None):
        if read_out not in READ_OUTS:
            raise ValueError(f"unknown read-out {read_out!r}; valid: {', '.join(READ_OUTS)}")
        self.policy, self.read_out, self.generator = policy, read_out, generator
        self.device = policy.ctx.device
        self.uniform = uniform_fingerprints(spec, num_envs).to(self.device)  # [B, N, A]
        self.reset()

    def reset(self) -> None:
        B = self.uniform.shape[0]
        self.state = self.policy.initial_state(B)
        self.fp = self.uniform.clone()
        self.first = torch.ones(B, dtype=torch.bool, device=self.device)

    def act(self, obs: Any) -> Any:
        """Actions ``[B, N]`` (mixed: ``[B, N, A]``) for ``obs [B, N, S]`` (numpy in, numpy
        out; tensors in, tensors out, for a torch-native env)."""
        tensors = isinstance(obs, torch.Tensor)
        x = obs if tensors else torch.from_numpy(obs)
        out = self.policy.act(x.to(self.device), self.fp, self.first, self.state,
                              self.generator, greedy=self.read_out != "sampled")
        self.state, self.fp = out.state, out.probs
        self.first = torch.zeros_like(self.first)
        actions = out.probs if self.read_out == "mixed" else out.actions  # [B, N, A] or [B, N]
        return actions if tensors else actions.cpu().numpy()

    def episodes_ended(self, done: Any) -> None:
        """Copies in ``done [B]`` start new episodes at the next step."""
        first = done if isinstance(done, torch.Tensor) else torch.from_numpy(done.copy())
        self.first = first.to(self.device)
        self.fp = torch.where(self.first[:, None, None], self.uniform, self.fp)


def run_episodes(actor: NetworkedPolicy | Controller, env: BatchedEnv, seeds: Sequence[int],
                 read_out: ReadOut = "greedy", generator: torch.Generator | None = None,
                 record: Callable[[BatchedEnv], dict[str, np.ndarray]] | None = None
                 ) -> list[EpisodeResult]:
    """Run one episode per copy with the given seeds (``len(seeds) == env.num_envs``).

    ``actor`` is a trained policy, acting by ``read_out`` (sampled with ``generator``; see
    :class:`PolicyController`), or a :class:`Controller`. Copies that finish early keep being
    stepped (auto-reset) but only their first episode is kept. ``record(env)``, if given, is
    called at the start and after every step and its arrays (each ``[B, ...]``) are stacked per
    copy into ``EpisodeResult.series``.
    """
    B = env.num_envs
    if len(seeds) != B:
        raise ValueError(f"run_episodes needs {B} seeds, got {len(seeds)}")
    if isinstance(actor, NetworkedPolicy):
        actor = PolicyController(actor, env.spec, B, read_out, generator)
    actor.reset()
    obs = env.reset(seed=list(seeds))
    rewards: list[np.ndarray] = []
    finished = np.zeros(B, dtype=bool)
    length = np.zeros(B, dtype=np.int64)
    collided = np.zeros(B, dtype=bool)
    frames = [record(env)] if record else []
    while not finished.all():
        obs, _, done, info = env.step(actor.act(obs))
        done = _host(done)
        rewards.append(np.where(finished, np.nan, _host(info["global_reward"])))
        length += ~finished * info.get("control_steps", 1)  # a held decision covers several
        collided |= ~finished & _host(info.get("collided", np.zeros(B, dtype=bool)))
        if record:
            frames.append(record(env) if not done.any() else _final_frame(record, env, done))
        finished |= done
        if done.any() and hasattr(actor, "episodes_ended"):
            actor.episodes_ended(done)
    r = np.stack(rewards)  # [T_max, B], NaN after each copy's end
    return [EpisodeResult(int(seeds[b]), int(length[b]), float(np.nanmean(r[:, b])),
                          float(np.nanstd(r[:, b])), bool(collided[b]),
                          _series(frames, b, int(length[b]))) for b in range(B)]


def _host(x: Any) -> np.ndarray:
    """A numpy array of ``x`` (a torch-native env's tensors are copied to the host)."""
    return x.cpu().numpy() if isinstance(x, torch.Tensor) else np.asarray(x)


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
