"""The RESCO benchmark maps (docs/environments.md, "The RESCO maps"): one table, read by the
scenario registry (:data:`netmarl.envs.SCENARIOS`, one entry per map) and by the ATSC code that
builds a map (:mod:`netmarl.envs.atsc.custom`).

It imports nothing, so that the registry lists the maps without importing the ATSC code.
"""

from __future__ import annotations

from dataclasses import dataclass

__all__ = ["RescoMap", "RESCO_MAPS"]


@dataclass(frozen=True)
class RescoMap:
    """One RESCO map: its files in ``sumo-rl``'s data, the simulated hour RESCO uses, its
    number of traffic lights and what ``netmarl scenarios`` says of it."""

    folder: str
    route_file: str
    begin_time: int
    agents: int
    description: str

    @property
    def key(self) -> str:
        return f"atsc_{self.folder}"


#: the RESCO maps by scenario name (net and routes as sumo-rl ships them; begin time and one
#: simulated hour as RESCO runs them)
RESCO_MAPS: dict[str, RescoMap] = {m.key: m for m in (
    RescoMap("cologne1", "cologne1.rou.xml", 25200, 1,
             "Cologne, one intersection (RESCO, 7:00-8:00)"),
    RescoMap("cologne3", "cologne3.rou.xml", 25200, 3,
             "Cologne, three intersections (RESCO, 7:00-8:00)"),
    RescoMap("cologne8", "cologne8.rou.xml", 25200, 8,
             "Cologne, eight intersections (RESCO, 7:00-8:00)"),
    RescoMap("ingolstadt1", "ingolstadt1.rou.xml", 57600, 1,
             "Ingolstadt, one intersection (RESCO, 16:00-17:00)"),
    RescoMap("ingolstadt7", "ingolstadt7.rou.xml", 57600, 7,
             "Ingolstadt corridor of seven (RESCO, 16:00-17:00)"),
    RescoMap("ingolstadt21", "ingolstadt21.rou.xml", 57600, 21,
             "Ingolstadt region of 21 (RESCO, 16:00-17:00)"),
    RescoMap("grid4x4", "grid4x4_1.rou.xml", 0, 16, "synthetic 4x4 grid (RESCO)"),
    RescoMap("arterial4x4", "arterial4x4_1.rou.xml", 0, 16,
             "synthetic 4x4 arterial network (RESCO)"),
)}
