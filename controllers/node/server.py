"""The controller node's loop: configure, then frames and readings in, one command per clock tick out.

Modes (the configure message's ``mode``):

- ``lockstep``: a clock tick names the newest frame and readings sent before it; the node
  answers the tick only once it holds them, so the run is a function of its inputs alone
  (the simulator waits for each answer: the same run as in-process, bit for bit).
- ``realtime``: the node answers every tick at once with whatever has arrived, as a lab's
  fixed-rate planner does; the simulator runs on the wall clock and does not wait.

A tick answered before is answered again with the same bytes (the simulator asks again
when an answer is late, e.g. while a restarted node reconnects); an older one is ignored.
Every message that does not follow the schema, or belongs to another run, is dropped
with one line on stderr; nothing a message holds can stop the node.
"""

from __future__ import annotations

import os
import queue
import signal
import sys
import time
from pathlib import Path

import numpy as np

from controllers.locating import estimate_target
from controllers.node import schema
from controllers.node.build import build_station
from controllers.node.state import StateError, config_digest, load_state, save_state
from controllers.node.transport import keys, session_config, zenoh_error_line

PROG = "controllers.node"
#: Lines of rejected messages logged before the log only counts them (then one line per 1000).
LOG_LIMIT = 100
#: A lock-step tick whose frame or readings never come is dropped after this long (s).
PENDING_TIMEOUT = 5.0
#: Exit status when the endpoint cannot be listened on (the simulator then tries another port).
EXIT_LISTEN = 3
#: Exit status of an injected crash (--fault crash@K).
EXIT_CRASH = 70
#: A frame, readings or clock counter may run at most this far ahead of the last one taken
#: (a lost stretch of messages), so that one stray counter cannot make every later message
#: look old.
MAX_SEQ_GAP = 1000
#: A frame or readings message may be stamped at most this far (time units) after the newest
#: clock tick (or the run's start), so that one wrong stamp cannot make later frames look old
#: for long (a tracker's frame comes within a control period or two of its tick).
MAX_LEAD = 1.0
#: A clock tick may be at most this far (time units) after the last tick answered: one tick
#: stamped far ahead would otherwise make every later real tick look as if time went back.
MAX_TICK_LEAD = 10.0


class RejectLog:
    """One line per rejected message on ``stream``, up to :data:`LOG_LIMIT`, then counts only."""

    def __init__(self, stream=None):
        self.stream = stream or sys.stderr
        self.count = 0

    def __call__(self, line: str) -> None:
        self.count += 1
        if self.count <= LOG_LIMIT:
            self.stream.write(f"{PROG}: rejected {line}\n")
        elif self.count % 1000 == 0:
            self.stream.write(f"{PROG}: rejected {self.count} messages so far (lines after the first {LOG_LIMIT} "
                              "not shown)\n")
        self.stream.flush()


def warm_up() -> None:
    """Compile (or load from numba's cache) every kernel a run calls, before the node says it is ready."""
    from types import SimpleNamespace

    from controllers.controller import SwarmController
    from controllers.filters import FilterParams
    from controllers.adapters import DiscreteSteeringAdapter

    swarm = SimpleNamespace(alpha=1.0, beta=0.25, C_r=2.0, l_r=0.5, C_a=1.0, l_a=1.0, C_o=0.2, C_c=1.0,
                            heading_gain=2.0, halt_gain=4.0, halt_time=0.5, cruise_speed=2.0)
    search = SimpleNamespace(policy="divide", mu=1.5, min_flight=1.0, wall_margin=0.8, region_margin=0.5)
    locating = SimpleNamespace(consensus=0.25, estimate_interval=0.1, min_samples=80, window=5, tolerance=0.04,
                               min_agents=3, lost_timeout=1.0, max_duration=10.0, duplicate_radius=0.5, solver="kernel")
    rng = np.random.default_rng(0)
    ctl = SwarmController(np.zeros(8, dtype=np.int64), np.array([[0.0, 0.0, 10.0, 10.0]]), swarm, search, locating,
                          FilterParams(), 1.0, 0.5, 1.0, rng)
    ctl.reset(0.0)
    pos = np.array([[5.0 + 0.3 * np.cos(a), 5.0 + 0.3 * np.sin(a)] for a in np.linspace(0, 6, 8)])
    vel = np.zeros((8, 2))
    for k in range(80):  # a target under the swarm: consensus, locating, registers, fits
        readings = np.exp(-0.5 * np.sum((pos - 5.0) ** 2, axis=1) / 0.25) + 0.05 * rng.standard_normal(8)
        valid = None if k % 2 else np.arange(8) != 3
        ctl.compute_action(0.05 * k, pos, vel, readings, valid)
    estimate_target(pos, np.ones(8) * 0.5, 1.0, 0.5, 1.0)
    adapter = DiscreteSteeringAdapter(8, {"ctrl_lo": np.array([[0.0, -4.0]]), "ctrl_hi": np.array([[2.0, 4.0]])})
    adapter.command(np.ones((8, 2)), vel, np.zeros(8), np.zeros(8, dtype=np.int8), np.zeros(8, dtype=np.uint8))


class Node:
    """One controller node on ``listen`` (a loopback endpoint), serving one run at a time."""

    def __init__(self, listen: str, fleet: str = "fleet", state_path: Path | None = None, checkpoint_every: int = 20,
                 exit_with_parent: bool = False, log: RejectLog | None = None, fault: tuple[str, int] | None = None):
        self.listen, self.keys = listen, keys(fleet)
        self.state_path = Path(state_path) if state_path is not None else None
        self.checkpoint_every = checkpoint_every
        self.exit_with_parent = exit_with_parent
        self.fault = fault
        self.parent = os.getppid()
        self.log = log or RejectLog()
        self.inbox: queue.Queue = queue.Queue()
        self.stopping = False
        self.session = None
        self._declared = []
        # The run served (set by a configure message or a state file).
        self.config: dict | None = None
        self.run: int | None = None
        self.digest = ""
        self.station = None
        self.mode = "lockstep"
        self.last_tick = -1
        self.last_tick_t = 0.0  # the last answered tick's time (the run's start before its first)
        self.last_reply = b""
        self.pending: schema.Clock | None = None
        self.pending_since = 0.0
        self.since_save = 0
        self.stopped = ""  # why the run's controller stopped (an error in a tick), or "" while it serves

    # -- set-up --------------------------------------------------------------------------------
    def resume_from_state(self) -> bool:
        """Load the state file if there is one (StateError if it is unusable); True if a run was resumed."""
        if self.state_path is None:
            return False
        loaded = load_state(self.state_path)
        if loaded is None:
            return False
        header, state = loaded
        try:
            self.config, self.station = state["config"], state["station"]
            self.last_tick, self.last_reply = int(state["last_tick"]), bytes(state["last_reply"])
            self.run, self.mode, self.digest = int(self.config["run"]), self.config["mode"], config_digest(self.config)
            self.last_tick_t = schema.peek_header(self.last_reply)[3] if self.last_reply else \
                float(self.config["reset"]["t"])
        except (KeyError, TypeError, ValueError):  # schema.SchemaError is a ValueError
            raise StateError(f"state file {self.state_path} is damaged (missing parts)") from None
        return True

    def open(self) -> None:
        import zenoh

        self.session = zenoh.open(session_config("peer", listen=(self.listen,)))
        put = self.inbox.put
        k = self.keys
        self._declared = [
            self.session.declare_subscriber(k["frame"], lambda s: put(("frame", bytes(s.payload)))),
            self.session.declare_subscriber(k["up"], lambda s: put(("readings", bytes(s.payload)))),
            self.session.declare_subscriber(k["clock"], lambda s: put(("clock", bytes(s.payload)))),
            self.session.declare_queryable(k["configure"], lambda q: put(("configure", q))),
        ]
        self.publisher = self.session.declare_publisher(k["down"])

    def close(self) -> None:
        for entity in self._declared:
            try:
                entity.undeclare()
            except Exception:  # noqa: BLE001 - closing anyway
                pass
        self._declared = []
        if self.session is not None:
            self.session.close()
            self.session = None

    # -- the loop ------------------------------------------------------------------------------
    def serve(self, until: float | None = None) -> None:
        """Handle messages until SIGTERM/SIGINT (``stopping``), the parent exits (``exit_with_parent``)
        or ``until`` (a ``time.monotonic`` deadline) passes."""
        while not self.stopping:
            if until is not None and time.monotonic() > until:
                return
            try:
                kind, payload = self.inbox.get(timeout=0.25)
            except queue.Empty:
                if self.exit_with_parent and os.getppid() != self.parent:
                    return
                self._expire_pending()
                continue
            self.handle(kind, payload)

    def handle(self, kind: str, payload) -> None:
        """One message from the transport (never raises for anything in it)."""
        if kind == "configure":
            self._configure(payload)
            return
        try:
            if self.station is None:
                raise schema.SchemaError(f"{kind} message before any configure message; allowed: a configure query "
                                         f"on {self.keys['configure']} first")
            if self.stopped:
                raise schema.SchemaError(f"{kind} message for run {self.run:#x}, whose controller stopped: "
                                         f"{self.stopped}; allowed: a new configure message")
            st = self.station
            if kind == "frame":
                m = schema.decode(payload, schema.FRAME, self.run, st.n)
                self._check_input(m, st.last_frame_seq, "frame")
                stale = st.on_frame(m.seq, m.t, m.visible, m.positions, m.headings, m.velocities)
                if stale:  # a stray frame stamped ahead went before it: taken, but said, not lost in silence
                    self.log(f"frame message: frame {m.seq} at t={m.t!r}: {stale} of its cars have a newer frame "
                             f"already; their positions in it were dropped")
            elif kind == "readings":
                m = schema.decode(payload, schema.READINGS, self.run, st.n)
                self._check_input(m, st.last_readings_seq, "readings")
                st.on_readings(m.seq, m.t, m.valid, m.values)
            else:
                m = schema.decode(payload, schema.CLOCK, self.run, st.n)
                if m.seq == self.last_tick and self.last_reply:
                    self.publisher.put(self.last_reply)  # asked again: the same answer
                else:
                    self._check_clock(m)
                    self.pending, self.pending_since = m, time.monotonic()
        except schema.SchemaError as exc:
            self.log(f"{kind} message: {exc}")
            return
        except Exception as exc:  # noqa: BLE001 - nothing a message holds may stop the node
            self.log(f"{kind} message: could not be handled ({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})")
            return
        try:
            self._answer_pending()
        except Exception as exc:  # noqa: BLE001 - a tick the controller cannot take ends its run, not the node
            self.pending = None
            self.stopped = (f"tick {self.last_tick + 1} raised {type(exc).__name__}"
                            f"{': ' + str(exc).splitlines()[0] if str(exc) else ''}")
            self.log(f"clock message: the controller stopped: {self.stopped}; every later message of run "
                     f"{self.run:#x} is refused until a new configure message")

    def _clock_time(self) -> float:
        """The newest tick's time taken (or the run's start)."""
        return self.pending.t if self.pending is not None else self.last_tick_t

    def _check_input(self, m, last_seq: int, what: str) -> None:
        if m.seq < last_seq:  # the same seq is a message sent again (after a lost reply): taken once, silently
            raise schema.SchemaError(f"{what} {m.seq} is older than {what} {last_seq}, the last taken; dropped")
        if m.seq > last_seq + MAX_SEQ_GAP:
            raise schema.SchemaError(f"{what} {m.seq} is {m.seq - last_seq} after {what} {last_seq}, the last taken; "
                                     f"allowed: at most {MAX_SEQ_GAP} ahead")
        if m.t > self._clock_time() + MAX_LEAD:
            raise schema.SchemaError(f"{what} {m.seq} is stamped t={m.t!r}, {m.t - self._clock_time():g} after the "
                                     f"newest tick; allowed: at most {MAX_LEAD:g} after it")

    def _check_clock(self, c: schema.Clock) -> None:
        """Against the last tick answered (the state the controller is in), and the one waiting."""
        last, last_t, waiting = self.last_tick, self.last_tick_t, self.pending
        if c.seq < last or (waiting is not None and c.seq < waiting.seq):
            newest = waiting.seq if waiting is not None and c.seq < waiting.seq else last
            raise schema.SchemaError(f"tick {c.seq} is older than tick {newest}, already taken; dropped")
        if c.seq > max(last, 0) + MAX_SEQ_GAP:
            raise schema.SchemaError(f"tick {c.seq} is {c.seq - last} after tick {last}, the last answered; allowed: "
                                     f"at most {MAX_SEQ_GAP} ahead")
        if c.t < last_t:
            raise schema.SchemaError(f"tick {c.seq} at t={c.t!r} is before tick {last}'s t={last_t!r}; allowed: times "
                                     f"that never go back")
        if c.t > last_t + MAX_TICK_LEAD:
            raise schema.SchemaError(f"tick {c.seq} at t={c.t!r} is {c.t - last_t:g} after tick {last}'s; allowed: at "
                                     f"most {MAX_TICK_LEAD:g} after it")
        if waiting is not None and c.seq == waiting.seq and c.t != waiting.t:
            raise schema.SchemaError(f"tick {c.seq} sent again at t={c.t!r}, first at t={waiting.t!r}; allowed: the "
                                     f"same tick the same")
        problem = self.station.failed_problem(c.failed)
        if problem:
            raise schema.SchemaError(f"tick {c.seq}'s failed mask: {problem}")

    def _answer_pending(self) -> None:
        c = self.pending
        if c is None:
            return
        st = self.station
        if self.mode == "lockstep" and (st.last_frame_seq < c.frame_seq or st.last_readings_seq < c.readings_seq):
            return  # its frame or readings are still on their way
        self.pending = None
        self._tick(c)

    def _expire_pending(self) -> None:
        if self.pending is not None and time.monotonic() - self.pending_since > PENDING_TIMEOUT:
            self.log(f"clock message: tick {self.pending.seq} waited {PENDING_TIMEOUT:g} s for frame "
                     f"{self.pending.frame_seq} and readings {self.pending.readings_seq}, which never came; dropped")
            self.pending = None

    def _tick(self, c: schema.Clock) -> None:
        if self.fault is not None and c.seq >= self.fault[1]:
            if self.fault[0] == "crash":
                os._exit(EXIT_CRASH)  # noqa: SLF001 - an injected crash: no clean-up, as a real one
            return  # stall: alive, connected, silent
        st = self.station
        ctl = st.controller
        st.set_failed(c.failed)
        before = len(ctl.registrations)
        st.tick(c.seq, c.t)
        regs = [(r.time, r.swarm, r.x, r.y) for r in ctl.registrations]
        known = min(c.registrations_known, len(regs))
        # A registration refined since it was sent (a later estimate moved it) is sent again, and
        # every one after it: the simulator replaces its list from ``first`` on.
        sent = getattr(self, "sent_registrations", [])
        first = next((i for i in range(min(known, len(sent))) if sent[i] != regs[i]), known)
        self.sent_registrations = regs
        cmd = schema.Command(seq=c.seq, t=c.t, kind=st.kind, forces=st.forces, steer=st.steer, throttle=st.throttle,
                             registrations_total=len(regs), first=first, registrations=regs[first:],
                             phase=ctl.phase, heading=ctl.heading, centre=ctl.centre, estimate=ctl.estimate,
                             kalman_f=ctl.kalman_f, status_b=ctl.status_b)
        if st.kind == schema.FORCE and not np.all(np.isfinite(st.forces)):
            raise ValueError("the controller's forces are not finite")
        data = schema.encode_command(self.run, cmd)
        self.last_tick, self.last_tick_t, self.last_reply = c.seq, c.t, data
        self.since_save += 1
        if self.state_path is not None and (len(regs) > before or self.since_save >= self.checkpoint_every):
            self.checkpoint()  # before the registration leaves the node
        self.publisher.put(data)

    def checkpoint(self) -> None:
        save_state(self.state_path, {"run": self.run, "tick": self.last_tick, "digest": self.digest},
                   {"config": self.config, "station": self.station, "last_tick": self.last_tick,
                    "last_reply": self.last_reply})
        self.since_save = 0

    def _configure(self, query) -> None:
        with query:
            try:
                payload = query.payload
                if payload is None:
                    raise schema.SchemaError("configure query without a payload; allowed: a configure message")
                message = schema.decode_json(bytes(payload), "configure message")
                digest = config_digest(message)
                if self.station is not None and not self.stopped and message.get("run") == self.run and digest == self.digest:
                    reply = {"ok": True, "run": self.run, "resumed": True, "tick": self.last_tick}
                else:
                    station = build_station(message)
                    self.config, self.station, self.digest = message, station, digest
                    self.run, self.mode = int(message["run"]), message["mode"]
                    self.last_tick, self.last_reply, self.pending = -1, b"", None
                    self.last_tick_t, self.stopped = float(message["reset"]["t"]), ""
                    if self.state_path is not None:
                        self.checkpoint()
                    reply = {"ok": True, "run": self.run, "resumed": False, "tick": -1}
            except schema.SchemaError as exc:
                self.log(f"configure message: {exc}")
                reply = {"ok": False, "error": str(exc)}
            except Exception as exc:  # noqa: BLE001 - nothing a message holds may stop the node
                problem = f"could not be handled ({type(exc).__name__}: {str(exc).splitlines()[0] if str(exc) else ''})"
                self.log(f"configure message: {problem}")
                reply = {"ok": False, "error": problem}
            query.reply(self.keys["configure"], schema.encode_json({"schema": schema.CONFIG_SCHEMA, **reply}))


def main(args) -> int:
    node = Node(args.listen, args.fleet, args.state, args.checkpoint_every, args.exit_with_parent, fault=args.fault)
    try:
        resumed = node.resume_from_state()
    except StateError as exc:  # bad input, like a bad flag: refused before the node serves
        sys.stderr.write(f"python -m {PROG}: error: argument --state: {exc}\n")
        return 2

    def stop(signum, frame):  # noqa: ARG001
        node.stopping = True

    signal.signal(signal.SIGTERM, stop)
    signal.signal(signal.SIGINT, stop)
    try:  # before the kernels' warm-up: a port already taken is known at once, not seconds later
        node.open()
    except Exception as exc:  # noqa: BLE001 - zenoh's ZError: the endpoint is taken or refused
        sys.stderr.write(f"python -m {PROG}: error: cannot listen on {args.listen}: {zenoh_error_line(exc)}; "
                         f"allowed: a free port (this status, {EXIT_LISTEN}, tells a simulator that started the "
                         f"node to try another)\n")
        return EXIT_LISTEN
    try:
        warm_up()  # messages that come meanwhile wait in the inbox; "ready" is said after it
        note = f" resumed run {node.run:#x} after tick {node.last_tick}" if resumed else ""
        sys.stdout.write(f"ready {args.listen} fleet {args.fleet}{note}\n")
        sys.stdout.flush()
        node.serve()
    finally:
        node.close()
    return 0
