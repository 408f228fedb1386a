"""CACC Catch-up and Slow-down in torch: the numpy platoons of :mod:`netmarl.envs.cacc`, batched
over copies on any device, so that a GPU run keeps the environment beside the networks.

Same dynamics, rewards, seeds and reference quirks as :class:`~netmarl.envs.cacc.CACCEnv`, which
stays the reference implementation: every formula below is the numpy one, written with torch
operations on ``[B, N]`` tensors. The initial state of an episode is drawn exactly as there (one
``numpy.random.RandomState(seed).rand()`` per episode, on the host) and moved to the device, so
both backends start every episode alike. In float64 on the CPU the two give the same
observations and rewards up to float rounding (``tests/test_cacc.py``); in float32 they agree
to the tolerance stated there.

Actions come in and every array goes out as a torch tensor on the env's device (``tensors =
True``); :meth:`metrics` and :meth:`state_dict` return numpy arrays (recording, checkpoints).
Chosen with ``env.backend=torch`` (and ``env.dtype``) in a run config.
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

import numpy as np
import torch

from netmarl.envs.base import BatchedEnv, EnvStateError, resolve_seeds
from netmarl.envs.cacc import (
    ACTION_GAINS,
    CACCConfig,
    CACCEnv,
    action_gains,
    check_platoon_memory,
    gain_bounds,
)

__all__ = ["TorchCACCEnv"]


class TorchCACCEnv(BatchedEnv):
    """``num_envs`` platoons of one CACC scenario as tensors on ``device``.

    Shapes: ``B = num_envs``, ``N = n_vehicles``, ``T = episode_steps``.
    """

    tensors = True

    def __init__(self, config: CACCConfig, num_envs: int = 1, mode: str = "train",
                 autoreset: bool = True, device: torch.device | str | None = None):
        self.config = cfg = config
        self.num_envs, self.mode, self.autoreset = num_envs, mode, autoreset
        self.device = torch.device(device or "cpu")
        self.dtype = torch.float64 if cfg.dtype == "float64" else torch.float32
        B, N, T = num_envs, cfg.n_vehicles, cfg.episode_steps
        check_platoon_memory(cfg, B, self.device)
        # the facts (spec, graph) and the episode draws are the numpy env's own
        self._reference = CACCEnv(cfg, num_envs=1, mode=mode)
        self.spec, self.graph = self._reference.spec, self._reference.graph
        z: dict[str, Any] = {"dtype": self.dtype, "device": self.device}
        self._gains = torch.as_tensor(ACTION_GAINS, **z)  # [4, 2]
        self._rows = torch.arange(B, device=self.device)
        self._h, self._v, self._u = (torch.zeros(B, N, **z) for _ in range(3))
        self._v0 = torch.zeros(B, T + 1, **z)  # leader speed profile
        self._t = torch.zeros(B, dtype=torch.int64, device=self.device)
        self._collided = torch.zeros(B, dtype=torch.bool, device=self.device)
        self._done = torch.ones(B, dtype=torch.bool, device=self.device)
        self._seeds = np.zeros(B, dtype=np.int64)
        self._started = False
        self._terminal: dict[str, np.ndarray] = {}
        self._current = (torch.zeros(B, N, **z), torch.zeros(B, N, **z))

    # ------------------------------------------------------------------ episodes
    def _start(self, rows: np.ndarray, seeds: np.ndarray) -> None:
        h, v, v0 = self._reference._initial_state(seeds)  # numpy, on the host
        idx = torch.as_tensor(rows, device=self.device)
        z: dict[str, Any] = {"dtype": self.dtype, "device": self.device}
        self._h[idx], self._v[idx] = torch.as_tensor(h, **z), torch.as_tensor(v, **z)
        self._v0[idx] = torch.as_tensor(v0, **z)
        self._u[idx] = 0.0
        self._t[idx] = 0
        self._collided[idx] = False
        self._done[idx] = False
        self._seeds[rows] = seeds

    def reset(self, seed: int | Sequence[int] | None = None) -> torch.Tensor:
        """Start every copy (seeds as :meth:`CACCEnv.reset`); returns ``obs [B, N, 5]``."""
        seeds = resolve_seeds(seed, self.num_envs, self.config.default_seed)
        self._start(np.arange(self.num_envs), seeds)
        self._started = True
        return self._observe()

    # ------------------------------------------------------------------ dynamics
    def _ovm_speed(self, h: torch.Tensor) -> torch.Tensor:
        cfg = self.config
        span = cfg.headway_go - cfg.headway_st
        ramp = 0.5 * cfg.speed_max * (
            1.0 - torch.cos(torch.pi * (h.clamp(min=cfg.headway_st) - cfg.headway_st) / span))
        return torch.where(h >= cfg.headway_go, torch.full_like(h, cfg.speed_max), ramp)

    def _predecessor_speed(self, v: torch.Tensor, leader: torch.Tensor) -> torch.Tensor:
        return torch.cat([leader[:, None], v[:, :-1]], dim=1)

    def _observe(self) -> torch.Tensor:
        """The five features of the numpy env at the current step, ``[B, N, 5]`` float32."""
        cfg = self.config
        h, v, u = self._h, self._v, self._u
        v_pred = self._predecessor_speed(v, self._v0[self._rows, self._t])
        v_ovm = self._ovm_speed(h)
        self._current = (v_pred, v_ovm)
        scale = cfg.speed_diff_scale
        obs = torch.stack([
            (v - cfg.speed_target) / cfg.speed_target,
            ((v_pred - v) / scale).clamp(-2.0, 2.0),
            ((v_ovm - v) / scale).clamp(-2.0, 2.0),
            (h + (v_pred - v) * cfg.control_interval - cfg.headway_target) / cfg.headway_target,
            u / cfg.accel_max,
        ], dim=-1)
        return obs.to(torch.float32)

    def step(self, actions: Any) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor,
                                          dict[str, Any]]:
        """Advance every platoon one control interval; ``actions [B, N]`` in ``0..3``, a mixed
        action ``[B, N, 4]`` or a gains action ``[B, N, 2]``
        (:func:`netmarl.envs.cacc.action_gains`).

        Returns ``obs [B, N, 5]``, ``reward [B, N]`` (float32), ``done [B]`` and ``info`` as
        :meth:`CACCEnv.step`, all tensors on the device except ``episode_seed`` (numpy).
        """
        if not self._started:
            raise EnvStateError("call reset() before step()")
        if bool(self._done.any()):
            b = int(torch.nonzero(self._done)[0])
            raise EnvStateError(f"copy {b} is done; call reset() before stepping it again")
        gains = self._action_gains(torch.as_tensor(actions, device=self.device))  # [B, N, 2]
        cfg, dt = self.config, self.config.control_interval
        h, v = self._h, self._v
        alpha, beta = gains[..., 0], gains[..., 1]  # [B, N]
        v_pred, v_ovm = self._current
        u_des = alpha * (v_ovm - v) + beta * (v_pred - v)
        v_new = (v + u_des.clamp(cfg.accel_min, cfg.accel_max) * dt).clamp(0.0, cfg.speed_max)
        u_new = (v_new - v) / dt
        v_pred_new = self._predecessor_speed(v_new, self._v0[self._rows, self._t + 1])
        h_new = h + 0.5 * dt * ((v_pred + v_pred_new) - (v + v_new))
        frozen = self._collided[:, None]  # a collided platoon no longer moves
        self._h = torch.where(frozen, h, h_new)
        self._v = torch.where(frozen, v, v_new)
        self._u = torch.where(frozen, self._u, u_new)
        self._collided = self._collided | (self._h.min(dim=1).values < cfg.headway_min)
        self._t = self._t + 1
        reward = self._reward()
        done = (self._t >= cfg.episode_steps) | (
            self._collided & (self._t % cfg.done_granularity == 0))
        obs = self._observe()
        info = {"global_reward": reward.sum(dim=1), "episode_seed": self._seeds.copy(),
                "step": self._t.clone(), "collided": self._collided.clone(), "final_obs": obs}
        self._done = done.clone()
        if bool(done.any()):
            self._terminal = self.metrics()
            if self.autoreset:
                rows = torch.nonzero(done).flatten().cpu().numpy()
                self._start(rows, self._seeds[rows] + self.num_envs)
                obs = torch.where(done[:, None, None], self._observe(), obs)
        return obs, reward.to(torch.float32), done, info

    def _action_gains(self, a: torch.Tensor) -> torch.Tensor:
        """(alpha, beta) ``[B, N, 2]`` of integer actions ``[B, N]``, a gains action
        ``[B, N, 2]`` or a mixed ``[B, N, 4]`` (:func:`~netmarl.envs.cacc.action_gains`).

        Gains are checked on the device (one host sync); a mixed action (evaluation only, not
        the training path) is checked and mapped by the numpy env's function, on the host, which
        also words the error of a gains action out of bounds.
        """
        if a.ndim == 3 and a.shape == (self.num_envs, self.config.n_vehicles, 2) \
                and a.is_floating_point():
            low, high = gain_bounds(self.spec)
            if bool((~torch.isfinite(a) | (a < low) | (a > high)).any()):
                action_gains(a.cpu().numpy(), self.spec, self.num_envs)  # raises, one line
            return a.to(self.dtype)
        if a.ndim == 3 or self.spec.action_bounds is not None:  # mixed, or refused
            gains = action_gains(a.cpu().numpy(), self.spec, self.num_envs)
            return torch.as_tensor(gains, dtype=self.dtype, device=self.device)
        shape = (self.num_envs, self.config.n_vehicles)
        if a.shape != shape or bool(((a < 0) | (a > 3)).any()):
            raise ValueError(f"actions must be integers 0..3 of shape (num_envs={shape[0]}, "
                             f"n_agents={shape[1]})")
        return self._gains[a.long()]

    def _reward(self) -> torch.Tensor:
        cfg = self.config
        h, v, u = self._h, self._v, self._u
        r = (-(h - cfg.headway_target) ** 2 - cfg.reward_v * (v - cfg.speed_target) ** 2
             - cfg.reward_u * u ** 2)
        if self.mode == "train":
            r = r - cfg.collision_weight * (h - cfg.collision_headway).clamp(max=0.0) ** 2
        return torch.where(self._collided[:, None], torch.full_like(r, -cfg.collision_penalty),
                           r)

    # ------------------------------------------------------------------ state and records
    _STATE_FIELDS = ("_h", "_v", "_u", "_v0", "_t", "_collided", "_done")

    def state_dict(self) -> dict[str, Any]:
        """The simulator state as numpy arrays (the numpy env's format): exact resume."""
        state: dict[str, Any] = {k.lstrip("_"): getattr(self, k).cpu().numpy().copy()
                                 for k in self._STATE_FIELDS}
        state["seeds"], state["started"] = self._seeds.copy(), self._started
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict` output (also a numpy env's, of the same shapes)."""
        for k in self._STATE_FIELDS:
            old = getattr(self, k)
            value = torch.as_tensor(np.asarray(state[k.lstrip("_")]), device=self.device)
            if value.shape != old.shape:
                raise ValueError(f"CACC state {k.lstrip('_')!r} has shape {tuple(value.shape)}, "
                                 f"expected {tuple(old.shape)}")
            setattr(self, k, value.to(old.dtype))
        self._seeds = np.asarray(state["seeds"], dtype=np.int64).copy()
        self._started = bool(state["started"])
        self._observe()

    @property
    def episode_seeds(self) -> np.ndarray:
        return self._seeds.copy()

    def terminal_metrics(self) -> dict[str, np.ndarray]:
        return self._terminal

    def metrics(self) -> dict[str, np.ndarray]:
        """As :meth:`CACCEnv.metrics`, numpy arrays on the host."""
        def host(x: torch.Tensor) -> np.ndarray:
            return x.cpu().numpy().copy()

        return {"headway": host(self._h), "speed": host(self._v), "accel": host(self._u),
                "leader_speed": host(self._v0[self._rows, self._t]),
                "collided": host(self._collided), "step": host(self._t)}
