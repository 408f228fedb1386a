"""Small scenario specs and graphs for algorithm tests (no simulator needed)."""

from __future__ import annotations

import subprocess
from pathlib import Path

from netmarl.envs.base import EnvSpec
from netmarl.graph import AgentGraph


def spec_for(graph: AgentGraph, obs_sizes=None, action_sizes=None) -> EnvSpec:
    n = graph.n_agents
    return EnvSpec(name="synthetic", agent_ids=graph.agent_ids,
                   obs_sizes=tuple(obs_sizes or [3] * n),
                   action_sizes=tuple(action_sizes or [3] * n),
                   control_interval=1.0, episode_steps=100, simulator="numpy")


def directed_graph() -> AgentGraph:
    """5 agents: a -> b -> c chain of listening, d listens to a, e isolated."""
    return AgentGraph(list("abcde"), {"a": ["b"], "b": ["c"], "d": ["a"], "c": []})


# ------------------------------------------------------------------ a tiny SUMO network
#: a 4-way signal ``A`` and a 3-way (T) signal ``B`` one road apart, an unsignalled junction
#: ``C`` on a road from ``B``
NODES = """<nodes>
  <node id="A" x="0" y="0" type="traffic_light"/>
  <node id="B" x="200" y="0" type="traffic_light"/>
  <node id="C" x="400" y="0" type="priority"/>
  <node id="W" x="-200" y="0" type="priority"/>
  <node id="N" x="0" y="200" type="priority"/>
  <node id="S" x="0" y="-200" type="priority"/>
  <node id="BN" x="200" y="200" type="priority"/>
  <node id="E" x="600" y="0" type="priority"/>
</nodes>
"""
ROADS = [("W", "A"), ("N", "A"), ("S", "A"), ("A", "B"), ("BN", "B"), ("B", "C"), ("C", "E")]
EDGES = "<edges>\n" + "".join(
    f'  <edge id="{a}{b}" from="{a}" to="{b}" numLanes="1" speed="13.9"/>\n'
    f'  <edge id="{b}{a}" from="{b}" to="{a}" numLanes="1" speed="13.9"/>\n'
    for a, b in ROADS) + "</edges>\n"
ROUTES = """<routes>
  <vType id="car" length="5" minGap="2.5"/>
  <flow id="we" type="car" begin="0" end="600" vehsPerHour="600" from="WA" to="CE"/>
  <flow id="nw" type="car" begin="0" end="600" vehsPerHour="300" from="NA" to="AW"/>
  <flow id="sb" type="car" begin="0" end="600" vehsPerHour="300" from="SA" to="BBN"/>
</routes>
"""


def tiny_network(folder: Path) -> tuple[str, str]:
    """Build the tiny network with SUMO's netconvert into ``folder``; ``(net, routes)``."""
    from netmarl.envs.atsc.grid import _netconvert_binary

    (folder / "t.nod.xml").write_text(NODES)
    (folder / "t.edg.xml").write_text(EDGES)
    subprocess.run([_netconvert_binary(), "--node-files", "t.nod.xml", "--edge-files",
                    "t.edg.xml", "--output-file", "t.net.xml", "--no-warnings", "true"],
                   cwd=folder, check=True, capture_output=True, timeout=120)
    (folder / "t.rou.xml").write_text(ROUTES)
    return str(folder / "t.net.xml"), str(folder / "t.rou.xml")
