"""What every benchmark module shares: result files, statistics, timers, fresh processes."""

from __future__ import annotations

import datetime as dt
import hashlib
import json
import os
import platform
import statistics
import subprocess
import sys
import tempfile
import time
from collections.abc import Callable, Iterable, Mapping
from pathlib import Path
from typing import Any

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
RESULTS = HERE / "results"
#: Debian's ``libjemalloc2``, the allocator the ATSC comparisons use
JEMALLOC = "/usr/lib/x86_64-linux-gnu/libjemalloc.so.2"


# ---------------------------------------------------------------------------- statistics
def stats(values: Iterable[float]) -> dict[str, float]:
    """Median, min, max and count of ``values``."""
    values = list(values)
    return {"median": statistics.median(values), "min": min(values), "max": max(values),
            "reps": len(values)}


def median_range(values: Iterable[float]) -> tuple[float, list[float]]:
    """The median of ``values`` and ``[min, max]``."""
    values = list(values)
    return float(np.median(values)), [min(values), max(values)]


def loglog_slope(x: Iterable[float], y: Iterable[float]) -> float:
    """Slope of a least-squares line through ``(log x, log y)``."""
    return float(np.polyfit(np.log(list(x)), np.log(list(y)), 1)[0])


# ---------------------------------------------------------------------------- result files
def machine() -> dict[str, Any]:
    """The machine and the versions a figure depends on."""
    import torch

    import netmarl

    info: dict[str, Any] = {"platform": platform.platform(), "cpus": os.cpu_count(),
                            "python": platform.python_version(), "torch": torch.__version__,
                            "numpy": np.__version__, "netmarl": netmarl.__version__}
    try:
        from netmarl.envs.atsc.grid import sumo_version

        info["sumo"] = sumo_version()
    except (ImportError, OSError, subprocess.SubprocessError):
        pass  # no SUMO here: the CACC figures do not need it
    return info


def write_result(path: Path, data: Mapping[str, Any], command: str) -> None:
    """``data`` as JSON at ``path``, after the command that measured it and the machine."""
    path.parent.mkdir(parents=True, exist_ok=True)
    doc = {"command": command,
           "date": dt.datetime.now(dt.timezone.utc).isoformat(timespec="seconds"),
           "machine": machine(), "load_1min_at_end": os.getloadavg()[0], **data}
    path.write_text(json.dumps(doc, indent=2) + "\n")
    print(f"wrote {path}")


def read_result(path: Path) -> dict[str, Any] | None:
    """A result file, or None if it does not exist."""
    return json.loads(path.read_text()) if path.is_file() else None


def parse_assignments(pairs: Iterable[str], flag: str) -> dict[str, str]:
    """``["KEY=VALUE", ...]`` -> ``{KEY: VALUE}``; ``flag`` names the option in errors."""
    out = {}
    for pair in pairs:
        key, sep, value = pair.partition("=")
        if not sep or not key.strip():
            raise ValueError(f"{flag} {pair!r}: expected KEY=VALUE")
        out[key.strip()] = value
    return out


def parse_overrides(pairs: Iterable[str], flag: str = "--set") -> dict[str, Any]:
    """Training overrides as ``netmarl train --set`` reads them (YAML scalars)."""
    from netmarl.config import parse_value

    return {k: parse_value(v) for k, v in parse_assignments(pairs, flag).items()}


# ---------------------------------------------------------------------------- processes
#: run in a fresh interpreter by :func:`in_fresh_process`
_CHILD = ("import importlib, json, sys; sys.path.insert(0, sys.argv[1]); "
          "module, name = sys.argv[2].rsplit('.', 1); "
          "out = getattr(importlib.import_module(module), name)(**json.loads(sys.argv[3])); "
          "open(sys.argv[4], 'w').write(json.dumps(out))")


def in_fresh_process(function: str, kwargs: Mapping[str, Any],
                     env: Mapping[str, str] | None = None, src: Path | None = None,
                     timeout: float = 3600) -> Any:
    """``function(**kwargs)`` in a new interpreter, as ``netmarl train`` runs one training per
    process; returns its (JSON) result.

    ``function``: ``"module.name"``, a module of this folder. ``env``: variables set for the
    child on top of this process's (``LD_PRELOAD``, for example). ``src``: a netmarl source
    tree put first on the child's ``PYTHONPATH`` (another revision's ``src/``).
    """
    child_env = dict(os.environ) | dict(env or {})
    if src is not None:
        child_env["PYTHONPATH"] = os.pathsep.join(
            p for p in (str(src), child_env.get("PYTHONPATH", "")) if p)
    with tempfile.TemporaryDirectory(prefix="netmarl-bench-") as tmp:
        out = Path(tmp) / "result.json"
        subprocess.run([sys.executable, "-c", _CHILD, str(HERE), function, json.dumps(kwargs),
                        str(out)], check=True, env=child_env, cwd=ROOT,
                       stdout=subprocess.DEVNULL, timeout=timeout)
        return json.loads(out.read_text())


# ---------------------------------------------------------------------------- timers
class CallTimer:
    """Wall seconds spent inside chosen callables, by name (``spent``).

    :meth:`wrap` replaces ``owner.attr`` by a timed wrapper until :meth:`restore`, which puts a
    class attribute back (libsumo's ``simulation.step``) and removes an instance attribute so
    that the method of the class shows again.
    """

    def __init__(self) -> None:
        self.spent: dict[str, float] = {}
        self._originals: list[tuple[object, str, Callable, bool]] = []

    def wrap(self, key: str, owner: object, attr: str) -> None:
        real = getattr(owner, attr)
        self._originals.append((owner, attr, real, attr in vars(owner)))
        self.spent.setdefault(key, 0.0)

        def timed(*args, **kwargs):
            t = time.perf_counter()
            try:
                return real(*args, **kwargs)
            finally:
                self.spent[key] += time.perf_counter() - t

        setattr(owner, attr, timed)

    def reset(self) -> None:
        self.spent = dict.fromkeys(self.spent, 0.0)

    def restore(self) -> None:
        for owner, attr, real, own in reversed(self._originals):
            if own:
                setattr(owner, attr, real)
            else:
                delattr(owner, attr)
        self._originals = []


def sumo_seconds(env: Any) -> float | None:
    """Wall seconds copy 0 has spent inside SUMO's stepping so far (the environment's own
    counter, ``metrics()["sumo_step_wall_s"]``, so SUMO may run in this process or in its
    worker), or None where that means nothing: not ATSC, several copies (they step in
    parallel), or TraCI (its counter holds the round trips)."""
    config = getattr(env, "config", None)
    if env.num_envs != 1 or getattr(config, "backend", None) != "libsumo":
        return None
    try:
        return float(env.metrics()["sumo_step_wall_s"][0])
    except (AttributeError, KeyError):
        return None


def params_digest(policy: Any) -> str:
    """First 16 hex digits of the SHA-256 of a policy's parameters: equal trajectories give
    equal digests (fixed seeds)."""
    return hashlib.sha256(b"".join(p.detach().numpy().tobytes()
                                   for p in policy.parameters())).hexdigest()[:16]
