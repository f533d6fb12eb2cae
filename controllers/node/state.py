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

Format: the line ``SWRM-NODE-STATE 2``, one line of JSON (run, tick, the configure
message's digest, and ``payload_sha256``, the SHA-256 of what follows), then a pickle of the
state. Pickle keeps any controller structure without a hand-kept field list; the file is the
node's own (written 0600, read only by a node given it with ``--state``), not a message:
never load a state file from elsewhere. The checksum is verified before anything is
unpickled, so a damaged byte is refused instead of resumed from. Version 1 files (no
checksum) are still read, unchecked. Written to a temporary name, fsync'ed and renamed, so a
crash leaves the old file or the new one, never half of one.
"""

from __future__ import annotations

import hashlib
import json
import os
import pickle
from pathlib import Path

MAGIC = b"SWRM-NODE-STATE 2\n"
#: Written before the checksum existed: read without one (a file that has one is checked anyway).
LEGACY_MAGIC = b"SWRM-NODE-STATE 1\n"
#: What ``--state`` accepts (the node checkpoints beside the file, so its folder must take new files).
STATE_ALLOWED = "a file path in an existing folder where files can be created"


class StateError(RuntimeError):
    """A state file that cannot be used; the message is one line."""


def config_digest(message: dict) -> str:
    return hashlib.sha256(json.dumps(message, sort_keys=True, separators=(",", ":")).encode()).hexdigest()[:16]


def state_path_problem(path: Path) -> str | None:
    """Why the node could not checkpoint to ``path`` (one line), or None: the folder must exist
    and take a new file (a probe, so the answer is the file system's own: read-only mounts,
    /proc, permissions, a root user)."""
    path = Path(path)
    folder = path.parent
    if path.is_dir():
        return f"{path} is a directory"
    if path.exists() and not path.is_file():  # a FIFO would block the first read for good
        return f"{path} is not a regular file"
    if not folder.is_dir():
        return f"the folder {folder} does not exist" if not folder.exists() else f"{folder} is not a folder"
    probe = folder / f".{path.name}.probe{os.getpid()}"
    try:
        os.close(os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600))
        probe.unlink()
    except OSError as exc:
        return f"cannot create files in {folder} ({exc.strerror or type(exc).__name__})"
    return None


def save_state(path: Path, header: dict, state: dict) -> None:
    """Write ``header`` (JSON-able) and ``state`` (picklable) to ``path`` atomically, with the
    payload's checksum added to the header."""
    path = Path(path)
    payload = pickle.dumps(state, protocol=5)
    header = {**header, "payload_sha256": hashlib.sha256(payload).hexdigest()}
    data = MAGIC + json.dumps(header, sort_keys=True).encode() + b"\n" + payload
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
    magic = next((m for m in (MAGIC, LEGACY_MAGIC) if data.startswith(m)), None)
    if magic is None:
        raise StateError(f"{path} is not a controller node state file (no {MAGIC.strip().decode()!r} line)")
    line_end = data.find(b"\n", len(magic))
    if line_end < 0:
        raise StateError(f"state file {path} is damaged (no header line)")
    payload = data[line_end + 1:]
    try:
        header = json.loads(data[len(magic):line_end])
    except (ValueError, RecursionError) as exc:
        raise StateError(f"state file {path} is damaged (header: {type(exc).__name__})") from None
    if not isinstance(header, dict):
        raise StateError(f"state file {path} is damaged (bad header)")
    checksum = header.get("payload_sha256")
    if checksum is None and magic == MAGIC:
        raise StateError(f"state file {path} is damaged (its header has no payload_sha256)")
    if checksum is not None and checksum != hashlib.sha256(payload).hexdigest():
        raise StateError(f"state file {path} is damaged (its payload does not match the checksum in its header)")
    try:
        state = pickle.loads(payload)
    except Exception as exc:  # noqa: BLE001 - an unchecked (version 1) payload can raise anything
        if checksum is not None and isinstance(exc, (TypeError, AttributeError, ImportError)):
            # Intact bytes (the checksum held) whose structures this code no longer has: a state
            # field added or removed since the file was written.
            raise StateError(f"state file {path} was written by another version of controllers/ "
                             f"({type(exc).__name__}); allowed: a state file of this version (remove it to "
                             f"start the run afresh)") from None
        raise StateError(f"state file {path} is damaged ({type(exc).__name__})") from None
    if not isinstance(state, dict):
        raise StateError(f"state file {path} is damaged (bad state)")
    return header, state
