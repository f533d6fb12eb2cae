"""Outputs written atomically: a temporary file beside the target, fsync'ed, then renamed; and
the checks, made before a command starts its work, that its outputs can be written."""

from __future__ import annotations

import os
import stat
import tempfile
from collections.abc import Callable, Iterable, Mapping, Sequence
from pathlib import Path

from swarmsim.sweeps.tasks import SweepError
from swarmsim.sweeps.triallog import _cell, _csv_line, read_trials


def written_in_place(path: str | os.PathLike) -> bool:
    """True for an existing output that is neither a regular file nor a folder (a device such as
    /dev/null, a FIFO, a terminal): renaming a finished file over it would replace the node itself
    (as root, /dev/null with a regular file), so it is written through, as a shell's ``>`` would."""
    try:
        mode = os.stat(path).st_mode
    except OSError:  # absent (or a dangling link): the rename creates it
        return False
    return not (stat.S_ISREG(mode) or stat.S_ISDIR(mode))


def is_fifo(path: str | os.PathLike) -> bool:
    """True for a FIFO (a named pipe): an input read from one waits for good while nothing writes it."""
    try:
        return stat.S_ISFIFO(os.stat(path).st_mode)
    except OSError:
        return False


def read_toml_file(path: str | os.PathLike) -> dict:
    """A --config file's contents; ValueError with one line naming what is wrong with it (every
    command's --config reads it here, so each says the same)."""
    import tomllib

    shown = repr(str(path))
    if is_fifo(path):  # reading one without a writer would wait for good
        raise ValueError(f"{shown} is a FIFO (a pipe); allowed: a TOML file (write it to a file first)")
    try:
        with open(path, "rb") as f:
            return tomllib.loads(f.read().decode("utf-8-sig"))  # a BOM (Windows editors) is not TOML
    except FileNotFoundError:
        raise ValueError(f"no such file {shown}; allowed: a readable TOML file") from None
    except IsADirectoryError:
        raise ValueError(f"{shown} is a directory; allowed: a readable TOML file") from None
    except (OSError, UnicodeDecodeError) as e:
        raise ValueError(f"cannot read {shown} ({type(e).__name__}); allowed: a readable TOML file") from None
    except tomllib.TOMLDecodeError as e:
        raise ValueError(f"{shown} is not valid TOML ({e})") from None


def _atomic_replace(path: Path, write: Callable[[Path], None]) -> None:
    path = Path(path)
    if path.is_dir():
        # os.replace would fail only after the whole output was written (or, on an empty folder
        # on some systems, swap the folder away); the commands check this before any work.
        raise IsADirectoryError(21, "Is a directory", str(path))
    if written_in_place(path):
        try:
            write(path)
        except OSError as exc:
            raise _named(exc, path) from None
        return
    path.parent.mkdir(parents=True, exist_ok=True)
    remove_stale_temporaries(path.parent, f".{path.name}.", ".tmp")
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.{os.getpid()}.", suffix=".tmp")
    os.close(fd)
    try:
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp's 0600 -> what open() would give
        write(Path(tmp))
        with open(tmp, "rb+") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException as exc:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        if isinstance(exc, OSError):
            raise _named(exc, path) from None
        raise


def _named(exc: OSError, path: Path) -> OSError:
    """``exc`` naming the output (not its temporary file), for the one line that reports it."""
    if exc.errno is None:
        return exc
    return type(exc)(exc.errno, exc.strerror, str(path))


def remove_stale_temporaries(folder: Path, prefix: str, suffix: str) -> None:
    """Remove ``folder``'s temporary files ``PREFIX<pid>...SUFFIX`` whose process has gone: an
    output's temporary name carries its writer's PID, so one left by a killed run (SIGKILL runs
    no clean-up) goes with the next write of the same output, and a live writer's stays."""
    try:
        names = os.listdir(folder)
    except OSError:
        return
    for name in names:
        if not (name.startswith(prefix) and name.endswith(suffix)):
            continue
        pid = name[len(prefix):].split(".", 1)[0]
        if pid.isdigit() and int(pid) != os.getpid() and not _alive(int(pid)):
            try:
                os.unlink(os.path.join(folder, name))
            except OSError:
                pass


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    return True


def _umask() -> int:
    mask = os.umask(0o022)
    os.umask(mask)
    return mask


def atomic_write_text(path: str | os.PathLike, text: str) -> None:
    """Write ``text`` to a temporary file beside ``path``, then rename it into place (through
    ``path`` itself where it is a FIFO or a device; IsADirectoryError where it is a folder)."""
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


def folder_problem(folder: str | os.PathLike) -> str | None:
    """Why files cannot be created in ``folder`` (None if they can). Folders that do not exist
    yet are made and removed again, and a probe file is created in it, so the answer is the
    file system's own (read-only mounts, permissions, a root user, /proc)."""
    out = Path(folder)
    if out.exists() and not out.is_dir():
        return f"{str(out)!r} exists and is not a folder"
    missing, parent = [], out
    while not parent.exists() and parent != parent.parent:
        missing.append(parent)
        parent = parent.parent
    if not parent.is_dir():
        return f"{str(out)!r}: {str(parent)!r} is not a folder"
    # Another command checking the same new folder at the same moment makes and removes it too:
    # a folder that appears is used as it is, and one that vanishes is made again.
    for attempt in range(3):
        made = []
        try:
            for new in reversed(missing):
                try:
                    new.mkdir()
                    made.append(new)
                except FileExistsError:
                    if not new.is_dir():
                        raise
            probe = out / f".probe{os.getpid()}"
            os.close(os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600))
            probe.unlink()
            return None
        except FileNotFoundError as e:
            if attempt == 2:
                return f"cannot write in {str(out)!r} ({e.strerror or type(e).__name__})"
        except OSError as e:
            return f"cannot write in {str(out)!r} ({e.strerror or type(e).__name__})"
        finally:
            for new in reversed(made):
                try:
                    new.rmdir()
                except OSError:
                    pass
    return None


def output_problem(path: str | os.PathLike, *, log: bool = False) -> str | None:
    """Why the output file ``path`` (in a folder :func:`folder_problem` accepts) cannot be
    written, or None if it can: a folder in its place never; a FIFO or a device only when
    written whole (:func:`atomic_write_text` writes through it); and a ``log`` (trials.csv,
    appended to and read back) must be a regular file this process may read and write."""
    path = Path(path)
    try:
        mode = path.stat().st_mode
    except FileNotFoundError:
        return None
    except OSError as e:
        return f"cannot use {str(path)!r} ({e.strerror or type(e).__name__})"
    if stat.S_ISDIR(mode):
        return f"{str(path)!r} is a folder"
    if log and not stat.S_ISREG(mode):
        return f"{str(path)!r} exists and is not a regular file"
    if log and not os.access(path, os.R_OK | os.W_OK):
        return f"cannot write {str(path)!r} (permission denied)"
    return None


def output_folder_arg(text: str) -> str:
    """argparse type of an output folder flag: an empty path would be the current folder."""
    import argparse

    if not text.strip():
        raise argparse.ArgumentTypeError("the folder path is empty; allowed: a folder path where files can be written")
    return text


def sweep_outputs_problem(out: str | os.PathLike, logs: Mapping[str, Sequence[str] | None],
                          outputs: Sequence[str] = ()) -> str | None:
    """Why a sweep command could not write its files in the folder ``out`` (one line, with what is
    allowed), or None. The folder must take new files (:func:`folder_problem`); each of ``logs``
    (trials.csv and the like: name -> its columns, None for any) and ``outputs`` (written from
    the records at the end) must be absent or writable (:func:`output_problem`); and a log that
    exists must be one the sweep can resume (its header, as :func:`read_trials` checks it)."""
    out = Path(out)
    problem = folder_problem(out)
    if problem:
        return f"{problem}; allowed: a folder path where files can be written"
    names = [*logs, *outputs]
    for name in names:
        problem = output_problem(out / name, log=name in logs)
        if problem:
            return f"{problem}; allowed: a folder in which {', '.join(names)} are regular files or absent"
    for name, columns in logs.items():
        try:
            read_trials(out / name, columns)
        except SweepError as e:
            return str(e)
    return None
