"""AgentGraph: who talks to whom in a networked multi-agent system.

Agent ``i`` *lists* its neighbours ``N_i``: the agents it receives states, fingerprints and
messages from. Lists may be directed (Monaco: ``i`` lists ``j`` does not imply ``j`` lists
``i``). Hop distances are breadth-first depths along the lists, ``-1`` where no path exists,
exactly as the reference computes them (docs/environments.md, "ATSC Monaco: neighbours and
distances").

The model side reads neighbours in ascending agent index (the reference's ``neighbor_mask``
order, docs/algorithms.md, item 3); ``listed`` order is kept for code that needs the scenario's
own order (the reference IA2C observation concatenation, quirk Q5 in docs/algorithms.md,
"Reference quirks").

Example:
    >>> g = AgentGraph.chain(4)
    >>> g.neighbors
    ((1,), (0, 2), (1, 3), (2,))
    >>> g.distances[0].tolist()
    [0, 1, 2, 3]
    >>> AgentGraph.grid(2, 2).k_hop(2).neighbors[0]
    (1, 2, 3)
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping, Sequence
from functools import cached_property

import numpy as np

__all__ = ["AgentGraph"]


class AgentGraph:
    """Ordered, possibly directed neighbour lists over agent ids.

    Args:
        agent_ids: the agents, in index order (index ``i`` is the row of every ``[N, ...]``
            array in the library).
        neighbors: for each agent id, the ids of its neighbours in the scenario's order.
            Agents missing from the mapping have no neighbours.

    Raises:
        ValueError: on an unknown id, a duplicate agent or neighbour, or a self-loop.
    """

    def __init__(self, agent_ids: Sequence[str], neighbors: Mapping[str, Sequence[str]]):
        ids = tuple(str(a) for a in agent_ids)
        if not ids:
            raise ValueError("AgentGraph needs at least one agent")
        if len(set(ids)) != len(ids):
            dup = next(a for a in ids if ids.count(a) > 1)
            raise ValueError(f"duplicate agent id {dup!r}")
        index = {a: i for i, a in enumerate(ids)}
        for owner in neighbors:
            if owner not in index:
                raise ValueError(f"neighbour list given for unknown agent id {owner!r}")
        listed: list[tuple[int, ...]] = []
        for a in ids:
            row = tuple(neighbors.get(a, ()))
            for b in row:
                if b not in index:
                    raise ValueError(f"agent {a!r} lists unknown neighbour id {b!r}")
                if b == a:
                    raise ValueError(f"agent {a!r} lists itself as a neighbour (self-loop)")
            if len(set(row)) != len(row):
                dup = next(b for b in row if row.count(b) > 1)
                raise ValueError(f"agent {a!r} lists neighbour {dup!r} twice")
            listed.append(tuple(index[b] for b in row))
        self.agent_ids: tuple[str, ...] = ids
        self.listed_neighbors: tuple[tuple[int, ...], ...] = tuple(listed)
        self.index: dict[str, int] = index

    # ------------------------------------------------------------------ constructors
    @classmethod
    def from_indices(cls, neighbors: Sequence[Sequence[int]], prefix: str = "a") -> AgentGraph:
        """Build from integer neighbour lists; agent ids become ``f"{prefix}{i}"``."""
        ids = [f"{prefix}{i}" for i in range(len(neighbors))]
        for i, row in enumerate(neighbors):
            for j in row:
                if not 0 <= int(j) < len(ids):
                    raise ValueError(f"agent {i} lists out-of-range neighbour index {j}")
        return cls(ids, {ids[i]: [ids[j] for j in row] for i, row in enumerate(neighbors)})

    @classmethod
    def chain(cls, n: int, prefix: str = "v") -> AgentGraph:
        """A platoon: vehicle ``i`` listens to ``i - 1`` and ``i + 1``
        (docs/environments.md, "CACC: platoon and constants")."""
        if n < 1:
            raise ValueError(f"chain needs n >= 1, got {n}")
        return cls.from_indices([[j for j in (i - 1, i + 1) if 0 <= j < n] for i in range(n)],
                                prefix)

    @classmethod
    def grid(cls, n_rows: int, n_cols: int, prefix: str = "nt") -> AgentGraph:
        """An ``n_rows x n_cols`` lattice named as the ATSC Grid (docs/environments.md,
        "ATSC Grid").

        Node ``k`` (1-based) sits at row ``(k-1) // n_cols`` (south to north) and column
        ``(k-1) % n_cols`` (west to east); neighbours are listed North, East, South, West.
        """
        if n_rows < 1 or n_cols < 1:
            raise ValueError(f"grid needs positive sizes, got {n_rows} x {n_cols}")
        rows: list[list[int]] = []
        for k in range(n_rows * n_cols):
            r, c = divmod(k, n_cols)
            row = []
            if r + 1 < n_rows:
                row.append(k + n_cols)  # north
            if c + 1 < n_cols:
                row.append(k + 1)  # east
            if r > 0:
                row.append(k - n_cols)  # south
            if c > 0:
                row.append(k - 1)  # west
            rows.append(row)
        ids = [f"{prefix}{k + 1}" for k in range(n_rows * n_cols)]
        return cls(ids, {ids[k]: [ids[j] for j in row] for k, row in enumerate(rows)})

    # ------------------------------------------------------------------ views
    @property
    def n_agents(self) -> int:
        return len(self.agent_ids)

    @cached_property
    def neighbors(self) -> tuple[tuple[int, ...], ...]:
        """Neighbour indices of every agent in ascending index order (the model's order)."""
        return tuple(tuple(sorted(row)) for row in self.listed_neighbors)

    @cached_property
    def degrees(self) -> np.ndarray:
        """Number of listed neighbours per agent, ``[N]`` int64."""
        return np.array([len(r) for r in self.listed_neighbors], dtype=np.int64)

    @property
    def max_degree(self) -> int:
        return int(self.degrees.max(initial=0))

    @cached_property
    def adjacency(self) -> np.ndarray:
        """``[N, N]`` bool: ``adjacency[i, j]`` is True when ``i`` lists ``j``."""
        adj = np.zeros((self.n_agents, self.n_agents), dtype=bool)
        for i, row in enumerate(self.listed_neighbors):
            adj[i, list(row)] = True
        return adj

    @cached_property
    def is_symmetric(self) -> bool:
        return bool((self.adjacency == self.adjacency.T).all())

    @cached_property
    def distances(self) -> np.ndarray:
        """``[N, N]`` int64 hop distances by BFS along the lists; ``-1`` = unreachable."""
        n = self.n_agents
        dist = np.full((n, n), -1, dtype=np.int64)
        for src in range(n):
            dist[src, src] = 0
            queue = deque([src])
            while queue:
                u = queue.popleft()
                for v in self.listed_neighbors[u]:
                    if dist[src, v] < 0:
                        dist[src, v] = dist[src, u] + 1
                        queue.append(v)
        dist.setflags(write=False)
        return dist

    def neighbor_index(self, order: str = "ascending") -> tuple[np.ndarray, np.ndarray]:
        """Padded neighbour table for batched gathers.

        Args:
            order: ``"ascending"`` (model order) or ``"listed"`` (the scenario's order).

        Returns:
            ``index [N, D_max]`` int64 (padding entries point at the agent itself, so a gather
            never goes out of range) and ``mask [N, D_max]`` bool (True for real neighbours).
        """
        rows = {"ascending": self.neighbors, "listed": self.listed_neighbors}.get(order)
        if rows is None:
            raise ValueError(f"order must be 'ascending' or 'listed', got {order!r}")
        d_max = max(self.max_degree, 1)
        index = np.repeat(np.arange(self.n_agents, dtype=np.int64)[:, None], d_max, axis=1)
        mask = np.zeros((self.n_agents, d_max), dtype=bool)
        for i, row in enumerate(rows):
            index[i, : len(row)] = row
            mask[i, : len(row)] = True
        return index, mask

    def k_hop(self, k: int) -> AgentGraph:
        """The graph whose neighbours are all agents at hop distance ``1..k`` (ascending).

        Used by NeurComm-2Hop (docs/algorithms.md, "NeurComm-2Hop reading").
        """
        if k < 1:
            raise ValueError(f"k_hop needs k >= 1, got {k}")
        d = self.distances
        rows = {
            self.agent_ids[i]: [self.agent_ids[j] for j in range(self.n_agents)
                                if 1 <= d[i, j] <= k]
            for i in range(self.n_agents)
        }
        return AgentGraph(self.agent_ids, rows)

    def __repr__(self) -> str:
        return (f"AgentGraph(n_agents={self.n_agents}, max_degree={self.max_degree}, "
                f"symmetric={self.is_symmetric})")

    def __eq__(self, other: object) -> bool:
        return (isinstance(other, AgentGraph) and self.agent_ids == other.agent_ids
                and self.listed_neighbors == other.listed_neighbors)

    def __hash__(self) -> int:
        return hash((self.agent_ids, self.listed_neighbors))
