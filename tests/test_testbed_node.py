"""The controller node over Zenoh on loopback (issue 16), as a lab would run it.

Every node here is ``python -m controllers.node`` in a subprocess on a free
``tcp/127.0.0.1`` port, stopped by the test that started it; every session has multicast and
gossip scouting off (``controllers.node.transport``); every wait is bounded.

- lock-step through the node is the in-process run, summary for summary (registration for
  registration), with or without a testbed profile, through the API and the CLI;
- a node that crashes or stalls: the cars hold, time out and stop within the stated time,
  and the run ends on one line, exit 1, with nothing half-written;
- a node restarted with its state file resumes: killed after any tick with K = 1, the run is
  the uninterrupted run;
- malformed, wrong-version and foreign messages on every key are dropped with one line each
  and change nothing;
- the node's and the simulator's sockets are all on 127.0.0.1.
"""

from __future__ import annotations

import dataclasses
import json
import os
import re
import select
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from controllers.node import schema
from controllers.node.state import MAGIC
from controllers.node.transport import keys, session_config
from swarmsim.config import SimConfig, with_overrides
from swarmsim.loop.simulation import Simulation
from swarmsim.testbed.link import STOP_BRAKING, NodeLostError, TestbedError, TestbedLink
from swarmsim.testbed.remote import RemoteClient, free_port
from swarmsim.ui.run import summary_dict

zenoh = pytest.importorskip("zenoh")

REPO = Path(__file__).resolve().parent.parent
SHORT = dataclasses.replace(SimConfig(), duration=5.0)


def comparable(result, cfg) -> dict:
    summary = summary_dict(result, cfg)
    summary.pop("wall_seconds")
    return json.loads(json.dumps(summary))


class NodeHandle:
    def __init__(self, proc: subprocess.Popen, endpoint: str, stderr_path: Path):
        self.proc, self.endpoint, self.stderr_path = proc, endpoint, stderr_path

    def stderr(self) -> str:
        return self.stderr_path.read_text()

    def stop(self) -> None:
        if self.proc.poll() is None:
            self.proc.terminate()
            try:
                self.proc.wait(5)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait(5)


@pytest.fixture
def start_node(tmp_path_factory):
    """``start_node(*args, port=None)``: a ready node (stopped at the end of the test)."""
    started: list[NodeHandle] = []

    def start(*args: str, port: int | None = None) -> NodeHandle:
        endpoint = f"tcp/127.0.0.1:{port or free_port()}"
        err = tmp_path_factory.mktemp("node") / "stderr.txt"
        with open(err, "w") as f:
            proc = subprocess.Popen([sys.executable, "-m", "controllers.node", "--listen", endpoint, *args],
                                    stdout=subprocess.PIPE, stderr=f, text=True, cwd=REPO)
        handle = NodeHandle(proc, endpoint, err)
        started.append(handle)
        deadline = time.monotonic() + 120
        while time.monotonic() < deadline:
            ready, _, _ = select.select([proc.stdout], [], [], 0.5)
            if ready:
                line = proc.stdout.readline()
                if line.startswith("ready "):
                    return handle
            if proc.poll() is not None:
                raise AssertionError(f"node exited with {proc.returncode}: {err.read_text()}")
        raise AssertionError("node not ready in 120 s")

    yield start
    for handle in started:
        handle.stop()


@pytest.fixture(scope="module")
def shared_node(tmp_path_factory):
    """One node for the tests that can take turns on it (a node serves one run at a time)."""
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    err = tmp_path_factory.mktemp("shared_node") / "stderr.txt"
    with open(err, "w") as f:
        proc = subprocess.Popen([sys.executable, "-m", "controllers.node", "--listen", endpoint],
                                stdout=subprocess.PIPE, stderr=f, text=True, cwd=REPO)
    handle = NodeHandle(proc, endpoint, err)
    try:
        ready, _, _ = select.select([proc.stdout], [], [], 120)
        assert ready and proc.stdout.readline().startswith("ready "), err.read_text()
        yield handle
    finally:
        handle.stop()


def remote_sim(cfg, seed, endpoint, **client):
    link = TestbedLink(RemoteClient(endpoint=endpoint, **client), realtime=client.get("realtime", False))
    try:
        return Simulation(cfg, seed, controller=link), link
    except BaseException:
        link.close()
        raise


def run_remote(cfg, seed, endpoint, on_step=None, **client):
    sim, link = remote_sim(cfg, seed, endpoint, **client)
    try:
        return sim.run(on_step=on_step)
    finally:
        link.close()


def cli(args, timeout=180) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "swarmsim.run", *args], cwd=REPO, capture_output=True, text=True,
                          timeout=timeout)


# -- lock-step is the in-process run -----------------------------------------------------------------

def test_lockstep_through_the_node_is_the_in_process_run(shared_node):
    """The default run (case 1, 4 swarms of 8, 50 time units), registration for registration."""
    cfg = SimConfig()
    base = Simulation(cfg, 0).run()
    remote = run_remote(cfg, 0, shared_node.endpoint)
    assert comparable(remote, cfg) == comparable(base, cfg)
    assert remote.metrics.registered == base.metrics.registered > 5


@pytest.mark.parametrize("profile, vehicle", [("amlt-gen1", "microcar_gen1"), ("amlt-gen2", "microcar")])
def test_lockstep_with_a_profile_is_the_in_process_profile_run(shared_node, profile, vehicle):
    cfg = with_overrides(SimConfig(), {"duration": 15.0, "vehicle": vehicle, "testbed": {"profile": profile}})
    base = Simulation(cfg, 5).run()
    assert comparable(run_remote(cfg, 5, shared_node.endpoint), cfg) == comparable(base, cfg)


def test_the_cli_starts_its_node_and_gives_the_in_process_summary(tmp_path):
    local, remote = tmp_path / "local.json", tmp_path / "remote.json"
    a = cli(["--duration", "5", "--seed", "3", "--no-rrd", "--quiet", "--summary", str(local)])
    b = cli(["--duration", "5", "--seed", "3", "--no-rrd", "--quiet", "--summary", str(remote), "--controller", "remote"])
    assert a.returncode == 0 and b.returncode == 0, (a.stderr, b.stderr)
    assert b.stderr == ""
    strip = lambda p: {k: v for k, v in json.loads(p.read_text()).items() if k != "wall_seconds"}  # noqa: E731
    assert strip(local) == strip(remote)


def test_a_started_node_is_stopped_with_the_run():
    client = RemoteClient()
    proc = client.process.proc
    assert proc.poll() is None
    client.close()
    assert proc.poll() is not None


# -- a node that dies or stalls ------------------------------------------------------------------------

def _stop_times(message: str) -> tuple[float, float]:
    last = float(re.search(r"last command \(t=([0-9.]+)\)", message).group(1))
    stopped = float(re.search(r"all stopped \(speed < [0-9.]+\) by t=([0-9.]+)", message).group(1))
    return last, stopped


def test_a_crashed_node_ends_the_run_on_one_line_after_a_safe_stop(start_node, tmp_path):
    node = start_node("--fault", "crash@60")
    summary, rrd = tmp_path / "s.json", tmp_path / "r.rrd"
    proc = cli(["--node", node.endpoint, "--node-timeout", "2", "--quiet", "--summary", str(summary), "--rrd", str(rrd)])
    assert proc.returncode == 1, proc.stderr
    lines = proc.stderr.splitlines()
    assert len(lines) == 1 and "controller node lost at t=3.00" in lines[0], proc.stderr
    last, stopped = _stop_times(lines[0])
    assert last == pytest.approx(2.95) and stopped - last <= 0.25 + STOP_BRAKING  # command timeout + braking
    recorded = json.loads(summary.read_text())
    assert recorded["status"] == "failed" and "controller node lost" in recorded["error"]
    assert not rrd.exists() and sorted(p.name for p in tmp_path.iterdir()) == ["s.json"]  # nothing half-written


@pytest.mark.parametrize("realtime", [False, True])
def test_a_stalled_node_is_lost_and_the_cars_stop_in_time(start_node, realtime):
    node = start_node("--fault", "stall@30")
    cfg = with_overrides(SimConfig(), {"duration": 10.0, "vehicle": "microcar", "testbed": {"profile": "amlt-gen2"}})
    started = time.monotonic()
    with pytest.raises(NodeLostError) as info:
        run_remote(cfg, 1, node.endpoint, node_timeout=1.0, realtime=realtime)
    message = str(info.value)
    assert "\n" not in message and "controller node lost" in message
    last, stopped = _stop_times(message)
    assert last == pytest.approx(1.45)  # tick 29, the last answered
    assert stopped - last <= 0.3 + STOP_BRAKING  # gen 2's command timeout + braking
    assert time.monotonic() - started < 30


# -- a restarted node resumes ---------------------------------------------------------------------------

def test_a_node_restarted_with_its_state_file_resumes_the_run(start_node, tmp_path):
    state = tmp_path / "node.state"
    port = free_port()
    first = start_node("--state", str(state), "--checkpoint-every", "1", port=port)
    cfg = dataclasses.replace(SimConfig(), duration=10.0)
    base = Simulation(cfg, 3).run()
    nodes = [first]

    def on_step(sim, record):
        if sim.controller.k == 100:  # after tick 99 was answered (and checkpointed)
            nodes[-1].proc.kill()
            nodes[-1].proc.wait(5)
            assert state.read_bytes().startswith(MAGIC)
            nodes.append(start_node("--state", str(state), "--checkpoint-every", "1", port=port))

    result = run_remote(cfg, 3, first.endpoint, on_step=on_step, node_timeout=60.0)
    assert len(nodes) == 2
    assert comparable(result, cfg) == comparable(base, cfg)
    assert [p.name for p in tmp_path.iterdir()] == ["node.state"]  # written atomically: no temporary left


def test_a_state_file_that_is_not_one_is_refused_on_one_line(tmp_path):
    bad = tmp_path / "bad.state"
    bad.write_text("hello")
    proc = subprocess.run([sys.executable, "-m", "controllers.node", "--listen", f"tcp/127.0.0.1:{free_port()}",
                           "--state", str(bad)], capture_output=True, text=True, timeout=60, cwd=REPO)
    assert proc.returncode == 2 and len(proc.stderr.splitlines()) == 1 and "not a controller node state" in proc.stderr


# -- bad messages change nothing --------------------------------------------------------------------------

def test_malformed_and_foreign_messages_are_dropped_with_one_line_each(shared_node, capsys):
    cfg = SHORT
    base = Simulation(cfg, 0).run()
    k = keys()
    rogue = zenoh.open(session_config("peer", connect=(shared_node.endpoint,)))
    good = schema.encode_clock(7, schema.Clock(3, 0.15, 0, 0, 0, np.zeros(cfg.n_agents, dtype=bool)))
    garbage = {
        "frame": b"\x00garbage",
        "up": good[:4] + (2).to_bytes(2, "little") + good[6:],  # schema version 2
        "clock": good,  # well formed, but of another run
        "down": b"SWRM" + bytes(60),
    }
    before = shared_node.stderr().count("\n")
    replies = []

    def on_step(sim, record):
        if sim.controller.k == 10:
            for key, data in garbage.items():
                rogue.put(k[key], data)
            replies.extend(bytes(r.ok.payload) for r in rogue.get(k["configure"], payload=b"{not json", timeout=5)
                           if r.ok is not None)

    try:
        result = run_remote(cfg, 0, shared_node.endpoint, on_step=on_step)
    finally:
        rogue.close()
    assert comparable(result, cfg) == comparable(base, cfg)
    assert replies and json.loads(replies[0])["ok"] is False and "JSON" in json.loads(replies[0])["error"]
    time.sleep(0.5)
    node_lines = shared_node.stderr().splitlines()[before:]
    assert len(node_lines) == 4 and all(line.startswith("controllers.node: rejected ") for line in node_lines)
    text = "\n".join(node_lines)
    assert "version 2" in text and "of run 0x7" in text and "configure message" in text and "frame message" in text
    sim_lines = capsys.readouterr().err.splitlines()
    assert len(sim_lines) == 1 and "rejected command message" in sim_lines[0]
    assert shared_node.proc.poll() is None  # the node is still serving


# -- the transport stays on loopback -------------------------------------------------------------------------

def _inet_sockets(pid: int) -> list[tuple[str, str]]:
    """(local, remote) hex addresses of every TCP/UDP socket of process ``pid``."""
    inodes = set()
    for fd in Path(f"/proc/{pid}/fd").iterdir():
        try:
            target = os.readlink(fd)
        except OSError:
            continue
        if target.startswith("socket:["):
            inodes.add(target[8:-1])
    found = []
    for table in ("tcp", "tcp6", "udp", "udp6"):
        for line in Path(f"/proc/net/{table}").read_text().splitlines()[1:]:
            fields = line.split()
            if fields[9] in inodes:
                found.append((table, fields[1], fields[2]))
    return found


LOOPBACK = ("0100007F", "0000000000000000FFFF00000100007F")  # 127.0.0.1 in /proc/net/tcp and tcp6
SCOUTING_PORT = 7446  # Zenoh's multicast scouting port


def _port(address: str) -> int:
    return int(address.split(":")[1], 16)


@pytest.mark.skipif(not Path("/proc/net/tcp").exists(), reason="needs Linux /proc")
def test_every_socket_of_the_node_and_the_simulator_is_on_loopback(shared_node):
    port = int(shared_node.endpoint.rsplit(":", 1)[1])
    sim, link = remote_sim(SHORT, 0, shared_node.endpoint)
    try:
        for _ in range(5):
            sim.step()
        node = _inet_sockets(shared_node.proc.pid)
        ours = [s for s in _inet_sockets(os.getpid()) if port in (_port(s[1]), _port(s[2]))]
        assert any(_port(local) == port for _, local, _ in node), node          # the node's listener
        assert any(_port(remote) == port for _, _, remote in ours), ours        # our client's link to it
        for table, local, remote in node + ours:
            assert table in ("tcp", "tcp6") and local.split(":")[0] in LOOPBACK, (table, local)
            assert remote.split(":")[0] in LOOPBACK + ("00000000", "0" * 32), (table, remote)
        everything = node + _inet_sockets(os.getpid())
        assert not [s for s in everything if s[0].startswith("udp") and _port(s[1]) == SCOUTING_PORT]
    finally:
        link.close()


def test_sessions_refuse_anything_but_loopback_and_never_scout():
    for endpoint in ("tcp/0.0.0.0:7447", "tcp/192.168.1.5:7447", "udp/127.0.0.1:7447", "tcp/localhost:7447",
                     "tcp/127.0.0.1:0", "tcp/127.0.0.1:70000", "tcp/[::]:7447"):
        with pytest.raises(ValueError, match="loopback"):
            session_config("peer", listen=(endpoint,))
    config = session_config("client", connect=("tcp/127.0.0.1:7447",))
    get = lambda key: json.loads(config.get_json(key))  # noqa: E731
    assert get("scouting/multicast/enabled") is False and get("scouting/gossip/enabled") is False
    assert get("listen/endpoints") == [] and get("connect/endpoints") == ["tcp/127.0.0.1:7447"]
    node = session_config("peer", listen=("tcp/127.0.0.1:7447",))
    assert json.loads(node.get_json("listen/endpoints")) == ["tcp/127.0.0.1:7447"]
    assert json.loads(node.get_json("scouting/multicast/enabled")) is False


def test_nothing_listening_is_one_line_exit_1(tmp_path):
    summary = tmp_path / "s.json"
    proc = cli(["--node", f"tcp/127.0.0.1:{free_port()}", "--duration", "1", "--no-rrd", "--summary", str(summary)])
    assert proc.returncode == 1 and len(proc.stderr.splitlines()) == 1 and "cannot reach" in proc.stderr, proc.stderr
    assert json.loads(summary.read_text())["status"] == "failed"


def test_a_realtime_run_runs_on_the_wall_clock(tmp_path):
    summary = tmp_path / "s.json"
    started = time.monotonic()
    proc = cli(["--controller", "remote", "--realtime", "--testbed", "amlt-gen2", "--duration", "2", "--no-rrd",
                "--quiet", "--summary", str(summary)])
    assert proc.returncode == 0, proc.stderr
    recorded = json.loads(summary.read_text())
    assert recorded["sim_time"] == pytest.approx(2.0) and recorded["wall_seconds"] >= 1.9
    assert time.monotonic() - started >= 2.0


@pytest.mark.parametrize("args, words", [
    (["--listen", "tcp/0.0.0.0:7447"], "loopback"),
    (["--checkpoint-every", "0"], "--checkpoint-every"),
    (["--checkpoint-every", "5"], "no --state is given"),  # accepted and unused before
    (["--fleet", "a/b"], "--fleet"),
    (["--fault", "explode@3"], "--fault"),
])
def test_node_bad_flags_are_one_line_exit_2(args, words):
    proc = subprocess.run([sys.executable, "-m", "controllers.node", *args], capture_output=True, text=True,
                          timeout=60, cwd=REPO)
    assert proc.returncode == 2 and len(proc.stderr.splitlines()) == 1 and words in proc.stderr, proc.stderr


def test_a_node_given_an_unusable_configure_says_why(shared_node, monkeypatch):
    from swarmsim.testbed import remote

    real = remote.configure_message
    monkeypatch.setattr(remote, "configure_message", lambda *a: {**real(*a), "mode": "warp"})
    with pytest.raises(TestbedError, match="refused the run.*mode 'warp'; allowed: lockstep, realtime"):
        remote_sim(SHORT, 0, shared_node.endpoint)
