"""Files that are replaced whole or not at all: a run's config.json, its checkpoints, its CSVs
when a resume trims them, an evaluation's outputs.

The content goes to a temporary file in the same folder, is flushed to disk, and takes the
final name with os.replace (atomic on POSIX within one file system). A reader, a
resumed run or a crash therefore sees the old file or the new one, never a part of one: a
Ctrl-C during the write (KeyboardInterrupt) or an error leaves the old file as it was and no
temporary file behind.
"""

from __future__ import annotations

import csv
import os
import tempfile
from collections.abc import Callable, Mapping, Sequence
from pathlib import Path
from typing import IO, Any

# mkstemp makes the file 0600; the final file gets what open() would have given it
_UMASK = os.umask(0o022)
os.umask(_UMASK)


def replace_atomically(path: str | os.PathLike, write: Callable[[IO[Any]], None], binary: bool = False) -> None:
    """write(f) into a temporary file beside `path` (opened "wb" if binary, else text with
    newline="" as the csv module wants), fsync, then os.replace it onto `path`, with the
    permissions open() would give a new file. Creates the folder. Anything write() raises
    (KeyboardInterrupt included) is raised after the temporary file is removed; `path` is
    then untouched."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        os.fchmod(fd, 0o666 & ~_UMASK)
        with os.fdopen(fd, "wb") if binary else os.fdopen(fd, "w", newline="", encoding="utf-8") as f:
            write(f)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def write_text_atomically(path: str | os.PathLike, text: str) -> None:
    """Path.write_text, replace_atomically."""
    replace_atomically(path, lambda f: f.write(text))


def write_csv_atomically(path: str | os.PathLike, rows: Sequence[Mapping[str, Any]],
                         fieldnames: Sequence[str] | None = None) -> None:
    """A CSV of `rows` under a header of `fieldnames` (default: the first row's keys; a
    missing cell is empty), replace_atomically."""
    def write(f: IO[Any]) -> None:
        w = csv.DictWriter(f, fieldnames=list(rows[0]) if fieldnames is None else list(fieldnames))
        w.writeheader()
        w.writerows(rows)
    replace_atomically(path, write)
