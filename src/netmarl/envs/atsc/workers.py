"""Copies of a scenario behind one interface: in-process (B = 1) or one worker process each.

libsumo holds one simulation per process, so B > 1 copies run in ``spawn``-ed worker processes,
each owning one :class:`~netmarl.envs.atsc.sim.SumoCopy`. Workers start once and are reused across
episodes; commands and arrays travel over pipes. Every wait on a worker has a timeout and checks
that the worker is alive, so a dead worker (or a dead SUMO) raises :class:`WorkerError` naming the
worker, its episode seed and the message, instead of hanging. On any worker error, on ``close`` and
on garbage collection every worker is stopped (and killed if it does not stop).
"""

from __future__ import annotations

import multiprocessing as mp
import signal
import time
import weakref
from collections.abc import Sequence
from typing import Any

from netmarl.envs.atsc.sim import SumoCopy

__all__ = ["WorkerError", "LocalCopies", "WorkerPool"]


class WorkerError(RuntimeError):
    """A simulation copy failed (its SUMO died, raised, or its worker stopped answering)."""


class LocalCopies:
    """Copies run in this process (used for B = 1). ``kwargs_list[b]`` builds copy ``b``."""

    def __init__(self, kwargs_list: Sequence[dict[str, Any]], timeout: float):
        self.copies = [SumoCopy(**kw) for kw in kwargs_list]

    def call(self, method: str, args: dict[int, tuple] | None = None) -> dict[int, Any]:
        """Run ``copy.method(*args[b])`` for every ``b`` in ``args`` (all copies if None)."""
        args = args if args is not None else {b: () for b in range(len(self.copies))}
        out = {}
        for b, a in args.items():
            copy = self.copies[b]
            try:
                out[b] = getattr(copy, method)(*a)
            except Exception as err:
                raise WorkerError(f"ATSC copy {b} (episode seed {copy.seed}) failed in {method}: "
                                  f"{type(err).__name__}: {err}") from err
        return out

    def close(self) -> None:
        for copy in self.copies:
            copy.close()
        self.copies = []


def _worker_main(conn: Any, kwargs: dict[str, Any]) -> None:
    """Worker loop: build one copy, then answer ``(method, args)`` commands until ``close``."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and closes us
    copy = None
    try:
        copy = SumoCopy(**kwargs)
        conn.send(("ok", None))
        while True:
            method, args = conn.recv()
            if method == "close":
                break
            try:
                conn.send(("ok", getattr(copy, method)(*args)))
            except Exception as err:  # reported to the parent, which closes every worker
                detail = copy.handle.last_error() if copy.cfg.backend == "traci" else ""
                conn.send(("error", f"{type(err).__name__}: {err}"
                                    + (f" (SUMO: {detail})" if detail else "")))
    except (EOFError, OSError):  # parent gone
        pass
    except Exception as err:  # construction failed
        try:
            conn.send(("error", f"{type(err).__name__}: {err}"))
        except OSError:
            pass
    finally:
        if copy is not None:
            copy.close()


def _shutdown(procs: list[Any], conns: list[Any]) -> None:
    """Ask every worker to close, then terminate / kill the ones still running."""
    for conn in conns:
        try:
            conn.send(("close", ()))
        except (OSError, ValueError):
            pass
    deadline = time.monotonic() + 10.0
    for p in procs:
        p.join(max(0.0, deadline - time.monotonic()))
    for p in procs:
        if p.is_alive():
            p.terminate()
            p.join(2.0)
        if p.is_alive():
            p.kill()
            p.join(2.0)
    for conn in conns:
        conn.close()


class WorkerPool:
    """One worker process per copy; ``call`` sends to all addressed workers, then collects.

    Args:
        kwargs_list: ``SumoCopy`` constructor arguments per copy.
        timeout: seconds to wait for any one reply.
    """

    def __init__(self, kwargs_list: Sequence[dict[str, Any]], timeout: float):
        ctx = mp.get_context("spawn")  # no fork: the parent may hold torch threads or SUMO
        self.timeout = timeout
        self.procs, self.conns = [], []
        self.seeds = [None] * len(kwargs_list)
        self._finalizer = weakref.finalize(self, _shutdown, self.procs, self.conns)
        for b, kw in enumerate(kwargs_list):
            parent, child = ctx.Pipe()
            proc = ctx.Process(target=_worker_main, args=(child, kw), daemon=True,
                               name=f"netmarl-atsc-worker{b}")
            proc.start()
            child.close()
            self.procs.append(proc)
            self.conns.append(parent)
        for b in range(len(self.procs)):
            self._receive(b, "start")

    @property
    def pids(self) -> list[int]:
        return [p.pid for p in self.procs]

    def _fail(self, b: int, what: str, message: str) -> None:
        seed = self.seeds[b]
        self.close()
        raise WorkerError(f"ATSC worker {b} (episode seed {seed}) failed in {what}: {message}")

    def _receive(self, b: int, what: str) -> Any:
        conn, proc = self.conns[b], self.procs[b]
        deadline = time.monotonic() + self.timeout
        while not conn.poll(0.2):
            if not proc.is_alive():
                self._fail(b, what, f"worker process died (exit code {proc.exitcode})")
            if time.monotonic() > deadline:
                self._fail(b, what, f"no reply within {self.timeout:g} s")
        try:
            status, value = conn.recv()
        except (EOFError, OSError):
            self._fail(b, what, f"worker process died (exit code {proc.exitcode})")
        if status != "ok":
            self._fail(b, what, value)
        return value

    def call(self, method: str, args: dict[int, tuple] | None = None) -> dict[int, Any]:
        """Run ``method(*args[b])`` in every addressed worker in parallel; results by ``b``."""
        if not self._finalizer.alive:
            raise WorkerError("the ATSC worker pool is closed")
        args = args if args is not None else {b: () for b in range(len(self.procs))}
        for b, a in args.items():
            if method == "reset":
                self.seeds[b] = a[0]
            try:
                self.conns[b].send((method, a))
            except (OSError, ValueError):
                self._fail(b, method, "worker pipe closed (worker died)")
        return {b: self._receive(b, method) for b in args}

    def close(self) -> None:
        self._finalizer()
