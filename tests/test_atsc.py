"""ATSC Grid and Monaco (docs/environments.md, "ATSC", "ATSC Grid", "ATSC Monaco")."""

from __future__ import annotations

import os
import signal
import time

import numpy as np
import pytest

from netmarl.config import ConfigError
from netmarl.envs import make
from netmarl.envs.atsc import monaco
from netmarl.envs.atsc.config import ATSCConfig
from netmarl.envs.atsc.controllers import FixedTimeController, GreedyController
from netmarl.envs.atsc.grid import (
    GRID_PHASES,
    GridGeometry,
    build_grid_network,
    grid_flow_table,
    sumo_version,
)
from netmarl.envs.atsc.layout import monaco_layout
from netmarl.envs.atsc.netfile import read_net
from netmarl.envs.atsc.signals import transition_state
from netmarl.envs.atsc.workers import WorkerError, _has_fixed_addresses, _maps_file, worker_environ

MONACO_IDS = sorted(monaco.NODE_PHASE_KEY)
MONACO_LINKS = [14, 12, 6, 3, 6, 12, 5, 12, 6, 18, 6, 2, 12, 6, 4, 12, 6, 9, 14, 6, 3, 12, 12, 11,
                12, 12, 22, 9]
MONACO_N_A = [6, 4, 2, 2, 2, 4, 2, 4, 2, 5, 2, 2, 4, 2, 2, 4, 2, 3, 6, 3, 2, 4, 4, 4, 4, 4, 6, 3]
MONACO_IA2C_NS = [48, 54, 30, 3, 24, 58, 11, 41, 26, 35, 49, 2, 46, 6, 13, 38, 11, 23, 35, 36, 24,
                  12, 42, 46, 42, 71, 58, 31]
GRID_IA2C_NS = [36, 48, 48, 48, 36, 48, 60, 60, 60, 48, 48, 60, 60, 60, 48, 48, 60, 60, 60, 48, 36,
                48, 48, 48, 36]


@pytest.fixture(scope="module")
def cache(tmp_path_factory):
    return str(tmp_path_factory.mktemp("atsc-cache"))


def grid(cache, **kw):
    kw.setdefault("episode_seconds", 300)
    return make("atsc_grid", cache_dir=cache, **kw)


def monaco_env(**kw):
    kw.setdefault("episode_seconds", 300)
    return make("atsc_monaco", **kw)


def cycle_actions(env, t):
    """The naive cycle for one copy, ``(t // 6) mod n_a`` (docs/environments.md,
    "ATSC: sanity numbers")."""
    return ((t // 6) % np.asarray(env.spec.action_sizes))[None, :]


def run(env, steps, policy="cycle", seed=10000):
    """Roll ``steps`` control steps; returns stacked obs [T, B, N, S] and rewards [T, B, N]."""
    obs = [env.reset(seed=seed)]
    rewards = []
    rng = np.random.default_rng(0)
    for t in range(steps):
        if policy == "cycle":
            a = np.repeat(cycle_actions(env, t), env.num_envs, axis=0)
        else:
            sizes = np.asarray(env.spec.action_sizes)
            a = rng.integers(0, sizes, (env.num_envs, env.spec.n_agents))
        o, r, _, _ = env.step(a)
        obs.append(o)
        rewards.append(r)
    return np.stack(obs), np.stack(rewards)


# ---------------------------------------------------------------------- pure logic
@pytest.mark.parametrize("prev, new, expected", [
    ("GGgrrrGGgrrr", "GGgrrrGGgrrr", "GGgrrrGGgrrr"),  # same phase: no yellow
    ("GGgrrrGGgrrr", "rrrGrGrrrGrG", "yyyrrryyyrrr"),
    ("rrrGrGrrrGrG", "rrrGGrrrrGGr", "rrrGryrrrGry"),
    ("rrrGGrrrrGGr", "rrrGGGrrrrrr", "rrrGGrrrryyr"),
    ("rrrrrrrrrGGG", "rrrGGGrrrrrr", "rrrrrrrrryyy"),
    ("rrGrrrrrGrrr", "GGgrrrGGgrrr", "GGgrrrGGgrrr"),  # no green -> red link: no yellow at all
    ("Gg", "rG", "yG"),
])
def test_transition_strings(prev, new, expected):
    assert transition_state(prev, new) == expected
    assert transition_state(None, new) == new


def test_grid_flow_table_matches_reference():
    flows = grid_flow_table(GridGeometry(), 1100, 925)
    by_slot = {}
    for _fid, src, dst, begin, _end, rate in flows:
        by_slot.setdefault(begin // 300, []).append((src, dst, rate))
    f1 = [by_slot[s][0][2] for s in range(7)]
    assert f1 == [264, 461, 594, 660, 495, 330, 165]
    assert [r for _, _, r in by_slot[0]] == [264] * 3 + [440] * 3
    f3 = [next(r for src, _, r in by_slot[s] if src == "np2_nt2") for s in range(3, 10)]
    assert f3 == [166, 444, 499, 555, 444, 333, 111]
    f4 = [next(r for src, _, r in by_slot[s] if src == "np6_nt5") for s in range(3, 10)]
    assert f4 == [277, 740, 832, 925, 740, 555, 185]
    ods = {(s, d) for _, s, d, *_ in flows}
    assert ("np12_nt24", "nt2_np2") in ods and ("np16_nt21", "nt5_np6") in ods
    assert ("np10_nt25", "nt21_np16") in ods and len(ods) == 12
    assert abs(sum(r for *_, r in flows) * 300 / 3600 - 3681) < 1


def test_monaco_flows_match_reference():
    flows = monaco.monaco_flow_table(325)
    assert len(flows) == 88
    per_slot = [sum(1 for f in flows if f[4] == 300 * s) for s in range(11)]
    assert per_slot == [2, 4, 8, 10, 12, 16, 12, 10, 8, 4, 2]


def test_extended_lanes_duplicate_key_later_wins():
    assert monaco.EXTENDED_LANES[("9431", "10099#3_1")] == ("10099#1_1", "10099#2_1", "gneE14_0")
    assert len(monaco.EXTENDED_LANES) == len(monaco.EXTENDED_LANES_RAW) - 1 == 31


# ---------------------------------------------------------------------- network layouts
def test_grid_network_layout(cache):
    folder = build_grid_network(GridGeometry(), cache, 86400.0)
    facts = read_net(folder / "exp.net.xml")
    assert sorted(facts.tl_links, key=lambda s: int(s[2:])) == [f"nt{k}" for k in range(1, 26)]
    assert all(len(v) == 12 for v in facts.tl_links.values())
    n, e, s, w = "nt12_nt7", "nt8_nt7", "nt2_nt7", "nt6_nt7"
    assert facts.tl_links["nt7"] == (f"{n}_0",) * 3 + (f"{e}_0",) * 2 + (f"{e}_1",) + \
        (f"{s}_0",) * 3 + (f"{w}_0",) * 2 + (f"{w}_1",)
    assert facts.tl_links["nt1"][6] == "np1_nt1_0" and facts.tl_links["nt1"][11] == "np20_nt1_1"
    assert facts.lane_length["nt7_nt12_0"] == pytest.approx(179.2, abs=1.0)  # netconvert 1.28
    assert facts.lane_length["nt7_nt8_0"] == pytest.approx(185.6, abs=1.0)
    assert (folder / "exp.add.xml").read_text().count("<laneAreaDetector") == 150
    mtime = (folder / "exp.net.xml").stat().st_mtime
    assert build_grid_network(GridGeometry(), cache, 86400.0) == folder  # cached, not rebuilt
    assert (folder / "exp.net.xml").stat().st_mtime == mtime


def test_grid_spec_graph_and_sizes(cache):
    with grid(cache) as env:
        assert env.spec.agent_ids == tuple(f"nt{k}" for k in range(1, 26))
        assert env.spec.obs_sizes == (12,) * 25 and env.spec.action_sizes == (5,) * 25
        assert env.spec.episode_steps == 60 and env.spec.obs_high == 2.0
        g = env.graph
        ids = g.agent_ids
        assert [ids[j] for j in g.listed_neighbors[0]] == ["nt6", "nt2"]
        assert [ids[j] for j in g.listed_neighbors[6]] == ["nt12", "nt8", "nt2", "nt6"]
        assert [12 * (1 + len(r)) for r in g.listed_neighbors] == GRID_IA2C_NS
        assert g.distances.max() == 8 and g.distances[0, 24] == 8
        assert len(env.layout.phases[0]) == 5 and env.layout.phases[0] == GRID_PHASES


def test_monaco_layout_matches_reference():
    lay = monaco_layout(read_net(monaco.default_net_file()), dedupe=False)
    assert lay.agent_ids == tuple(MONACO_IDS)
    assert list(lay.obs_sizes) == MONACO_LINKS
    assert list(lay.action_sizes) == MONACO_N_A
    # capacities of docs/environments.md, "ATSC Monaco: extended lanes" (wave weight = 1 / cap)
    i = MONACO_IDS.index("9431")
    caps = 1.0 / lay.wave_weight[:, i, :6].max(axis=0)
    assert caps == pytest.approx([10.005, 10.005, 3.425, 3.425, 16.089, 16.089], abs=1e-3)
    j = MONACO_IDS.index("9429")
    assert lay.links[j][9] == "10064#3_1" and 1 / lay.wave_weight[:, j, 9].max() == \
        pytest.approx(17.355, abs=1e-3)


def test_monaco_graph_and_distances():
    with monaco_env() as env:
        g = env.graph
        assert g.agent_ids == tuple(MONACO_IDS)
        assert [MONACO_LINKS[i] + sum(MONACO_LINKS[j] for j in row)
                for i, row in enumerate(g.listed_neighbors)] == MONACO_IA2C_NS
        d = g.distances
        for node in ("8996", "9433", "9480", "cluster_8751_9630"):
            row = d[MONACO_IDS.index(node)]
            assert (row == -1).sum() == 27 and row[MONACO_IDS.index(node)] == 0
        assert d.max() == 8 and not g.is_symmetric
        assert env.spec.obs_dim == 22 and env.spec.n_actions == 6 and env.spec.obs_high == np.inf


def test_live_sumo_layout_equals_parsed(cache):
    """getControlledLanes of a running SUMO equals the layout parsed from the net file."""
    for env in (grid(cache, in_process=True), monaco_env(in_process=True)):
        with env:
            env.reset(seed=1)
            api = env._copies.copies[0].handle.api
            for node, links in zip(env.layout.agent_ids, env.layout.links):
                assert tuple(api.trafficlight.getControlledLanes(node)) == links
            if env.spec.name == "atsc_grid":
                logic = api.trafficlight.getAllProgramLogics("nt1")[0]
                assert len(logic.phases) == 6


def test_dedupe_lanes_halves_grid_state(cache):
    with grid(cache, dedupe_lanes=True) as env:
        assert env.spec.obs_sizes == (6,) * 25
        _, rew = run(env, 30)
    with grid(cache) as env:
        obs_full, rew_full = run(env, 30)
    assert rew.sum() > rew_full.sum()  # repeated lanes weigh the faithful reward up
    assert obs_full[:, 0, 0, 0].tolist() == obs_full[:, 0, 0, 1].tolist()  # N0 repeated


# ---------------------------------------------------------------------- episodes
def test_first_obs_zero_and_short_episode(cache):
    with grid(cache, episode_seconds=100, autoreset=False) as env:
        obs = env.reset(seed=5)
        assert obs.shape == (1, 25, 12) and obs.dtype == np.float32 and not obs.any()
        for t in range(20):
            obs, rew, done, info = env.step(cycle_actions(env, t))
            assert rew.dtype == np.float32 and (rew <= 0).all()
            assert (obs >= 0).all() and (obs <= 2).all()
        assert done.all() and info["step"][0] == 20 and obs.any()
        assert env.metrics()["sim_time"][0] == 100.0
        with pytest.raises(Exception, match="done"):
            env.step(cycle_actions(env, 0))


@pytest.mark.parametrize("in_process", [False, True])
def test_sumo_stepping_time_is_counted_where_sumo_runs(cache, in_process):
    """``sumo_step_wall_s`` grows with every step, in the worker as in this process, and stays
    below the wall time of the steps that contain it."""
    with grid(cache, episode_seconds=300, in_process=in_process, autoreset=False) as env:
        env.reset(seed=5)
        start = env.metrics()["sumo_step_wall_s"][0]
        t0 = time.perf_counter()
        counted = []
        for t in range(30):
            env.step(cycle_actions(env, t))
            counted.append(env.metrics()["sumo_step_wall_s"][0])
        wall = time.perf_counter() - t0
    steps = np.diff([start] + counted)
    assert (steps > 0).all() and counted[-1] - start < wall


@pytest.mark.parametrize("scenario", ["atsc_grid", "atsc_monaco"])
def test_libsumo_and_traci_identical(cache, scenario):
    kw = {"cache_dir": cache} if scenario == "atsc_grid" else {}
    results = []
    for backend in ("libsumo", "traci"):
        with make(scenario, backend=backend, traci_listen_all=True, episode_seconds=300,
                  **kw) as env:
            results.append(run(env, 60, policy="random", seed=77))
    np.testing.assert_array_equal(results[0][0], results[1][0])
    np.testing.assert_array_equal(results[0][1], results[1][1])
    assert results[0][1].sum() < 0


def test_workers_equal_single_runs_and_autoreset(cache):
    with grid(cache, num_envs=2, episode_seconds=100) as env:
        assert env._copies.__class__.__name__ == "WorkerPool"
        obs2, rew2 = run(env, 20, seed=40)
        # autoreset: the 20th step ended both episodes; copies continue with seeds s + B
        assert env.episode_seeds.tolist() == [42, 43] and not obs2[-1].any()
    for b, seed in enumerate((40, 41)):
        with grid(cache, episode_seconds=100) as env:
            obs1, rew1 = run(env, 20, seed=seed)
        np.testing.assert_array_equal(rew1[:, 0], rew2[:, b])
        np.testing.assert_array_equal(obs1[:-1, 0], obs2[:-1, b])


@pytest.mark.parametrize("backend", ["libsumo", "traci"])
def test_default_b1_runs_in_a_worker_without_address_randomisation(cache, backend):
    """SUMO goes to a worker process at B = 1 too, without address randomisation (which its
    TraCI server inherits): reproducibility, see the heap test below."""
    with grid(cache, episode_seconds=50, backend=backend, traci_listen_all=True) as env:
        assert env._copies.__class__.__name__ == "WorkerPool"
        assert env._copies.pids[0] != os.getpid()
        assert _has_fixed_addresses(env._copies.pids[0])
    with grid(cache, episode_seconds=50, backend=backend, traci_listen_all=True,
              in_process=True) as env:
        assert env._copies.__class__.__name__ == "LocalCopies"


def test_in_process_with_several_copies_is_refused_before_any_folder(cache, tmp_path):
    with pytest.raises(ValueError, match="in_process=True supports num_envs=1 only"):
        grid(cache, num_envs=2, in_process=True, work_dir=str(tmp_path))
    assert list(tmp_path.iterdir()) == []


JEMALLOC = "/usr/lib/x86_64-linux-gnu/libjemalloc.so.2"


def _preload_stand_in() -> str | None:
    """A shared library that SUMO's worker does not load by itself: jemalloc where Debian's
    ``libjemalloc2`` is installed, else torch's bundled OpenMP runtime (plain C)."""
    import torch

    for lib in (JEMALLOC, os.path.join(os.path.dirname(torch.__file__), "lib", "libgomp.so.1")):
        if os.path.isfile(lib):
            return lib
    return None


@pytest.mark.parametrize("bad, message", [
    ("libjemalloc.so.2", "absolute path of an existing file"),
    ("/nonexistent/libjemalloc.so.2", "absolute path of an existing file"),
    ("/usr/lib/a.so /usr/lib/b.so", "absolute path of an existing file"),
])
def test_sumo_preload_must_name_an_existing_file(bad, message):
    with pytest.raises(ValueError, match=message):
        ATSCConfig(sumo_preload=bad)


def test_sumo_preload_with_an_ld_preload_separator_is_refused(tmp_path):
    lib = tmp_path / "a:b.so"
    lib.write_bytes(b"")
    with pytest.raises(ValueError, match="cannot contain spaces or colons"):
        ATSCConfig(sumo_preload=str(lib))


def test_sumo_preload_is_refused_in_process(tmp_path):
    lib = tmp_path / "lib.so"
    lib.write_bytes(b"")
    with pytest.raises(ValueError, match="with in_process=True start this process under"):
        ATSCConfig(sumo_preload=str(lib), in_process=True)


def test_worker_environ_adds_the_preload_to_an_inherited_one():
    parent = {"LD_PRELOAD": "/a/liba.so", "PYTHONPATH": "/p"}
    env = worker_environ(parent, "/b/libb.so")
    assert env["LD_PRELOAD"] == "/a/liba.so:/b/libb.so"
    assert env["PYTHONPATH"].endswith(os.pathsep + "/p") and parent["LD_PRELOAD"] == "/a/liba.so"
    assert "LD_PRELOAD" not in worker_environ({}, None)
    assert worker_environ({}, "/b/libb.so")["LD_PRELOAD"] == "/b/libb.so"


def test_worker_that_did_not_load_the_preload_raises(cache, tmp_path):
    """ld.so skips a file it cannot preload with a message only; the pool must not go on
    silently with another allocator than the config names."""
    fake = tmp_path / "notalib.so"
    fake.write_text("not a shared library\n")
    folders = tmp_path / "work"
    folders.mkdir()
    with pytest.raises(WorkerError, match="did not load sumo_preload"):
        grid(cache, sumo_preload=str(fake), work_dir=str(folders))
    assert list(folders.iterdir()) == []


@pytest.mark.parametrize("backend", ["libsumo", "traci"])
def test_sumo_preload_is_loaded_into_the_worker(cache, backend):
    lib = _preload_stand_in()
    if lib is None:
        pytest.skip("neither jemalloc nor torch's libgomp.so.1 found")
    with grid(cache, sumo_preload=lib, backend=backend, traci_listen_all=True,
              episode_seconds=60) as env:
        obs, _ = run(env, 12)
        assert _maps_file(env._copies.pids[0], lib)
    assert obs.shape[:2] == (13, 1) and np.isfinite(obs).all()


def _monaco_two_episodes(churn: bool) -> np.ndarray:
    """Obs [2 * 720, N, S] of two chained Monaco episodes under fixed random actions; with
    ``churn``, this process allocates and frees buffers of random sizes around every step."""
    rng, heap_rng, kept, obs = np.random.default_rng(0), np.random.default_rng(1), [], []
    with make("atsc_monaco") as env:
        sizes = np.asarray(env.spec.action_sizes)
        env.reset(seed=100)
        for _ in range(2 * env.spec.episode_steps):
            if churn:
                count = int(heap_rng.integers(1, 50))
                kept.append([bytearray(int(n)) for n in heap_rng.integers(1, 5000, count)])
                if len(kept) > 20:
                    kept.pop(int(heap_rng.integers(0, len(kept))))
            obs.append(env.step(rng.integers(0, sizes, (1, env.spec.n_agents)))[0][0])
    return np.stack(obs)


@pytest.mark.slow
def test_monaco_trajectory_does_not_depend_on_this_process_heap():
    """Same seed, same actions, a different heap history here: the same trajectory.

    SUMO's results depend on the addresses its objects get; with libsumo in this process
    (``in_process=True``) the two runs part in the second episode (seen at step 1064 of 1440
    on this machine), and so did two workers with address randomisation on. The default
    worker keeps SUMO's heap to itself and starts without address randomisation."""
    np.testing.assert_array_equal(_monaco_two_episodes(churn=False),
                                  _monaco_two_episodes(churn=True))


def test_records_in_test_mode(cache):
    with grid(cache, mode="test", record_metrics=True, episode_seconds=300,
              autoreset=False) as env:
        run(env, 60)
        rec = env.pop_records()
        assert env.pop_records() == {"traffic": [], "trips": []}
    traffic, trips = rec["traffic"], rec["trips"]
    assert [r["time_sec"] for r in traffic] == list(range(1, 301))
    assert {r["copy"] for r in traffic} == {0} and {r["episode_seed"] for r in traffic} == {10000}
    last = traffic[-1]
    assert 50 < last["number_total_car"] < 400 and 0 <= last["avg_speed_mps"] < 20
    assert 0 < np.mean([r["avg_queue"] for r in traffic]) < 10
    assert 150 < sum(r["number_departed_car"] for r in traffic) <= 177  # 2112 veh/h
    assert len(trips) == sum(r["number_arrived_car"] for r in traffic) > 0
    assert set(trips[0]) == {"copy", "episode_seed", "id", "depart_sec", "arrival_sec",
                             "duration_sec", "wait_step", "wait_sec"}
    assert all(t["arrival_sec"] - t["depart_sec"] == pytest.approx(t["duration_sec"])
               for t in trips)
    with pytest.raises(ValueError, match="mode='test'"):
        grid(cache, record_metrics=True)


def test_monaco_fixed_time_metrics_and_determinism():
    runs = []
    for _ in range(2):
        with monaco_env(mode="test", record_metrics=True, autoreset=False) as env:
            ctrl = FixedTimeController(env)
            obs = env.reset(seed=3)
            for _ in range(60):
                a = ctrl.act(obs)
                assert (a < np.asarray(env.spec.action_sizes)).all()
                obs, _, _, _ = env.step(a)
            runs.append(env.pop_records())
    assert runs[0] == runs[1]
    traffic = runs[0]["traffic"]
    assert len(traffic) == 300 and traffic[-1]["number_total_car"] > 10
    assert 0 <= np.mean([r["avg_wait_sec"] for r in traffic]) < 300


# ---------------------------------------------------------------------- controllers
def test_controllers_valid_and_greedy_beats_random(cache):
    with grid(cache, episode_seconds=500) as env:
        greedy, fixed = GreedyController(env), FixedTimeController(env, green_steps=[2, 1, 3, 1, 1])
        totals = {}
        for name in ("greedy", "random"):
            obs = env.reset(seed=9)
            rng, total = np.random.default_rng(1), 0.0
            for _ in range(100):
                a = greedy.act(obs) if name == "greedy" else rng.integers(0, 5, (1, 25))
                assert a.shape == (1, 25) and a.dtype == np.int64
                obs, rew, _, _ = env.step(a)
                total += rew.sum()
            totals[name] = total
        assert totals["greedy"] > totals["random"]
        assert fixed.act(obs).shape == (1, 25)
    # fixed-time phase sequence with per-phase durations [2, 1, 3, 1, 1]
    seq = [(t % 8 >= fixed.ends[0]).sum() for t in range(8)]
    assert seq == [0, 0, 1, 2, 2, 2, 3, 4]


def test_greedy_picks_max_wave_phase_monaco():
    with monaco_env() as env:
        greedy = GreedyController(env)
        obs = np.zeros((2, 28, 22), dtype=np.float32)
        i = MONACO_IDS.index("9433")  # phases Gg, rG
        obs[1, i, 1] = 1.0  # only link 1 is loaded: green in both phases -> tie -> phase 0
        obs[0, i, 0] = 1.0  # link 0 green only in phase 0
        a = greedy.act(obs)
        assert a[0, i] == 0 and a[1, i] == 0 and (a < np.asarray(env.spec.action_sizes)).all()
        obs[1, i, 0] = 0.0
        j = MONACO_IDS.index("9713")  # 3.0: link 2 green in phases 1 and ... pick phase 2 load
        obs[1, j, 3:6] = 1.0  # links 3-5 green only in phase 2 (rrrGGGGrr)
        assert greedy.act(obs)[1, j] == 2


# ---------------------------------------------------------------------- errors and API
def test_bad_input_is_one_line(tmp_path):
    with pytest.raises(FileNotFoundError, match="not found"):
        make("atsc_monaco", net_file=str(tmp_path / "missing.net.xml"))
    bad = tmp_path / "bad.net.xml"
    bad.write_text("<net><edge")
    with pytest.raises(ValueError, match="not a valid SUMO network"):
        make("atsc_monaco", net_file=str(bad))
    with pytest.raises(ConfigError, match="unknown key 'episode_len'"):
        make("atsc_grid", episode_len=10)
    with pytest.raises(ConfigError, match="gui"):
        make("atsc_grid", gui=True)


def _alive(pid):
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    try:  # a zombie is not alive
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().split(")")[-1].split()[0] != "Z"
    except OSError:
        return False


def test_killed_worker_gives_clear_error_and_no_leftovers(cache):
    env = grid(cache, num_envs=2, worker_timeout=30)
    env.reset(seed=21)
    env.step(np.zeros((2, 25), dtype=int))
    pids = env._copies.pids
    os.kill(pids[1], signal.SIGKILL)
    with pytest.raises(WorkerError, match=r"worker 1 \(episode seed 22\).*died"):
        env.step(np.zeros((2, 25), dtype=int))
    env.close()
    time.sleep(0.2)
    assert not any(_alive(p) for p in pids)
    assert not os.path.exists(env._folder)  # the killed worker's files are gone too


def test_grid_size_parameter(cache):
    with grid(cache, n_rows=3, n_cols=4, episode_seconds=100) as env:
        assert env.spec.n_agents == 12 and env.graph.distances.max() == 5
        _, rew = run(env, 20)
        assert rew.sum() <= 0


# ---------------------------------------- sanity (docs/environments.md, "ATSC: sanity numbers")
SANITY = {  # docs/environments.md, "ATSC: sanity numbers": seed 10000, reference code, SUMO 1.28.0
    "atsc_grid": dict(reward=-704.16, avg_queue=4.33, avg_speed=1.81, avg_wait=48.8,
                      departed=3001, arrived=2162, trip_wait=444),
    "atsc_monaco": dict(reward=-514.80, avg_queue=2.63, avg_speed=1.38, avg_wait=110,
                        departed=1617, arrived=781, trip_wait=453),
}


@pytest.mark.slow
@pytest.mark.parametrize("scenario", ["atsc_grid", "atsc_monaco"])
def test_full_episode_sanity_numbers(cache, scenario):
    """Naive 30 s cycle, seed 10000, 720 recorded steps, against the reference's numbers
    (docs/environments.md, "ATSC: sanity numbers").

    With SUMO 1.28 (the version they were measured with) the numbers agree to their printed digits;
    other SUMO versions change the traffic, so there only a loose 15 % band is asserted.
    """
    kw = {"cache_dir": cache} if scenario == "atsc_grid" else {}
    with make(scenario, mode="test", record_metrics=True, episode_seconds=3600,
              autoreset=False, **kw) as env:
        _, rew = run(env, 720)
        rec = env.pop_records()
    traffic, trips = rec["traffic"], rec["trips"]
    got = dict(reward=rew.sum(axis=(1, 2)).mean(),
               avg_queue=np.mean([r["avg_queue"] for r in traffic]),
               avg_speed=np.mean([r["avg_speed_mps"] for r in traffic]),
               avg_wait=np.mean([r["avg_wait_sec"] for r in traffic]),
               departed=sum(r["number_departed_car"] for r in traffic),
               arrived=sum(r["number_arrived_car"] for r in traffic),
               trip_wait=np.mean([t["wait_sec"] for t in trips]))
    exact = sumo_version().startswith("1.28.")
    for key, want in SANITY[scenario].items():
        tol = (0.006 * abs(want) + 0.01) if exact else 0.15 * abs(want)
        assert abs(got[key] - want) <= tol, (key, got[key], want)
    assert len(trips) == got["arrived"]


def test_wave_wait_state(cache):
    with grid(cache, state="wave_wait", episode_seconds=200) as env:
        assert env.spec.obs_sizes == (24,) * 25 and env.spec.obs_high == np.inf
        obs, rew = run(env, 40)
        greedy = GreedyController(env)
        assert greedy.act(obs[-1]).shape == (1, 25)
    with grid(cache, episode_seconds=200) as env:
        obs_w, rew_w = run(env, 40)
    np.testing.assert_array_equal(obs[:, :, :, :12], obs_w)  # wave part unchanged
    np.testing.assert_array_equal(rew, rew_w)
    wait = obs[:, 0, :, 12:]
    assert wait.max() > 0 and (wait >= 0).all()
    # N0 is repeated three times in the link layout, so its wait is too
    assert (wait[:, :, 0] == wait[:, :, 1]).all()
    with monaco_env(state="wave_wait", episode_seconds=200) as env:
        obs_m, _ = run(env, 40)
        n = env.layout.obs_sizes[3]  # 8996: 3 links
        assert env.spec.obs_sizes[3] == 2 * n and not obs_m[:, 0, 3, 2 * n:].any()


@pytest.mark.parametrize("scenario", ["atsc_grid", "atsc_monaco"])
@pytest.mark.parametrize("algo", ["neurcomm", "imagcomm"])
def test_training_update(cache, scenario, algo):
    """One NeurComm / ImagComm update on each scenario (Monaco: padded heterogeneous agents)."""
    from netmarl.runconfig import resolve_config
    from netmarl.train import Trainer

    env_kw = {"env.episode_seconds": 100}
    if scenario == "atsc_grid":
        env_kw["env.cache_dir"] = cache
    cfg = resolve_config(scenario, algo, {**env_kw, "a2c.batch_size": 20, "total_steps": 20})
    trainer = Trainer(cfg)
    try:
        before = [p.detach().clone() for p in trainer.policy.parameters()]
        rows = trainer.iteration()
        assert len(rows) == 1 and rows[0]["episode_steps"] == 20
        assert np.isfinite(rows[0]["train_reward"]) and rows[0]["train_reward"] <= 0
        assert any(not (a == b.detach()).all() for a, b in zip(before, trainer.policy.parameters()))
    finally:
        trainer.close()


def test_workers_need_no_main_guard(cache, tmp_path):
    """B > 1 from a plain script (no ``if __name__ == "__main__"``) must not re-run the script."""
    import subprocess
    import sys

    script = tmp_path / "plain.py"
    script.write_text(
        "import numpy as np\n"
        "from netmarl.envs import make\n"
        f"env = make('atsc_grid', num_envs=2, episode_seconds=20, cache_dir={cache!r})\n"
        "env.reset(seed=1)\n"
        "print('RAN', env.step(np.zeros((2, 25), dtype=int))[1].shape)\n"
        "env.close()\n")
    out = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                         timeout=120)
    assert out.returncode == 0, out.stderr[-500:]
    assert out.stdout.count("RAN") == 1 and "(2, 25)" in out.stdout


def _children(pid):
    try:
        with open(f"/proc/{pid}/task/{pid}/children") as fh:
            return [int(x) for x in fh.read().split()]
    except OSError:
        return []


def test_killed_traci_sumo_names_worker_seed_and_sumo(cache):
    env = grid(cache, num_envs=2, backend="traci", traci_listen_all=True, worker_timeout=30)
    env.reset(seed=31)
    env.step(np.zeros((2, 25), dtype=int))
    workers = env._copies.pids
    sumos = _children(workers[0]) + _children(workers[1])
    assert len(sumos) == 2
    os.kill(sumos[0], signal.SIGKILL)
    with pytest.raises(WorkerError, match=r"worker 0 \(episode seed 31\) failed in step"):
        env.step(np.zeros((2, 25), dtype=int))
    env.close()
    time.sleep(0.2)
    assert not any(_alive(p) for p in workers + sumos)


def _shown_first_step(fix):
    """Strings sent in the first step of a Monaco episode with every node on its last phase."""
    with monaco_env(fix_reset_phase=fix, episode_seconds=50, in_process=True) as env:
        env.reset(seed=2)
        copy = env._copies.copies[0]
        tls = copy.handle.api.trafficlight
        start = [tls.getRedYellowGreenState(n) for n in env.layout.agent_ids]
        sent, show = [], copy._show
        copy._show = lambda strings: (sent.append(list(strings)), show(strings))[1]
        env.step(np.asarray(env.spec.action_sizes)[None, :] - 1)
        return start, sent[0], env.layout.phases


def test_fix_reset_phase_uses_sumo_start_state():
    start, faithful, phases = _shown_first_step(False)
    # reference: previous action 0 at reset (docs/environments.md, "ATSC: control step")
    assert faithful == [transition_state(p[0], p[-1]) for p in phases]
    _, fixed, _ = _shown_first_step(True)
    assert fixed == [transition_state(s, p[-1]) for s, p in zip(start, phases)]
    assert fixed != faithful


def test_speed_dev_readings():
    """speedDev unset = SUMO >= 1.0 default (0.1); 0.0 = the paper's SUMO 0.32 reading."""
    from netmarl.envs.atsc.grid import grid_routes_xml

    assert "speedDev" not in grid_routes_xml(GridGeometry(), 1100, 925, None)
    assert 'speedDev="0"' in grid_routes_xml(GridGeometry(), 1100, 925, 0.0)
    assert 'speedDev="0.1"' in monaco.monaco_routes_xml(325)


def test_concurrent_grid_builds_agree(tmp_path):
    """Racing builders (as parallel runs would) end with one complete cached network."""
    from concurrent.futures import ThreadPoolExecutor

    geo = GridGeometry(2, 2)
    with ThreadPoolExecutor(3) as pool:
        folders = list(pool.map(lambda _: build_grid_network(geo, tmp_path, 86400.0), range(3)))
    assert len(set(folders)) == 1 and (folders[0] / "exp.net.xml").exists()
    assert [p.name for p in tmp_path.iterdir()] == [folders[0].name]  # no leftover temp folders
    assert len(read_net(folders[0] / "exp.net.xml").tl_links) == 4


def test_garbage_collected_env_stops_its_workers(cache):
    import gc

    env = grid(cache, num_envs=2)
    env.reset(seed=3)
    pids = env._copies.pids
    del env
    gc.collect()
    time.sleep(0.3)
    assert not any(_alive(p) for p in pids)


def test_a_failed_traci_connect_kills_its_sumo_server(tmp_path, monkeypatch):
    """A connection error other than a refused port (here: a TraCI client whose signature does
    not match) is raised, and the server started for it does not outlive the start."""
    import subprocess
    import sys

    import traci.connection

    from netmarl.envs.atsc import sim

    started, real_popen = [], subprocess.Popen

    def popen(*args, **kwargs):
        started.append(real_popen(*args, **kwargs))
        return started[-1]

    def mismatched_client(*args):
        raise TypeError("Connection.__init__() takes 4 positional arguments but 7 were given")

    monkeypatch.setattr(sim.subprocess, "Popen", popen)
    monkeypatch.setattr(traci.connection, "Connection", mismatched_client)
    server = [sys.executable, "-c", "import time; time.sleep(60)"]  # stands in for sumo
    with pytest.raises(TypeError, match="positional arguments"):
        sim._start_traci(server, str(tmp_path / "err.log"))
    assert len(started) == 1 and started[0].poll() is not None


def listening_addresses(pid: int) -> list[str]:
    """``ADDRESS:PORT`` (hex, as the kernel writes them) of every TCP socket of process
    ``pid`` in the LISTEN state, read from ``/proc/net/tcp`` and ``tcp6``."""
    import re

    inodes = set()
    for fd in os.listdir(f"/proc/{pid}/fd"):
        with_target = re.fullmatch(r"socket:\[(\d+)\]", os.readlink(f"/proc/{pid}/fd/{fd}"))
        if with_target:
            inodes.add(with_target.group(1))
    found = []
    for table in ("/proc/net/tcp", "/proc/net/tcp6"):
        for line in open(table).read().splitlines()[1:]:
            fields = line.split()
            if fields[3] == "0A" and fields[9] in inodes:  # 0A: TCP_LISTEN
                found.append(fields[1])
    return found


def test_traci_needs_the_open_port_accepted_and_listens_only_until_connected(tmp_path):
    """SUMO's TraCI server listens on every interface (0.0.0.0; SUMO has no option for the
    address), so backend='traci' is refused without env.traci_listen_all; once netmarl has
    connected, SUMO listens on nothing."""
    import subprocess

    from netmarl.envs.atsc import sim

    with pytest.raises(ValueError, match="traci_listen_all=true"):
        ATSCConfig(backend="traci")
    with pytest.raises(ValueError, match="traci_listen_all=true"):
        ATSCConfig(backend="traci", gui=True)
    assert ATSCConfig(backend="traci", traci_listen_all=True).traci_listen_all
    try:
        binary = sim.sumo_binary()
    except (ImportError, FileNotFoundError) as err:
        pytest.skip(f"SUMO is not installed: {err}")
    net = [binary, "-n", str(monaco.default_net_file()), "--no-step-log", "true"]
    from sumolib.miscutils import getFreeSocketPort

    port = getFreeSocketPort()
    server = subprocess.Popen(net + ["--remote-port", str(port)], stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)
    try:
        want = f"00000000:{port:04X}"  # 0.0.0.0, every interface
        deadline = time.monotonic() + 30
        while want not in listening_addresses(server.pid) and time.monotonic() < deadline:
            time.sleep(0.02)
        assert listening_addresses(server.pid) == [want]
    finally:
        server.kill()
        server.wait()
    connection = sim._start_traci(net, str(tmp_path / "err.log"))
    try:  # SUMO closes its listening socket once it has accepted netmarl's connection
        deadline = time.monotonic() + 10
        while listening_addresses(connection._process.pid) and time.monotonic() < deadline:
            time.sleep(0.02)
        assert listening_addresses(connection._process.pid) == []
    finally:
        connection.close()


def test_an_evaluation_keeps_the_trained_spaces_and_graph(cache):
    from netmarl.evaluate import check_same_spaces
    from netmarl.runconfig import resolve_config

    cfg = resolve_config("atsc_grid", "ia2c", {"env.n_rows": 2, "env.n_cols": 2,
                                              "env.episode_seconds": 50, "env.cache_dir": cache})
    assert check_same_spaces(cfg, {"peak_flow1": 2000})["peak_flow1"] == 2000  # demand: kept
    with pytest.raises(ValueError, match="env.state=wave_wait changes the run's observation "
                       "sizes: a trained policy"):
        check_same_spaces(cfg, {"state": "wave_wait"})
