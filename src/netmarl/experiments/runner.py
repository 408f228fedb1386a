"""Sweep executors: a local process pool (spawn) or Ray tasks, with progress and a results CSV.

Both executors hand each :class:`~netmarl.experiments.sweep.SweepPoint` to
:func:`~netmarl.experiments.sweep.run_point` (a top-level, picklable function) and collect the
result rows as they arrive, so one failed run never stops the others. Every finished run prints
one line; an overall bar shows done / running / failed and the ETA. ``<root>/sweep_results.csv``
is rewritten (atomically) after every result, so an interrupted sweep leaves what it finished,
and rebuilt from the run folders at the end. A sweep holds an ``flock`` on ``<root>/.sweep.lock``
for its whole life, so a second sweep on the same root is refused (docs/reliability.md).
"""

from __future__ import annotations

import contextlib
import csv
import io
import multiprocessing
import os
import signal
import sys
import threading
import time
from collections.abc import Callable, Iterable, Iterator
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any

from netmarl.experiments.sweep import (
    RESULT_FIELDS,
    RESULT_TAIL,
    SweepPoint,
    SweepSpec,
    failed_result,
    grid_columns,
    rebuilt_result,
    run_point,
    skipped_result,
)
from netmarl.runs import FileLock, RunLockedError
from netmarl.stopping import TrainingInterrupted

__all__ = ["run_sweep", "SweepProgress", "RunFn"]

RunFn = Callable[[SweepPoint], dict[str, Any]]
OnDone = Callable[[dict[str, Any]], None]


class SweepProgress:
    """One line per finished run plus an overall rich bar (done / running / failed, ETA).

    Args:
        total: runs to execute (skipped ones excluded).
        capacity: runs that can execute at once (workers or Ray CPUs).
        enabled: draw the bar (the per-run lines are printed either way).
    """

    def __init__(self, total: int, capacity: int, enabled: bool = True) -> None:
        from rich.console import Console
        from rich.progress import (
            BarColumn,
            MofNCompleteColumn,
            Progress,
            TextColumn,
            TimeElapsedColumn,
            TimeRemainingColumn,
        )

        self.total, self.capacity = total, max(1, capacity)
        self.done = self.failed = 0
        self.console = Console(highlight=False)
        self._bar = Progress(TextColumn("sweep"), BarColumn(), MofNCompleteColumn(),
                             TextColumn("{task.description}"), TimeElapsedColumn(),
                             TextColumn("ETA"), TimeRemainingColumn(), console=self.console,
                             disable=not enabled, transient=False)
        self._task = self._bar.add_task(self._status(), total=total)

    def _status(self) -> str:
        running = min(self.capacity, self.total - self.done)
        return f"running {running} · failed {self.failed}"

    def __enter__(self) -> SweepProgress:
        self._bar.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._bar.stop()

    def finished(self, row: dict[str, Any]) -> None:
        """Report one finished run (its result row) and advance the bar."""
        self.done += 1
        self.failed += row["status"] == "failed"
        self._bar.console.print(f"[{self.done:>{len(str(self.total))}}/{self.total}] "
                                f"{describe(row)}", markup=False, soft_wrap=True)
        self._bar.update(self._task, advance=1, description=self._status())


def describe(row: dict[str, Any]) -> str:
    """A result row as one progress line."""
    name = f"{row['scenario']}/{row['label']}/seed{row['seed']}"
    if row["status"] == "failed":
        return f"FAILED  {name}: {row['error']}"
    extra = "".join(f", {k} {row[k]:.2f}" for k in ("avg_queue_length", "trip_delay_s")
                    if row.get(k) is not None)
    return (f"{row['status']:<7s} {name}: reward {row['mean_reward']:.2f} +- "
            f"{row['std_reward']:.2f} per step over {row['episodes']} episodes{extra}, "
            f"{row['trained_steps']} steps, {row['wall_s']:.1f} s")


def write_results(path: Path, rows: Iterable[dict[str, Any]], grid: list[str]) -> None:
    """Write ``sweep_results.csv`` atomically (temp file + rename)."""
    fields = [*RESULT_FIELDS, *grid, *RESULT_TAIL]
    buf = io.StringIO()
    writer = csv.DictWriter(buf, fields, lineterminator="\n", extrasaction="ignore")
    writer.writeheader()
    writer.writerows({k: ("" if v is None else v) for k, v in row.items()} for row in rows)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(f".{path.name}.tmp-{os.getpid()}")
    tmp.write_text(buf.getvalue(), encoding="utf-8")
    os.replace(tmp, path)


#: the sweep process that started this worker (set by the worker initializer)
_SWEEP_PID: int | None = None
#: set by the sweep process when it stops (a multiprocessing Event shared with every worker)
_SWEEP_STOPPED: Any = None


def _init_worker(stopped: Any) -> None:
    """Worker initializer: ignore SIGINT (the sweep process passes a stop on as SIGTERM, so
    a Ctrl-C that reaches the whole process group counts once), keep the sweep's stop flag,
    and watch the sweep process: when it dies (a killed sweep would otherwise leave its
    trainings running, holding their locks) the worker sends itself one SIGTERM, so its
    training checkpoints and stops, and :func:`_run_in_worker` then ends the worker. (Linux's
    PR_SET_PDEATHSIG would signal once per exiting thread of the sweep, and a second SIGTERM
    means "stop without a checkpoint".)
    """
    global _SWEEP_PID, _SWEEP_STOPPED
    _SWEEP_PID = os.getppid()
    _SWEEP_STOPPED = stopped
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    threading.Thread(target=_stop_when_orphaned, args=(_SWEEP_PID,), daemon=True,
                     name="netmarl-parent-watch").start()


def _stop_when_orphaned(parent: int, poll_s: float = 0.25) -> None:
    while os.getppid() == parent:
        time.sleep(poll_s)
    os.kill(os.getpid(), signal.SIGTERM)


def _run_in_worker(run_fn: RunFn, point: SweepPoint) -> dict[str, Any] | None:
    """Run one point, unless the sweep has stopped; a worker whose sweep process has died
    exits instead of returning (no one would read its result, and the pool's queue would keep
    it waiting for ever)."""
    if _SWEEP_STOPPED is not None and _SWEEP_STOPPED.is_set():
        return None  # queued to this worker before the stop (the pool hands tasks out early)
    try:
        return run_fn(point)
    finally:  # also after a second SIGTERM's SystemExit, which the pool would catch
        if _SWEEP_PID is not None and os.getppid() != _SWEEP_PID:
            os._exit(128 + signal.SIGTERM)


#: seconds a stopped Ray sweep waits for its cancelled tasks before shutting Ray down
RAY_STOP_WAIT_S = 300


class SweepInterrupted(TrainingInterrupted):
    """The sweep stopped on SIGINT or SIGTERM once its running trainings had checkpointed."""

    def __init__(self, signum: int):
        super().__init__(signum, f"stopped by {signal.Signals(signum).name}; the running "
                         "points checkpointed; the same command resumes them")


@contextlib.contextmanager
def _forward_stops(forward: Callable[[], None]) -> Iterator[None]:
    """In the main thread, turn SIGINT and SIGTERM into :class:`SweepInterrupted` after
    ``forward()`` has passed the stop on to the workers."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def handle(signum: int, frame: Any) -> None:
        signal.signal(signal.SIGINT, signal.SIG_IGN)  # the shutdown below must finish
        signal.signal(signal.SIGTERM, signal.SIG_IGN)
        print(f"netmarl sweep: {signal.Signals(signum).name} received: asking the running "
              "points to checkpoint and stop", file=sys.stderr)
        forward()
        raise SweepInterrupted(signum)

    previous = {sig: signal.signal(sig, handle) for sig in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield
    finally:
        for sig, handler in previous.items():
            signal.signal(sig, handler)


def _run_local(points: list[SweepPoint], workers: int, run_fn: RunFn, on_done: OnDone) -> None:
    """Each point in a spawned worker process; results handled as they complete. A stop
    (SIGINT, SIGTERM) reaches every worker as SIGTERM and waits for their checkpoints."""
    context = multiprocessing.get_context("spawn")
    stopped = context.Event()
    pool = ProcessPoolExecutor(max_workers=workers, mp_context=context,
                               initializer=_init_worker, initargs=(stopped,))

    def forward() -> None:
        stopped.set()  # a point already handed to a worker must not start after the stop
        for proc in list(getattr(pool, "_processes", {}).values()):
            with contextlib.suppress(ProcessLookupError):
                os.kill(proc.pid, signal.SIGTERM)

    try:
        with _forward_stops(forward):
            futures = {pool.submit(_run_in_worker, run_fn, p): p for p in points}
            for future in as_completed(futures):
                try:
                    row = future.result()
                except Exception as err:  # noqa: BLE001 - e.g. a worker killed by the OS
                    row = failed_result(futures[future], err)
                if row is not None:  # None: a point the stopped sweep never started
                    on_done(row)
    except BaseException:
        pool.shutdown(wait=True, cancel_futures=True)
        raise
    pool.shutdown(wait=True)


def _import_ray() -> Any:
    try:
        import ray
    except ImportError:
        raise RuntimeError("the Ray executor needs ray: pip install 'netmarl[sweep]'") from None
    return ray


def _ray_connect(ray: Any, address: str, workers: int) -> bool:
    """Connect to (or, for ``local``, start) Ray; True if this call must shut it down."""
    if ray.is_initialized():  # e.g. a test or a notebook already called ray.init
        return False
    if address == "local":
        # the node address is loopback, but Ray's servers still listen on every interface:
        # check_spec refuses "local" unless the user accepted that (ray_listen_all)
        ray.init(num_cpus=workers if workers > 1 else None, include_dashboard=False,
                 log_to_driver=True, _node_ip_address="127.0.0.1")
    else:
        ray.init(address=address, log_to_driver=True)
    return True


def _ray_capacity(ray: Any) -> int:
    try:
        return int(ray.cluster_resources().get("CPU", 1))
    except Exception:  # noqa: BLE001 - capacity only feeds the progress line
        return 1


def _run_ray(points: list[SweepPoint], address: str, workers: int, run_fn: RunFn,
             on_done: OnDone, on_capacity: Callable[[int], None]) -> None:
    """Each point a Ray task with ``num_cpus=1``; results gathered with ``ray.wait``."""
    ray = _import_ray()
    owned = _ray_connect(ray, address, workers)
    pending: dict[Any, SweepPoint] = {}

    def forward() -> None:  # Ray delivers a cancel to a running task as SIGINT
        for ref in list(pending):
            with contextlib.suppress(Exception):
                ray.cancel(ref)

    try:
        on_capacity(_ray_capacity(ray))
        task = ray.remote(num_cpus=1, max_retries=0)(run_fn)
        with _forward_stops(forward):
            pending.update({task.remote(p): p for p in points})
            try:
                _gather_ray(ray, pending, on_done)
            except SweepInterrupted:  # let the cancelled tasks write their checkpoints
                ray.wait(list(pending), num_returns=len(pending), timeout=RAY_STOP_WAIT_S)
                raise
    finally:
        if owned:
            ray.shutdown()


def _gather_ray(ray: Any, pending: dict[Any, SweepPoint], on_done: OnDone) -> None:
    """Hand each finished task's row to ``on_done`` until none is pending."""
    while pending:
        ready, _ = ray.wait(list(pending), num_returns=1)
        for ref in ready:
            point = pending.pop(ref)
            try:
                row = ray.get(ref)
            except Exception as err:  # noqa: BLE001 - a task that died
                row = failed_result(point, err)
            on_done(row)


def run_sweep(spec: SweepSpec, points: list[SweepPoint], progress: bool = True,
              run_fn: RunFn = run_point) -> list[dict[str, Any]]:
    """Run every point not yet finished; returns one result row per point (in point order).

    Args:
        spec: the sweep (root, workers, ray_address).
        points: its expanded points (:func:`~netmarl.experiments.sweep.expand`).
        progress: draw the overall bar.
        run_fn: the per-point function (a picklable top-level function).

    Returns:
        Rows with ``status`` ``ok``, ``skipped`` or ``failed`` (also written to
        ``<root>/sweep_results.csv``).

    Raises:
        RunLockedError: another sweep holds the root (one line naming its PID and host); the
            lock of a sweep killed with ``kill -9`` is gone with it and is taken over.
    """
    root = Path(spec.root).expanduser().resolve()
    root.mkdir(parents=True, exist_ok=True)
    lock = FileLock(root / SWEEP_LOCK)
    if not lock.acquire():
        raise RunLockedError(f"sweep root {root} is in use by another sweep, {lock.holder()} "
                             f"(lock file {lock.path})")
    try:
        return _run_locked(spec, points, progress, run_fn, root)
    finally:
        lock.release()


#: the lock file of a sweep root
SWEEP_LOCK = ".sweep.lock"


def _run_locked(spec: SweepSpec, points: list[SweepPoint], progress: bool, run_fn: RunFn,
                root: Path) -> list[dict[str, Any]]:
    rows: dict[str, dict[str, Any]] = {}
    todo = []
    for p in points:
        try:
            done = skipped_result(p)
        except ValueError as err:  # e.g. the run folder holds another config
            done = failed_result(p, err)
        if done is None:
            todo.append(p)
        else:
            rows[p.run_dir] = done
    csv_path = root / "sweep_results.csv"
    grid = grid_columns(points)

    def ordered() -> list[dict[str, Any]]:
        return [rows[p.run_dir] for p in points if p.run_dir in rows]

    _announce(len(points), rows)
    bar = SweepProgress(len(todo), spec.workers, enabled=progress and bool(todo))

    def on_done(row: dict[str, Any]) -> None:
        rows[row["run_dir"]] = row
        bar.finished(row)
        write_results(csv_path, ordered(), grid)

    with bar:
        if spec.ray_address and todo:
            _run_ray(todo, spec.ray_address, spec.workers, run_fn, on_done,
                     lambda n: setattr(bar, "capacity", max(1, n)))
        elif todo:
            _run_local(todo, spec.workers, run_fn, on_done)
    for p in points:  # the results as the run folders hold them now
        final = rebuilt_result(p, rows.get(p.run_dir))
        if final is not None:
            rows[p.run_dir] = final
    write_results(csv_path, ordered(), grid)
    return ordered()


def _announce(total: int, rows: dict[str, dict[str, Any]]) -> None:
    skipped = sum(r["status"] == "skipped" for r in rows.values())
    failed = [r for r in rows.values() if r["status"] == "failed"]
    print(f"sweep: {total} runs, {skipped} already finished (skipped), "
          f"{total - len(rows)} to run")
    for row in failed:
        print(f"FAILED  {row['scenario']}/{row['label']}/seed{row['seed']}: {row['error']}")
