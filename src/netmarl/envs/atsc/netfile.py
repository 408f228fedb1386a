"""Read what the environment needs from a SUMO ``.net.xml`` without starting SUMO.

``getControlledLanes`` of a traffic light lists the incoming lane of every signal link in link
index order (docs/environments.md, "ATSC: state entries"). The same facts are in the net file's
``<connection ... tl=... linkIndex=...>`` elements, so the main process can build the layout,
padding and masks without a simulation (libsumo allows only one per process; B > 1 runs them in
workers). The tests check the parsed layout against ``getControlledLanes`` of a live SUMO.
"""

from __future__ import annotations

import os
import xml.etree.ElementTree as ET
from dataclasses import dataclass, field
from pathlib import Path

__all__ = ["NetFacts", "read_net"]


@dataclass(frozen=True)
class NetFacts:
    """Signal links, lanes, programs and road links of a network.

    Attributes:
        tl_links: per traffic-light id, the incoming lane id of each link (link index order).
        lane_length: length in metres of every non-internal lane.
        tl_out_links: per traffic-light id, the outgoing lane id of each link.
        tl_programs: per traffic-light id, the phase strings of its first ``tlLogic`` program
            in file order (greens, yellows and reds as the network defines them).
        tl_junctions: per traffic-light id, the junctions it controls (the end nodes of its
            links' incoming edges).
        edges: every non-internal edge as ``(from junction, to junction)``.
        tl_shared_lanes: per traffic-light id and link index, further incoming lanes that the
            same link signals (networks where one signal index serves several lanes; only
            read with ``any_network=True``, which also gives an unused link index the lane
            ``""``).
    """

    tl_links: dict[str, tuple[str, ...]]
    lane_length: dict[str, float]
    tl_out_links: dict[str, tuple[str, ...]] = field(default_factory=dict)
    tl_programs: dict[str, tuple[str, ...]] = field(default_factory=dict)
    tl_junctions: dict[str, frozenset[str]] = field(default_factory=dict)
    edges: dict[str, tuple[str, str]] = field(default_factory=dict)
    tl_shared_lanes: dict[str, dict[int, tuple[str, ...]]] = field(default_factory=dict)


class _Parser:
    """The handlers of one pass over a net file (``start`` / ``end`` of each element)."""

    def __init__(self, path: Path, any_network: bool) -> None:
        self.path, self.any_network = path, any_network
        self.shared: dict[str, dict[int, list[str]]] = {}
        self.links: dict[str, dict[int, str]] = {}
        self.outs: dict[str, dict[int, str]] = {}
        self.lengths: dict[str, float] = {}
        self.programs: dict[str, list[str]] = {}
        self.edges: dict[str, tuple[str, str]] = {}
        self.link_edges: dict[str, set[str]] = {}
        self.current_tl: str | None = None

    def required(self, elem: ET.Element, name: str) -> str:
        """Attribute ``name`` of ``elem``, which SUMO's network schema requires."""
        value = elem.get(name)
        if value is None:
            raise ValueError(f"{self.path}: a <{elem.tag}> element without its {name!r} "
                             "attribute: not a valid SUMO network")
        return value

    def start(self, elem: ET.Element) -> None:
        if elem.tag == "tlLogic":
            tl = self.required(elem, "id")
            self.current_tl = tl if tl not in self.programs else None  # the first program only
            if self.current_tl is not None:
                self.programs[tl] = []
        elif elem.tag == "phase" and self.current_tl is not None:
            self.programs[self.current_tl].append(self.required(elem, "state"))
        elif elem.tag == "edge" and elem.get("function") != "internal":
            # walking areas and crossings join no junctions: "" matches none
            self.edges[self.required(elem, "id")] = (elem.get("from", ""), elem.get("to", ""))

    def end(self, elem: ET.Element) -> None:
        if elem.tag == "lane" and not elem.get("id", ":").startswith(":"):
            self.lengths[self.required(elem, "id")] = float(self.required(elem, "length"))
        elif elem.tag == "tlLogic":
            self.current_tl = None
        elif elem.tag == "connection" and elem.get("tl") is not None:
            self.connection(elem)
        elif elem.tag == "edge":
            elem.clear()

    def connection(self, elem: ET.Element) -> None:
        lane = f"{elem.get('from')}_{elem.get('fromLane')}"
        tl, index = self.required(elem, "tl"), int(self.required(elem, "linkIndex"))
        slot = self.links.setdefault(tl, {})
        if slot.setdefault(index, lane) != lane:
            if not self.any_network:
                raise ValueError(f"{self.path}: traffic light {tl!r} link {index} has two "
                                 "incoming lanes")
            extra = self.shared.setdefault(tl, {}).setdefault(index, [])
            if lane not in extra:
                extra.append(lane)
        self.outs.setdefault(tl, {})[index] = f"{elem.get('to')}_{elem.get('toLane')}"
        self.link_edges.setdefault(tl, set()).add(self.required(elem, "from"))

    def facts(self) -> NetFacts:
        if not self.links:
            raise ValueError(f"{self.path}: not a SUMO network with traffic lights (no signal "
                             "links)")
        tl_links = {}
        for tl, slot in self.links.items():
            size = max(slot) + 1
            if len(slot) != size and not self.any_network:
                raise ValueError(f"{self.path}: traffic light {tl!r} has gaps in its link "
                                 "indices")
            tl_links[tl] = tuple(slot.get(i, "") for i in range(size))
        edges = self.edges
        return NetFacts(
            tl_links=tl_links, lane_length=self.lengths,
            tl_out_links={tl: tuple(o.get(i, "") for i in range(len(tl_links[tl])))
                          for tl, o in self.outs.items()},
            tl_programs={tl: tuple(p) for tl, p in self.programs.items()},
            tl_junctions={tl: frozenset(edges[e][1] for e in es if e in edges)
                          for tl, es in self.link_edges.items()},
            edges=edges,
            tl_shared_lanes={tl: {k: tuple(v) for k, v in d.items()}
                             for tl, d in self.shared.items()})


def read_net(path: str | os.PathLike, any_network: bool = False) -> NetFacts:
    """Parse ``path``.

    Args:
        path: a SUMO ``.net.xml``.
        any_network: accept a signal link index that serves several incoming lanes (kept in
            ``tl_shared_lanes``) and link indices no connection uses (lane ``""``); the
            paper's networks have neither, so by default both are errors.

    Raises:
        FileNotFoundError: the file does not exist.
        ValueError: it is not a readable SUMO network or has no traffic lights.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"SUMO network file not found: {path}")
    parser = _Parser(path, any_network)
    try:
        for event, elem in ET.iterparse(path, events=("start", "end")):
            (parser.start if event == "start" else parser.end)(elem)
    except ET.ParseError as err:
        raise ValueError(f"{path}: not a valid SUMO network file ({err})") from None
    return parser.facts()
