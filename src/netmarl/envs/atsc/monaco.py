"""ATSC Monaco: the reference's hand-made tables and its demand (docs/environments.md,
"ATSC Monaco").

The network is the MoST crop ``most.net.xml`` shipped in ``netmarl/data/monaco`` (GPL-3.0, see
the PROVENANCE and NOTICE files there). Everything else is code: the 28 agents, their phase sets,
the directed neighbour lists, the extended upstream lanes and the flows.
"""

from __future__ import annotations

from importlib import resources
from pathlib import Path

__all__ = ["PHASE_SETS", "NODE_PHASE_KEY", "NEIGHBORS", "EXTENDED_LANES", "EXTENDED_LANES_RAW",
           "QUEUE_MAX", "VEHICLE_SPACING", "default_net_file", "monaco_routes_xml",
           "monaco_flow_table"]

#: Phase strings by key, indexed by action (docs/environments.md, "ATSC Monaco: agents and
#: phases").
PHASE_SETS: dict[str, tuple[str, ...]] = {
    "4.0": ("GGgrrrGGgrrr", "rrrGGgrrrGGg", "rrGrrrrrGrrr", "rrrrrGrrrrrG"),
    "4.1": ("GGgrrGGGrrr", "rrGrrrrrrrr", "rrrGgrrrGGg", "rrrrGrrrrrG"),
    "4.2": ("GGGGrrrrrrrr", "GGggrrGGggrr", "rrrGGGGrrrrr", "grrGGggrrGGg"),
    "2.0": ("GGrrr", "ggGGG"),
    "2.1": ("GGGrrr", "rrGGGg"),
    "2.2": ("Grr", "gGG"),
    "2.3": ("GGGgrr", "GrrrGG"),
    "2.4": ("GGGGrr", "rrrrGG"),
    "2.5": ("Gg", "rG"),
    "2.6": ("GGGg", "rrrG"),
    "2.7": ("GGg", "rrG"),
    "3.0": ("GGgrrrGGg", "rrGrrrrrG", "rrrGGGGrr"),
    "3.1": ("GgrrGG", "rGrrrr", "rrGGGr"),
    "3.2": ("GGGGrrrGG", "rrrrGGGGr", "GGGGrrGGr"),
    "5.0": ("GGGGgrrrrGGGggrrrr", "grrrGrrrrgrrGGrrrr", "GGGGGrrrrrrrrrrrrr",
            "rrrrrrrrrGGGGGrrrr", "rrrrrGGggrrrrrggGg"),
    "6.0": ("GGGgrrrGGGgrrr", "rrrGrrrrrrGrrr", "GGGGrrrrrrrrrr", "rrrrrrrrrrGGGG",
            "rrrrGGgrrrrGGg", "rrrrrrGrrrrrrG"),
    "6.1": ("GGgrrGGGrrrGGGgrrrGGGg", "rrGrrrrrrrrrrrGrrrrrrG", "GGGrrrrrGGgrrrrGGgrrrr",
            "GGGrrrrrrrGrrrrrrGrrrr", "rrrGGGrrrrrrrrrrrrGGGG", "rrrGGGrrrrrGGGgrrrGGGg"),
}

#: Phase key of every agent (docs/environments.md, "ATSC Monaco: agents and phases").
NODE_PHASE_KEY: dict[str, str] = {
    "10026": "6.0", "8794": "4.0", "8940": "2.1", "8996": "2.2", "9007": "2.3", "9058": "4.0",
    "9153": "2.0", "9309": "4.0", "9413": "2.3", "9429": "5.0", "9431": "2.4", "9433": "2.5",
    "9466": "4.0", "9480": "2.3", "9531": "2.6", "9561": "4.0", "9643": "2.3", "9713": "3.0",
    "9721": "6.0", "9837": "3.1", "9884": "2.7", "cluster_8751_9630": "4.0",
    "cluster_8985_9609": "4.0", "cluster_9043_9052": "4.1", "cluster_9389_9689": "4.0",
    "cluster_9563_9597": "4.2", "joinedS_0": "6.1", "joinedS_1": "3.2",
}

#: Directed neighbour lists in the reference's order; missing = no neighbours
#: (docs/environments.md, "ATSC Monaco: neighbours and distances").
NEIGHBORS: dict[str, tuple[str, ...]] = {
    "10026": ("9431", "9561", "cluster_9563_9597", "9531"),
    "8794": ("cluster_8985_9609", "9837", "9058", "cluster_9563_9597"),
    "8940": ("9007", "9429"),
    "9007": ("9309", "8940"),
    "9058": ("cluster_8985_9609", "8794", "joinedS_0"),
    "9153": ("9643",),
    "9309": ("9466", "9007", "cluster_9043_9052"),
    "9413": ("9721", "9837"),
    "9429": ("cluster_9043_9052", "8940"),
    "9431": ("9721", "9884", "9561", "10026"),
    "9466": ("9309", "joinedS_0"),
    "9531": ("joinedS_1",),
    "9561": ("cluster_9389_9689", "10026"),
    "9643": ("9153",),
    "9713": ("9721",),
    "9721": ("9431", "9713", "9413"),
    "9837": ("9413", "8794", "cluster_8985_9609"),
    "9884": ("9713", "cluster_9389_9689"),
    "cluster_8985_9609": ("9837", "8794", "9058"),
    "cluster_9043_9052": ("cluster_9563_9597", "10026", "joinedS_1"),
    "cluster_9389_9689": ("cluster_8751_9630", "9884", "9561", "8996"),
    "cluster_9563_9597": ("10026", "8794", "joinedS_0", "cluster_9043_9052"),
    "joinedS_0": ("9058", "cluster_9563_9597", "9466"),
    "joinedS_1": ("9531", "9429"),
}

#: The reference's EXTENDED_LANES entries in source order, duplicate key included
#: (docs/environments.md, "ATSC Monaco: extended lanes"): ((node, link lane), extra upstream
#: lanes).
EXTENDED_LANES_RAW: tuple[tuple[tuple[str, str], tuple[str, ...]], ...] = (
    (("9431", "10099#3_1"), ("10099#1_1", "10099#2_1")),
    (("10026", "-10046#0_1"), ("-10046#1_1",)),
    (("10026", "-10089#4_1"), ("10031#1_1",)),
    (("10026", "-10089#4_2"), ("10031#1_2",)),
    (("8940", "10065#1_1"), ("10065#0_1",)),
    (("9007", "-10065#0_1"), ("-10065#1_1",)),
    (("9429", "10064#3_1"), ("gneE12_0",)),
    (("9429", "10064#3_2"), ("gneE12_1",)),
    (("9431", "10099#3_1"), ("10099#1_1", "10099#2_1", "gneE14_0")),
    (("9433", "10052#5_1"), ("10052#4_1",)),
    (("9433", "10180#3_1"), ("10180#1_1",)),
    (("9466", "-10067#0_1"), ("-10067#1_1", "-10117#0_1")),
    (("9480", "10183#13_1"), ("10183#12_1",)),
    (("9480", "-10183#14_1"), ("-10183#16_1",)),
    (("9531", "10077_1"), ("10116_1",)),
    (("9561", "10046#1_1"), ("10046#0_1",)),
    (("9643", "-10178_1"), ("-10179_1",)),
    (("9643", "-10051#1_1"), ("-10051#2_1",)),
    (("9713", "-10094#2_1"), ("-10094#3_1",)),
    (("9713", "10094#1_1"), ("10094#0_1", "10097#2_1")),
    (("9721", "10094#3_1"), ("10094#2_1",)),
    (("cluster_8751_9630", "-10078#2_1"), ("-10078#3_1", "10085_1")),
    (("cluster_9043_9052", "-10090#0_1"), ("-10090#1_1", "10080#2_1")),
    (("cluster_9043_9052", "-10090#0_2"), ("-10090#1_2",)),
    (("cluster_9389_9689", "-10046#5_1"), ("10083#1_1", "-10083#2_1")),
    (("cluster_9563_9597", "10090#1_1"), ("10090#0_1",)),
    (("cluster_9563_9597", "10090#1_2"), ("10090#0_2",)),
    (("cluster_9563_9597", "10108#5_1"), ("gneE8_0",)),
    (("cluster_9563_9597", "10108#5_2"), ("gneE8_1",)),
    (("joinedS_0", "gneE7_0"), ("-10108#5_1",)),
    (("joinedS_0", "gneE7_1"), ("-10108#5_2",)),
    (("joinedS_1", "10181#2_1"), ("10181#1_1",)),
)

#: Effective table: like a Python dict literal, the later of two duplicate keys wins.
EXTENDED_LANES: dict[tuple[str, str], tuple[str, ...]] = dict(EXTENDED_LANES_RAW)

#: Reward cap per link (vehicles), the reference's QUEUE_MAX.
QUEUE_MAX = 10.0
#: Metres per vehicle in a lane's capacity: 5 m length + 2.5 m minGap
#: (docs/environments.md, "ATSC Monaco: extended lanes").
VEHICLE_SPACING = 7.5

# Candidate flows (from, to, via), lists A1, A2, B1, B2 (docs/environments.md,
# "ATSC Monaco: demand").
_FLOWS: dict[str, tuple[tuple[str, str, str], ...]] = {
    "A1": (("-10114#1", "-10079", "10115#2 -10109"),
           ("-10114#1", "-10079", "-10114#0 10108#0 gneE5"),
           ("-10114#1", "-10079", "-10114#0 10108#0 10102"),
           ("-10114#1", "10076", "-10114#0 10107 10102")),
    "A2": (("10096#1", "10063", "10089#3"),
           ("-10185#1", "-10071#3", "gneE20"),
           ("10096#1", "10063", "10109"),
           ("-10185#1", "-10061#5", "gneE19")),
    "B1": (("10052#1", "10104", "10181#1 -10089#3"),
           ("-10064#9", "10104", "-10068 10102"),
           ("-10051#2", "10043", "10181#1 gneE4"),
           ("-10064#9", "-10110", "-10064#4 -10064#3")),
    "B2": (("10061#4", "-10085", "10065#2 10102"),
           ("10071#3", "10085", "10065#2 -10064#3"),
           ("-10070#1", "-10086", "gneE9"),
           ("-10063", "10085", "gneE8")),
}
_VOLS_A = (1, 2, 4, 4, 4, 4, 2, 1, 0, 0, 0)
_VOLS_B = (0, 0, 0, 1, 2, 4, 4, 4, 4, 2, 1)
SLOT_SECONDS = 300


def default_net_file() -> Path:
    """The packaged ``most.net.xml``."""
    return Path(str(resources.files("netmarl") / "data" / "monaco" / "most.net.xml"))


def monaco_flow_table(flow_rate: float) -> list[tuple[str, str, str, str, int, int, float]]:
    """All flows ``(id, from, to, via, begin, end, vehsPerHour)`` in file order
    (docs/environments.md, "ATSC Monaco: demand")."""
    flows = []
    for slot, (na, nb) in enumerate(zip(_VOLS_A, _VOLS_B)):
        k = 0
        for name, count in (("A1", na), ("A2", na), ("B1", nb), ("B2", nb)):
            for src, dst, via in _FLOWS[name][:count]:
                flows.append((f"f{slot}_{k}", src, dst, via, slot * SLOT_SECONDS,
                              (slot + 1) * SLOT_SECONDS, flow_rate))
                k += 1
    return flows


def monaco_routes_xml(flow_rate: float) -> str:
    """The route file: vType ``car`` (speedDev 0.1) and the 88 flows."""
    lines = ['<routes>',
             '  <vType id="car" length="5" accel="5" decel="10" speedDev="0.1"/>']
    for fid, src, dst, via, begin, end, rate in monaco_flow_table(flow_rate):
        lines.append(f'  <flow id="{fid}" departPos="random_free" from="{src}" to="{dst}" '
                     f'via="{via}" begin="{begin}" end="{end}" vehsPerHour="{rate:g}" '
                     f'type="car"/>')
    lines.append('</routes>')
    return "\n".join(lines) + "\n"
