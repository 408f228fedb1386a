"""ATSC Grid: network files, compilation with ``netconvert``, caching and demand
(docs/environments.md, "ATSC Grid").

The reference grid is 5 x 5 (``nt1..nt25``); here the size is a parameter. Names generalise the
reference's: node ``ntk`` (1-based) sits at row ``(k-1) // n_cols`` (south to north), column
``(k-1) % n_cols`` (west to east), 200 m apart; boundary nodes ``np1..`` lie 75 m outside the
grid, numbered south side (west to east), east side (south to north), north side (east to west),
west side (north to south), which gives exactly the reference's ``np1..np20`` for 5 x 5.

Demand scaled to other sizes (beyond the reference, which has only 5 x 5). Each OD flow keeps
the reference's rate; the OD sets grow with the grid:

* F1 (N->S, minor) and F3 (S->N, minor) use the interior columns ``1..n_cols-2`` (all columns when
  ``n_cols < 3``); F1 is "crossed": its i-th entry (columns east to west) pairs with its i-th exit
  (columns west to east); F3 goes straight.
* F2 (W->E, major) and F4 (E->W, major) use every second row ``0, 2, 4, ...``; F2 is crossed
  (entries north to south, exits south to north); F4 goes straight.

For 5 x 5 these are exactly the reference's twelve ODs (docs/environments.md,
"ATSC Grid: demand").
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import tempfile
from dataclasses import dataclass
from pathlib import Path

__all__ = ["GRID_PHASES", "GRID_STATIC_PROGRAM", "GridGeometry", "build_grid_network",
           "grid_routes_xml", "grid_flow_table", "BUILDER_VERSION", "sumo_version"]

#: Action -> green string over the 12 links of every node
#: (docs/environments.md, "ATSC Grid: links and phases").
GRID_PHASES = ("GGgrrrGGgrrr", "rrrGrGrrrGrG", "rrrGGrrrrGGr", "rrrGGGrrrrrr", "rrrrrrrrrGGG")

#: The start-up program of every node (exp.tll.xml): (state, duration in s).
GRID_STATIC_PROGRAM = (("GGgrrrGGgrrr", 30), ("yyyrrryyyrrr", 3), ("rrrGrGrrrGrG", 30),
                       ("rrrGryrrrGry", 3), ("rrrGGrrrrGGr", 30), ("rrryyrrrryyr", 3))

#: Bump when the generated files change, so cached networks are rebuilt.
BUILDER_VERSION = 1

# (approach, exit, from_lane, to_lane) in the reference's order; directions N, E, S, W
# (docs/environments.md, "ATSC Grid: links and phases").
_CONNECTIONS = (
    ("S", "N", 0, 0), ("N", "S", 0, 0), ("W", "E", 0, 0), ("E", "W", 0, 0),  # through
    ("S", "W", 0, 1), ("N", "E", 0, 1), ("W", "N", 1, 0), ("E", "S", 1, 0),  # left
    ("S", "E", 0, 0), ("N", "W", 0, 0), ("W", "S", 0, 0), ("E", "N", 0, 0),  # right
)

# Slot multipliers of the four OD groups (docs/environments.md, "ATSC Grid: demand"): first
# active slot, multipliers.
_F12_SLOTS = (0, (0.4, 0.7, 0.9, 1.0, 0.75, 0.5, 0.25))
_F34_SLOTS = (3, (0.3, 0.8, 0.9, 1.0, 0.8, 0.6, 0.2))
SLOT_SECONDS = 300


@dataclass(frozen=True)
class GridGeometry:
    """Size and spacing of an ``n_rows x n_cols`` grid (metres)."""

    n_rows: int = 5
    n_cols: int = 5
    spacing: float = 200.0
    boundary: float = 75.0

    def nt(self, row: int, col: int) -> str:
        return f"nt{row * self.n_cols + col + 1}"

    def np_south(self, col: int) -> str:
        return f"np{col + 1}"

    def np_east(self, row: int) -> str:
        return f"np{self.n_cols + row + 1}"

    def np_north(self, col: int) -> str:
        return f"np{self.n_cols + self.n_rows + (self.n_cols - 1 - col) + 1}"

    def np_west(self, row: int) -> str:
        return f"np{2 * self.n_cols + self.n_rows + (self.n_rows - 1 - row) + 1}"

    @property
    def agent_ids(self) -> list[str]:
        return [f"nt{k + 1}" for k in range(self.n_rows * self.n_cols)]

    def around(self, row: int, col: int) -> dict[str, str]:
        """The node north, east, south and west of intersection ``(row, col)``."""
        R, C = self.n_rows, self.n_cols
        return {
            "N": self.nt(row + 1, col) if row + 1 < R else self.np_north(col),
            "E": self.nt(row, col + 1) if col + 1 < C else self.np_east(row),
            "S": self.nt(row - 1, col) if row > 0 else self.np_south(col),
            "W": self.nt(row, col - 1) if col > 0 else self.np_west(row),
        }

    def cells(self) -> list[tuple[int, int]]:
        return [divmod(k, self.n_cols) for k in range(self.n_rows * self.n_cols)]


# ---------------------------------------------------------------------- network files
def _nodes_xml(g: GridGeometry) -> str:
    lines = ['<nodes>']
    for r, c in g.cells():
        lines.append(f'  <node id="{g.nt(r, c)}" x="{c * g.spacing}" y="{r * g.spacing}" '
                     f'type="traffic_light"/>')
    x_max, y_max = (g.n_cols - 1) * g.spacing, (g.n_rows - 1) * g.spacing
    for c in range(g.n_cols):
        x = c * g.spacing
        lines.append(f'  <node id="{g.np_south(c)}" x="{x}" y="{-g.boundary}" type="priority"/>')
        lines.append(f'  <node id="{g.np_north(c)}" x="{x}" y="{y_max + g.boundary}" '
                     f'type="priority"/>')
    for r in range(g.n_rows):
        y = r * g.spacing
        lines.append(f'  <node id="{g.np_east(r)}" x="{x_max + g.boundary}" y="{y}" '
                     f'type="priority"/>')
        lines.append(f'  <node id="{g.np_west(r)}" x="{-g.boundary}" y="{y}" type="priority"/>')
    lines.append('</nodes>')
    return "\n".join(lines) + "\n"


def _edge_pairs(g: GridGeometry) -> list[tuple[str, str, str]]:
    """``(from, to, type)`` for both directions of every adjacent pair (type a: E-W, b: N-S)."""
    pairs = []
    for r, c in g.cells():
        me = g.nt(r, c)
        nb = g.around(r, c)
        for d in ("N", "E", "S", "W"):
            kind = "a" if d in "EW" else "b"
            other = nb[d]
            if other.startswith("np") or d in ("N", "E"):  # each internal pair once
                pairs.append((me, other, kind))
                pairs.append((other, me, kind))
    return pairs


def _edges_xml(g: GridGeometry) -> str:
    lines = ['<edges>']
    for a, b, kind in _edge_pairs(g):
        lines.append(f'  <edge id="{a}_{b}" from="{a}" to="{b}" type="{kind}"/>')
    lines.append('</edges>')
    return "\n".join(lines) + "\n"


def _types_xml() -> str:
    return ('<types>\n'
            '  <type id="a" priority="2" numLanes="2" speed="20"/>\n'
            '  <type id="b" priority="1" numLanes="1" speed="11"/>\n'
            '</types>\n')


def _connections_xml(g: GridGeometry) -> str:
    lines = ['<connections>']
    for r, c in g.cells():
        me, nb = g.nt(r, c), g.around(r, c)
        for src, dst, fl, tl in _CONNECTIONS:
            lines.append(f'  <connection from="{nb[src]}_{me}" to="{me}_{nb[dst]}" '
                         f'fromLane="{fl}" toLane="{tl}"/>')
    lines.append('</connections>')
    return "\n".join(lines) + "\n"


def _tll_xml(g: GridGeometry) -> str:
    lines = ['<tlLogics>']
    for node in g.agent_ids:
        lines.append(f'  <tlLogic id="{node}" programID="0" offset="0" type="static">')
        for state, dur in GRID_STATIC_PROGRAM:
            lines.append(f'    <phase duration="{dur}" state="{state}"/>')
        lines.append('  </tlLogic>')
    lines.append('</tlLogics>')
    return "\n".join(lines) + "\n"


def _detectors_xml(g: GridGeometry, period: float) -> str:
    """E2 detectors from 50 m to 1 m before the stop line on every lane entering a signal.

    Detector ids equal lane ids (docs/environments.md, "ATSC Grid: detectors"). Their output
    goes to SUMO's null device ``NUL`` with a period longer than any episode: the environment
    reads them through the API only (the reference wrote about 280 MB of XML per episode).
    """
    lines = ['<additional>']
    for r, c in g.cells():
        me, nb = g.nt(r, c), g.around(r, c)
        for d in ("N", "E", "S", "W"):
            for lane in range(2 if d in "EW" else 1):
                lid = f"{nb[d]}_{me}_{lane}"
                lines.append(f'  <laneAreaDetector id="{lid}" lane="{lid}" pos="-50" '
                             f'endPos="-1" period="{period:g}" file="NUL"/>')
    lines.append('</additional>')
    return "\n".join(lines) + "\n"


# ---------------------------------------------------------------------- compile and cache
def _netconvert_binary() -> str:
    import sumo  # the eclipse-sumo wheel; imported only when a grid is built

    path = Path(sumo.SUMO_HOME) / "bin" / "netconvert"
    if not path.exists():
        raise FileNotFoundError(f"netconvert not found at {path} (is eclipse-sumo installed?)")
    return str(path)


def sumo_version() -> str:
    """Version of the installed eclipse-sumo wheel (``sumo.__version__`` reads 0.0.0)."""
    from importlib.metadata import PackageNotFoundError, version

    try:
        return version("eclipse-sumo")
    except PackageNotFoundError:
        import sumo

        return str(sumo.SUMO_HOME)


def _cache_key(g: GridGeometry, period: float) -> str:
    payload = json.dumps({"geometry": [g.n_rows, g.n_cols, g.spacing, g.boundary],
                          "period": period, "builder": BUILDER_VERSION,
                          "sumo": sumo_version()}, sort_keys=True)
    return hashlib.sha256(payload.encode()).hexdigest()[:16]


def _compile(folder: Path, g: GridGeometry, period: float) -> None:
    """Write the plain-XML inputs into ``folder`` and run ``netconvert`` there."""
    files = {"exp.nod.xml": _nodes_xml(g), "exp.edg.xml": _edges_xml(g),
             "exp.typ.xml": _types_xml(), "exp.con.xml": _connections_xml(g),
             "exp.tll.xml": _tll_xml(g), "exp.add.xml": _detectors_xml(g, period)}
    for name, text in files.items():
        (folder / name).write_text(text, encoding="utf-8")
    cmd = [_netconvert_binary(), "--node-files", "exp.nod.xml", "--edge-files", "exp.edg.xml",
           "--type-files", "exp.typ.xml", "--connection-files", "exp.con.xml",
           "--tllogic-files", "exp.tll.xml", "--output-file", "exp.net.xml",
           "--no-warnings", "true"]
    proc = subprocess.run(cmd, cwd=folder, capture_output=True, text=True, timeout=300)
    if proc.returncode != 0 or not (folder / "exp.net.xml").exists():
        msg = (proc.stderr or proc.stdout).strip().splitlines()
        raise RuntimeError(f"netconvert failed for the {g.n_rows}x{g.n_cols} grid: "
                           f"{msg[-1] if msg else 'no output'}")


def build_grid_network(g: GridGeometry, cache_dir: str | os.PathLike, period: float) -> Path:
    """The folder holding ``exp.net.xml`` and ``exp.add.xml`` for grid ``g``, built if needed.

    Networks are cached under ``cache_dir/grid-<key>`` where the key hashes the geometry, the
    detector period, the builder version and the SUMO version. A build happens in a private
    temporary folder that is renamed into place, so concurrent builders never see half a network
    (the loser of a race discards its copy).
    """
    root = Path(cache_dir).expanduser()
    target = root / f"grid-{_cache_key(g, period)}"
    if (target / "exp.net.xml").exists():
        return target
    root.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".building-", dir=root))
    try:
        _compile(tmp, g, period)
        try:
            os.rename(tmp, target)
        except OSError:  # another process finished first
            if not (target / "exp.net.xml").exists():
                raise
    finally:
        shutil.rmtree(tmp, ignore_errors=True)
    return target


# ---------------------------------------------------------------------- demand
def _od_groups(g: GridGeometry) -> dict[str, list[tuple[str, str]]]:
    """Entry -> exit edges of the four OD groups (module docstring), in file order."""
    C, R = g.n_cols, g.n_rows
    cols = list(range(1, C - 1)) if C >= 3 else list(range(C))
    rows = list(range(0, R, 2))
    top, right = R - 1, C - 1

    def north_in(c): return f"{g.np_north(c)}_{g.nt(top, c)}"
    def south_out(c): return f"{g.nt(0, c)}_{g.np_south(c)}"
    def south_in(c): return f"{g.np_south(c)}_{g.nt(0, c)}"
    def north_out(c): return f"{g.nt(top, c)}_{g.np_north(c)}"
    def west_in(r): return f"{g.np_west(r)}_{g.nt(r, 0)}"
    def east_out(r): return f"{g.nt(r, right)}_{g.np_east(r)}"
    def east_in(r): return f"{g.np_east(r)}_{g.nt(r, right)}"
    def west_out(r): return f"{g.nt(r, 0)}_{g.np_west(r)}"

    return {
        "F1": [(north_in(a), south_out(b)) for a, b in zip(cols[::-1], cols)],
        "F2": [(west_in(a), east_out(b)) for a, b in zip(rows[::-1], rows)],
        "F3": [(south_in(c), north_out(c)) for c in cols],
        "F4": [(east_in(r), west_out(r)) for r in rows],
    }


def grid_flow_table(g: GridGeometry, peak_flow1: float, peak_flow2: float
                    ) -> list[tuple[str, str, str, int, int, int]]:
    """All flows ``(id, from, to, begin, end, vehsPerHour)`` in file order
    (docs/environments.md, "ATSC Grid: demand").

    ``vehsPerHour`` is truncated to an integer as the reference's ``%d`` does.
    """
    groups = _od_groups(g)
    scales = {"F1": 0.6 * peak_flow1, "F2": 1.0 * peak_flow1,
              "F3": 0.6 * peak_flow2, "F4": 1.0 * peak_flow2}
    slots = {"F1": _F12_SLOTS, "F2": _F12_SLOTS, "F3": _F34_SLOTS, "F4": _F34_SLOTS}
    flows = []
    for slot in range(10):
        k = 0
        for name in ("F1", "F2", "F3", "F4"):
            first, mults = slots[name]
            if not first <= slot < first + len(mults):
                continue
            rate = int(scales[name] * mults[slot - first])
            for src, dst in groups[name]:
                flows.append((f"f{slot}_{k}", src, dst, slot * SLOT_SECONDS,
                              (slot + 1) * SLOT_SECONDS, rate))
                k += 1
    return flows


def grid_routes_xml(g: GridGeometry, peak_flow1: float, peak_flow2: float,
                    speed_dev: float | None) -> str:
    """The route file: vType ``type1`` and the flows of :func:`grid_flow_table`.

    ``speed_dev=None`` leaves SUMO's default (0.1 since SUMO 1.0); ``0.0`` is the paper's SUMO 0.32
    reading (docs/environments.md, "ATSC: SUMO versions").
    """
    dev = "" if speed_dev is None else f' speedDev="{speed_dev:g}"'
    lines = ['<routes>', f'  <vType id="type1" length="5" accel="5" decel="10"{dev}/>']
    for fid, src, dst, begin, end, rate in grid_flow_table(g, peak_flow1, peak_flow2):
        lines.append(f'  <flow id="{fid}" departPos="random_free" from="{src}" to="{dst}" '
                     f'begin="{begin}" end="{end}" vehsPerHour="{rate}" type="type1"/>')
    lines.append('</routes>')
    return "\n".join(lines) + "\n"
