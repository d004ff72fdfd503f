"""Atomic writes: a reader never sees half a file, and a failed write leaves the old one."""

from __future__ import annotations

import csv
import io
import json
import math
import os
import tempfile
from collections.abc import Iterable, Sequence
from pathlib import Path

from pgax import _lazy


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def write_atomic(path: Path, data: bytes) -> None:
    """Write `data` to `path` through a temporary file in the same directory and a rename.
    An OSError (disk full, permission denied, read-only) is a WriteError naming the path;
    the file that was there is then unchanged."""
    from pgax.errors import WriteError

    path = Path(path)
    try:
        _write_then_rename(path, data)
    except WriteError:
        raise
    except OSError as error:
        kept = " (the earlier file there is unchanged)" if path.exists() else ""
        raise WriteError(error.errno, f"could not write {path}: "
                         f"{error.strerror or error}{kept}; free space or fix the "
                         "permissions, then run again (--resume carries a run on from its "
                         "last checkpoint).") from error


def _write_then_rename(path: Path, data: bytes) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    handle, temporary = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.")
    try:
        os.fchmod(handle, 0o666 & ~_umask())  # mkstemp's 0600 would outlive the rename
        with os.fdopen(handle, "wb") as stream:
            stream.write(data)
            stream.flush()
            os.fsync(stream.fileno())  # the data is on disk before the rename makes it current
        os.replace(temporary, path)
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise


def _finite_or_none(value):
    if isinstance(value, float) and not math.isfinite(value):
        return None  # JSON has no NaN/inf; null says "not defined" honestly
    if isinstance(value, dict):
        return {key: _finite_or_none(item) for key, item in value.items()}
    if isinstance(value, list | tuple):
        return [_finite_or_none(item) for item in value]
    return value


def write_json(path: Path, data) -> None:
    write_atomic(path, (json.dumps(_finite_or_none(data), indent=2) + "\n").encode())


def write_csv(path: Path, header: Sequence[str], rows: Iterable[Sequence]) -> None:
    buffer = io.StringIO()
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow(header)
    writer.writerows(rows)
    write_atomic(path, buffer.getvalue().encode())


def save_figure(figure, path: Path, dpi: int = 120) -> None:
    """Render a matplotlib figure to PNG in memory and write it atomically.

    A figure of `pgax.io.plots.new_figure` belongs to nobody else; one that pyplot made is
    also closed, so that pyplot lets it go."""
    import sys

    buffer = io.BytesIO()
    figure.savefig(buffer, format="png", dpi=dpi, bbox_inches="tight")
    pyplot = sys.modules.get("matplotlib.pyplot")  # never imported here: that picks a backend
    if pyplot is not None and not _lazy.is_stand_in(pyplot):
        pyplot.close(figure)
    write_atomic(path, buffer.getvalue())
