"""Metrics writer of a run: one CSV per group (train.csv, eval.csv) plus TensorBoard events.

CSV columns are the keys seen so far; a row with a new key rewrites the file with the wider
header (rare: it happens when, e.g., the first gradient update adds loss columns). On resume
the writer appends to the existing files. TensorBoard (torch.utils.tensorboard) is optional:
without the tensorboard package the CSVs are still written.
"""

from __future__ import annotations

import csv
import logging
import math
import os
from pathlib import Path

from pripg_core.atomic_file import write_csv_atomically

log = logging.getLogger(__name__)


class MetricsWriter:
    def __init__(self, run_dir: str | os.PathLike, tensorboard: bool = True,
                 sinks: tuple = (), purge_step: int | None = None) -> None:
        """sinks: callables sink(group, env_step, row) that also get every row (e.g. the
        learner node's publisher of pripg_msgs/TrainingMetrics). purge_step (a resumed run:
        its checkpoint's env step + 1): TensorBoard hides the events an earlier attempt logged
        at that step or later, as truncate_after drops them from the CSVs."""
        self.run_dir = Path(run_dir)
        self.sinks = tuple(sinks)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self._columns: dict[str, list[str]] = {}
        self._tb = None
        if tensorboard:
            try:
                from torch.utils.tensorboard import SummaryWriter
                self._tb = SummaryWriter(log_dir=str(self.run_dir / "tensorboard"), purge_step=purge_step)
            except Exception as exc:  # tensorboard not installed or not importable
                log.warning("TensorBoard disabled: %s", exc)

    def _path(self, group: str) -> Path:
        return self.run_dir / f"{group}.csv"

    def write(self, group: str, step: int, values: dict[str, float]) -> None:
        """One row of `group` at env step `step`."""
        row = {"env_steps": int(step)}
        row.update({k: _num(v) for k, v in values.items()})
        path = self._path(group)
        cols = self._columns.get(group)
        if cols is None and path.exists():
            with open(path, newline="") as f:
                cols = next(csv.reader(f), None)
        new = [k for k in row if cols is None or k not in cols]
        if cols is None:
            cols = list(row)
            with open(path, "w", newline="") as f:
                csv.writer(f).writerow(cols)
        elif new:
            with open(path, newline="") as f:
                old = list(csv.DictReader(f))
            cols = cols + new
            write_csv_atomically(path, old, cols)  # the whole log: never half of it on a Ctrl-C
        self._columns[group] = cols
        with open(path, "a", newline="") as f:
            csv.DictWriter(f, fieldnames=cols, restval="").writerow(row)
        for sink in self.sinks:
            sink(group, int(step), row)
        if self._tb is not None:
            for k, v in row.items():
                if k != "env_steps" and not math.isnan(v):
                    self._tb.add_scalar(f"{group}/{k}", v, int(step))

    def truncate_after(self, step: int) -> int:
        """Drop the rows of every CSV group logged after env step `step` (a resumed run restarts
        from its checkpoint's step, so rows a lost attempt wrote past it would appear twice).
        Returns how many rows were dropped."""
        dropped = 0
        for path in sorted(self.run_dir.glob("*.csv")):
            with open(path, newline="") as f:
                reader = csv.DictReader(f)
                cols, rows = reader.fieldnames, list(reader)
            if not cols:
                continue
            keep = [r for r in rows if _num(r.get("env_steps")) <= step]
            if len(keep) == len(rows):
                continue
            dropped += len(rows) - len(keep)
            write_csv_atomically(path, keep, cols)
        return dropped

    def read(self, group: str) -> list[dict[str, str]]:
        path = self._path(group)
        if not path.exists():
            return []
        with open(path, newline="") as f:
            return list(csv.DictReader(f))

    def flush(self) -> None:
        if self._tb is not None:
            self._tb.flush()

    def close(self) -> None:
        if self._tb is not None:
            self._tb.close()
            self._tb = None


def _num(value) -> float:
    try:
        return float(value)
    except (TypeError, ValueError):
        return float("nan")
