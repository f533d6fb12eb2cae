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
``NUMBA_CACHE_DIR``, when set, is left as the user set it.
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


def _use_source_keyed_cache() -> None:
    if os.environ.get("NUMBA_CACHE_DIR"):
        return
    root = Path(__file__).resolve().parent.parent / ".numba_cache"
    try:
        cache = root / kernel_sources_digest()
        cache.mkdir(parents=True, exist_ok=True)
    except OSError:  # a read-only install: numba's own default place
        return
    import numba  # noqa: PLC0415 (only once the folder exists)

    numba.config.CACHE_DIR = str(cache)


_use_source_keyed_cache()
