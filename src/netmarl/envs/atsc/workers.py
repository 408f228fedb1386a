"""Copies of a scenario behind one interface: in this process or one worker process each.

libsumo holds one simulation per process, and its results depend on the addresses its objects
get (``ATSCConfig.in_process``), so by default every copy runs in a worker process of its own,
started without address-space randomisation (Linux), each owning one
:class:`~netmarl.envs.atsc.sim.SumoCopy`. A worker is a fresh interpreter started with
``subprocess`` (``python -c "...worker_entry(fd)"``) and talks over a socket pair wrapped in a
``multiprocessing`` connection. Unlike ``multiprocessing``'s spawn, this never re-imports the
user's main script, so scripts need no ``if __name__ == "__main__"`` guard, and unlike fork it
inherits no simulator or torch state. Workers start once and are reused across
episodes; commands and arrays travel over pipes. Every wait on a worker has a timeout and checks
that the worker is alive, so a dead worker (or a dead SUMO) raises :class:`WorkerError` naming the
worker, its episode seed and the message, instead of hanging. On any worker error, on ``close`` and
on garbage collection every worker is stopped (and killed if it does not stop).
"""

from __future__ import annotations

import ctypes
import os
import signal
import socket
import subprocess
import sys
import time
import warnings
import weakref
from collections.abc import Mapping, Sequence
from multiprocessing.connection import Connection
from pathlib import Path
from typing import Any

from netmarl.envs.atsc.sim import SumoCopy
from netmarl.envs.base import SimulatorError

__all__ = ["WorkerError", "LocalCopies", "WorkerPool"]


class WorkerError(SimulatorError):
    """A simulation copy failed (its SUMO died, raised, or its worker stopped answering)."""


class LocalCopies:
    """Copies run in this process (``in_process=True``). ``kwargs_list[b]`` builds copy ``b``."""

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


def worker_entry(fd: int) -> None:
    """Entry point of a worker interpreter: serve the copy whose arguments arrive first."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)  # the parent handles Ctrl-C and closes us
    conn = Connection(fd)
    try:
        kwargs = conn.recv()
    except (EOFError, OSError):
        return
    _serve(conn, kwargs)


def _serve(conn: Any, kwargs: dict[str, Any]) -> None:
    """Worker loop: build one copy, then answer ``(method, args)`` commands until ``close``."""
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


#: Linux ``personality`` flag: no address-space layout randomisation for the process
ADDR_NO_RANDOMIZE = 0x0040000


def _fixed_addresses() -> None:
    """In the worker before ``exec`` (Linux): turn off address-space randomisation.

    SUMO's results depend on the addresses its objects get: with randomisation on, two fresh
    workers given the same seed and actions can part (a Monaco episode did, at step 1,064 of
    1,440). Failure is left silent here; the parent checks the flag and warns.
    """
    libc = ctypes.CDLL(None, use_errno=True)
    current = libc.personality(0xFFFFFFFF)  # query
    if current != -1:
        libc.personality(current | ADDR_NO_RANDOMIZE)


def _has_fixed_addresses(pid: int) -> bool:
    """Whether process ``pid`` runs without address-space randomisation (Linux)."""
    try:
        return bool(int(Path(f"/proc/{pid}/personality").read_text(), 16) & ADDR_NO_RANDOMIZE)
    except (OSError, ValueError):
        return False


def worker_environ(parent: Mapping[str, str], preload: str | None) -> dict[str, str]:
    """A worker's environment: ``parent``'s, with netmarl importable and ``preload`` (the
    ``sumo_preload`` library, if any) added to the ``LD_PRELOAD`` it inherits."""
    env = dict(parent)
    src_root = str(Path(__file__).resolve().parents[3])  # the folder holding netmarl/
    env["PYTHONPATH"] = os.pathsep.join(p for p in (src_root, env.get("PYTHONPATH")) if p)
    if preload:
        env["LD_PRELOAD"] = ":".join(p for p in (env.get("LD_PRELOAD"), preload) if p)
    return env


def _maps_file(pid: int, path: str) -> bool:
    """Whether process ``pid`` has the file ``path`` mapped (Linux ``/proc/PID/maps``)."""
    target = os.path.realpath(path)
    try:
        lines = Path(f"/proc/{pid}/maps").read_text().splitlines()
    except OSError:
        return False
    return any(line.split(maxsplit=5)[-1] == target for line in lines)


def _launch(b: int, kwargs: dict[str, Any]) -> tuple[subprocess.Popen, Connection]:
    """Start worker ``b`` as a fresh interpreter and send it the copy's arguments."""
    mine, theirs = socket.socketpair()
    fd = theirs.fileno()
    env = worker_environ(os.environ, kwargs["cfg"].sumo_preload)
    code = f"from netmarl.envs.atsc.workers import worker_entry; worker_entry({fd})"
    linux = sys.platform.startswith("linux")
    proc = subprocess.Popen([sys.executable, "-c", code], pass_fds=(fd,), env=env,
                            stdin=subprocess.DEVNULL,
                            preexec_fn=_fixed_addresses if linux else None)
    theirs.close()
    if not (linux and _has_fixed_addresses(proc.pid)):  # shown once: one warning location
        warnings.warn("SUMO workers run with address-space randomisation (could not turn it off "
                      "here); ATSC trajectories may differ between runs with the same seeds",
                      RuntimeWarning, stacklevel=2)
    conn = Connection(mine.detach())
    conn.send(kwargs)
    return proc, conn


def _shutdown(procs: list[Any], conns: list[Any]) -> None:
    """Ask every worker to close, then terminate / kill the ones still running."""
    for conn in conns:
        try:
            conn.send(("close", ()))
        except (OSError, ValueError):
            pass
    deadline = time.monotonic() + 10.0
    for p in procs:
        try:
            p.wait(max(0.01, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            pass
    for p in procs:
        for stop in (p.terminate, p.kill):
            if p.poll() is None:
                stop()
                try:
                    p.wait(2.0)
                except subprocess.TimeoutExpired:
                    pass
    for conn in conns:
        conn.close()


class WorkerPool:
    """One worker process per copy; ``call`` sends to all addressed workers, then collects.

    Args:
        kwargs_list: ``SumoCopy`` constructor arguments per copy.
        timeout: seconds to wait for any one reply.
    """

    def __init__(self, kwargs_list: Sequence[dict[str, Any]], timeout: float):
        self.timeout = timeout
        self.procs: list[subprocess.Popen] = []
        self.conns: list[Connection] = []
        self.seeds = [None] * len(kwargs_list)
        self._finalizer = weakref.finalize(self, _shutdown, self.procs, self.conns)
        for b, kw in enumerate(kwargs_list):
            proc, conn = _launch(b, kw)
            self.procs.append(proc)
            self.conns.append(conn)
        for b in range(len(self.procs)):
            self._receive(b, "start")
        preload = kwargs_list[0]["cfg"].sumo_preload if kwargs_list else None
        for b, proc in enumerate(self.procs):  # ld.so skips a bad preload with a message only
            if preload and not _maps_file(proc.pid, preload):
                self._fail(b, "start", f"it did not load sumo_preload {preload} (not a shared "
                                       f"library for this machine? see the worker's stderr)")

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
            if proc.poll() is not None:
                self._fail(b, what, f"worker process died ({_exit_text(proc)})")
            if time.monotonic() > deadline:
                self._fail(b, what, f"no reply within {self.timeout:g} s")
        try:
            status, value = conn.recv()
        except (EOFError, OSError):
            self._fail(b, what, f"worker process died ({_exit_text(proc)})")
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


def _exit_text(proc: Any, wait_s: float = 2.0) -> str:
    """How a worker process ended: ``exit code N`` or ``killed by signal N (SIGKILL)``."""
    try:
        code = proc.wait(timeout=wait_s)
    except subprocess.TimeoutExpired:
        return "its pipe closed; the process has not exited"
    if code < 0:
        try:
            name = signal.Signals(-code).name
        except ValueError:
            name = "unknown signal"
        return f"killed by signal {-code} ({name})"
    return f"exit code {code}"
