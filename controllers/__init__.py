"""The on-board algorithm of the swarms (numpy and numba; never imports a simulator).

Importing the package points numba's on-disk cache of compiled kernels (``cache=True``) at
a directory named after the sources of every module that defines kernels: numba checks a
cached kernel only against its *own* file, so a kernel that inlines one from another file
(``controllers.step.control_step`` calls the filters', locating's and swarming's kernels;
the simulator's compiled loop calls it) would otherwise keep running stale code after
that other file changed.

The package's API for a fleet: :class:`controllers.controller.SwarmController` (plain
arrays in, forces and registrations out), built on :mod:`controllers.state` (parameters
and state) and :mod:`controllers.step` (the compiled control step);
:mod:`controllers.reference` is the same step in readable numpy.
``NUMBA_CACHE_DIR``, when set to a folder this process can write, is used as it is; otherwise
the cache is the first writable of: beside the sources, the user's cache folder, the temporary
folder (a read-only checkout compiles its kernels once there).
"""

from __future__ import annotations

import hashlib
import os
from pathlib import Path

#: Folders whose modules define numba kernels: this package and the simulator's.
_KERNEL_DIRS = (Path(__file__).resolve().parent, Path(__file__).resolve().parent.parent / "swarmsim")


def kernel_sources_digest() -> str:
    """A hash of every module that defines numba kernels (``@njit``), in a fixed order."""
    digest = hashlib.sha256()
    for folder in _KERNEL_DIRS:
        for path in sorted(folder.rglob("*.py")):
            text = path.read_bytes()
            if b"@njit" in text:
                digest.update(str(path.relative_to(folder)).encode() + b"\0" + text)
    return digest.hexdigest()[:16]


def _writable(folder: Path) -> bool:
    try:
        folder.mkdir(parents=True, exist_ok=True)
        probe = folder / f".probe{os.getpid()}"
        probe.touch()
        probe.unlink()
    except OSError:
        return False
    return True


def _use_source_keyed_cache() -> None:
    """The first folder of these this process can write: the user's NUMBA_CACHE_DIR; beside
    the sources; the user's cache folder; the temporary folder. numba refuses to run a cached
    kernel from a folder it cannot write (a read-only checkout, another user's), and ends in a
    traceback when it finds none of its own either."""
    user = os.environ.get("NUMBA_CACHE_DIR")
    if user and _writable(Path(user)):
        return
    digest = kernel_sources_digest()
    home = os.environ.get("XDG_CACHE_HOME") or (os.path.join(os.path.expanduser("~"), ".cache")
                                                 if os.environ.get("HOME") else "")
    candidates = [Path(__file__).resolve().parent.parent / ".numba_cache" / digest]
    if home:
        candidates.append(Path(home) / "swarmsim" / "numba" / digest)
    import tempfile  # noqa: PLC0415

    candidates.append(Path(tempfile.gettempdir()) / f"swarmsim-numba-{os.getuid() if hasattr(os, 'getuid') else 0}"
                      / digest)
    cache = next((c for c in candidates if _writable(c)), None)
    if cache is None:
        return  # numba's own default, and its own error
    import numba  # noqa: PLC0415 (only once the folder exists)

    numba.config.CACHE_DIR = str(cache)


_use_source_keyed_cache()
