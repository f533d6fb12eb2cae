"""The node's state file: what a restarted node resumes from.

What it keeps: everything the controller decides from (the whole ``ControlStation``: the
``SwarmController`` with its filters, phases, headings, registers, registrations and its
random generator, the pose estimator, the reading inbox), the configure message it
serves, the last control tick it answered and its encoded reply (sent again if the
simulator asks for that tick once more). A node checkpoints every K ticks and before it
sends any command that carries a new registration, so a registration the simulator has
seen is never lost; the ticks between the last checkpoint and a crash are (the resumed
node skips them, as it would lost readings). With K = 1 a killed and restarted node
continues exactly where it stopped (tests/test_testbed_node.py checks the whole run is
then the uninterrupted run's).

Format: the line ``SWRM-NODE-STATE 1``, one line of JSON (run, tick, time, the configure
message's digest), then a pickle of the state. Pickle keeps any controller structure
without a hand-kept field list; the file is the node's own (written 0600, read only by a
node given it with ``--state``), not a message: never load a state file from elsewhere.
Written to a temporary name, fsync'ed and renamed, so a crash leaves the old file or the
new one, never half of one.
"""

from __future__ import annotations

import hashlib
import json
import os
import pickle
from pathlib import Path

MAGIC = b"SWRM-NODE-STATE 1\n"


class StateError(RuntimeError):
    """A state file that cannot be used; the message is one line."""


def config_digest(message: dict) -> str:
    return hashlib.sha256(json.dumps(message, sort_keys=True, separators=(",", ":")).encode()).hexdigest()[:16]


def save_state(path: Path, header: dict, state: dict) -> None:
    """Write ``header`` (JSON-able) and ``state`` (picklable) to ``path`` atomically."""
    path = Path(path)
    data = MAGIC + json.dumps(header, sort_keys=True).encode() + b"\n" + pickle.dumps(state, protocol=5)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o600)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
    try:  # the rename itself survives a power cut once the directory is synced
        dir_fd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(dir_fd)
        finally:
            os.close(dir_fd)
    except OSError:
        pass


def load_state(path: Path) -> tuple[dict, dict] | None:
    """(header, state) of ``path``; None if it does not exist; StateError if it is not a state file."""
    path = Path(path)
    try:
        data = path.read_bytes()
    except FileNotFoundError:
        return None
    except OSError as exc:
        raise StateError(f"state file {path} cannot be read ({type(exc).__name__})") from None
    if not data.startswith(MAGIC):
        raise StateError(f"{path} is not a controller node state file (no {MAGIC.strip().decode()!r} line)")
    line_end = data.find(b"\n", len(MAGIC))
    try:
        header = json.loads(data[len(MAGIC):line_end])
        state = pickle.loads(data[line_end + 1:])
    except (ValueError, pickle.UnpicklingError, EOFError, AttributeError, ImportError) as exc:
        raise StateError(f"state file {path} is damaged ({type(exc).__name__})") from None
    if not isinstance(header, dict) or not isinstance(state, dict):
        raise StateError(f"state file {path} is damaged (bad header or state)")
    return header, state
