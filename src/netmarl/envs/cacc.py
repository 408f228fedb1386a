"""CACC Catch-up and Slow-down: platoons of OVM-controlled vehicles, natively batched in numpy.

Faithful to the reference ``envs/cacc_env.py`` (docs/environments.md, "CACC"):

* vehicles ``i = 0..N-1`` follow an uncontrolled leader with speed profile ``v0[t]``;
* each agent picks one of four (alpha, beta) gain pairs of an optimal-velocity-model controller
  ("CACC: dynamics"), or the env is given the gains themselves (:func:`action_gains`); speeds
  are clipped to ``[0, v_max]``; headways follow a trapezoidal update;
* reward ``-(h-h*)^2 - a (v-v*)^2 - b u^2`` plus, in training mode only, the potential-collision
  cost ``-5 min(h-10, 0)^2`` ("CACC: reward");
* a headway below ``h_min`` freezes the platoon; every agent then gets ``-G`` per step until the
  next multiple of ``done_granularity`` (60) steps, where the episode ends;
* an episode with seed ``s`` draws one ``numpy.random.RandomState(s).rand()`` value ``U``
  ("CACC: initial conditions"): catch-up starts the first gap at ``h* (1.5 + U)``, slow-down
  starts every speed at ``v* (1.5 + U)`` with the leader slowing linearly to ``v*`` over 30 s
  (``1.5 + U`` is ``initial_low + initial_span U`` at the defaults).

Reference quirks kept by default (docs/environments.md, "CACC: reference quirks"): slow-down
may start above ``v_max`` so that the first step clips the speed and reports a large fake
deceleration. Set ``fix_reference_quirks=True`` to cap the initial speed (followers and leader) at
``v_max``.

All copies of the batch advance with array operations: there is no loop over copies or vehicles.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import Any, Literal

import numpy as np
from pydantic import Field, model_validator

from netmarl.config import StrictModel, build, check_memory
from netmarl.envs.base import BatchedEnv, EnvSpec, check_actions, ensure_steppable, resolve_seeds
from netmarl.graph import AgentGraph

__all__ = ["CACCConfig", "CACCEnv", "cacc_config", "ACTION_GAINS", "ovm_speed",
           "action_gains", "gain_limit", "gain_bounds", "check_platoon_memory"]

#: (alpha, beta) of the OVM controller for actions 0..3 (docs/environments.md, "CACC: dynamics").
ACTION_GAINS = np.array([[0.0, 0.0], [0.5, 0.0], [0.0, 0.5], [0.5, 0.5]])

N_FEATURES = 5

#: how far a mixed action's probabilities may stray from a distribution (float32 softmax rounding)
MIXED_TOLERANCE = 1e-4


def gain_limit(control_interval: float) -> float:
    """The largest gain ``alpha`` or ``beta`` that a gains action ``[B, N, 2]`` may hold.

    ``1 / (2 dt)`` (5 at the default 0.1 s): with both gains below it ``dt (alpha + beta) <= 1``,
    so one step's new speed ``(1 - dt (alpha + beta)) v + dt alpha V(h) + dt beta v_pred`` lies
    between the old speed and the gain-weighted target and never overshoots it; larger gains
    make the explicit update overshoot and oscillate.
    """
    return 0.5 / control_interval


def gain_bounds(spec: EnvSpec) -> tuple[float, float]:
    """The (low, high) of every gain of a gains action: the scenario's ``action_bounds`` with
    ``action=gains``, else ``[0, gain_limit(dt)]``."""
    return spec.action_bounds or (0.0, gain_limit(spec.control_interval))


def action_gains(actions: Any, spec: EnvSpec, num_envs: int) -> np.ndarray:
    """The (alpha, beta) gains ``[B, N, 2]`` that a joint action applies.

    With the scenario option ``action=gains`` (``spec.action_bounds`` set) only a gains action
    is accepted, within those bounds. Otherwise ``actions`` is one of

    * ``[B, N]`` integers in ``0..3``: one level of :data:`ACTION_GAINS` each;
    * a *mixed action* ``[B, N, 4]``: per follower a probability over the four levels, which
      applies their expected gains ``p @ ACTION_GAINS``. The OVM acceleration is linear in the
      gains, so before the acceleration limits a mixed action gives exactly the expected
      acceleration of sampling from ``p`` (docs/algorithms.md, "Evaluation": the mixed
      read-out);
    * a *gains action* ``[B, N, 2]``: the (alpha, beta) of every follower itself, finite and
      within ``[0, gain_limit(dt)]`` (:func:`gain_limit`), e.g. a linear controller's constant
      gains (:mod:`netmarl.linear`).
    """
    arr = np.asarray(actions)
    is_gains = arr.shape == (num_envs, spec.n_agents, 2) and arr.dtype.kind == "f"
    if spec.action_bounds is not None and not is_gains:
        raise ValueError(f"{spec.name} with action=gains takes a gains action, floats of shape "
                         f"(num_envs={num_envs}, n_agents={spec.n_agents}, 2); got {arr.dtype} "
                         f"{arr.shape} (set action=levels for the four levels)")
    if is_gains:
        low, high = gain_bounds(spec)
        bad = ~np.isfinite(arr) | (arr < low) | (arr > high)
        if bad.any():
            b, i, k = np.argwhere(bad)[0]
            raise ValueError(f"gain {('alpha', 'beta')[k]} = {arr[b, i, k]:g} of agent "
                             f"{spec.agent_ids[i]!r} (copy {b}) is outside [{low:g}, {high:g}], "
                             "the bounds of a gains action")
        return arr.astype(np.float64)
    if arr.ndim != 3:
        return ACTION_GAINS[check_actions(arr, spec, num_envs)]
    levels = len(ACTION_GAINS)
    if arr.shape != (num_envs, spec.n_agents, levels) or arr.dtype.kind != "f":
        raise ValueError(f"a mixed action must be floats of shape (num_envs={num_envs}, "
                         f"n_agents={spec.n_agents}, {levels}), or a gains action of shape "
                         f"(num_envs={num_envs}, n_agents={spec.n_agents}, 2); got {arr.dtype} "
                         f"{arr.shape}")
    if not (np.all(np.isfinite(arr)) and arr.min() >= -MIXED_TOLERANCE
            and np.abs(arr.sum(axis=-1) - 1.0).max() <= MIXED_TOLERANCE):
        raise ValueError("a mixed action must hold one probability distribution over the "
                         f"{levels} levels per follower (non-negative, summing to 1)")
    return arr.astype(np.float64) @ ACTION_GAINS


class CACCConfig(StrictModel):
    """Constants of the CACC scenarios; defaults are the reference values (docs/environments.md,
    "CACC: platoon and constants")."""

    scenario: Literal["catchup", "slowdown"] = "catchup"
    n_vehicles: int = Field(8, ge=2, description="platoon size N (agents)")
    control_interval: float = Field(0.1, gt=0, le=10, description="seconds per control step")
    episode_seconds: float = Field(60.0, gt=0, description="episode length in seconds")
    headway_min: float = Field(1.0, ge=0, description="collision threshold (m)")
    headway_st: float = Field(5.0, ge=0, description="OVM stop headway (m)")
    headway_go: float = Field(35.0, gt=0, description="OVM full-speed headway (m)")
    speed_max: float = Field(30.0, gt=0, description="v_max (m/s)")
    accel_max: float = Field(2.5, gt=0, description="u_max (m/s^2)")
    accel_min: float = Field(-2.5, lt=0, description="u_min (m/s^2)")
    headway_target: float = Field(20.0, gt=0, description="h* (m)")
    speed_target: float = Field(15.0, gt=0, description="v* (m/s)")
    reward_v: float = Field(1.0, ge=0, description="weight a of the speed term")
    reward_u: float = Field(0.1, ge=0, description="weight b of the acceleration term")
    collision_penalty: float = Field(1000.0, ge=0, description="G: per agent per step")
    collision_weight: float = Field(5.0, ge=0, description="training-only soft-collision weight")
    collision_headway: float = Field(10.0, ge=0, description="soft-collision headway (m)")
    speed_diff_scale: float = Field(5.0, gt=0, description="VDIFF of features 2 and 3 (m/s)")
    slowdown_seconds: float = Field(30.0, gt=0, description="leader slow-down duration (s)")
    initial_low: float = Field(
        1.5, gt=0, description="start of an episode with draw U: catch-up's first gap is "
        "h* (initial_low + initial_span U), slow-down's starting speed v* times the same")
    initial_span: float = Field(1.0, ge=0, description="width of that start's range (see "
                                "initial_low)")
    done_granularity: int = Field(60, ge=1, description="collided episodes end at multiples")
    fix_reference_quirks: bool = Field(False, description="cap slow-down initial speed at v_max")
    default_seed: int = Field(12, ge=0, description="episode seed when reset() gets none")
    backend: Literal["numpy", "torch"] = Field(
        "numpy", description="numpy (the reference implementation) or torch (the same "
        "platoons as tensors on the training device, netmarl.envs.cacc_torch)")
    dtype: Literal["float64", "float32"] = Field(
        "float64", description="arithmetic of the torch backend (numpy computes in float64)")
    action: Literal["levels", "gains"] = Field(
        "levels", description="levels: each follower picks one of the four (alpha, beta) levels "
        "(the paper's); gains: each follower gives its (alpha, beta) itself, a [B, N, 2] action "
        "within [0, gain_max]")
    gain_max: float | None = Field(
        None, gt=0, description="action=gains: the upper bound of both gains (default and at "
        "most 1 / (2 control_interval))")

    @model_validator(mode="after")
    def _check(self) -> CACCConfig:
        if self.headway_go <= self.headway_st:
            raise ValueError(f"headway_go ({self.headway_go}) must exceed headway_st "
                             f"({self.headway_st})")
        if not math.isfinite(self.episode_seconds / self.control_interval):
            raise ValueError(f"episode_seconds / control_interval ({self.episode_seconds:g} / "
                             f"{self.control_interval:g}) is beyond a float's range")
        if self.episode_steps < 1:
            raise ValueError("episode_seconds / control_interval must be at least one step")
        if self.gain_max is not None:
            limit = gain_limit(self.control_interval)
            if self.action != "gains":
                raise ValueError("gain_max bounds the gains of action=gains; set action=gains "
                                 "or leave gain_max out")
            if self.gain_max > limit:
                raise ValueError(f"gain_max ({self.gain_max:g}) must be at most 1 / (2 "
                                 f"control_interval) = {limit:g}")
        return self

    @property
    def episode_steps(self) -> int:
        return int(round(self.episode_seconds / self.control_interval))

    @property
    def action_bounds(self) -> tuple[float, float] | None:
        """(low, high) of every gain with ``action=gains``; None for the four levels."""
        if self.action == "levels":
            return None
        return 0.0, self.gain_max if self.gain_max is not None else gain_limit(
            self.control_interval)


def check_platoon_memory(cfg: CACCConfig, num_envs: int, device: Any = None) -> None:
    """Refuse, before anything is allocated, ``num_envs`` platoons whose arrays cannot fit.

    The numpy backend keeps float64 state on the host: two ``[B, T+1]`` leader profiles and
    seven ``[B, N]`` arrays. The torch backend keeps a ``[B, T+1]`` profile and five ``[B, N]``
    tensors on ``device`` (in ``cfg.dtype``), and makes its episode draws on the host as float64
    (``[B, T+1]`` and two ``[B, N]``).

    Raises:
        ConfigError: naming ``num_envs``, the platoon, the steps and the bytes needed.
    """
    B, N, T = num_envs, cfg.n_vehicles, cfg.episode_steps
    what = (f"num_envs={B} platoons of {N} vehicles over {T:,} steps (episode_seconds="
            f"{cfg.episode_seconds:g})")
    if cfg.backend == "numpy":
        check_memory(8 * B * (2 * (T + 1) + 7 * N), what)
        return
    on_device = (8 if cfg.dtype == "float64" else 4) * B * (T + 1 + 5 * N)
    on_host = 8 * B * (T + 1 + 2 * N)
    if device is not None and getattr(device, "type", str(device)).startswith("cuda"):
        check_memory(on_device, what, device)
        check_memory(on_host, what)
    else:
        check_memory(on_device + on_host, what)


def ovm_speed(h: np.ndarray, cfg: CACCConfig) -> np.ndarray:
    """Optimal-velocity target speed V(h) (docs/environments.md, "CACC: dynamics"), elementwise.

    ``V = v_max / 2 (1 - cos(pi (h - h_st) / (h_go - h_st)))`` on ``[h_st, h_go]``, 0 below and
    ``v_max`` above. Clipping ``h`` to ``h_st`` gives the lower branch exactly (cos(0) = 1), so
    one ``where`` remains.
    """
    span = cfg.headway_go - cfg.headway_st
    ramp = 0.5 * cfg.speed_max * (
        1.0 - np.cos(np.pi * (np.maximum(h, cfg.headway_st) - cfg.headway_st) / span))
    return np.where(h >= cfg.headway_go, cfg.speed_max, ramp)


def _clip(x: np.ndarray, low: float, high: float) -> np.ndarray:
    """``np.clip`` for scalar bounds as two ufunc calls (a third of its overhead at small B)."""
    return np.minimum(np.maximum(x, low), high)


class CACCEnv(BatchedEnv):
    """``num_envs`` independent platoons of one CACC scenario.

    Shapes: ``B = num_envs``, ``N = n_vehicles``, ``T = episode_steps``.
    """

    def __init__(self, config: CACCConfig, num_envs: int = 1, mode: str = "train",
                 autoreset: bool = True):
        self.config = cfg = config
        self.num_envs = num_envs
        self.mode = mode
        self.autoreset = autoreset
        self.graph = AgentGraph.chain(cfg.n_vehicles)
        self.spec = EnvSpec(
            name=f"cacc_{cfg.scenario}", agent_ids=self.graph.agent_ids,
            obs_sizes=(N_FEATURES,) * cfg.n_vehicles,
            # four levels, or two gains within action_bounds (alpha, beta)
            action_sizes=(len(ACTION_GAINS) if cfg.action == "levels" else 2,) * cfg.n_vehicles,
            control_interval=cfg.control_interval, episode_steps=cfg.episode_steps,
            simulator="numpy", action_bounds=cfg.action_bounds)
        B, N, T = num_envs, cfg.n_vehicles, cfg.episode_steps
        check_platoon_memory(cfg, B)
        self._rows = np.arange(B)
        self._h = np.zeros((B, N))  # headway to predecessor (m)
        self._v = np.zeros((B, N))  # speed (m/s)
        self._u = np.zeros((B, N))  # applied acceleration of the last step (m/s^2)
        self._v0 = np.zeros((B, T + 1))  # leader speed profile
        self._t = np.zeros(B, dtype=np.int64)
        self._collided = np.zeros(B, dtype=bool)
        self._done = np.ones(B, dtype=bool)
        self._seeds = np.zeros(B, dtype=np.int64)
        self._started = False
        self._terminal: dict[str, np.ndarray] = {}
        # predecessor and OVM speeds [B, N] of the current state (set by _observe)
        self._current = (np.zeros((B, N)), np.zeros((B, N)))

    # ------------------------------------------------------------------ episodes
    def _initial_state(self, seeds: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Headways ``[K, N]``, speeds ``[K, N]`` and leader profiles ``[K, T+1]`` for seeds."""
        cfg = self.config
        K, N, T = len(seeds), cfg.n_vehicles, cfg.episode_steps
        # One legacy-MT19937 uniform per episode, as the reference's np.random.seed(s); rand().
        draws = np.array([np.random.RandomState(int(s)).rand() for s in seeds])
        start = cfg.initial_low + cfg.initial_span * draws  # [K]: 1.5 + U by default
        h = np.full((K, N), cfg.headway_target)
        v0 = np.full((K, T + 1), cfg.speed_target)
        if cfg.scenario == "catchup":
            h[:, 0] = cfg.headway_target * start
            v = np.full((K, N), cfg.speed_target)
        else:
            v_init = cfg.speed_target * start
            if cfg.fix_reference_quirks:
                v_init = np.minimum(v_init, cfg.speed_max)
            v = np.repeat(v_init[:, None], N, axis=1)
            n_slow = min(int(round(cfg.slowdown_seconds / cfg.control_interval)), T + 1)
            ramp = np.linspace(0.0, 1.0, n_slow)[None, :]  # [1, n_slow]
            v0[:, :n_slow] = v_init[:, None] + (cfg.speed_target - v_init[:, None]) * ramp
        return h, v, v0

    def _start(self, rows: np.ndarray, seeds: np.ndarray) -> None:
        h, v, v0 = self._initial_state(seeds)
        self._h[rows], self._v[rows], self._v0[rows] = h, v, v0
        self._u[rows] = 0.0
        self._t[rows] = 0
        self._collided[rows] = False
        self._done[rows] = False
        self._seeds[rows] = seeds

    def reset(self, seed: int | Sequence[int] | None = None) -> np.ndarray:
        """Start every copy; copy ``b`` uses seed ``seed + b`` (or ``seed[b]``).

        Returns:
            ``obs [B, N, 5]`` float32.
        """
        seeds = resolve_seeds(seed, self.num_envs, self.config.default_seed)
        self._start(self._rows, seeds)
        self._started = True
        return self._observe()

    # ------------------------------------------------------------------ dynamics
    def _predecessor_speed(self, v: np.ndarray, leader: np.ndarray) -> np.ndarray:
        """``[B, N]``: leader speed for vehicle 0, vehicle ``i-1``'s speed otherwise."""
        return np.concatenate([leader[:, None], v[:, :-1]], axis=1)

    def _observe(self) -> np.ndarray:
        """The five features (docs/environments.md, "CACC: observation") at the current step,
        ``[B, N, 5]`` float32.

        Also keeps the predecessor speeds and OVM speeds of this state for the next
        :meth:`step`, which needs the same two arrays (every state change ends here).
        """
        cfg = self.config
        h, v, u = self._h, self._v, self._u
        v_pred = self._predecessor_speed(v, self._v0[self._rows, self._t])
        v_ovm = ovm_speed(h, cfg)
        self._current = (v_pred, v_ovm)
        scale = cfg.speed_diff_scale
        obs = np.stack([
            (v - cfg.speed_target) / cfg.speed_target,
            _clip((v_pred - v) / scale, -2.0, 2.0),
            _clip((v_ovm - v) / scale, -2.0, 2.0),
            (h + (v_pred - v) * cfg.control_interval - cfg.headway_target) / cfg.headway_target,
            u / cfg.accel_max,
        ], axis=-1)  # [B, N, 5]
        return obs.astype(np.float32)

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Advance every platoon by one control interval.

        Args:
            actions: ``[B, N]`` integers in ``0..3``, a mixed action ``[B, N, 4]`` or a
                gains action ``[B, N, 2]`` (:func:`action_gains`); with ``action=gains``
                only the last.

        Returns:
            ``obs [B, N, 5]``, ``reward [B, N]``, ``done [B]``, ``info`` (see ``envs.base``).
        """
        ensure_steppable(self._started, self._done)
        gains = action_gains(actions, self.spec, self.num_envs)  # [B, N, 2]
        cfg, dt, rows = self.config, self.config.control_interval, self._rows
        h, v = self._h, self._v
        alpha, beta = gains[..., 0], gains[..., 1]  # [B, N] each
        v_pred, v_ovm = self._current  # of the current state, from the last _observe
        u_des = alpha * (v_ovm - v) + beta * (v_pred - v)
        v_new = _clip(v + _clip(u_des, cfg.accel_min, cfg.accel_max) * dt, 0.0, cfg.speed_max)
        u_new = (v_new - v) / dt
        v_pred_new = self._predecessor_speed(v_new, self._v0[rows, self._t + 1])
        h_new = h + 0.5 * dt * ((v_pred + v_pred_new) - (v + v_new))
        frozen = self._collided[:, None]  # a collided platoon no longer moves
        self._h = np.where(frozen, h, h_new)
        self._v = np.where(frozen, v, v_new)
        self._u = np.where(frozen, self._u, u_new)
        self._collided |= self._h.min(axis=1) < cfg.headway_min
        self._t += 1
        reward = self._reward()
        done = (self._t >= cfg.episode_steps) | (
            self._collided & (self._t % cfg.done_granularity == 0))
        obs = self._observe()
        info = {"global_reward": reward.sum(axis=1), "episode_seed": self._seeds.copy(),
                "step": self._t.copy(), "collided": self._collided.copy(), "final_obs": obs}
        self._done = done.copy()
        if done.any():
            self._terminal = self.metrics()
        if done.any() and self.autoreset:
            rows_done = np.flatnonzero(done)
            self._start(rows_done, self._seeds[rows_done] + self.num_envs)
            obs = obs.copy()
            obs[rows_done] = self._observe()[rows_done]
        return obs, reward.astype(np.float32), done, info

    def _reward(self) -> np.ndarray:
        """Per-vehicle reward ``[B, N]`` at the current (post-step) state (docs/environments.md,
        "CACC: reward")."""
        cfg = self.config
        h, v, u = self._h, self._v, self._u
        r = (-(h - cfg.headway_target) ** 2 - cfg.reward_v * (v - cfg.speed_target) ** 2
             - cfg.reward_u * u ** 2)
        if self.mode == "train":
            r = r - cfg.collision_weight * np.minimum(h - cfg.collision_headway, 0.0) ** 2
        return np.where(self._collided[:, None], -cfg.collision_penalty, r)

    _STATE_FIELDS = ("_h", "_v", "_u", "_v0", "_t", "_collided", "_done", "_seeds")

    def state_dict(self) -> dict[str, Any]:
        """The full simulator state (numpy arrays), for exact resume from a checkpoint."""
        state: dict[str, Any] = {k.lstrip("_"): getattr(self, k).copy()
                                 for k in self._STATE_FIELDS}
        state["started"] = self._started
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restore :meth:`state_dict` output (shapes must match this env's)."""
        for k in self._STATE_FIELDS:
            value = np.asarray(state[k.lstrip("_")])
            if value.shape != getattr(self, k).shape:
                raise ValueError(f"CACC state {k.lstrip('_')!r} has shape {value.shape}, "
                                 f"expected {getattr(self, k).shape}")
            setattr(self, k, value.astype(getattr(self, k).dtype).copy())
        self._started = bool(state["started"])
        self._observe()  # the cached arrays of the restored state

    @property
    def episode_seeds(self) -> np.ndarray:
        return self._seeds.copy()

    def terminal_metrics(self) -> dict[str, np.ndarray]:
        """:meth:`metrics` as they were at the end of the last step that ended an episode
        (before any auto-reset)."""
        return self._terminal

    def metrics(self) -> dict[str, np.ndarray]:
        """Headway, speed and acceleration per vehicle ``[B, N]`` plus leader speed ``[B]``."""
        return {"headway": self._h.copy(), "speed": self._v.copy(), "accel": self._u.copy(),
                "leader_speed": self._v0[self._rows, self._t].copy(),
                "collided": self._collided.copy(), "step": self._t.copy()}


def cacc_config(name: str, **overrides: Any) -> CACCConfig:
    """The validated :class:`CACCConfig` of ``"cacc_catchup"`` or ``"cacc_slowdown"``."""
    if "scenario" in overrides:
        raise ValueError("'scenario' is set by the scenario name, not as an override")
    return build(CACCConfig, {"scenario": name.removeprefix("cacc_"), **overrides}, where=name)

