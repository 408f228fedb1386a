"""The per-agent state layout of an ATSC scenario, as index and weight arrays.

A *state entry* is one component of an agent's own observation. Faithful to the reference
(docs/environments.md, "ATSC: state entries") every signal link is an entry, so a lane carrying
three movements appears three times; with ``dedupe_lanes=True`` each distinct incoming lane is one
entry (the older branches' layout: grid state 6 instead of 12). Observation, reward and the
``avg_queue`` metric all follow the same entries.

SUMO is queried once per *distinct* detector or lane; dense weight matrices expand those counts to
the repeated layout in one matrix product:

* ``obs[n, s] = sum_k counts[k] * wave_weight[k, n, s]``  (then ``/ norm_wave``, clip);
* ``reward[n] = -sum_k min(halting[k], cap) * reward_weight[k, n]``;
* ``queue[e] = sum_k lane_halting[k] * queue_weight[k, e]`` over all (node, entry) pairs ``e``.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from netmarl.envs.atsc import monaco
from netmarl.envs.atsc.grid import GRID_PHASES, GridGeometry
from netmarl.envs.atsc.netfile import NetFacts
from netmarl.envs.atsc.signals import green_links

__all__ = ["Layout", "grid_layout", "monaco_layout"]


@dataclass(frozen=True)
class Layout:
    """Everything a simulation copy needs to turn SUMO counts into arrays (picklable).

    Attributes:
        agent_ids: traffic-light ids in agent index order.
        phases: per agent, its green strings indexed by action.
        links: per agent, the incoming lane of each signal link (link index order).
        entries: per agent, per state entry, the link indices it stands for.
        wave_domain: ``"lanearea"`` (grid E2 detectors) or ``"lane"`` (Monaco).
        wave_ids: distinct ids queried for the wave, ``[K_w]``.
        wave_weight: ``[K_w, N, S_max]`` float64.
        reward_domain / reward_ids / reward_weight ``[K_r, N]`` / reward_cap: the queue reward.
        entry_source: ``[N, S_max]`` int64, the reward source (detector / first lane) of every
            entry, ``-1`` on padding; the optional wait state reads its lead vehicle.
        queue_ids: distinct lanes of the ``avg_queue`` metric, ``[K_q]``.
        queue_weight: ``[K_q, E]`` float64 with ``E`` = total number of entries.
        out_links: per agent, the outgoing lane of each signal link (max-pressure).
    """

    agent_ids: tuple[str, ...]
    phases: tuple[tuple[str, ...], ...]
    links: tuple[tuple[str, ...], ...]
    entries: tuple[tuple[tuple[int, ...], ...], ...]
    wave_domain: str
    wave_ids: tuple[str, ...]
    wave_weight: np.ndarray
    reward_domain: str
    reward_ids: tuple[str, ...]
    reward_weight: np.ndarray
    reward_cap: float
    entry_source: np.ndarray
    queue_ids: tuple[str, ...]
    queue_weight: np.ndarray
    out_links: tuple[tuple[str, ...], ...] = ()

    @property
    def n_agents(self) -> int:
        return len(self.agent_ids)

    @property
    def obs_sizes(self) -> tuple[int, ...]:
        return tuple(len(e) for e in self.entries)

    @property
    def action_sizes(self) -> tuple[int, ...]:
        return tuple(len(p) for p in self.phases)

    def green_mask(self) -> np.ndarray:
        """``[N, A_max, S_max]`` float64: 1 where an entry has a green link in a phase."""
        N, A, S = self.n_agents, max(self.action_sizes), max(self.obs_sizes)
        mask = np.zeros((N, A, S))
        for n, (phases, entries) in enumerate(zip(self.phases, self.entries)):
            for a, phase in enumerate(phases):
                green = green_links(phase)
                for s, links in enumerate(entries):
                    mask[n, a, s] = float(any(green[k] for k in links))
        return mask

    def pressure_weights(self) -> tuple[np.ndarray, np.ndarray]:
        """Max-pressure on the state entries: ``inflow [N, A_max, S_max]`` counts the green
        links of phase ``a`` that leave each entry of agent ``n``; ``outflow [N, A_max, N,
        S_max]`` counts those whose outgoing lane is the entry ``s'`` of agent ``m`` (the lane
        enters another signal; lanes that leave the controlled network count nothing).

        ``pressure[n, a] = sum_s obs[n, s] inflow[n, a, s] - sum_{m, s'} obs[m, s']
        outflow[n, a, m, s']``.
        """
        N, A, S = self.n_agents, max(self.action_sizes), max(self.obs_sizes)
        entry_of_lane: dict[str, tuple[int, int]] = {}  # first entry reading each lane
        entry_of_link = []  # per agent, link index -> entry index
        for n, entries in enumerate(self.entries):
            per_link = {}
            for s, group in enumerate(entries):
                for k in group:
                    per_link[k] = s
                entry_of_lane.setdefault(self.links[n][group[0]], (n, s))
            entry_of_link.append(per_link)
        inflow, outflow = np.zeros((N, A, S)), np.zeros((N, A, N, S))
        for n, phases in enumerate(self.phases):
            outs = self.out_links[n] if self.out_links else ()
            for a, phase in enumerate(phases):
                for k, green in enumerate(green_links(phase)):
                    if not green or k not in entry_of_link[n]:  # red, or no lane behind it
                        continue
                    inflow[n, a, entry_of_link[n][k]] += 1.0
                    target = entry_of_lane.get(outs[k]) if k < len(outs) else None
                    if target is not None:
                        outflow[n, a, target[0], target[1]] += 1.0
        return inflow, outflow


def _entries(links: tuple[str, ...], dedupe: bool) -> tuple[tuple[int, ...], ...]:
    """State entries of one node: one per link, or one per distinct lane (first-seen order);
    a link index without a lane (``""``, unused in a custom network) has none."""
    if not dedupe:
        return tuple((k,) for k, lane in enumerate(links) if lane)
    groups: dict[str, list[int]] = {}
    for k, lane in enumerate(links):
        if lane:
            groups.setdefault(lane, []).append(k)
    return tuple(tuple(g) for g in groups.values())


class _Index:
    """Assigns consecutive indices to distinct ids, in first-seen order."""

    def __init__(self) -> None:
        self.ids: dict[str, int] = {}

    def __call__(self, key: str) -> int:
        return self.ids.setdefault(key, len(self.ids))

    def tuple(self) -> tuple[str, ...]:
        return tuple(self.ids)


def _assemble(agent_ids: Sequence[str], phases: Sequence[Sequence[str]],
              links: Sequence[tuple[str, ...]], dedupe: bool,
              wave_lanes: Callable[[int, str], tuple[str, ...]],
              wave_scale: Callable[[int, str], float], wave_domain: str, reward_domain: str,
              reward_cap: float, out_links: Sequence[tuple[str, ...]] = ()) -> Layout:
    """Build the weight matrices of a :class:`Layout`.

    ``wave_lanes(n, lane)`` lists the lanes summed into an entry of agent ``n`` whose link lane
    is ``lane`` (the link lane first), ``wave_scale(n, lane)`` is the entry's divisor (1, or its
    capacity in vehicles). The reward and the wait state read the link lane (grid: its detector).
    """
    entries = tuple(_entries(lk, dedupe) for lk in links)
    N, S = len(agent_ids), max(len(e) for e in entries)
    w_idx, r_idx, q_idx = _Index(), _Index(), _Index()
    w_rows, r_rows, q_rows = [], [], []  # (source index, ..., value) triples
    e_total = 0
    source = np.full((N, S), -1, dtype=np.int64)
    for n, node_entries in enumerate(entries):
        for s, group in enumerate(node_entries):
            lane = links[n][group[0]]
            lanes = wave_lanes(n, lane)
            for extra in lanes:
                w_rows.append((w_idx(extra if wave_domain == "lane" else lane), n, s,
                               1.0 / wave_scale(n, lane)))
                q_rows.append((q_idx(extra), e_total))
            r_rows.append((r_idx(lane), n))
            source[n, s] = r_idx(lane)
            e_total += 1
    wave = np.zeros((len(w_idx.ids), N, S))
    for k, n, s, v in w_rows:
        wave[k, n, s] += v
    reward = np.zeros((len(r_idx.ids), N))
    for k, n in r_rows:
        reward[k, n] += 1.0
    queue = np.zeros((len(q_idx.ids), e_total))
    for k, e in q_rows:
        queue[k, e] += 1.0
    return Layout(tuple(agent_ids), tuple(map(tuple, phases)), tuple(map(tuple, links)), entries,
                  wave_domain, w_idx.tuple(), wave, reward_domain, r_idx.tuple(), reward,
                  reward_cap, source, q_idx.tuple(), queue, tuple(map(tuple, out_links)))


def grid_layout(facts: NetFacts, geometry: GridGeometry, dedupe: bool) -> Layout:
    """The grid: every node has the 12 links and the 5 phases of docs/environments.md,
    "ATSC Grid: links and phases".

    Wave and reward read the E2 detector whose id is the link's lane id; ``avg_queue`` reads the
    whole lane (docs/environments.md, "ATSC: recorded metrics").
    """
    ids = geometry.agent_ids
    missing = [a for a in ids if a not in facts.tl_links]
    if missing:
        raise ValueError(f"grid network lacks traffic lights {missing[:3]}")
    links = [facts.tl_links[a] for a in ids]
    for a, lk in zip(ids, links):
        if len(lk) != len(GRID_PHASES[0]):
            raise ValueError(f"grid node {a} has {len(lk)} signal links, expected 12")
    return _assemble(ids, [GRID_PHASES] * len(ids), links, dedupe,
                     wave_lanes=lambda n, lane: (lane,), wave_scale=lambda n, lane: 1.0,
                     wave_domain="lanearea", reward_domain="lanearea", reward_cap=np.inf,
                     out_links=[facts.tl_out_links.get(a, ()) for a in ids])


def monaco_layout(facts: NetFacts, dedupe: bool) -> Layout:
    """Monaco: phase sets, extended lanes and capacities (docs/environments.md, "ATSC Monaco").

    Wave of an entry = vehicles on its lane and extended lanes / capacity (total length / 7.5 m);
    reward = min(halting on the link's own lane, 10); ``avg_queue`` sums lane and extended lanes.

    Raises:
        ValueError: the network does not have the 28 expected signals with matching link counts.
    """
    ids = sorted(monaco.NODE_PHASE_KEY)
    phases = [monaco.PHASE_SETS[monaco.NODE_PHASE_KEY[a]] for a in ids]
    links = []
    for a, ph in zip(ids, phases):
        if a not in facts.tl_links:
            raise ValueError(f"Monaco network lacks traffic light {a!r}")
        if len(facts.tl_links[a]) != len(ph[0]):
            raise ValueError(f"Monaco traffic light {a!r} has {len(facts.tl_links[a])} links; "
                             f"its phase set {monaco.NODE_PHASE_KEY[a]} needs {len(ph[0])}")
        links.append(facts.tl_links[a])

    def lanes(n: int, lane: str) -> tuple[str, ...]:
        out = (lane,) + monaco.EXTENDED_LANES.get((ids[n], lane), ())
        unknown = [x for x in out if x not in facts.lane_length]
        if unknown:
            raise ValueError(f"Monaco network lacks lane {unknown[0]!r}")
        return out

    def capacity(n: int, lane: str) -> float:
        return sum(facts.lane_length[x] for x in lanes(n, lane)) / monaco.VEHICLE_SPACING

    return _assemble(ids, phases, links, dedupe, wave_lanes=lanes, wave_scale=capacity,
                     wave_domain="lane", reward_domain="lane", reward_cap=monaco.QUEUE_MAX,
                     out_links=[facts.tl_out_links.get(a, ()) for a in ids])
