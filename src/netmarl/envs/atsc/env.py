"""The batched ATSC environment (``atsc_grid``, ``atsc_monaco``, any network) over SUMO copies.

Shapes: ``B = num_envs``; ``N`` agents (25 grid, 28 Monaco); ``S_max`` the padded own-state size
(12 grid, 22 Monaco; 6 / 11 with ``dedupe_lanes``); ``A_max`` the padded action count (5 / 6).
"""

from __future__ import annotations

import os
import shutil
import tempfile
from collections.abc import Sequence
from typing import Any

import numpy as np

from netmarl.envs.atsc import monaco
from netmarl.envs.atsc.config import ATSCConfig, check_sumo_memory
from netmarl.envs.atsc.custom import check_routes, custom_graph, custom_layout
from netmarl.envs.atsc.grid import GridGeometry, build_grid_network, grid_routes_xml
from netmarl.envs.atsc.layout import Layout, grid_layout, monaco_layout
from netmarl.envs.atsc.netfile import read_net
from netmarl.envs.atsc.sim import CopyFiles
from netmarl.envs.atsc.workers import LocalCopies, WorkerPool
from netmarl.envs.base import (
    BatchedEnv,
    EnvSpec,
    EnvStateError,
    check_actions,
    ensure_steppable,
    resolve_seeds,
)
from netmarl.graph import AgentGraph

__all__ = ["ATSCEnv", "scenario_parts"]


def _cache_dir(cfg: ATSCConfig) -> str:
    return cfg.cache_dir or os.path.join(os.path.expanduser("~"), ".cache", "netmarl", "atsc")


def scenario_parts(cfg: ATSCConfig) -> tuple[Layout, CopyFiles, str, AgentGraph]:
    """Layout, static files, route-file text and agent graph of a scenario (no SUMO started).

    Raises:
        FileNotFoundError / ValueError: a missing or unreadable network file.
    """
    if cfg.scenario == "grid":
        geo = GridGeometry(cfg.n_rows, cfg.n_cols)
        folder = build_grid_network(geo, _cache_dir(cfg), cfg.detector_period)
        net = str(folder / "exp.net.xml")
        layout = grid_layout(read_net(net), geo, cfg.dedupe_lanes)
        files = CopyFiles(net, str(folder / "exp.add.xml"))
        routes = grid_routes_xml(geo, cfg.peak_flow1, cfg.peak_flow2, cfg.speed_dev)
        graph = AgentGraph.grid(cfg.n_rows, cfg.n_cols)
    elif cfg.scenario == "monaco":
        net = (os.path.expanduser(cfg.net_file) if cfg.net_file
               else str(monaco.default_net_file()))
        layout = monaco_layout(read_net(net), cfg.dedupe_lanes)
        files = CopyFiles(net, None)
        routes = monaco.monaco_routes_xml(cfg.flow_rate)
        graph = AgentGraph(layout.agent_ids, monaco.NEIGHBORS)
    else:  # any network: agents, phases and graph from the net file itself
        assert cfg.net_file is not None  # ATSCConfig requires it of atsc_custom
        net = os.path.expanduser(cfg.net_file)
        facts = read_net(net, any_network=True)
        layout = custom_layout(facts, cfg.dedupe_lanes)
        check_routes(cfg.route_files, facts, cfg.begin_time, cfg.episode_seconds,
                     empty_ok=cfg.allow_empty_routes)
        files = CopyFiles(net, None, tuple(cfg.route_files))
        routes = ""
        graph = custom_graph(facts, layout, cfg.neighbors)
    return layout, files, routes, graph


class ATSCEnv(BatchedEnv):
    """``num_envs`` SUMO copies of one traffic-signal scenario behind the batched interface.

    Args:
        cfg: the scenario config.
        num_envs: ``B``.
        mode: ``"train"`` or ``"test"`` (recording needs ``"test"``).
        autoreset: see :mod:`netmarl.envs.base`.
        name: the scenario key in the spec (default ``atsc_<cfg.scenario>``; the RESCO maps
            are ``custom`` configs under their own names).

    Attributes:
        layout: the state layout (link lanes, entries, weights) shared by all copies.
        graph: agents sorted as the scenario orders them; grid N, E, S, W neighbour order
            (docs/environments.md, "ATSC Grid: neighbours and distances"); Monaco's directed
            lists ("ATSC Monaco: neighbours and distances").
    """

    def __init__(self, cfg: ATSCConfig, num_envs: int = 1, mode: str = "train",
                 autoreset: bool = True, name: str | None = None):
        if cfg.record_metrics and mode != "test":
            raise ValueError("record_metrics=True needs mode='test' (the paper records "
                             "evaluation episodes only)")
        check_sumo_memory(cfg, num_envs)
        self.config, self.num_envs, self.mode, self.autoreset = cfg, num_envs, mode, autoreset
        self.layout, files, routes, self.graph = scenario_parts(cfg)
        lay = self.layout
        factor = 2 if cfg.state == "wave_wait" else 1
        clips = [cfg.clip_wave] + ([cfg.clip_wait] if factor == 2 else [])
        highs = [h for h in clips if h is not None]
        high = float(max(highs)) if len(highs) == len(clips) else np.inf
        self.spec = EnvSpec(
            name=name or f"atsc_{cfg.scenario}", agent_ids=lay.agent_ids,
            obs_sizes=tuple(factor * n for n in lay.obs_sizes),
            action_sizes=lay.action_sizes, control_interval=float(cfg.delta_time),
            episode_steps=cfg.episode_steps, simulator="sumo", obs_low=0.0, obs_high=high,
            extras={"phases": lay.phases, "links": lay.links, "backend": cfg.backend})
        record = cfg.record_metrics and mode == "test"
        if cfg.in_process and num_envs > 1:  # opt-in, not reproducible (see ATSCConfig)
            raise ValueError("in_process=True supports num_envs=1 only (libsumo runs one "
                             "simulation per process)")
        # one folder for every copy's route / tripinfo files, removed on close even when a
        # worker was killed before it could clean up
        self._folder = tempfile.mkdtemp(prefix="netmarl-atsc-", dir=cfg.work_dir)
        kwargs = [dict(cfg=cfg, layout=lay, files=files, routes_xml=routes, copy_index=b,
                       record=record, folder_root=self._folder) for b in range(num_envs)]
        pool = LocalCopies if cfg.in_process else WorkerPool
        try:
            self._copies = pool(kwargs, timeout=cfg.worker_timeout)
        except BaseException:
            shutil.rmtree(self._folder, ignore_errors=True)
            raise
        self._t = np.zeros(num_envs, dtype=np.int64)
        self._done = np.ones(num_envs, dtype=bool)
        self._seeds = np.zeros(num_envs, dtype=np.int64)
        self._started = False
        self._closed = False

    # ------------------------------------------------------------------ interface
    def reset(self, seed: int | Sequence[int] | None = None) -> np.ndarray:
        """Start every copy; copy ``b`` uses SUMO seed ``seed + b`` (or ``seed[b]``).

        Returns:
            ``obs [B, N, S_max]`` float32 (all zeros: the network is empty at t = 0).
        """
        self._check_open()
        seeds = resolve_seeds(seed, self.num_envs, self.config.default_seed)
        out = self._copies.call("reset", {b: (int(s),) for b, s in enumerate(seeds)})
        self._seeds[:] = seeds
        self._t[:] = 0
        self._done[:] = False
        self._started = True
        return np.stack([out[b] for b in range(self.num_envs)])

    def step(self, actions: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray, dict[str, Any]]:
        """Advance every copy one control step (``delta_time`` simulated seconds).

        Args:
            actions: ``[B, N]`` integers, agent ``i`` in ``0..action_sizes[i]-1``.

        Returns:
            ``obs [B, N, S_max]`` float32, ``reward [B, N]`` float32 (``-`` queue), ``done [B]``,
            ``info`` with ``global_reward``, ``episode_seed``, ``step``, ``final_obs``.
        """
        self._check_open()
        ensure_steppable(self._started, self._done)
        a = check_actions(actions, self.spec, self.num_envs)
        out = self._copies.call("step", {b: (a[b],) for b in range(self.num_envs)})
        obs = np.stack([out[b][0] for b in range(self.num_envs)])  # [B, N, S_max]
        reward = np.stack([out[b][1] for b in range(self.num_envs)])  # [B, N]
        self._t += 1
        done = self._t >= self.config.episode_steps
        info = {"global_reward": reward.sum(axis=1), "episode_seed": self._seeds.copy(),
                "step": self._t.copy(), "final_obs": obs}
        self._done = done.copy()
        if done.any():
            obs = self._end_episodes(np.flatnonzero(done), obs)
        return obs, reward, done, info

    def _end_episodes(self, rows: np.ndarray, obs: np.ndarray) -> np.ndarray:
        """Finish the done copies (complete their trip records) and auto-reset them."""
        self._copies.call("finish_episode", {int(b): () for b in rows})
        if not self.autoreset:
            return obs
        seeds = self._seeds[rows] + self.num_envs
        new = self._copies.call("reset", {int(b): (int(s),) for b, s in zip(rows, seeds)})
        obs = obs.copy()
        for b in rows:
            obs[b] = new[int(b)]
        self._seeds[rows] = seeds
        self._t[rows] = 0
        self._done[rows] = False
        return obs

    @property
    def episode_seeds(self) -> np.ndarray:
        return self._seeds.copy()

    @property
    def step_count(self) -> np.ndarray:
        """``[B]`` int64: control steps taken in each copy's current episode."""
        return self._t.copy()

    def metrics(self) -> dict[str, np.ndarray]:
        """Per copy ``[B]``: ``step``, ``sim_time`` (s), ``vehicles`` in the network, ``queue``
        (mean reward-halting count per state entry), ``wave`` (mean observation entry) and,
        for profiling, ``sumo_step_wall_s``: wall seconds the copy has spent inside SUMO's
        stepping since the environment started (in its worker; TraCI: the round trips)."""
        self._check_open()
        out = self._copies.call("metrics")
        keys = ("sim_time", "vehicles", "queue", "wave", "sumo_step_wall_s")
        res = {k: np.array([out[b][k] for b in range(self.num_envs)]) for k in keys}
        return {"step": self._t.copy(), **res}

    def pop_records(self) -> dict[str, list[dict[str, Any]]]:
        """Return and clear the recorded rows (``record_metrics=True`` in test mode).

        ``"traffic"``: one row per copy and simulated second with ``copy``, ``episode_seed``,
        ``time_sec``, ``number_total_car``, ``number_departed_car``, ``number_arrived_car``,
        ``avg_wait_sec`` (intersection delay), ``avg_speed_mps``, ``avg_queue``, ``std_queue``
        (docs/environments.md, "ATSC: recorded metrics"). ``"trips"``: one row per finished trip
        of an *ended* episode, from SUMO's tripinfo: ``copy``, ``episode_seed``, ``id``,
        ``depart_sec``, ``arrival_sec``, ``duration_sec``, ``wait_step`` (waitingCount),
        ``wait_sec`` (waitingTime).
        """
        self._check_open()
        out = self._copies.call("pop_records")
        return {k: [row for b in range(self.num_envs) for row in out[b][k]]
                for k in ("traffic", "trips")}

    def green_mask(self) -> np.ndarray:
        """``[N, A_max, S_max]`` float64: 1 where a wave entry has a green link in a phase
        (wait entries, if any, are 0)."""
        mask = self.layout.green_mask()
        pad = self.spec.obs_dim - mask.shape[2]
        return np.pad(mask, ((0, 0), (0, 0), (0, pad))) if pad else mask

    def close(self) -> None:
        """Stop every simulation and worker (safe to call twice)."""
        if not getattr(self, "_closed", True):  # absent: __init__ failed before the copies
            self._closed = True
            try:
                self._copies.close()
            finally:
                shutil.rmtree(self._folder, ignore_errors=True)

    def _check_open(self) -> None:
        if self._closed:
            raise EnvStateError("the environment is closed")

    def __del__(self) -> None:
        try:
            self.close()
        except Exception:
            pass
