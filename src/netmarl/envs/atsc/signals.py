"""Signal-phase helpers: the reference's yellow transition rule (docs/environments.md,
"ATSC: control step").

A phase is a SUMO red-yellow-green string with one character per signal link (``G`` priority
green, ``g`` permissive green, ``r`` red, ``y`` yellow).
"""

from __future__ import annotations

from collections.abc import Sequence

__all__ = ["transition_state", "transition_table", "green_links"]

_GREEN = frozenset("Gg")


def transition_state(prev: str | None, new: str) -> str:
    """The 2 s "yellow" string shown when a node switches from phase ``prev`` to ``new``.

    Rule of docs/environments.md, "ATSC: control step": with no previous phase, or the same
    phase, the new green string is used.
    Otherwise a link that is green in ``prev`` and red in ``new`` shows ``y``; a link that is red
    in ``prev`` and green in ``new`` stays ``r``; every other link takes ``new``'s character. If no
    link goes from green to red, there is no yellow: the new green string is used unchanged.

    Example:
        >>> transition_state("GGgrrrGGgrrr", "rrrGrGrrrGrG")
        'yyyrrryyyrrr'
        >>> transition_state("rrrGGrrrrGGr", "rrrGGGrrrrrr")
        'rrrGGrrrryyr'
    """
    if prev is None or prev == new:
        return new
    if len(prev) != len(new):
        raise ValueError(f"phase strings differ in length: {prev!r} vs {new!r}")
    out = []
    any_yellow = False
    for old_c, new_c in zip(prev, new):
        if old_c in _GREEN and new_c == "r":
            out.append("y")
            any_yellow = True
        elif old_c == "r" and new_c in _GREEN:
            out.append("r")
        else:
            out.append(new_c)
    return "".join(out) if any_yellow else new


def transition_table(phases: Sequence[str]) -> list[list[str]]:
    """``table[p][a]``: the transition string from phase ``p`` to phase ``a`` of one node."""
    return [[transition_state(p, a) for a in phases] for p in phases]


def green_links(phase: str) -> list[bool]:
    """Per link: True where the phase string shows green (``G`` or ``g``)."""
    return [c in _GREEN for c in phase]
