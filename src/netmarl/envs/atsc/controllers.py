"""Non-learning ATSC controllers: ``greedy`` (max wave), ``max_pressure`` and ``fixed_time``.

Both act on a batched ATSC env's observations ``obs [B, N, S_max]`` and return joint actions
``[B, N]`` int64, without a Python loop over agents or copies.
"""

from __future__ import annotations

import numpy as np

__all__ = ["GreedyController", "MaxPressureController", "FixedTimeController"]


class GreedyController:
    """Pick, per node, the phase whose green links carry the largest total wave.

    ``score[b, n, a] = sum_s obs[b, n, s] * green[n, a, s]`` with ``green`` the env's
    ``[N, A_max, S_max]`` link-membership matrix (1 where a state entry has a green ``G``/``g``
    link in phase ``a``); invalid (padded) actions score ``-inf``; ties go to the lowest index.

    Difference from the reference (docs/environments.md, "ATSC: baseline controllers"): its grid
    ``LargeGridController`` sums hard-coded pairs of observation indices meant for the old
    de-duplicated 6-lane layout (``[N0, E0, E1, S0, W0, W1]``) while the observation has 12 link
    entries, so it compares the wrong lanes; its Monaco controller reads an attribute that no
    longer exists and crashes. This one derives the green sets from the phase strings, so it fits
    the 12-link grid, the de-duplicated layout and every Monaco node alike.

    Args:
        env: an ATSC env (``netmarl.envs.make("atsc_grid" | "atsc_monaco", ...)``).
    """

    def __init__(self, env):
        self.env = env
        self.green = np.asarray(env.green_mask(), dtype=np.float64)  # [N, A_max, S_max]
        self.valid = np.asarray(env.spec.action_mask)  # [N, A_max]

    def reset(self) -> None:
        """Nothing to reset: the controller is memoryless."""

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Args: ``obs [B, N, S_max]``. Returns: actions ``[B, N]`` int64."""
        obs = np.asarray(obs, dtype=np.float64)
        if obs.ndim != 3 or obs.shape[1:] != (self.green.shape[0], self.green.shape[2]):
            raise ValueError(f"obs must be [B, N={self.green.shape[0]}, "
                             f"S_max={self.green.shape[2]}], got {obs.shape}")
        score = np.einsum("bns,nas->bna", obs, self.green)  # [B, N, A_max]
        score = np.where(self.valid[None], score, -np.inf)
        return score.argmax(axis=-1).astype(np.int64)


class MaxPressureController:
    """Max-pressure (Varaiya 2013): per node, the phase whose green links have the largest
    pressure, the vehicles upstream of them minus the vehicles on the lanes they feed.

    Read from the observations every agent already has: ``score[b, n, a] = sum_s obs[b, n, s]
    inflow[n, a, s] - sum_{m, s'} obs[b, m, s'] outflow[n, a, m, s']``, where an outgoing
    lane counts through the state entry of the signal it enters, and counts nothing where it
    leaves the controlled network (:meth:`~netmarl.envs.atsc.layout.Layout.pressure_weights`).
    On the Grid the observation is the E2 detectors' count near the stop line; on every other
    network the whole lane's vehicles over its capacity. Invalid actions score ``-inf``; ties
    go to the lowest index.

    Args:
        env: an ATSC env.
    """

    def __init__(self, env):
        self.env = env
        inflow, outflow = env.layout.pressure_weights()
        S = env.spec.obs_dim  # wave_wait observations: the wait half weighs nothing
        pad = S - inflow.shape[2]
        self.inflow = np.pad(inflow, ((0, 0), (0, 0), (0, pad)))  # [N, A_max, S]
        self.outflow = np.pad(outflow, ((0, 0), (0, 0), (0, 0), (0, pad)))  # [N, A, N, S]
        self.valid = np.asarray(env.spec.action_mask)  # [N, A_max]

    def reset(self) -> None:
        """Nothing to reset: the controller is memoryless."""

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Args: ``obs [B, N, S_max]``. Returns: actions ``[B, N]`` int64."""
        obs = np.asarray(obs, dtype=np.float64)
        inflow = np.einsum("bns,nas->bna", obs, self.inflow)  # [B, N, A_max]
        outflow = np.einsum("bms,nams->bna", obs, self.outflow)  # [B, N, A_max]
        score = inflow - outflow
        score = np.where(self.valid[None], score, -np.inf)
        return score.argmax(axis=-1).astype(np.int64)


class FixedTimeController:
    """Cycle every node through its phases ``0, 1, ..., n_a - 1``, holding each for a fixed time.

    With the default 6 control steps (30 s at 5 s per step) per phase this is the "naive cycle"
    of docs/environments.md, "ATSC: sanity numbers": node ``i`` plays ``(step // 6) mod n_a[i]``.
    The step is read from ``env.step_count`` (per copy), so copies at different points of their
    episodes stay in phase with their own episode start.

    Args:
        env: an ATSC env.
        green_steps: control steps per phase, one int for all phases or one per phase index
            (indices beyond a node's ``n_a`` are ignored).
    """

    def __init__(self, env, green_steps: int | list[int] = 6):
        self.env = env
        sizes = np.asarray(env.spec.action_sizes)  # [N]
        A = int(sizes.max())
        steps = np.broadcast_to(np.asarray(green_steps, dtype=np.int64), (A,)).copy()
        if (steps < 1).any():
            raise ValueError(f"green_steps must be >= 1 control step, got {green_steps}")
        # ends[n, a]: cumulative steps at the end of phase a of node n's cycle; [N, A_max]
        valid = np.arange(A)[None, :] < sizes[:, None]
        self.ends = np.cumsum(np.where(valid, steps[None, :], 0), axis=1)
        self.cycle = self.ends[:, -1]  # [N]

    def reset(self) -> None:
        """Nothing to reset: the phase follows each copy's step counter."""

    def act(self, obs: np.ndarray) -> np.ndarray:
        """Args: ``obs [B, N, S_max]`` (unused). Returns: actions ``[B, N]`` int64."""
        t = np.asarray(self.env.step_count, dtype=np.int64)  # [B]
        pos = t[:, None] % self.cycle[None, :]  # [B, N]
        return (pos[:, :, None] >= self.ends[None, :, :]).sum(axis=-1).astype(np.int64)
