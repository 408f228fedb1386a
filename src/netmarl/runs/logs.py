"""The run's logs: ``train.csv`` (an append-only CSV that a resume trims to its checkpoint)
and TensorBoard scalars."""

from __future__ import annotations

import csv
import io
import os
import warnings
from collections.abc import Mapping
from pathlib import Path
from typing import IO, Any

from netmarl.runs.files import atomic_write, first_line

__all__ = ["CsvLog", "ScalarLog", "upgrade_csv_header"]


def upgrade_csv_header(path: Path, fieldnames: list[str]) -> None:
    """Append the last of ``fieldnames`` to the header of a CSV written before that column
    existed (a ``train.csv`` from before ``env_restarts``).

    Old rows keep one field fewer, which CSV readers read as an empty last column.
    """
    if not path.is_file():
        return
    text = path.read_text(encoding="utf-8")
    header, sep, rest = text.partition("\n")
    if sep and header == ",".join(fieldnames[:-1]):
        tmp = path.with_name(path.name + ".upgrade")
        tmp.write_text(",".join(fieldnames) + "\n" + rest, encoding="utf-8")
        os.replace(tmp, path)


class CsvLog:
    """An append-only CSV log (``train.csv``: one row per episode), flushed after every row.

    Opening an existing file checks its header against ``fieldnames`` and drops a torn last
    line (a write cut short by a crash), so appended rows never merge with it.

    Args:
        path: the CSV file (created with a header if missing or empty).
        fieldnames: the columns, in order.
        fsync: also ``os.fsync`` after every row (durable against power loss; slower).

    Raises:
        ValueError: if the file's header differs from ``fieldnames``.
    """

    def __init__(self, path: str | Path, fieldnames: list[str], fsync: bool = False) -> None:
        self.path = Path(path)
        self.fieldnames = list(fieldnames)
        self._fsync = fsync
        if len(set(self.fieldnames)) != len(self.fieldnames) or not self.fieldnames:
            raise ValueError(f"fieldnames must be non-empty and unique, got {self.fieldnames}")
        text = self.path.read_text(encoding="utf-8") if self.path.is_file() else ""
        complete = text[: text.rfind("\n") + 1]
        if complete:
            self._check_header(complete)
        if complete != text:
            with open(self.path, "r+b") as fh:
                fh.truncate(len(complete.encode("utf-8")))
        self._fh = open(self.path, "a", encoding="utf-8", newline="", buffering=1)
        self._writer = csv.DictWriter(self._fh, self.fieldnames, restval="", lineterminator="\n")
        if not complete:
            self._writer.writeheader()
            self._sync()

    def _check_header(self, text: str) -> None:
        header = next(csv.reader([text.split("\n", 1)[0]]), [])
        if header != self.fieldnames:
            raise ValueError(
                f"{self.path} has columns {header}, expected {self.fieldnames}; "
                "it belongs to a different run layout"
            )

    @classmethod
    def resume(
        cls, path: str | Path, fieldnames: list[str], keep_until: int | float, key: str = "episode"
    ) -> CsvLog:
        """Open a log for a resumed run, dropping rows written after its checkpoint.

        Rows whose ``key`` is above ``keep_until`` and a torn last line are removed, and the file
        is rewritten atomically, so the resumed run appends with no duplicated or missing rows.

        Args:
            path: the CSV file (a missing file starts a new log).
            fieldnames: the columns, in order (must contain ``key``).
            keep_until: the last ``key`` value covered by the checkpoint being resumed.
            key: the column counting rows, e.g. ``episode``.

        Returns:
            The opened log.

        Raises:
            ValueError: if the header differs or a complete row has a non-numeric ``key``.
        """
        path = Path(path)
        if key not in fieldnames:
            raise ValueError(f"key {key!r} is not one of the fieldnames {list(fieldnames)}")
        if path.is_file():
            text = path.read_text(encoding="utf-8")
            complete = text[: text.rfind("\n") + 1]
            rows = list(csv.reader(complete.splitlines()))
            if rows and rows[0] != list(fieldnames):
                raise ValueError(f"{path} has columns {rows[0]}, expected {list(fieldnames)}")
            col = list(fieldnames).index(key)
            kept = [r for r in rows[1:] if cls._row_key(path, r, col, key) <= keep_until]
            atomic_write(path, lambda fh: cls._write_rows(fh, list(fieldnames), kept))
        return cls(path, fieldnames)

    @staticmethod
    def _row_key(path: Path, row: list[str], col: int, key: str) -> float:
        try:
            return float(row[col])
        except (IndexError, ValueError):
            raise ValueError(f"{path}: row {row} has no numeric {key!r}") from None

    @staticmethod
    def _write_rows(fh: IO[bytes], fieldnames: list[str], rows: list[list[str]]) -> None:
        buf = io.StringIO()
        csv.writer(buf, lineterminator="\n").writerows([fieldnames, *rows])
        fh.write(buf.getvalue().encode("utf-8"))

    def write(self, row: Mapping[str, Any]) -> None:
        """Append one row and flush it (missing fields are written empty).

        Args:
            row: values by column name.

        Raises:
            ValueError: if ``row`` has a field that is not a column.
        """
        unknown = [k for k in row if k not in self.fieldnames]
        if unknown:
            raise ValueError(f"{self.path}: unknown fields {unknown} (columns: {self.fieldnames})")
        self._writer.writerow(row)
        self._sync()

    def _sync(self) -> None:
        self._fh.flush()
        if self._fsync:
            os.fsync(self._fh.fileno())

    def close(self) -> None:
        """Flush and close the file (idempotent)."""
        if not self._fh.closed:
            self._sync()
            self._fh.close()

    def __enter__(self) -> CsvLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


class ScalarLog:
    """TensorBoard scalars via ``torch.utils.tensorboard.SummaryWriter``.

    If tensorboard cannot be imported, the log becomes a no-op after one warning.

    Args:
        tb_dir: the event-file folder (the run folder's ``tb/``).
        purge_step: on resume, the step resumed from; TensorBoard then hides events at or after
            it that an interrupted earlier process wrote, so curves have no doubled segment.
    """

    def __init__(self, tb_dir: str | Path, purge_step: int | None = None) -> None:
        self.tb_dir = Path(tb_dir)
        self._writer: Any = None
        try:
            from torch.utils.tensorboard import SummaryWriter
        except ImportError as err:
            warnings.warn(
                f"TensorBoard logging disabled ({first_line(err)}); CSV logs are still written",
                RuntimeWarning,
                stacklevel=2,
            )
            return
        self._writer = SummaryWriter(str(self.tb_dir), purge_step=purge_step)

    @property
    def enabled(self) -> bool:
        """False if tensorboard is unavailable (every call is then a no-op)."""
        return self._writer is not None

    def scalars(self, step: int, /, **values: float | None) -> None:
        """Log scalars at ``step``; ``None`` values are skipped.

        Tags with a ``/`` group curves: ``log.scalars(step, **{"loss/policy": 0.3})``.

        Args:
            step: the x-axis value (env steps).
            **values: tag -> number.
        """
        if self._writer is None:
            return
        for tag, value in values.items():
            if value is not None:
                self._writer.add_scalar(tag, float(value), global_step=step)

    def flush(self) -> None:
        """Write pending events to disk."""
        if self._writer is not None:
            self._writer.flush()

    def close(self) -> None:
        """Flush and close the event file (idempotent)."""
        if self._writer is not None:
            self._writer.close()
            self._writer = None

    def __enter__(self) -> ScalarLog:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
