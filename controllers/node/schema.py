"""The wire format between a testbed (or the simulator) and the controller node, version 1.

Two encodings, chosen per message by how often it goes:

- **configure** (once per run, a Zenoh query and its reply): UTF-8 JSON. It carries nested
  parameter tables and a random generator's state (128-bit integers), which JSON says
  plainly; Python's ``json`` writes every float so that it reads back to the same bits.
- **per-tick messages** (tracker frames, readings, clock ticks, commands: 20-60 a second):
  a fixed little-endian binary layout, a 32-byte header and then flat arrays. A 32-car
  frame is 1.4 kB instead of about 3.5 kB of JSON, costs no float formatting, carries
  float64 bits exactly (the lock-step run depends on it), and a tracker or radio bridge
  in C or on a microcontroller reads it with one ``struct`` and pointer arithmetic.

Header (every binary message)::

    offset  type      field
    0       4 bytes   magic  b"SWRM"
    4       uint16    version (1)
    6       uint16    kind    1 frame, 2 readings, 3 clock, 4 command
    8       uint64    run     the run id of the configure message
    16      uint32    seq     frame / readings counter (from 1), or the control tick (from 0)
    20      float64   t       capture time (frame, readings) or tick time (clock, command)
    28      uint32    n       number of cars

Bodies (arrays are row-major, ``f8`` = little-endian float64, ``u1`` = uint8, ``i1`` = int8)::

    frame     u4 flags (bit 0: headings follow, bit 1: velocities follow), u1[n] visible,
              f8[n,2] positions, [f8[n] headings], [f8[n,2] velocities]
    readings  u1[n] valid, f8[n] values
    clock     u4 frame_seq, u4 readings_seq (the newest sent before this tick; 0 = none),
              u4 registrations_known (how many the sender holds), u1[n] failed
    command   u2 command kind (1 force, 2 discrete), u2 0, then
                force:    f8[n,2] desired planar force (unit-mass acceleration)
                discrete: i1[n] steer (-1 right, 0 straight, +1 left), u1[n] throttle (0 stop, 1 go)
              then the state for logging: u4 n_swarms, u4 registrations_total,
              u4 first, u4 count, count x (f8 time, u4 swarm, f8 x, f8 y): the registrations from
              index ``first`` on, which replace the receiver's from there (new ones, and any the
              controller has refined since it sent them),
              u1[s] phase, f8[s,2] heading, f8[s,2] centre, f8[s,2] estimate (NaN: none),
              f8[n] kalman_f, u1[n] status_b

Every decoder checks the magic, the version, the kind, the exact length, the agent count
and that times and values are finite and bounded (:data:`MAX_TIME`, :data:`MAX_VALUE`) where they
must be, and raises :class:`SchemaError` with one
line naming the problem and what is allowed; callers log that line and drop the message.
"""

from __future__ import annotations

import json
import math
import struct
from dataclasses import dataclass

import numpy as np

VERSION = 1
MAGIC = b"SWRM"
HEADER = struct.Struct("<4sHHQIdI")
FRAME, READINGS, CLOCK, COMMAND = 1, 2, 3, 4
KIND_NAMES = {FRAME: "frame", READINGS: "readings", CLOCK: "clock", COMMAND: "command"}
FORCE, DISCRETE = 1, 2
HAS_HEADINGS, HAS_VELOCITIES = 1, 2
MAX_AGENTS = 65536
#: Bound of a time stamp's magnitude (about 30 years in seconds): a clock or frame beyond it is a bug.
MAX_TIME = 1e9
#: Bound of a position, velocity, heading or reading's magnitude: within it every force the
#: controller computes stays finite (the drag term grows as |v|^3).
MAX_VALUE = 1e6
_REG = np.dtype([("time", "<f8"), ("swarm", "<u4"), ("x", "<f8"), ("y", "<f8")])
#: The JSON schema tag of the configure message and its reply.
CONFIG_SCHEMA = "swarmsim.testbed/1"


class SchemaError(ValueError):
    """A message that does not follow this schema; the text is one line."""


@dataclass
class Frame:
    seq: int
    t: float
    visible: np.ndarray           # (n,) bool
    positions: np.ndarray         # (n, 2)
    headings: np.ndarray | None   # (n,) or None
    velocities: np.ndarray | None  # (n, 2) or None


@dataclass
class Readings:
    seq: int
    t: float
    valid: np.ndarray   # (n,) bool
    values: np.ndarray  # (n,)


@dataclass
class Clock:
    seq: int
    t: float
    frame_seq: int
    readings_seq: int
    registrations_known: int
    failed: np.ndarray  # (n,) bool


@dataclass
class Command:
    seq: int
    t: float
    kind: int                       # FORCE or DISCRETE
    forces: np.ndarray | None       # (n, 2)
    steer: np.ndarray | None        # (n,) int8
    throttle: np.ndarray | None     # (n,) uint8
    registrations_total: int
    first: int
    registrations: list             # [(time, swarm, x, y)], indices first .. first + count - 1
    phase: np.ndarray               # (s,) int8
    heading: np.ndarray             # (s, 2)
    centre: np.ndarray              # (s, 2)
    estimate: np.ndarray            # (s, 2)
    kalman_f: np.ndarray            # (n,)
    status_b: np.ndarray            # (n,) int8


# -- encoding ----------------------------------------------------------------------------------

def _header(kind: int, run: int, seq: int, t: float, n: int) -> bytes:
    return HEADER.pack(MAGIC, VERSION, kind, run, seq, t, n)


def _f8(a) -> bytes:
    return np.ascontiguousarray(a, dtype="<f8").tobytes()


def _u1(a) -> bytes:
    return np.ascontiguousarray(a, dtype="u1").tobytes()


def encode_frame(run: int, m: Frame) -> bytes:
    n = len(m.visible)
    flags = (HAS_HEADINGS if m.headings is not None else 0) | (HAS_VELOCITIES if m.velocities is not None else 0)
    parts = [_header(FRAME, run, m.seq, m.t, n), struct.pack("<I", flags), _u1(m.visible), _f8(m.positions)]
    if m.headings is not None:
        parts.append(_f8(m.headings))
    if m.velocities is not None:
        parts.append(_f8(m.velocities))
    return b"".join(parts)


def encode_readings(run: int, m: Readings) -> bytes:
    return b"".join([_header(READINGS, run, m.seq, m.t, len(m.valid)), _u1(m.valid), _f8(m.values)])


def encode_clock(run: int, m: Clock) -> bytes:
    return b"".join([_header(CLOCK, run, m.seq, m.t, len(m.failed)),
                     struct.pack("<III", m.frame_seq, m.readings_seq, m.registrations_known), _u1(m.failed)])


def encode_command(run: int, m: Command) -> bytes:
    n = len(m.kalman_f)
    parts = [_header(COMMAND, run, m.seq, m.t, n), struct.pack("<HH", m.kind, 0)]
    if m.kind == FORCE:
        parts.append(_f8(m.forces))
    else:
        parts += [np.ascontiguousarray(m.steer, dtype="i1").tobytes(), _u1(m.throttle)]
    s = len(m.phase)
    regs = np.array([tuple(r) for r in m.registrations], dtype=_REG)
    parts += [struct.pack("<IIII", s, m.registrations_total, m.first, len(regs)), regs.tobytes(),
              np.ascontiguousarray(m.phase, dtype="u1").tobytes(), _f8(m.heading), _f8(m.centre), _f8(m.estimate),
              _f8(m.kalman_f), np.ascontiguousarray(m.status_b, dtype="u1").tobytes()]
    return b"".join(parts)


# -- decoding ----------------------------------------------------------------------------------

class _Reader:
    def __init__(self, data: bytes, what: str):
        self.data, self.pos, self.what = data, HEADER.size, what

    def take(self, dtype, count: int) -> np.ndarray:
        size = np.dtype(dtype).itemsize * count
        if self.pos + size > len(self.data):
            raise SchemaError(f"{self.what} is truncated ({len(self.data)} bytes); allowed: the layout of "
                              f"schema version {VERSION} (controllers/node/schema.py)")
        out = np.frombuffer(self.data, dtype=dtype, count=count, offset=self.pos).copy()
        self.pos += size
        return out

    def unpack(self, fmt: str) -> tuple:
        st = struct.Struct(fmt)
        if self.pos + st.size > len(self.data):
            raise SchemaError(f"{self.what} is truncated ({len(self.data)} bytes); allowed: the layout of "
                              f"schema version {VERSION} (controllers/node/schema.py)")
        values = st.unpack_from(self.data, self.pos)
        self.pos += st.size
        return values

    def done(self) -> None:
        if self.pos != len(self.data):
            raise SchemaError(f"{self.what} has {len(self.data) - self.pos} bytes past its end; allowed: exactly the "
                              f"layout of schema version {VERSION}")


def peek_header(data: bytes) -> tuple[int, int, int, float, int]:
    """(kind, run, seq, t, n) of a binary message, its magic and version checked."""
    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise SchemaError("message is not bytes")
    data = bytes(data)
    if len(data) < HEADER.size:
        raise SchemaError(f"message of {len(data)} bytes is shorter than the {HEADER.size}-byte header; allowed: "
                          f"schema version {VERSION} messages")
    magic, version, kind, run, seq, t, n = HEADER.unpack_from(data)
    if magic != MAGIC:
        raise SchemaError(f"message does not start with {MAGIC!r} (got {magic!r}); allowed: schema version "
                          f"{VERSION} messages")
    if version != VERSION:
        raise SchemaError(f"message of schema version {version}; allowed: version {VERSION}")
    if kind not in KIND_NAMES:
        raise SchemaError(f"message kind {kind}; allowed: " + ", ".join(f"{k} ({v})" for k, v in KIND_NAMES.items()))
    if not (math.isfinite(t) and abs(t) <= MAX_TIME):
        raise SchemaError(f"{KIND_NAMES[kind]} message has the time {t!r}; allowed: a finite time within "
                          f"±{MAX_TIME:g}")
    if not 1 <= n <= MAX_AGENTS:
        raise SchemaError(f"{KIND_NAMES[kind]} message for {n} cars; allowed: 1-{MAX_AGENTS}")
    return kind, run, seq, t, n


def decode(data: bytes, expect_kind: int, run: int | None = None, n_agents: int | None = None):
    """The message in ``data``, which must be of ``expect_kind`` (and of ``run`` and ``n_agents`` if given)."""
    kind, msg_run, seq, t, n = peek_header(data)
    name = KIND_NAMES[expect_kind]
    if kind != expect_kind:
        raise SchemaError(f"a {KIND_NAMES[kind]} message where a {name} message belongs; allowed: {name}")
    if run is not None and msg_run != run:
        raise SchemaError(f"{name} message of run {msg_run:#x}; allowed: the configured run {run:#x}")
    if n_agents is not None and n != n_agents:
        raise SchemaError(f"{name} message for {n} cars; allowed: the configured {n_agents}")
    r = _Reader(bytes(data), f"{name} message")
    if kind == FRAME:
        (flags,) = r.unpack("<I")
        if flags & ~(HAS_HEADINGS | HAS_VELOCITIES):
            raise SchemaError(f"frame message flags {flags:#x}; allowed: bits 0 (headings) and 1 (velocities)")
        visible = _mask(r.take("u1", n), "frame visible")
        positions = r.take("<f8", 2 * n).reshape(n, 2)
        headings = r.take("<f8", n) if flags & HAS_HEADINGS else None
        velocities = r.take("<f8", 2 * n).reshape(n, 2) if flags & HAS_VELOCITIES else None
        r.done()
        for what, arr, rows in (("positions", positions, visible), ("headings", headings, visible),
                                ("velocities", velocities, visible)):
            if arr is not None and not _bounded(arr[rows]):
                raise SchemaError(f"frame message has non-finite or huge {what} of visible cars; allowed: finite "
                                  f"numbers within ±{MAX_VALUE:g}")
        return Frame(seq, t, visible, positions, headings, velocities)
    if kind == READINGS:
        valid = _mask(r.take("u1", n), "readings valid")
        values = r.take("<f8", n)
        r.done()
        if not _bounded(values[valid]):
            raise SchemaError(f"readings message has non-finite or huge valid readings; allowed: finite numbers "
                              f"within ±{MAX_VALUE:g} (valid 0 for a missing one)")
        return Readings(seq, t, valid, values)
    if kind == CLOCK:
        frame_seq, readings_seq, known = r.unpack("<III")
        failed = _mask(r.take("u1", n), "clock failed")
        r.done()
        return Clock(seq, t, frame_seq, readings_seq, known, failed)
    cmd_kind, _ = r.unpack("<HH")
    forces = steer = throttle = None
    if cmd_kind == FORCE:
        forces = r.take("<f8", 2 * n).reshape(n, 2)
        if not np.all(np.isfinite(forces)):
            raise SchemaError("command message has non-finite forces; allowed: finite numbers")
    elif cmd_kind == DISCRETE:
        steer = r.take("i1", n)
        throttle = r.take("u1", n)
        if np.any((steer < -1) | (steer > 1)) or np.any(throttle > 1):
            raise SchemaError("command message has a steer outside -1, 0, 1 or a throttle outside 0, 1; allowed: "
                              "those values")
    else:
        raise SchemaError(f"command kind {cmd_kind}; allowed: {FORCE} (force), {DISCRETE} (discrete)")
    s, total, first, count = r.unpack("<IIII")
    if s > n or first + count > total:
        raise SchemaError(f"command message with {s} swarms for {n} cars or registrations {first}+{count} of "
                          f"{total}; allowed: 1 <= swarms <= cars, first + count <= total")
    regs = r.take(_REG, count)
    phase = r.take("u1", s).astype(np.int8)
    heading = r.take("<f8", 2 * s).reshape(s, 2)
    centre = r.take("<f8", 2 * s).reshape(s, 2)
    estimate = r.take("<f8", 2 * s).reshape(s, 2)
    kalman_f = r.take("<f8", n)
    status_b = r.take("u1", n).astype(np.int8)
    r.done()
    registrations = [(float(x["time"]), int(x["swarm"]), float(x["x"]), float(x["y"])) for x in regs]
    if any(not (math.isfinite(a) and math.isfinite(c) and math.isfinite(d)) or b >= max(s, 1)
           for a, b, c, d in registrations):
        raise SchemaError("command message has a registration with a non-finite value or an unknown swarm; "
                          "allowed: finite time and position, swarm below n_swarms")
    return Command(seq, t, cmd_kind, forces, steer, throttle, total, first, registrations, phase, heading, centre,
                   estimate, kalman_f, status_b)


def _bounded(values: np.ndarray) -> bool:
    return bool(np.all(np.abs(values) <= MAX_VALUE))  # False for NaN too


def _mask(values: np.ndarray, what: str) -> np.ndarray:
    if np.any(values > 1):
        raise SchemaError(f"{what} has a byte other than 0 or 1; allowed: 0 or 1 per car")
    return values.astype(bool)


# -- configure (JSON) --------------------------------------------------------------------------

def encode_json(message: dict) -> bytes:
    """A configure message or reply as UTF-8 JSON (NaN and infinities refused: JSON has none)."""
    return json.dumps(message, allow_nan=False, separators=(",", ":")).encode()


def _no_constant(name: str):
    raise ValueError(f"{name} is not a JSON number (RFC 8259); finite numbers only")


def decode_json(data: bytes, what: str) -> dict:
    """A JSON object of this schema (``schema`` = :data:`CONFIG_SCHEMA`); SchemaError otherwise."""
    try:
        message = json.loads(bytes(data).decode("utf-8"), parse_constant=_no_constant)
    except (UnicodeDecodeError, ValueError) as exc:  # JSONDecodeError, NaN, or an integer of over 4300 digits
        raise SchemaError(f"{what} is not UTF-8 JSON ({str(exc).splitlines()[0]}); allowed: a JSON object") from None
    except RecursionError:  # json's decoder recurses once per nesting level
        raise SchemaError(f"{what} is nested too deeply for JSON's decoder; allowed: a JSON object of this "
                          f"schema (a few levels deep)") from None
    if not isinstance(message, dict):
        raise SchemaError(f"{what} is not a JSON object; allowed: a JSON object")
    if message.get("schema") != CONFIG_SCHEMA:
        raise SchemaError(f"{what} has schema {message.get('schema')!r}; allowed: {CONFIG_SCHEMA!r}")
    return message
