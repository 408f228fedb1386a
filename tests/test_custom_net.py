"""Any SUMO network (``atsc_custom``), the RESCO maps and the max-pressure controller, on the
tiny network of :func:`tests.helpers.tiny_network` (built with netconvert in the test)."""

from __future__ import annotations

import importlib.util
import subprocess
from pathlib import Path

import numpy as np
import pytest

from netmarl.baselines import make_controller
from netmarl.config import ConfigError
from netmarl.envs import SCENARIOS, make
from netmarl.envs.atsc.custom import custom_layout, green_phases, resco_files, signal_neighbors
from netmarl.envs.atsc.grid import _netconvert_binary
from netmarl.envs.atsc.netfile import read_net
from netmarl.envs.atsc.signals import transition_state
from netmarl.envs.resco import RESCO_MAPS
from tests.helpers import EDGES, NODES, ROUTES, tiny_network


@pytest.fixture(scope="module")
def tiny(tmp_path_factory) -> tuple[str, str]:
    return tiny_network(tmp_path_factory.mktemp("tiny-net"))


def _make(tiny, **kw):
    net, routes = tiny
    return make("atsc_custom", net_file=net, route_files=[routes], episode_seconds=300,
                **kw)


def test_agents_phases_graph_and_padding(tiny):
    facts = read_net(tiny[0], any_network=True)
    assert sorted(facts.tl_links) == ["A", "B"]
    env = _make(tiny)
    try:
        spec = env.spec
        assert spec.agent_ids == ("A", "B")
        for n, tl in enumerate(spec.agent_ids):
            greens = green_phases(facts.tl_programs[tl])
            assert spec.extras["phases"][n] == greens and spec.action_sizes[n] == len(greens)
            assert all("y" not in g for g in greens)
        assert spec.obs_sizes[0] > spec.obs_sizes[1]  # 4-way A has more links than the T
        assert spec.obs_mask[1, spec.obs_sizes[1]:].sum() == 0  # B padded and masked
        # A and B share a road; C has no signal and is not an agent
        assert signal_neighbors(facts, ("A", "B")) == {"A": ["B"], "B": ["A"]}
        assert env.graph.distances[0, 1] == 1
        obs = env.reset(seed=3)
        total = 0.0
        for _ in range(60):
            obs, reward, done, info = env.step(np.zeros((1, 2), dtype=np.int64))
            total += info["global_reward"].sum()
        assert done.all() and total < 0  # 300 s = 60 steps; queues form on the red approaches
        assert obs.shape == (1, 2, spec.obs_dim) and np.isfinite(obs).all()
    finally:
        env.close()


def test_yellow_transitions_come_from_the_greens(tiny):
    facts = read_net(tiny[0], any_network=True)
    a, b = green_phases(facts.tl_programs["A"])[:2]
    yellow = transition_state(a, b)
    assert "y" in yellow and len(yellow) == len(a)


def test_user_neighbors_replace_the_derived_graph(tiny):
    env = _make(tiny, neighbors={"A": [], "B": []})
    try:
        assert (env.graph.distances[0, 1], env.graph.distances[1, 0]) == (-1, -1)
    finally:
        env.close()
    with pytest.raises(ValueError, match="'Q', not a traffic light"):
        _make(tiny, neighbors={"A": ["Q"]})


def test_max_pressure_serves_the_loaded_approach(tiny):
    env = _make(tiny)
    try:
        mp = make_controller("max_pressure", env)
        inflow, outflow = env.layout.pressure_weights()
        obs = np.zeros((1, 2, env.spec.obs_dim))
        a = 0
        lane_entries = [s for s in range(env.spec.obs_sizes[a])
                        if inflow[a, 1, s] > 0 and inflow[a, 0, s] == 0]
        obs[0, a, lane_entries] = 1.0  # vehicles only where phase 1 gives green
        assert mp.act(obs)[0, a] == 1
        assert outflow[0].sum() > 0  # A's links into B count B's entries downstream
    finally:
        env.close()


@pytest.mark.parametrize("override, message", [
    ({"net_file": "/no/such.net.xml"}, "SUMO network file not found"),
    ({"route_files": ["/no/such.rou.xml"]}, "route file not found"),
])
def test_missing_files_are_one_line(tiny, override, message):
    net, routes = tiny
    kw = {"net_file": net, "route_files": [routes], **override}
    with pytest.raises((FileNotFoundError, ValueError), match=message):
        make("atsc_custom", **kw)


def test_a_route_file_of_another_network_is_refused(tiny, tmp_path):
    other = tmp_path / "other.rou.xml"
    other.write_text('<routes><flow id="x" begin="0" end="9" number="2" from="XY" to="YZ"/>'
                     '</routes>')
    with pytest.raises(ValueError, match="drives on edge 'XY'.*another network"):
        make("atsc_custom", net_file=tiny[0], route_files=[str(other)])


def test_a_network_without_traffic_lights_is_refused(tmp_path):
    (tmp_path / "n.nod.xml").write_text(NODES.replace("traffic_light", "priority"))
    (tmp_path / "n.edg.xml").write_text(EDGES)
    subprocess.run([_netconvert_binary(), "--node-files", "n.nod.xml", "--edge-files",
                    "n.edg.xml", "--output-file", "n.net.xml", "--no-warnings", "true"],
                   cwd=tmp_path, check=True, capture_output=True, timeout=120)
    (tmp_path / "n.rou.xml").write_text(ROUTES)
    with pytest.raises(ValueError, match="not a SUMO network with traffic lights"):
        make("atsc_custom", net_file=str(tmp_path / "n.net.xml"),
             route_files=[str(tmp_path / "n.rou.xml")])


def test_custom_needs_its_files():
    with pytest.raises(ConfigError, match="atsc_custom needs env.net_file"):
        make("atsc_custom")


def test_the_registry_has_one_entry_per_resco_map():
    resco_entries = {name for name, e in SCENARIOS.items()
                     if e.family == "atsc" and "(RESCO" in e.description}
    assert resco_entries == set(RESCO_MAPS)
    assert SCENARIOS["atsc_cologne1"].agents == "1 intersection"
    assert SCENARIOS["atsc_ingolstadt21"].agents == "21 intersections"
    for name, m in RESCO_MAPS.items():
        assert SCENARIOS[name].description == m.description and m.key == name


@pytest.mark.skipif(importlib.util.find_spec("sumo_rl") is None,
                    reason="the RESCO maps come with sumo-rl: pip install 'netmarl[resco]'")
@pytest.mark.parametrize("name", list(RESCO_MAPS))
def test_a_resco_map_has_the_traffic_lights_its_table_says(name):
    net, routes = resco_files(name)
    assert Path(routes).name == RESCO_MAPS[name].route_file and Path(routes).is_file()
    layout = custom_layout(read_net(net, any_network=True), dedupe=False)
    assert layout.n_agents == RESCO_MAPS[name].agents


@pytest.mark.skipif(importlib.util.find_spec("sumo_rl") is None,
                    reason="the RESCO maps come with sumo-rl: pip install 'netmarl[resco]'")
def test_a_resco_map_loads_and_runs():
    env = make("atsc_cologne8", episode_seconds=60)
    try:
        assert env.spec.n_agents == 8 and env.config.begin_time == 25200
        assert Path(env.config.net_file).name == "cologne8.net.xml"
        assert (env.graph.distances >= 0).all()  # one connected network
        obs = env.reset(seed=1)
        greedy = make_controller("greedy", env)
        for _ in range(12):  # 60 s of 5 s steps
            obs, reward, done, info = env.step(greedy.act(obs))
        assert done.all() and np.isfinite(reward).all()
    finally:
        env.close()


@pytest.mark.parametrize("routes", [
    "<routes/>",
    '<routes><vType id="car"/><flow id="late" type="car" begin="400" end="600" '
    'vehsPerHour="600" from="WA" to="CE"/><trip id="t" depart="1:00:00" from="WA" to="CE"/>'
    "</routes>",
    None,  # the net file given as the route file
], ids=["empty", "after-the-episode", "net-file"])
def test_routes_without_a_departure_in_the_episode_are_refused(tiny, tmp_path, capsys, routes):
    net = tiny[0]
    path = net if routes is None else str(tmp_path / "r.rou.xml")
    if routes is not None:
        Path(path).write_text(routes)
    with pytest.raises(ValueError, match="no vehicle departs .* between 0 s and 300 s"):
        make("atsc_custom", net_file=net, route_files=[path], episode_seconds=300)
    env = make("atsc_custom", net_file=net, route_files=[path], episode_seconds=300,
               allow_empty_routes=True)
    env.close()
    err = capsys.readouterr().err
    assert err.count("netmarl: warning: no vehicle departs") == 1, err


def test_departures_inside_the_episode_are_counted(tiny):
    from netmarl.envs.atsc.custom import check_routes

    facts = read_net(tiny[0], any_network=True)
    assert check_routes((tiny[1],), facts, 0, 300) == 3  # the three flows of ROUTES
    assert check_routes((tiny[1],), facts, 600, 300, empty_ok=True) == 0  # flows end at 600


def test_controller_evaluations_are_filed_by_network(tiny, tmp_path, capsys):
    import json
    import shutil

    from netmarl.cli import main

    other = tmp_path / "other.net.xml"
    shutil.copy(tiny[0], other)
    for net in (tiny[0], str(other)):
        code = main(["evaluate", "--controller", "greedy", "--scenario", "atsc_custom",
                     "--root", str(tmp_path / "runs"), "--episodes", "1",
                     "--set", f"env.net_file={net}", "--set", f"env.route_files=[{tiny[1]}]",
                     "--set", "env.episode_seconds=60"])
        assert code == 0, capsys.readouterr().err
    folders = sorted(p.name for p in (tmp_path / "runs" / "atsc_custom").iterdir())
    assert folders == ["greedy__net=other", "greedy__net=t"]
    # the network is the scenario; the shorter episode is a condition of it
    summary = json.loads((tmp_path / "runs" / "atsc_custom" / "greedy__net=other" / "seed0" /
                          "conditions" / "episode_seconds=60" / "summary.json").read_text())
    assert summary["net_file"] == str(other.resolve())
    assert summary["route_files"] == [str(Path(tiny[1]).resolve())]


def test_route_files_takes_a_single_path_as_a_list_of_one(tiny, tmp_path, capsys):
    import json

    from netmarl.cli import main
    from netmarl.envs import env_config

    net, routes = tiny
    listed = env_config("atsc_custom", net_file=net, route_files=[routes]).route_files
    assert env_config("atsc_custom", net_file=net, route_files=routes).route_files == listed
    assert env_config("atsc_custom", net_file=net, route_files=Path(routes)).route_files == listed
    assert listed == (routes,)
    # the README's form: --set env.route_files=PATH, no brackets
    code = main(["evaluate", "--controller", "greedy", "--scenario", "atsc_custom",
                 "--root", str(tmp_path / "runs"), "--episodes", "1",
                 "--set", f"env.net_file={net}", "--set", f"env.route_files={routes}",
                 "--set", "env.episode_seconds=60"])
    assert code == 0, capsys.readouterr().err
    summary = json.loads((tmp_path / "runs" / "atsc_custom" / "greedy__net=t" / "seed0" /
                          "conditions" / "episode_seconds=60" / "summary.json").read_text())
    assert summary["route_files"] == [str(Path(routes).resolve())]
