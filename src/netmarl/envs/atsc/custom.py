"""ATSC on any SUMO network: agents, phases, graph and state layout read from the net file.

``atsc_custom`` (``env.net_file`` and ``env.route_files``) and the RESCO maps (``atsc_cologne8``,
``atsc_ingolstadt21``, ...) are built here from what the network itself says:

* **agents**: every traffic light (``tlLogic``) of the network, sorted by id;
* **actions**: the green phases of its first program, in program order, without repeats: a
  phase is green when it shows a ``G``/``g`` and no ``y``. The yellow shown when a node switches
  is derived from the two greens by the same rule as on the paper's networks (a link going from
  green to red shows ``y`` for ``yellow_time`` seconds; docs/environments.md, "ATSC: control
  step"), so the network's own yellow phases are not needed;
* **state** (as Monaco): one entry per signal link, the vehicles on its incoming lane over the
  lane's capacity (length / 7.5 m; where one signal index serves several lanes, their vehicles
  over their summed capacity); **reward**: minus the halting vehicles per link (its first
  lane), capped at 10; heterogeneous agents are padded and masked;
* **graph**: two traffic lights are neighbours when a road leads from a junction of one to a
  junction of the other, directly or through junctions without a signal (up to
  ``MAX_HOPS`` edges); both directions count, since queues spill back against the flow. A user
  may pass their own lists (``env.neighbors: {tl: [tl, ...]}``).

The RESCO benchmark maps (Ault and Sharon, NeurIPS 2021 Datasets and Benchmarks) come from the
``sumo-rl`` package's data (``pip install 'netmarl[resco]'``), with RESCO's simulated hour
(their table: :mod:`netmarl.envs.resco`).
"""

from __future__ import annotations

import os
import sys
import xml.etree.ElementTree as ET
from collections.abc import Mapping
from pathlib import Path

from netmarl.envs.atsc import monaco
from netmarl.envs.atsc.layout import Layout, _assemble
from netmarl.envs.atsc.netfile import NetFacts
from netmarl.envs.resco import RESCO_MAPS
from netmarl.graph import AgentGraph

__all__ = ["green_phases", "custom_layout", "signal_neighbors", "check_routes", "resco_files"]

#: edges followed from one signal through unsignalled junctions when looking for neighbours
MAX_HOPS = 6


def green_phases(program: tuple[str, ...]) -> tuple[str, ...]:
    """The distinct green phases of a program, in program order.

    Example:
        >>> green_phases(("GGrr", "yyrr", "rrGG", "rryy", "GGrr"))
        ('GGrr', 'rrGG')
    """
    out: dict[str, None] = {}
    for state in program:
        if "y" not in state.lower() and any(c in "Gg" for c in state):
            out.setdefault(state, None)
    return tuple(out)


def custom_layout(facts: NetFacts, dedupe: bool) -> Layout:
    """The layout of every traffic light of ``facts`` (see the module docstring).

    Raises:
        ValueError: a traffic light without a green phase, or whose phases do not match its
            number of links (one line naming it).
    """
    ids = sorted(facts.tl_links)
    phases = []
    for tl in ids:
        greens = green_phases(facts.tl_programs.get(tl, ()))
        if not greens:
            raise ValueError(f"traffic light {tl!r} has no green phase in its program")
        if any(len(g) != len(facts.tl_links[tl]) for g in greens):
            raise ValueError(f"traffic light {tl!r}: its phases have {len(greens[0])} "
                             f"characters, its links {len(facts.tl_links[tl])}")
        phases.append(greens)
    links = [facts.tl_links[tl] for tl in ids]
    # (agent, first lane) -> the further lanes its link signals
    shared: dict[tuple[int, str], tuple[str, ...]] = {}
    for n, tl in enumerate(ids):
        for k, extra in facts.tl_shared_lanes.get(tl, {}).items():
            shared[n, links[n][k]] = tuple(dict.fromkeys(shared.get((n, links[n][k]), ())
                                                         + extra))

    def lanes(n: int, lane: str) -> tuple[str, ...]:
        return (lane,) + shared.get((n, lane), ())

    def capacity(n: int, lane: str) -> float:
        return sum(facts.lane_length[x] for x in lanes(n, lane)) / monaco.VEHICLE_SPACING

    return _assemble(ids, phases, links, dedupe, wave_lanes=lanes,
                     wave_scale=capacity, wave_domain="lane", reward_domain="lane",
                     reward_cap=monaco.QUEUE_MAX,
                     out_links=[facts.tl_out_links.get(tl, ()) for tl in ids])


def signal_neighbors(facts: NetFacts, ids: tuple[str, ...]) -> dict[str, list[str]]:
    """Each traffic light's neighbours: the signals one road away (see the module docstring),
    symmetric, in id order."""
    controls: dict[str, str] = {}
    for tl in ids:
        for junction in facts.tl_junctions.get(tl, ()):
            controls.setdefault(junction, tl)
    out_edges: dict[str, list[str]] = {}
    for src, dst in facts.edges.values():
        out_edges.setdefault(src, []).append(dst)
    links: dict[str, set[str]] = {tl: set() for tl in ids}
    for tl in ids:
        frontier = set(facts.tl_junctions.get(tl, ()))
        seen = set(frontier)
        for _ in range(MAX_HOPS):
            nxt = set()
            for junction in frontier:
                for dst in out_edges.get(junction, ()):
                    other = controls.get(dst)
                    if other is not None and other != tl:
                        links[tl].add(other)
                        links[other].add(tl)
                    elif other is None and dst not in seen:
                        nxt.add(dst)
            seen |= nxt
            frontier = nxt
    return {tl: sorted(links[tl]) for tl in ids}


def custom_graph(facts: NetFacts, layout: Layout,
                 neighbors: Mapping[str, list[str]] | None) -> AgentGraph:
    """The agent graph: the user's lists if given (every id must be a traffic light of the
    network), else :func:`signal_neighbors`.

    Raises:
        ValueError: a list names an unknown traffic light (one line).
    """
    ids = layout.agent_ids
    if neighbors is None:
        return AgentGraph(list(ids), signal_neighbors(facts, ids))
    unknown = sorted({x for k, v in neighbors.items() for x in [k, *v]} - set(ids))
    if unknown:
        raise ValueError(f"env.neighbors names {unknown[0]!r}, not a traffic light of the "
                         f"network (traffic lights: {', '.join(ids[:8])}"
                         f"{', ...' if len(ids) > 8 else ''})")
    return AgentGraph(list(ids), {tl: list(neighbors.get(tl, [])) for tl in ids})


def check_routes(route_files: tuple[str, ...], facts: NetFacts, begin: float = 0.0,
                 seconds: float | None = None, empty_ok: bool = False) -> int:
    """Every route file exists and drives only on edges of the network, and (with
    ``seconds``) some vehicle departs inside the episode.

    Reads ``<route edges=...>`` and the ``from`` / ``to`` (and ``via``) edges of trips and
    flows; a route file naming an edge the network lacks is refused before SUMO starts. An
    episode without a departure (an empty ``<routes/>``, every departure after the episode's
    end, the net file given as a route file) would score the best possible reward, 0, so it
    is refused too, or with ``empty_ok`` only warned about on stderr.

    Args:
        route_files: the ``.rou.xml`` files.
        facts: the network they drive on.
        begin: the simulated second the episode starts at.
        seconds: the episode's length; None skips the departure check.
        empty_ok: warn about an episode without departures instead of refusing it.

    Returns:
        The vehicles and flows that depart inside the episode.

    Raises:
        FileNotFoundError: a missing file. ValueError: an unreadable file, an edge the
            network does not have (naming the file, the edge and how many more), or no
            departure inside the episode.
    """
    if not route_files:
        raise ValueError("atsc_custom needs env.route_files (one or more .rou.xml files)")
    end = begin + (seconds if seconds is not None else float("inf"))
    departing = 0
    for name in route_files:
        path = Path(os.path.expanduser(name))
        if not path.is_file():
            raise FileNotFoundError(f"route file not found: {path}")
        missing: set[str] = set()
        try:
            for _, elem in ET.iterparse(path):
                used = (elem.get("edges", "").split() if elem.tag == "route" else
                        [elem.get("from"), elem.get("to"), *elem.get("via", "").split()]
                        if elem.tag in ("trip", "flow") else [])
                missing.update(e for e in used if e and e not in facts.edges)
                departing += _departs_inside(elem, begin, end)
                elem.clear()
        except ET.ParseError as err:
            raise ValueError(f"{path}: not a valid SUMO route file ({err})") from None
        if missing:
            first = sorted(missing)[0]
            raise ValueError(f"{path} drives on edge {first!r} (and {len(missing) - 1} more) "
                             "that the network does not have: a route file of another network?")
    if seconds is not None and not departing:
        message = (f"no vehicle departs in {', '.join(route_files)} between {begin:g} s and "
                   f"{end:g} s (the episode), so every policy would score the best possible "
                   "reward; give routes with traffic inside the episode, or set "
                   "env.allow_empty_routes=true to only warn")
        if not empty_ok:
            raise ValueError(message)
        print(f"netmarl: warning: {message}", file=sys.stderr)
    return departing


#: SUMO's default end of a flow without ``end`` (24 hours)
FLOW_END_DEFAULT = 86400.0


def _time(text: str | None) -> float | None:
    """A SUMO time, seconds (``"25200"``) or ``[[D:]H:]M:S`` (``"7:00:00"``); None if it is
    not a time (``"triggered"``, ``"now"``, ...)."""
    if text is None:
        return None
    try:
        parts = [float(p) for p in text.split(":")]
    except ValueError:
        return None
    seconds = 0.0
    for part, unit in zip(reversed(parts), (1, 60, 3600, 86400)):
        seconds += part * unit
    return seconds


def _departs_inside(elem: ET.Element, begin: float, end: float) -> bool:
    """True if a ``vehicle`` / ``trip`` departs in [begin, end), or a ``flow`` inserts in it.
    A departure that is not a time (``triggered``, ``now``) counts: it cannot be ruled out."""
    if elem.tag in ("vehicle", "trip"):
        depart = _time(elem.get("depart"))
        return depart is None or begin <= depart < end
    if elem.tag == "flow":
        if elem.get("number") == "0":
            return False
        start = _time(elem.get("begin", "0"))
        stop = _time(elem.get("end")) if elem.get("end") is not None else FLOW_END_DEFAULT
        if start is None or stop is None:
            return True
        return start < end and stop > begin
    return False


def resco_files(name: str) -> tuple[str, str]:
    """``(net file, route file)`` of a RESCO map, from the installed ``sumo-rl`` package.

    Raises:
        ValueError: ``sumo-rl`` is not installed (one line with the command that installs it).
    """
    import importlib.util

    spec = importlib.util.find_spec("sumo_rl")
    if spec is None or not spec.submodule_search_locations:
        raise ValueError(f"{name} needs the RESCO maps of the sumo-rl package: "
                         "pip install 'netmarl[resco]'")
    m = RESCO_MAPS[name]
    base = Path(list(spec.submodule_search_locations)[0]) / "nets" / "RESCO" / m.folder
    return str(base / f"{m.folder}.net.xml"), str(base / m.route_file)
