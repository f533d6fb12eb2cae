"""The controller node over Zenoh: starting one on loopback, and the station client that talks to it.

:class:`NodeProcess` starts ``python -m controllers.node`` on a free ``tcp/127.0.0.1`` port
(it warms its kernels, then prints ``ready``), relays its stderr lines and stops it at the
end (SIGTERM, then SIGKILL after 3 s; the node also exits when this process does).
:class:`RemoteClient` is the link's station client over a Zenoh client session:

- ``reset`` sends the configure message (a query; the node replies ok, or the problem);
- each tick publishes what the world delivered (frames, readings) and the clock tick,
  then, in lock-step, waits for that tick's command, publishing the tick's messages again
  every 0.2 s (a node restarted from its state file picks up there) for at most
  ``node_timeout`` seconds, after which the node is lost; in realtime it waits only until
  the tick's deadline (half a control period) and uses the newest command it has, and the
  node is lost after ``node_timeout`` seconds without a new one;
- a command that does not follow the schema (or is of another run) is dropped with one
  line on stderr and never stops the run.
"""

from __future__ import annotations

import queue
import secrets
import socket
import subprocess
import sys
import threading
import time
from types import SimpleNamespace

import numpy as np

from controllers.controller import Registration
from controllers.node import schema
from controllers.state import params_to_message
from controllers.node.transport import keys, session_config, zenoh_error_line
from swarmsim.testbed.link import Command, NodeSilent, TestbedError

PROG = "python -m swarmsim.run"
#: A lock-step tick's messages are sent again after this long without its command (s).
RETRY = 0.2
#: How long the configure query may take, retries included (s).
CONFIGURE_TIMEOUT = 10.0
#: The node's exit status when its endpoint is taken (controllers.node.server.EXIT_LISTEN).
EXIT_LISTEN = 3
LOG_LIMIT = 100


def free_port() -> int:
    """A TCP port free on 127.0.0.1 just now (the node may still lose it to a race: then another is tried)."""
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class NodeProcess:
    """A controller node this run starts and stops."""

    def __init__(self, state=None, checkpoint_every: int | None = None, fleet: str = "fleet",
                 start_timeout: float = 180.0, tries: int = 3):
        self.state, self.checkpoint_every, self.fleet = state, checkpoint_every, fleet
        self.start_timeout, self.tries = start_timeout, tries
        self.proc: subprocess.Popen | None = None
        self.endpoint = ""
        self.ready = threading.Event()
        self.last_lines: list[str] = []

    def command(self, endpoint: str) -> list[str]:
        cmd = [sys.executable, "-m", "controllers.node", "--listen", endpoint, "--fleet", self.fleet,
               "--exit-with-parent"]
        if self.state is not None:
            cmd += ["--state", str(self.state)]
        if self.checkpoint_every is not None and self.state is not None:  # the node takes it only with --state
            cmd += ["--checkpoint-every", str(self.checkpoint_every)]
        return cmd

    def start(self) -> str:
        """Start the node and wait until it is ready; its endpoint (TestbedError if it does not start)."""
        for _ in range(self.tries):
            endpoint = f"tcp/127.0.0.1:{free_port()}"
            self.ready.clear()
            self.last_lines = []
            self.proc = subprocess.Popen(self.command(endpoint), stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                         stderr=subprocess.PIPE, text=True)
            threading.Thread(target=self._read_stdout, args=(self.proc,), daemon=True).start()
            threading.Thread(target=self._relay_stderr, args=(self.proc,), daemon=True).start()
            deadline = time.monotonic() + self.start_timeout
            while time.monotonic() < deadline and self.proc.poll() is None and not self.ready.wait(0.1):
                pass
            if self.ready.is_set():
                self.endpoint = endpoint
                return endpoint
            if self.proc.poll() == EXIT_LISTEN:
                continue  # the port was taken meanwhile: another one
            self.stop()
            why = self.last_lines[-1] if self.last_lines else "no message"
            raise TestbedError(f"the controller node did not start (status {self.proc.returncode}): {why}")
        raise TestbedError(f"the controller node could not listen on a free loopback port in {self.tries} tries")

    def _read_stdout(self, proc) -> None:
        for line in proc.stdout:
            if line.startswith("ready "):
                self.ready.set()

    def _relay_stderr(self, proc) -> None:
        for line in proc.stderr:
            self.last_lines = (self.last_lines + [line.rstrip("\n")])[-5:]
            if self.ready.is_set():  # before that: start-up failures, reported as one line by start()
                sys.stderr.write(line)
                sys.stderr.flush()

    @property
    def exited(self) -> int | None:
        return None if self.proc is None else self.proc.poll()

    def stop(self) -> None:
        proc = self.proc
        if proc is None or proc.poll() is not None:
            return
        proc.terminate()
        try:
            proc.wait(3.0)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(3.0)


class _Log:
    def __init__(self):
        self.count = 0

    def __call__(self, line: str) -> None:
        self.count += 1
        if self.count <= LOG_LIMIT:
            sys.stderr.write(f"{PROG}: rejected {line}\n")
        elif self.count % 1000 == 0:
            sys.stderr.write(f"{PROG}: rejected {self.count} messages so far\n")
        sys.stderr.flush()


def configure_message(sim, link, run: int, mode: str) -> dict:
    """Every number the node needs for this run (see controllers/node/build.py); the reset is added by ``reset``."""
    p = link.profile
    params = sim.world.adapter_params()
    return {
        "schema": schema.CONFIG_SCHEMA, "kind": "configure", "run": run, "mode": mode,
        "controller": {
            "params": params_to_message(sim.own_controller.params),
            # The controller's stream, untouched so far: the node draws the numbers the in-process controller would.
            "rng": sim.rngs["controller"].bit_generator.state,
        },
        "reset": {"t": 0.0, "heading_angle": None},
        "station": {"track_alpha": p.track_alpha, "track_beta": p.track_beta, "extrapolate_max": p.extrapolate_max},
        "vehicle": {"command": "discrete" if link.discrete else "force",
                    "ctrl_lo": np.asarray(params["ctrl_lo"]).tolist(), "ctrl_hi": np.asarray(params["ctrl_hi"]).tolist()},
    }


class RemoteClient:
    """The link's station client: the controller node at ``endpoint``, or one started for this run."""

    def __init__(self, endpoint: str | None = None, realtime: bool = False, node_timeout: float = 5.0,
                 node_state=None, checkpoint_every: int | None = None, fleet: str = "fleet"):
        self.realtime, self.node_timeout = realtime, node_timeout
        self.keys = keys(fleet)
        self.process = None
        self.session = None
        self.log = _Log()
        self.run = secrets.randbits(64)
        try:  # whatever goes wrong from here on (Ctrl-C included), the node this started is stopped
            if endpoint is None:
                self.process = NodeProcess(node_state, checkpoint_every, fleet)
                endpoint = self.process.start()
            self.endpoint = endpoint
            self._open(endpoint)
        except BaseException:
            self.close()
            raise

    def _open(self, endpoint: str) -> None:
        import zenoh

        try:
            self.session = zenoh.open(session_config("client", connect=(endpoint,)))
        except Exception as exc:  # noqa: BLE001 - zenoh's ZError: nothing listens there
            raise TestbedError(f"cannot reach a controller node at {endpoint}: "
                               f"{zenoh_error_line(exc)}; allowed: the endpoint of a running node "
                               f"(python -m controllers.node --listen {endpoint})") from None
        self.inbox: queue.Queue = queue.Queue()
        self._sub = self.session.declare_subscriber(self.keys["down"], lambda s: self.inbox.put(bytes(s.payload)))
        self._pubs = {k: self.session.declare_publisher(self.keys[k]) for k in ("frame", "up", "clock")}
        self.registrations: list[Registration] = []
        self.newest: schema.Command | None = None
        self.newest_wall = time.monotonic()
        self.sent: list[tuple[str, bytes]] = []
        self.frame_seq = self.readings_seq = 0

    # -- set-up ----------------------------------------------------------------------------------
    def bind(self, sim, link) -> None:
        self.n, self.n_swarms = sim.cfg.n_agents, sim.cfg.n_swarms
        self.message = configure_message(sim, link, self.run, "realtime" if self.realtime else "lockstep")
        s, n = self.n_swarms, self.n
        self.view = SimpleNamespace(kalman_f=np.zeros(n), status_b=np.zeros(n, dtype=np.int8),
                                    heading=np.zeros((s, 2)), centre=np.zeros((s, 2)),
                                    estimate=np.full((s, 2), np.nan), phase=np.zeros(s, dtype=np.int8))

    def reset(self, t: float, heading_angle: float | None) -> None:
        """Configure the node for this run (the controller's reset happens there)."""
        self.message["reset"] = {"t": float(t), "heading_angle": None if heading_angle is None else float(heading_angle)}
        payload = schema.encode_json(self.message)
        deadline = time.monotonic() + CONFIGURE_TIMEOUT
        problem = "no reply"
        while time.monotonic() < deadline:
            for reply in self.session.get(self.keys["configure"], payload=payload, timeout=2.0):
                if reply.ok is None:
                    problem = f"error reply {bytes(reply.err.payload)[:200]!r}"
                    continue
                try:
                    answer = schema.decode_json(bytes(reply.ok.payload), "configure reply")
                except schema.SchemaError as exc:
                    problem = str(exc)
                    continue
                if answer.get("ok") is True and answer.get("run") == self.run:
                    return
                why = str(answer.get("error", answer)).strip()
                raise TestbedError(f"the controller node at {self.endpoint} refused the run: "
                                   f"{why.splitlines()[0][:300] if why else 'no reason given'}")
            if self.process is not None and self.process.exited is not None:
                break
            time.sleep(0.05)  # the node's queryable may not be known to this session yet
        raise TestbedError(f"the controller node at {self.endpoint} did not answer the configure query on "
                           f"{self.keys['configure']} within {CONFIGURE_TIMEOUT:g} s ({problem})")

    # -- per tick ----------------------------------------------------------------------------------
    def _publish(self, key: str, data: bytes) -> None:
        self._pubs[key].put(data)
        self.sent.append((key, data))

    def frame(self, f) -> None:
        self.frame_seq = f.seq
        self._publish("frame", schema.encode_frame(self.run, f))

    def readings(self, r) -> None:
        self.readings_seq = r.seq
        self._publish("up", schema.encode_readings(self.run, r))

    def tick(self, k: int, t: float, failed: np.ndarray, deadline: float | None = None) -> Command | None:
        clock = schema.Clock(k, t, self.frame_seq, self.readings_seq, len(self.registrations), failed)
        self._publish("clock", schema.encode_clock(self.run, clock))
        try:
            if self.realtime:
                return self._newest_by(k, deadline)
            return self._wait_for(k, t)
        finally:
            self.sent = []

    def _wait_for(self, k: int, t: float) -> Command:
        start = time.monotonic()
        retry = start + RETRY
        while True:
            now = time.monotonic()
            if now - start > self.node_timeout:
                raise NodeSilent(f"no command for tick {k} within {self.node_timeout:g} s")
            if self.process is not None and self.process.exited is not None:
                raise NodeSilent(f"the node process exited with status {self.process.exited}")
            try:
                data = self.inbox.get(timeout=max(1e-3, min(retry, start + self.node_timeout) - now))
            except queue.Empty:
                if time.monotonic() >= retry:
                    for key, data in self.sent:
                        self._pubs[key].put(data)
                    retry = time.monotonic() + RETRY
                continue
            cmd = self._accept(data)
            if cmd is not None and cmd.seq == k:
                return self._command(cmd)

    def _newest_by(self, k: int, deadline: float) -> Command | None:
        while True:
            remaining = deadline - time.monotonic()
            try:
                data = self.inbox.get(timeout=remaining) if remaining > 0 else self.inbox.get_nowait()
            except queue.Empty:
                break
            self._accept(data)
            if self.newest is not None and self.newest.seq >= k and self.inbox.empty():
                break
        if time.monotonic() - self.newest_wall > self.node_timeout:
            raise NodeSilent(f"no new command for {self.node_timeout:g} s")
        if self.process is not None and self.process.exited is not None:
            raise NodeSilent(f"the node process exited with status {self.process.exited}")
        return None if self.newest is None else self._command(self.newest)

    def _accept(self, data: bytes) -> schema.Command | None:
        """A command from the node, if it follows the schema and is newer than the newest (else None)."""
        try:
            cmd = schema.decode(data, schema.COMMAND, self.run, self.n)
            if len(cmd.phase) != self.n_swarms:
                raise schema.SchemaError(f"command message for {len(cmd.phase)} swarms; allowed: {self.n_swarms}")
        except schema.SchemaError as exc:
            self.log(f"command message: {exc}")
            return None
        except Exception as exc:  # noqa: BLE001 - nothing a message holds may stop the run
            self.log(f"command message: could not be decoded ({type(exc).__name__})")
            return None
        if self.newest is not None and cmd.seq <= self.newest.seq:
            return None
        if cmd.first <= len(self.registrations):  # from ``first`` on: new ones, and any refined since sent
            self.registrations[cmd.first:] = [Registration(time=a, swarm=b, x=c, y=d)
                                              for a, b, c, d in cmd.registrations]
        v = self.view
        v.kalman_f, v.status_b, v.heading, v.centre, v.estimate, v.phase = (
            cmd.kalman_f, cmd.status_b, cmd.heading, cmd.centre, cmd.estimate, cmd.phase)
        self.newest, self.newest_wall = cmd, time.monotonic()
        return cmd

    @staticmethod
    def _command(cmd: schema.Command) -> Command:
        if cmd.kind == schema.DISCRETE:
            return Command(cmd.t, steer=cmd.steer, throttle=cmd.throttle)
        return Command(cmd.t, forces=cmd.forces)

    def close(self) -> None:
        if self.session is not None:
            try:
                self._sub.undeclare()
            except Exception:  # noqa: BLE001 - closing anyway
                pass
            self.session.close()
            self.session = None
        if self.process is not None:
            self.process.stop()
