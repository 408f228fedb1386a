"""Typed configuration of the two ATSC scenarios (docs/environments.md, "ATSC")."""

from __future__ import annotations

import os
import sys
from typing import Literal

from pydantic import Field, field_validator, model_validator

from netmarl.config import StrictModel, check_memory

__all__ = ["ATSCConfig", "SCENARIO_DEFAULTS", "check_sumo_memory", "SUMO_COPY_BYTES"]

#: a lower bound on one SUMO copy's memory (a grid worker process holds about 130 MB), so that a
#: num_envs no machine can hold is refused before any worker starts
SUMO_COPY_BYTES = 64 * 2**20

#: Values that differ between the two scenarios (docs/environments.md, "ATSC: configuration");
#: applied before user overrides.
SCENARIO_DEFAULTS: dict[str, dict[str, object]] = {
    "grid": {"norm_wave": 5.0, "clip_wave": 2.0},
    "monaco": {"norm_wave": 1.0, "clip_wave": None},
    "custom": {"norm_wave": 1.0, "clip_wave": None},  # waves are already lane occupancies
}


class ATSCConfig(StrictModel):
    """Settings of ``atsc_grid`` / ``atsc_monaco``; defaults are the reference's final configs.

    Attributes:
        scenario: ``"grid"`` or ``"monaco"`` (set by the scenario name).
        n_rows / n_cols: grid size (grid only; the reference is 5 x 5).
        delta_time: seconds per control step (yellow + green), integer since SUMO steps 1 s.
        yellow_time: seconds of the transition string at the start of each step.
        episode_seconds: simulated seconds per episode (3600 = 720 steps); shorten for tests.
        norm_wave / clip_wave: wave = count / norm_wave, clipped to [0, clip_wave] (None: no clip).
        state: ``"wave"`` (every final reference config) or ``"wave_wait"``: the own wave vector
            followed by the own wait vector (docs/environments.md, "ATSC: observations"),
            doubling the state size.
        norm_wait / clip_wait: wait = seconds / norm_wait, clipped to [0, clip_wait] (None: no
            clip); the reference configs leave them unused.
        peak_flow1 / peak_flow2: grid demand peaks (veh/h; docs/environments.md,
            "ATSC Grid: demand").
        flow_rate: Monaco veh/h per active flow (docs/environments.md, "ATSC Monaco: demand").
        speed_dev: grid vType ``speedDev``; None keeps SUMO's default (0.1 since SUMO 1.0),
            0.0 reproduces the paper's SUMO 0.32 reading (docs/environments.md,
            "ATSC: SUMO versions").
        time_to_teleport: SUMO ``--time-to-teleport`` in s (600; the older Monaco branch used 300).
        dedupe_lanes: False (faithful): one state entry per signal link, repeated lanes counted
            per link in observation, reward and ``avg_queue``. True: one entry per distinct
            incoming lane (grid state 6). See docs/environments.md, "ATSC: reference quirks".
        fix_reset_phase: False (faithful): the first step's transition assumes the previous action
            was 0. True: it starts from the signal state SUMO actually shows at t = 0 (the static
            program's first phase), so the first switch gets a correct yellow
            (docs/environments.md, "ATSC: control step").
        record_metrics: record the paper's per-second traffic rows and per-trip rows (test mode
            only); read them with ``env.pop_records()``.
        backend: ``"libsumo"`` (in-process, fastest) or ``"traci"`` (a SUMO server per copy).
        traci_listen_all: accept that ``backend="traci"`` opens a TCP port on every network
            interface: SUMO's TraCI server listens on all of them, unauthenticated, from its
            start until netmarl connects (SUMO has no option for the listening address; checked
            with SUMO 1.29), so ``traci`` is refused unless this is true
            (docs/reliability.md, "Open ports").
        gui: run ``sumo-gui`` (needs ``backend="traci"``).
        net_file: Monaco network file (None: the packaged MoST crop), or the network of
            ``atsc_custom`` (required there).
        route_files: ``atsc_custom``'s SUMO route files (``.rou.xml``): a list of one or more,
            or a single path; every edge they drive on must be in the network.
        allow_empty_routes: only warn (stderr) where no vehicle of ``route_files`` departs
            inside the episode, instead of refusing the network: such an episode scores the
            best possible reward whatever the signals do.
        begin_time: simulated second at which an episode starts (RESCO's Cologne maps start at
            25200, 7:00); the episode lasts ``episode_seconds`` from there.
        neighbors: ``atsc_custom``'s agent graph as lists of traffic-light ids
            (``{tl: [tl, ...]}``); None derives it from the roads between the signals
            (:mod:`netmarl.envs.atsc.custom`).
        cache_dir: where compiled grid networks are cached (None: ``~/.cache/netmarl/atsc``).
        work_dir: parent folder of the per-copy temporary folders (None: the system temp dir).
        detector_period: grid E2 aggregation period in s; longer than an episode so that the
            detectors never write an interval (their file is SUMO's null device anyway).
        in_process: run a single copy (B = 1) inside this process instead of a worker
            process. Saves the worker's round trip but is not reproducible: SUMO's results
            depend on the addresses its objects get, so on the process's heap history and on
            address randomisation (Monaco trajectories with the same seeds and actions part
            after one or two episodes). The default runs every copy in a worker process of its
            own, started without address randomisation (TraCI's SUMO server, the worker's
            child, inherits that).
        sumo_preload: absolute path of a shared library preloaded (``LD_PRELOAD``, Linux) into
            every SUMO worker and so into TraCI's SUMO server, not into this process; meant for
            an allocator such as jemalloc (Debian's ``libjemalloc2``:
            ``/usr/lib/x86_64-linux-gnu/libjemalloc.so.2``), with which SUMO steps faster
            (``BENCHMARKS.md``). SUMO's trajectories depend on its heap, so the allocator is part
            of a run's settings: set here, it is recorded in the run's config, and a worker that
            did not load it raises. Added to any ``LD_PRELOAD`` the workers inherit.
        worker_timeout: seconds to wait for any worker reply before raising.
        sumo_args: extra command-line options passed to SUMO.
        default_seed: episode seed when ``reset()`` gets none (the reference's 12).
    """

    scenario: Literal["grid", "monaco", "custom"] = "grid"
    n_rows: int = Field(5, ge=1, le=50)
    n_cols: int = Field(5, ge=1, le=50)
    delta_time: int = Field(5, ge=1)
    yellow_time: int = Field(2, ge=0)
    episode_seconds: int = Field(3600, ge=1)
    norm_wave: float = Field(5.0, gt=0)
    clip_wave: float | None = Field(2.0, gt=0)
    state: Literal["wave", "wave_wait"] = "wave"
    norm_wait: float = Field(1.0, gt=0)
    clip_wait: float | None = Field(None, gt=0)
    peak_flow1: float = Field(1100.0, ge=0)
    peak_flow2: float = Field(925.0, ge=0)
    flow_rate: float = Field(325.0, ge=0)
    speed_dev: float | None = Field(None, ge=0)
    time_to_teleport: int = Field(600)
    dedupe_lanes: bool = False
    fix_reset_phase: bool = False
    record_metrics: bool = False
    backend: Literal["libsumo", "traci"] = "libsumo"
    traci_listen_all: bool = False
    gui: bool = False
    net_file: str | None = None
    route_files: tuple[str, ...] = ()
    allow_empty_routes: bool = False
    begin_time: int = Field(0, ge=0)
    neighbors: dict[str, list[str]] | None = None
    cache_dir: str | None = None
    work_dir: str | None = None
    detector_period: float = Field(86400.0, gt=0)
    in_process: bool = False
    sumo_preload: str | None = None
    worker_timeout: float = Field(120.0, gt=0)
    sumo_args: tuple[str, ...] = ()
    default_seed: int = Field(12, ge=0)

    @model_validator(mode="after")
    def _check(self) -> ATSCConfig:
        if self.yellow_time >= self.delta_time:
            raise ValueError(f"yellow_time ({self.yellow_time}) must be below delta_time "
                             f"({self.delta_time})")
        if self.gui and self.backend != "traci":
            raise ValueError("gui=True needs backend='traci' (libsumo has no GUI)")
        if self.backend == "traci" and not self.traci_listen_all:
            raise ValueError("backend='traci' makes SUMO listen for TraCI on every network "
                             "interface until netmarl connects (SUMO cannot bind it to "
                             "127.0.0.1); set env.traci_listen_all=true to accept that, or use "
                             "backend='libsumo'")
        if self.episode_seconds < self.delta_time:
            raise ValueError("episode_seconds must cover at least one control step")
        if self.scenario != "grid" and (self.n_rows, self.n_cols) != (5, 5):
            raise ValueError("n_rows / n_cols apply to atsc_grid only")
        if self.scenario == "custom" and not self.net_file:
            raise ValueError("atsc_custom needs env.net_file (a SUMO .net.xml)")
        if self.scenario == "custom" and not self.route_files:
            raise ValueError("atsc_custom needs env.route_files (one or more .rou.xml files)")
        if self.scenario != "custom" and (self.route_files or self.neighbors is not None):
            raise ValueError("route_files and neighbors apply to atsc_custom and the RESCO "
                             "maps only")
        if self.sumo_preload is not None and self.in_process:
            raise ValueError("sumo_preload goes into SUMO's worker process; with in_process=True "
                             "start this process under LD_PRELOAD instead")
        return self

    @field_validator("route_files", mode="before")
    @classmethod
    def _one_route_file(cls, files: object) -> object:
        """A single path (``--set env.route_files=my.rou.xml``) is a list of one."""
        return (os.fspath(files),) if isinstance(files, (str, os.PathLike)) else files

    @field_validator("sumo_preload")
    @classmethod
    def _check_preload(cls, lib: str | None) -> str | None:
        """An existing file named by an absolute path that ``LD_PRELOAD`` can carry (Linux)."""
        if lib is None:
            return lib
        if not sys.platform.startswith("linux"):
            raise ValueError("sumo_preload needs Linux (LD_PRELOAD)")
        if not os.path.isabs(lib) or not os.path.isfile(lib):
            raise ValueError("must be the absolute path of an existing file")
        if any(c in lib for c in " :"):
            raise ValueError("cannot contain spaces or colons (LD_PRELOAD separators)")
        return lib

    @property
    def episode_steps(self) -> int:
        """Control steps per episode, ``ceil(episode_seconds / delta_time)``
        (docs/environments.md, "ATSC: control step")."""
        return -(-self.episode_seconds // self.delta_time)


def check_sumo_memory(cfg: ATSCConfig, num_envs: int, device: object = None) -> None:
    """Refuse, before any SUMO starts, ``num_envs`` copies that cannot fit in this machine's
    memory at :data:`SUMO_COPY_BYTES` each (SUMO runs on the host whatever ``device`` says).

    Raises:
        ConfigError: naming ``num_envs`` and the bytes needed.
    """
    check_memory(num_envs * SUMO_COPY_BYTES,
                 f"num_envs={num_envs} SUMO copies of {cfg.scenario} (at least "
                 f"{SUMO_COPY_BYTES // 2**20} MiB each)")
