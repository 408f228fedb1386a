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
from dataclasses import dataclass
from pathlib import Path

__all__ = ["NetFacts", "read_net"]


@dataclass(frozen=True)
class NetFacts:
    """Signal links and lane lengths of a network.

    Attributes:
        tl_links: per traffic-light id, the incoming lane id of each link (link index order).
        lane_length: length in metres of every non-internal lane.
    """

    tl_links: dict[str, tuple[str, ...]]
    lane_length: dict[str, float]


def read_net(path: str | os.PathLike) -> NetFacts:
    """Parse ``path``.

    Raises:
        FileNotFoundError: the file does not exist.
        ValueError: it is not a readable SUMO network or has no traffic lights.
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"SUMO network file not found: {path}")
    links: dict[str, dict[int, str]] = {}
    lengths: dict[str, float] = {}
    try:
        for _, elem in ET.iterparse(path, events=("end",)):
            if elem.tag == "lane" and not elem.get("id", ":").startswith(":"):
                lengths[elem.get("id")] = float(elem.get("length"))
            elif elem.tag == "connection" and elem.get("tl") is not None:
                lane = f"{elem.get('from')}_{elem.get('fromLane')}"
                slot = links.setdefault(elem.get("tl"), {})
                index = int(elem.get("linkIndex"))
                if slot.setdefault(index, lane) != lane:
                    raise ValueError(f"{path}: traffic light {elem.get('tl')!r} link {index} "
                                     f"has two incoming lanes")
            elif elem.tag == "edge":
                elem.clear()
    except ET.ParseError as err:
        raise ValueError(f"{path}: not a valid SUMO network file ({err})") from None
    if not links:
        raise ValueError(f"{path}: not a SUMO network with traffic lights (no signal links)")
    tl_links = {}
    for tl, slot in links.items():
        if sorted(slot) != list(range(len(slot))):
            raise ValueError(f"{path}: traffic light {tl!r} has gaps in its link indices")
        tl_links[tl] = tuple(slot[i] for i in range(len(slot)))
    return NetFacts(tl_links=tl_links, lane_length=lengths)
