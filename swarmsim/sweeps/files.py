"""Outputs written atomically: a temporary file beside the target, fsync'ed, then renamed."""

from __future__ import annotations

import os
import tempfile
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path

from swarmsim.sweeps.triallog import _cell, _csv_line


def _atomic_replace(path: Path, write: Callable[[Path], None]) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    os.close(fd)
    try:
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp's 0600 -> what open() would give
        write(Path(tmp))
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` to a temporary file beside ``path``, then rename it into place."""
    _atomic_replace(Path(path), lambda tmp: tmp.write_text(text, encoding="utf-8"))


def atomic_write_csv(path: str | os.PathLike, columns: Sequence[str], rows: Iterable[Mapping]) -> None:
    """A CSV (floats as repr, NaN as ``nan``, missing as empty) written atomically."""
    lines = [_csv_line(columns)]
    lines += [_csv_line([_cell(r.get(c, "")) if r.get(c) is not None else "" for c in columns]) for r in rows]
    atomic_write_text(path, "".join(lines))


def atomic_savefig(fig, path: str | os.PathLike, **kwargs) -> None:
    """``fig.savefig`` (format from the suffix) to a temporary file, then rename into place."""
    fmt = Path(path).suffix.lstrip(".") or "png"
    _atomic_replace(Path(path), lambda tmp: fig.savefig(tmp, format=fmt, **kwargs))
