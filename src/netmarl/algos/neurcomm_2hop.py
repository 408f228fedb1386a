"""NeurComm-2Hop: NeurComm over the two-hop neighbourhood (paper App. C; docs/algorithms.md,
"NeurComm-2Hop reading").

PROTOCOL: exactly :class:`~netmarl.algos.neurcomm.NeurComm`, but every neighbour set is
``{j : 1 <= d(i, j) <= 2}`` (the 2-hop mask left commented out in the reference CACC env): state
encoder, fingerprints, hidden-state messages and the critic's neighbour actions all cover up to
four neighbours on a chain. Rewards are unchanged.
"""

from __future__ import annotations

from netmarl.algos.neurcomm import NeurComm


class NeurComm2Hop(NeurComm):
    hops = 2
