"""Stopping a training gracefully on SIGINT or SIGTERM.

:class:`StopOnSignal` turns the first signal into a request that the training loop honours
between updates (it writes a checkpoint, then raises :class:`TrainingInterrupted`); the
command then exits with ``128 + signum`` (130, 143), and the same command resumes.
"""

from __future__ import annotations

import signal
import sys
import threading
import time
from collections.abc import Callable
from typing import Any

__all__ = ["StopOnSignal", "TrainingInterrupted", "stop_message"]


class TrainingInterrupted(Exception):
    """Training stopped on SIGINT or SIGTERM after its checkpoint was written (or could not be).

    Attributes:
        signum: the signal; the command exits with ``128 + signum`` (130, 143).
    """

    def __init__(self, signum: int, message: str):
        super().__init__(message)
        self.signum = signum


class StopOnSignal:
    """Turn SIGINT and SIGTERM into a stop request that the training loop honours between
    updates (``signum`` is set; the loop reads it).

    Installed only in the main thread, and not for a signal the process ignores (a sweep's
    workers ignore SIGINT: their parent passes every stop on as SIGTERM). A second signal
    exits at once with ``128 + signum``, without a checkpoint, except a SIGTERM within
    ``DUPLICATE_S`` of the first: a SIGTERM sent to a whole process group (``kill -- -PGID``,
    a batch scheduler, ``docker stop``) reaches a sweep's trainings both directly and passed
    on by the sweep, and that is one stop, which must still checkpoint.
    """

    SIGNALS = (signal.SIGINT, signal.SIGTERM)
    DUPLICATE_S = 2.0

    def __init__(self, clock: Callable[[], float] = time.monotonic) -> None:
        self.signum: int | None = None
        self._previous: dict[int, Any] = {}
        self._clock = clock
        self._first_at = 0.0

    def __enter__(self) -> StopOnSignal:
        if threading.current_thread() is threading.main_thread():
            for sig in self.SIGNALS:
                if signal.getsignal(sig) is not signal.SIG_IGN:
                    self._previous[sig] = signal.signal(sig, self._handle)
        return self

    def __exit__(self, *exc: object) -> None:
        for sig, handler in self._previous.items():
            signal.signal(sig, handler)

    def _handle(self, signum: int, frame: Any) -> None:
        if self.signum is not None:
            if (signum == self.signum == signal.SIGTERM
                    and self._clock() - self._first_at < self.DUPLICATE_S):
                return  # the same group-wide stop, delivered twice
            print(f"netmarl train: second {signal.Signals(signum).name}: stopping now, "
                  "without a checkpoint", file=sys.stderr)
            raise SystemExit(128 + signum)
        self.signum, self._first_at = signum, self._clock()
        print(f"netmarl train: {signal.Signals(signum).name} received: finishing the current "
              "update, then writing a checkpoint (send it again to stop at once)",
              file=sys.stderr)


def stop_message(signum: int, env_steps: int, checkpoint: object) -> str:
    """The one line a stop ends with: the signal, the step and the checkpoint written."""
    return (f"stopped by {signal.Signals(signum).name} at step {env_steps:,}; wrote "
            f"{checkpoint}; the same command resumes")
