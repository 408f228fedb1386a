"""The batched environment interface shared by every scenario (CACC, ATSC).

One environment object holds ``B`` independent copies of a scenario. Every array it returns is
batched over copies first, then agents:

* ``obs``    float32 ``[B, N, S_max]``: each agent's *own* local state, zero-padded to the
  largest state size (``spec.obs_mask`` marks the real entries). Composition of neighbourhood
  states, fingerprints and messages is the policy's job.
* ``reward`` float32 ``[B, N]``: each agent's local reward; the global reward is the sum.
* ``done``   bool ``[B]``.
* ``info``   dict of arrays batched over copies: always ``"global_reward" [B]``,
  ``"episode_seed" [B]``, ``"step" [B]`` (control steps taken in the episode before any
  auto-reset) and ``"final_obs" [B, N, S_max]`` (the observation reached by this step, equal to
  ``obs`` except for copies that were auto-reset).

Done copies. With ``autoreset=True`` (the default) a copy that reports ``done`` starts its next
episode inside the same ``step`` call: the returned ``obs`` row is the new episode's first
observation and ``info["final_obs"]`` keeps the terminal one. Copy ``b`` that last used seed ``s``
continues with seed ``s + B``, so copies never share a seed. With ``autoreset=False``, stepping a
done copy raises :class:`EnvStateError` until ``reset`` is called.
"""

from __future__ import annotations

from abc import ABC, abstractmethod
from collections.abc import Sequence
from dataclasses import dataclass, field
from functools import cached_property
from typing import TYPE_CHECKING, Any, TypeAlias

import numpy as np

from netmarl.graph import AgentGraph

if TYPE_CHECKING:
    import torch

__all__ = ["Array", "EnvSpec", "BatchedEnv", "EnvStateError", "SimulatorError", "resolve_seeds",
           "check_actions", "ensure_steppable", "MAX_SEED"]

#: the largest episode seed: SUMO's ``--seed`` is a C int (numpy's legacy seeding, which the
#: CACC draws use, takes up to 2**32 - 1)
MAX_SEED = 2**31 - 1


#: the arrays of a batched env: numpy, or torch tensors on its device where ``tensors`` is True
Array: TypeAlias = "np.ndarray | torch.Tensor"


class EnvStateError(RuntimeError):
    """The environment was used out of order (step before reset, step on a done copy)."""


class SimulatorError(RuntimeError):
    """A simulator copy failed (a SUMO worker died, hung or raised). The trainer survives a
    few in a row by restarting every copy's episode (``max_env_restarts``)."""


@dataclass(frozen=True)
class EnvSpec:
    """Static facts of a scenario: what every agent observes and may do.

    Attributes:
        name: the scenario key (``"cacc_catchup"``, ...).
        agent_ids: agent ids in index order.
        obs_sizes: per-agent own-state size (before padding to ``S_max``).
        action_sizes: per-agent number of discrete actions.
        control_interval: seconds of simulated time per control step.
        episode_steps: control steps in a full episode.
        simulator: ``"numpy"`` or ``"sumo"``.
        obs_low / obs_high: bounds of one observation entry (may be infinite).
        action_bounds: None for discrete actions; for continuous ones the (low, high) of every
            entry, and ``action_sizes[i]`` is then agent ``i``'s number of entries (CACC with
            ``action=gains``: 2, its alpha and beta).
    """

    name: str
    agent_ids: tuple[str, ...]
    obs_sizes: tuple[int, ...]
    action_sizes: tuple[int, ...]
    control_interval: float
    episode_steps: int
    simulator: str
    obs_low: float = -np.inf
    obs_high: float = np.inf
    extras: dict[str, Any] = field(default_factory=dict, compare=False)
    action_bounds: tuple[float, float] | None = None

    def __post_init__(self) -> None:
        n = len(self.agent_ids)
        if len(self.obs_sizes) != n or len(self.action_sizes) != n:
            raise ValueError("EnvSpec: agent_ids, obs_sizes and action_sizes differ in length")
        if min(self.action_sizes) < 1 or min(self.obs_sizes) < 1:
            raise ValueError("EnvSpec: every agent needs >= 1 action and >= 1 state entry")

    @property
    def n_agents(self) -> int:
        return len(self.agent_ids)

    @property
    def obs_dim(self) -> int:
        """``S_max``: the padded state size."""
        return max(self.obs_sizes)

    @property
    def n_actions(self) -> int:
        """``A_max``: the padded action count."""
        return max(self.action_sizes)

    @property
    def homogeneous(self) -> bool:
        return len(set(self.obs_sizes)) == 1 and len(set(self.action_sizes)) == 1

    @cached_property
    def obs_mask(self) -> np.ndarray:
        """``[N, S_max]`` bool: True on real state entries."""
        return np.arange(self.obs_dim)[None, :] < np.asarray(self.obs_sizes)[:, None]

    @cached_property
    def action_mask(self) -> np.ndarray:
        """``[N, A_max]`` bool: True on valid actions."""
        return np.arange(self.n_actions)[None, :] < np.asarray(self.action_sizes)[:, None]

    @property
    def episode_seconds(self) -> float:
        return self.control_interval * self.episode_steps


def resolve_seeds(seed: int | Sequence[int] | None, num_envs: int, default: int) -> np.ndarray:
    """Episode seeds ``[B]`` for a reset: int ``s`` gives ``s + b``; a list is taken as is."""
    if seed is None:
        seed = default
    if isinstance(seed, (int, np.integer)):
        return np.arange(num_envs, dtype=np.int64) + int(seed)
    seeds = np.asarray(list(seed), dtype=np.int64)
    if seeds.shape != (num_envs,):
        raise ValueError(f"reset(seed=...) needs an int or {num_envs} seeds, got {len(seeds)}")
    return seeds


def check_actions(actions: Any, spec: EnvSpec, num_envs: int) -> np.ndarray:
    """Validate a joint action ``[B, N]`` of integers within each agent's range.

    Raises:
        ValueError: naming the agent and its valid range on the first bad entry.
    """
    arr = np.asarray(actions)
    if arr.shape != (num_envs, spec.n_agents):
        raise ValueError(f"actions must have shape (num_envs={num_envs}, n_agents="
                         f"{spec.n_agents}), got {arr.shape}")
    if arr.dtype.kind not in "iu":
        if arr.dtype.kind == "f" and np.all(np.isfinite(arr)) and np.all(arr == np.round(arr)):
            arr = arr.astype(np.int64)
        else:
            raise ValueError(f"actions must be integers, got dtype {arr.dtype}")
    limits = np.asarray(spec.action_sizes)[None, :]
    bad = (arr < 0) | (arr >= limits)
    if bad.any():
        b, i = np.argwhere(bad)[0]
        raise ValueError(f"action {int(arr[b, i])} of agent {spec.agent_ids[i]!r} (copy {b}) is "
                         f"out of range; valid actions are 0..{spec.action_sizes[i] - 1}")
    return arr.astype(np.int64, copy=False)


def ensure_steppable(started: bool, done: np.ndarray) -> None:
    """Raise :class:`EnvStateError` before a step that the interface forbids: no ``reset`` yet,
    or a copy that is done (only reachable with ``autoreset=False``)."""
    if not started:
        raise EnvStateError("call reset() before step()")
    if done.any():
        b = int(np.flatnonzero(done)[0])
        raise EnvStateError(f"copy {b} is done; call reset() before stepping it again")


class BatchedEnv(ABC):
    """B independent copies of one scenario behind one batched ``reset`` / ``step``.

    Subclasses set ``spec``, ``graph``, ``num_envs``, ``mode`` and ``autoreset`` and implement
    :meth:`reset`, :meth:`step`, :meth:`metrics` and optionally :meth:`close`.
    """

    spec: EnvSpec
    graph: AgentGraph
    num_envs: int
    mode: str  # "train" (shaped rewards where the scenario has them) or "test"
    autoreset: bool
    #: True: actions in and every array out are torch tensors on the env's device
    tensors: bool = False

    @abstractmethod
    def reset(self, seed: int | Sequence[int] | None = None) -> Array:
        """Start a new episode in every copy; returns ``obs [B, N, S_max]``."""

    @abstractmethod
    def step(self, actions: Any) -> tuple[Array, Array, Array, dict[str, Any]]:
        """Advance every copy one control step; returns ``(obs, reward, done, info)``."""

    @property
    @abstractmethod
    def episode_seeds(self) -> np.ndarray:
        """``[B]`` int64: the seed of the episode each copy is in."""

    @abstractmethod
    def metrics(self) -> dict[str, np.ndarray]:
        """Physical quantities of the current state, batched over copies (for recording)."""

    def close(self) -> None:  # noqa: B027 - a default: numpy scenarios hold no resources
        """Release simulator resources (no-op for pure numpy scenarios)."""

    def __enter__(self) -> BatchedEnv:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
