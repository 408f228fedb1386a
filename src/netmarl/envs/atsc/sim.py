"""One SUMO simulation of one ATSC scenario copy (runs in-process or inside a worker).

:class:`SumoCopy` owns a SUMO handle (libsumo or a TraCI connection), writes each episode's route
file into its private temporary folder, and turns SUMO's counts into arrays through the weight
matrices of :class:`~netmarl.envs.atsc.layout.Layout`. SUMO starts once; every later episode is a
``load`` of the next episode's options into the same simulation (never a restart-and-sleep).

Per control step (docs/environments.md, "ATSC: control step"): the transition strings are set,
SUMO runs ``yellow_time`` seconds, the green strings are set, SUMO runs the rest of
``delta_time``; then the state and reward are read from subscriptions of each distinct detector /
lane (one batched call per domain). Only when recording does SUMO advance second by second.
"""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
import time
import xml.etree.ElementTree as ET
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from netmarl.envs.atsc.config import ATSCConfig
from netmarl.envs.atsc.layout import Layout
from netmarl.envs.atsc.signals import transition_state, transition_table

__all__ = ["SumoCopy", "CopyFiles", "sumo_binary"]

# TraCI variable ids (identical in libsumo and traci.constants).
VEH_NUMBER = 0x10
VEH_IDS = 0x12
LANE_POSITION = 0x56
HALTING = 0x14
SPEED = 0x40
WAITING_TIME = 0x7A
DEPARTED_IDS = 0x74
ARRIVED_NUMBER = 0x79


@dataclass(frozen=True)
class CopyFiles:
    """Static input files of a scenario (built once by the parent)."""

    net_file: str
    additional_file: str | None
    route_files: tuple[str, ...] = ()  # given route files (custom networks) instead of text


def sumo_binary(gui: bool = False) -> str:
    """Path of ``sumo`` / ``sumo-gui`` from the eclipse-sumo wheel (nothing assumed on PATH)."""
    import sumo

    path = Path(sumo.SUMO_HOME) / "bin" / ("sumo-gui" if gui else "sumo")
    if not path.exists():
        raise FileNotFoundError(f"SUMO binary not found at {path} (is eclipse-sumo installed?)")
    return str(path)


def _start_traci(cmd: list[str], err_file: str, tries: int = 3) -> Any:
    """Start a SUMO server on a free port and connect, polling every 20 ms (no 1 s sleeps).

    A server that could not be connected to is killed, whatever the error (a refused port is
    retried; anything else, such as a TraCI client that does not match the SUMO binary, is
    raised), so that no SUMO process outlives a failed start.
    """
    from sumolib.miscutils import getFreeSocketPort
    from traci.connection import Connection

    for _ in range(tries):
        port = getFreeSocketPort()
        with open(err_file, "ab") as err:
            proc = subprocess.Popen(cmd + ["--remote-port", str(port)],
                                    stdout=subprocess.DEVNULL, stderr=err)
        deadline = time.monotonic() + 60.0
        try:
            while proc.poll() is None and time.monotonic() < deadline:
                try:
                    return Connection("localhost", port, proc, None, True, None)
                except OSError:
                    time.sleep(0.02)
        except BaseException:
            _kill(proc)
            raise
        _kill(proc)
    raise RuntimeError(f"could not start SUMO over TraCI: {Path(err_file).read_text()[-300:]}")


def _kill(proc: subprocess.Popen) -> None:
    """Kill ``proc`` if it still runs, and reap it."""
    if proc.poll() is None:
        proc.kill()
        proc.wait()


def _wave_wait_index(sizes: tuple[int, ...]) -> np.ndarray:
    """``[N, 2 S_max]`` gather index into ``[wave | wait | 0]`` rows of width ``2 S_max + 1``
    that packs each agent's ``n_i`` wave then ``n_i`` wait entries, zero-padded."""
    S = max(sizes)
    index = np.full((len(sizes), 2 * S), 2 * S, dtype=np.int64)
    for n, size in enumerate(sizes):
        index[n, :size] = np.arange(size)
        index[n, size:2 * size] = S + np.arange(size)
    return index


class _Handle:
    """Start / load / close one simulation; ``api`` exposes ``.lane``, ``.vehicle``, ..."""

    _libsumo_open = False  # libsumo holds one simulation per process (process-wide fact)

    def __init__(self, backend: str, gui: bool, err_file: str):
        self.backend, self.gui, self.err_file = backend, gui, err_file
        self.api: Any = None

    def open(self, args: list[str]) -> None:
        """Start SUMO with ``args``, or load them into the running simulation."""
        if self.api is not None:
            self.api.load(args)
            return
        if self.backend == "libsumo":
            if _Handle._libsumo_open:
                raise RuntimeError("libsumo allows one simulation per process and one is open; "
                                   "close it or use num_envs > 1 / in_process=False (workers)")
            import libsumo

            libsumo.start([sumo_binary()] + args)
            _Handle._libsumo_open = True
            self.api = libsumo
        else:
            self.api = _start_traci([sumo_binary(self.gui)] + args, self.err_file)

    def last_error(self) -> str:
        """SUMO's last stderr line (TraCI backend), for error messages."""
        try:
            lines = Path(self.err_file).read_text(errors="replace").strip().splitlines()
        except OSError:
            return ""
        return lines[-1] if lines else ""

    def close(self) -> None:
        if self.api is None:
            return
        api, self.api = self.api, None
        try:
            api.close()
        finally:
            if self.backend == "libsumo":
                _Handle._libsumo_open = False


class SumoCopy:
    """One simulated copy: ``reset(seed) -> obs``, ``step(actions) -> (obs, reward)``.

    Args:
        cfg: the scenario config.
        layout: the state layout (agents, phases, weights).
        files: static network / additional files.
        routes_xml: the episode's route-file text (deterministic demand; docs/environments.md,
            "ATSC Grid: demand", "ATSC Monaco: demand").
        copy_index: ``b``, written into recorded rows.
        record: record per-second traffic rows and per-trip rows.
        folder_root: where the copy's temporary folder goes (None: ``cfg.work_dir``).
    """

    def __init__(self, cfg: ATSCConfig, layout: Layout, files: CopyFiles, routes_xml: str,
                 copy_index: int = 0, record: bool = False, folder_root: str | None = None):
        self.cfg, self.layout, self.files = cfg, layout, files
        self.routes_xml, self.copy_index, self.record = routes_xml, copy_index, record
        self.folder = Path(tempfile.mkdtemp(prefix=f"copy{copy_index}-",
                                            dir=folder_root or cfg.work_dir))
        self.handle = _Handle(cfg.backend, cfg.gui, err_file=str(self.folder / "sumo.err"))
        self.transitions = [transition_table(p) for p in layout.phases]
        N, S = layout.n_agents, max(layout.obs_sizes)
        self.zero_obs = np.zeros((N, S), dtype=np.float32)
        self.prev = np.zeros(N, dtype=np.int64)
        self.shown: list[str | None] = [None] * N
        self.time, self.seed, self.episode_open = 0, 0, False
        self.last_obs, self.last_halting = self.zero_obs, np.zeros(len(layout.reward_ids))
        self.last_wave_sum = 0.0
        self.traffic: list[dict[str, Any]] = []
        self.wait = cfg.state == "wave_wait"
        self.vehicle_vars = sorted(({SPEED, WAITING_TIME} if record else set())
                                   | ({LANE_POSITION, WAITING_TIME} if self.wait else set()))
        self.tracked: set[str] = set()
        self.start_states: list[str] | None = None
        self.obs_index = _wave_wait_index(layout.obs_sizes) if self.wait else None
        if self.wait:
            self.zero_obs = np.zeros((N, 2 * S), dtype=np.float32)
        self.trips: list[dict[str, Any]] = []
        self.stepping_seconds = 0.0  # wall time inside SUMO's stepping since built (profiling)

    # ------------------------------------------------------------------ episodes
    def _args(self, seed: int) -> list[str]:
        cfg = self.cfg
        if self.files.route_files:
            routes = ",".join(os.path.expanduser(f) for f in self.files.route_files)
        else:
            path = self.folder / "routes.rou.xml"
            path.write_text(self.routes_xml, encoding="utf-8")
            routes = str(path)
        end = cfg.begin_time + cfg.episode_steps * cfg.delta_time
        args = ["-n", self.files.net_file, "-r", routes, "--begin", str(cfg.begin_time),
                "--end", str(end), "--seed", str(int(seed)),
                "--time-to-teleport", str(cfg.time_to_teleport), "--no-step-log", "true",
                "--no-warnings", "true", "--duration-log.disable", "true"]
        if self.files.additional_file:
            args += ["-a", self.files.additional_file]
        if self.record:
            args += ["--tripinfo-output", str(self.folder / "tripinfo.xml")]
        if cfg.gui:
            args += ["--start", "true"]
        return args + list(cfg.sumo_args)

    def _subscribe(self) -> None:
        lay, api = self.layout, self.handle.api
        wanted: dict[str, dict[str, set[int]]] = {"lane": {}, "lanearea": {}}
        for i in lay.wave_ids:
            wanted[lay.wave_domain].setdefault(i, set()).add(VEH_NUMBER)
        for i in lay.reward_ids:
            wanted[lay.reward_domain].setdefault(i, set()).update(
                (HALTING, VEH_IDS) if self.wait else (HALTING,))
        if self.record:
            for i in lay.queue_ids:
                wanted["lane"].setdefault(i, set()).add(HALTING)
            api.simulation.subscribe([DEPARTED_IDS, ARRIVED_NUMBER])
        for domain, ids in wanted.items():
            module = getattr(api, domain)
            for i, var in ids.items():
                module.subscribe(i, sorted(var))

    def reset(self, seed: int) -> np.ndarray:
        """Start the episode with SUMO ``--seed seed``; returns the t = 0 obs ``[N, S_max]``.

        The network is empty at t = 0 (no vehicle is inserted before the first step), so the
        first observation is all zeros (docs/environments.md, "ATSC: control step").
        """
        self.finish_episode()
        self.handle.open(self._args(seed))
        self._subscribe()
        self.seed, self.time, self.episode_open = int(seed), 0, True
        self.tracked = set()
        # the reference assumes action 0 before the first step (docs/environments.md,
        # "ATSC: control step")
        self.prev[:] = 0
        self.start_states = None
        if self.cfg.fix_reset_phase:  # ...or, on request, the state SUMO really shows at t = 0
            tls = self.handle.api.trafficlight
            self.start_states = [tls.getRedYellowGreenState(n) for n in self.layout.agent_ids]
        self.shown = [None] * self.layout.n_agents
        self.last_obs, self.last_wave_sum = self.zero_obs, 0.0
        self.last_halting = np.zeros(len(self.layout.reward_ids))
        return self.zero_obs

    def finish_episode(self) -> None:
        """End a recorded episode: close SUMO so its tripinfo file is complete, then parse it."""
        if self.record and self.episode_open:
            self.handle.close()
            self._read_trips()
        self.episode_open = False

    # ------------------------------------------------------------------ control step
    def _show(self, strings: list[str]) -> bool:
        """Send the strings that differ from what each node shows; True if any was sent."""
        tls, ids, sent = self.handle.api.trafficlight, self.layout.agent_ids, False
        for n, state in enumerate(strings):
            if state != self.shown[n]:
                tls.setRedYellowGreenState(ids[n], state)
                self.shown[n] = state
                sent = True
        return sent

    def _advance(self, seconds: int) -> None:
        if seconds <= 0:
            return
        sim, clock = self.handle.api.simulation, time.perf_counter
        if self.record:
            for _ in range(seconds):
                start = clock()
                sim.step()
                self.stepping_seconds += clock() - start
                self.time += 1
                self._record_second()
        else:
            self.time += seconds
            start = clock()
            sim.step(float(self.cfg.begin_time + self.time))
            self.stepping_seconds += clock() - start

    def step(self, actions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """One control step with ``actions [N]``; returns ``obs [N, S_max]``, ``reward [N]``."""
        cfg, phases = self.cfg, self.layout.phases
        green = [phases[n][a] for n, a in enumerate(actions)]
        if self.start_states is not None:  # first step with fix_reset_phase
            yellow = [transition_state(s, g) for s, g in zip(self.start_states, green)]
            self.start_states = None
        else:
            yellow = [self.transitions[n][p][a] for n, (p, a) in enumerate(zip(self.prev, actions))]
        if yellow != green and cfg.yellow_time > 0:
            self._show(yellow)
            self._advance(cfg.yellow_time)
            self._show(green)
            self._advance(cfg.delta_time - cfg.yellow_time)
        else:  # nobody switches with a yellow: identical to showing green twice
            self._show(green)
            self._advance(cfg.delta_time)
        self.prev = np.asarray(actions, dtype=np.int64).copy()
        return self._measure()

    def _measure(self) -> tuple[np.ndarray, np.ndarray]:
        """Wave ``[N, S_max]`` float32 and queue reward ``[N]`` float32 (docs/environments.md,
        "ATSC: observations", "ATSC: rewards")."""
        lay, cfg, api = self.layout, self.cfg, self.handle.api
        wave_res = getattr(api, lay.wave_domain).getAllSubscriptionResults()
        counts = np.array([wave_res[i][VEH_NUMBER] for i in lay.wave_ids], dtype=np.float64)
        obs = np.einsum("k,kns->ns", counts, lay.wave_weight) / cfg.norm_wave  # [N, S_max]
        if cfg.clip_wave is not None:
            obs = np.clip(obs, 0.0, cfg.clip_wave)
        rew_res = (wave_res if lay.reward_domain == lay.wave_domain
                   else getattr(api, lay.reward_domain).getAllSubscriptionResults())
        halting = np.array([rew_res[i][HALTING] for i in lay.reward_ids], dtype=np.float64)
        self.last_halting = halting
        reward = -(np.minimum(halting, lay.reward_cap) @ lay.reward_weight)  # [N]
        self.last_wave_sum = float(obs.sum())
        if self.wait:
            obs = self._with_wait(obs, rew_res)
        self.last_obs = obs.astype(np.float32)
        return self.last_obs, reward.astype(np.float32)

    def _track(self, vehicles: Any) -> None:
        """Subscribe vehicles not seen yet to the per-vehicle variables in use."""
        api = self.handle.api
        for vid in vehicles:
            if vid not in self.tracked:
                api.vehicle.subscribe(vid, self.vehicle_vars)
                self.tracked.add(vid)

    def _with_wait(self, wave: np.ndarray, res: dict) -> np.ndarray:
        """``[N, 2 S_max]``: own wave entries, then own wait entries, per agent
        (docs/environments.md, "ATSC: observations").

        Wait of an entry: waiting time of the vehicle with the largest lane position on its
        detector (grid) or lane (Monaco); position 0 never wins (the reference's strict ``>``).
        """
        lay, cfg = self.layout, self.cfg
        on = [res[i][VEH_IDS] for i in lay.reward_ids]
        self._track(v for ids in on for v in ids)
        veh = self.handle.api.vehicle.getAllSubscriptionResults()
        lead = np.zeros(len(lay.reward_ids) + 1)  # last slot: padding entries read 0
        for k, ids in enumerate(on):
            best_pos = 0.0
            for v in ids:
                if veh[v][LANE_POSITION] > best_pos:
                    best_pos, lead[k] = veh[v][LANE_POSITION], veh[v][WAITING_TIME]
        wait = lead[lay.entry_source] / cfg.norm_wait  # [N, S_max]; -1 picks the 0 slot
        if cfg.clip_wait is not None:
            wait = np.clip(wait, 0.0, cfg.clip_wait)
        both = np.concatenate([wave, wait, np.zeros((len(wave), 1))], axis=1)  # [N, 2S+1]
        assert self.obs_index is not None  # built whenever the wait entries are on
        return np.take_along_axis(both, self.obs_index, axis=1)

    # ------------------------------------------------------------------ recording
    def _record_second(self) -> None:
        """One traffic row for the second just simulated (docs/environments.md,
        "ATSC: recorded metrics")."""
        api = self.handle.api
        sim = api.simulation.getSubscriptionResults()
        departed = sim[DEPARTED_IDS]
        self._track(departed)
        ids = api.vehicle.getIDList()
        res = api.vehicle.getAllSubscriptionResults()
        speed = np.array([res[v][SPEED] for v in ids], dtype=np.float64)
        wait = np.array([res[v][WAITING_TIME] for v in ids], dtype=np.float64)
        lanes = api.lane.getAllSubscriptionResults()
        halting = np.array([lanes[i][HALTING] for i in self.layout.queue_ids], dtype=np.float64)
        queue = halting @ self.layout.queue_weight  # [E]
        self.traffic.append({
            "copy": self.copy_index, "episode_seed": self.seed, "time_sec": self.time,
            "number_total_car": len(ids), "number_departed_car": len(departed),
            "number_arrived_car": int(sim[ARRIVED_NUMBER]),
            "avg_wait_sec": float(wait.mean()) if len(ids) else 0.0,
            "avg_speed_mps": float(speed.mean()) if len(ids) else 0.0,
            "avg_queue": float(queue.mean()), "std_queue": float(queue.std()),
        })

    def _read_trips(self) -> None:
        path = self.folder / "tripinfo.xml"
        if not path.exists():
            return
        for _, el in ET.iterparse(path):
            if el.tag == "tripinfo":
                self.trips.append({
                    "copy": self.copy_index, "episode_seed": self.seed, "id": el.get("id"),
                    "depart_sec": float(el.attrib["depart"]),
                    "arrival_sec": float(el.attrib["arrival"]),
                    "duration_sec": float(el.attrib["duration"]),
                    "wait_step": int(el.attrib["waitingCount"]),
                    "wait_sec": float(el.attrib["waitingTime"])})
                el.clear()
        path.unlink()

    def pop_records(self) -> dict[str, list[dict[str, Any]]]:
        out = {"traffic": self.traffic, "trips": self.trips}
        self.traffic, self.trips = [], []
        return out

    def metrics(self) -> dict[str, float]:
        """Current scalars: simulated time, vehicles in the network, mean link queue and wave,
        and the wall seconds spent inside SUMO's stepping since this copy was built."""
        vehicles = self.handle.api.vehicle.getIDCount() if self.handle.api is not None else 0
        lay = self.layout
        per_link = np.minimum(self.last_halting, lay.reward_cap) @ lay.reward_weight  # [N]
        n_entries = float(sum(lay.obs_sizes))
        return {"sim_time": float(self.time), "vehicles": float(vehicles),
                "queue": float(per_link.sum() / n_entries),
                "wave": self.last_wave_sum / n_entries,
                "sumo_step_wall_s": self.stepping_seconds}

    def close(self) -> None:
        try:
            self.finish_episode()
            self.handle.close()
        finally:
            shutil.rmtree(self.folder, ignore_errors=True)
