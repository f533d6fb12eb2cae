"""Bad input found by a QA pass, each refused as the project's rules say (or written as a user expects).

- an output that is a FIFO or a device is written in place, never replaced by a regular file;
  a socket is refused;
- a configure message nested too deeply for JSON's decoder is dropped with one line, and the
  node keeps serving;
- a state file whose folder is missing or takes no files is refused before any node starts;
- ``--replay`` refuses a ``--summary`` on the file it checks, a config that leaves a field out,
  and a seed ``--seed`` would refuse;
- a ``[testbed]`` value is reported as the ``--config`` file's, naming the file and the key;
- a state file that is garbage or damaged (one flipped byte) is refused with exit 2, one of
  another controller version as that;
- every command's ``--config`` reader words a bad file alike (one reader).

Every node here listens on a free ``tcp/127.0.0.1`` port with scouting off
(``controllers.node.transport.session_config``) and is stopped by its test.
"""

from __future__ import annotations

import json
import os
import pickle
import re
import select
import socket
import stat
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

from cli_checks import cli, one_line
from node_fakes import FakeQuery
from controllers.node import schema
from controllers.node.state import StateError, load_state, save_state
from swarmsim.config import SimConfig
from swarmsim.testbed.remote import free_port
from swarmsim.ui.run import main as run_main

REPO = Path(__file__).resolve().parent.parent
#: The first line of a state file written before the checksum (spelled out: such files exist on disk).
LEGACY_MAGIC = b"SWRM-NODE-STATE 1\n"


def _refused_in_process(argv: list[str], capsys) -> str:
    with pytest.raises(SystemExit) as info:
        run_main(argv)
    assert info.value.code == 2
    lines = capsys.readouterr().err.splitlines()
    assert len(lines) == 1, lines
    return lines[0]


# -- outputs that are not regular files ------------------------------------------------------------

def _drain(fifo: Path, into: list, deadline: float) -> None:
    """Read ``fifo`` until its writer closes it (or ``deadline``); a reader that never blocks on open,
    so a test whose FIFO was replaced by a file still ends."""
    fd = os.open(fifo, os.O_RDONLY | os.O_NONBLOCK)
    try:
        while time.monotonic() < deadline:
            try:
                chunk = os.read(fd, 1 << 16)
            except BlockingIOError:  # a writer holds it open, nothing to read yet
                select.select([fd], [], [], 0.1)
                continue
            if chunk:
                into.append(chunk)
            elif into:
                return  # the writer closed it
            else:
                time.sleep(0.05)  # no writer yet
    finally:
        os.close(fd)


@pytest.mark.parametrize("flag", ["--summary", "--rrd"])
def test_a_fifo_output_is_written_in_place_not_replaced(tmp_path, flag):
    fifo = tmp_path / "out"
    os.mkfifo(fifo)
    received: list[bytes] = []
    reader = threading.Thread(target=_drain, args=(fifo, received, time.monotonic() + 120), daemon=True)
    reader.start()
    extra = ["--no-rrd"] if flag == "--summary" else []
    proc = cli("swarmsim.run", ["--duration", "1", "--quiet", *extra, flag, str(fifo)], cwd=tmp_path)
    reader.join(30)
    assert proc.returncode == 0, proc.stderr
    assert stat.S_ISFIFO(os.stat(fifo).st_mode), "the FIFO was replaced by a regular file"
    data = b"".join(received)
    if flag == "--summary":
        assert json.loads(data)["status"] == "ok"
    else:
        assert len(data) > 1000  # the whole recording, copied in
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out"]  # no temporary left beside it


@pytest.mark.parametrize("flag", ["--summary", "--rrd"])
def test_a_socket_output_is_refused_before_the_run(tmp_path, flag, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)  # a short relative path: a Unix socket's name is limited to 107 bytes
    with socket.socket(socket.AF_UNIX) as s:
        s.bind("sock")
        line = _refused_in_process(["--duration", "1", "--quiet", flag, "sock"], capsys)
    assert flag in line and "is a socket" in line and "allowed" in line
    assert stat.S_ISSOCK(os.stat("sock").st_mode)


# -- a configure message nested too deeply -----------------------------------------------------------

def test_a_deeply_nested_configure_message_is_refused_as_not_following_the_schema():
    with pytest.raises(schema.SchemaError, match="nested too deeply"):
        schema.decode_json(b"[" * 5000, "configure message")


def test_a_configure_message_that_breaks_anything_is_answered_and_dropped_with_one_line(monkeypatch):
    from controllers.node import server

    lines = []
    node = server.Node("tcp/127.0.0.1:7447", log=lines.append)
    deep = FakeQuery(b"[" * 5000)
    node.handle("configure", deep)
    monkeypatch.setattr(server, "build_station", lambda message: 1 / 0)  # any other exception in building
    broken = FakeQuery(json.dumps({"schema": schema.CONFIG_SCHEMA}).encode())
    node.handle("configure", broken)
    assert [q.replies[0]["ok"] for q in (deep, broken)] == [False, False]
    assert "nested too deeply" in lines[0] and "ZeroDivisionError" in lines[1] and len(lines) == 2
    assert all("\n" not in line for line in lines)


def test_a_running_node_drops_a_deeply_nested_configure_and_keeps_serving(tmp_path):
    zenoh = pytest.importorskip("zenoh")
    from controllers.node.transport import keys, session_config

    endpoint = f"tcp/127.0.0.1:{free_port()}"
    err = tmp_path / "stderr.txt"
    with open(err, "w") as f:
        proc = subprocess.Popen([sys.executable, "-m", "controllers.node", "--listen", endpoint],
                                stdout=subprocess.PIPE, stderr=f, text=True, cwd=REPO)
    session = None
    try:
        ready, _, _ = select.select([proc.stdout], [], [], 120)
        assert ready and proc.stdout.readline().startswith("ready "), err.read_text()
        session = zenoh.open(session_config("client", connect=(endpoint,)))

        def ask(payload: bytes) -> dict:
            for _ in range(50):  # the node's queryable may not be known to this session yet
                replies = [bytes(r.ok.payload) for r in session.get(keys()["configure"], payload=payload, timeout=5)
                           if r.ok is not None]
                if replies:
                    return json.loads(replies[0])
                time.sleep(0.1)
            raise AssertionError(f"no reply; node status {proc.poll()}: {err.read_text()}")

        assert "nested too deeply" in ask(b"[" * 5000)["error"]
        assert "JSON" in ask(b"{not json")["error"]  # still serving
        assert proc.poll() is None
        time.sleep(0.3)
        lines = err.read_text().splitlines()
        assert len(lines) == 2 and all(line.startswith("controllers.node: rejected configure message") for line in lines)
    finally:
        if session is not None:
            session.close()
        proc.terminate()
        proc.wait(10)


def test_a_replayed_summary_nested_too_deeply_is_refused(tmp_path, capsys):
    deep = tmp_path / "deep.json"
    deep.write_text("[" * 5000)
    line = _refused_in_process(["--replay", str(deep), "--no-rrd", "--quiet"], capsys)
    assert "--replay" in line and "nested too deeply" in line


# -- a state file where none can be written ----------------------------------------------------------

def _unwritable_folders(tmp_path: Path) -> list[Path]:
    folders = [tmp_path / "nodir"]
    if Path("/proc").is_dir():
        folders.append(Path("/proc"))  # no file can be created there, even by root
    return folders


def test_swarmsim_refuses_a_node_state_it_could_not_write_before_starting_the_node(tmp_path):
    for folder in _unwritable_folders(tmp_path):
        started = time.monotonic()
        proc = cli("swarmsim.run", ["--controller", "remote", "--node-state", str(folder / "x.state"),
                                     "--duration", "2", "--no-rrd", "--quiet"], cwd=tmp_path, timeout=60)
        assert proc.returncode == 2, proc.stderr
        one_line(proc, "argument --node-state", str(folder), "allowed")
        assert time.monotonic() - started < 20  # refused up front, before a node warms up
        assert not folder.exists() or folder == Path("/proc")


def test_the_node_refuses_a_state_file_it_could_not_write_before_it_serves(tmp_path):
    for folder in _unwritable_folders(tmp_path):
        proc = cli("controllers.node", ["--listen", f"tcp/127.0.0.1:{free_port()}", "--state",
                                         str(folder / "x.state")], cwd=tmp_path, timeout=60)
        assert proc.returncode == 2 and proc.stdout == "", (proc.stdout, proc.stderr)
        one_line(proc, "argument --state", str(folder), "allowed")


# -- --replay --------------------------------------------------------------------------------------------

def _summary(tmp_path: Path, edit=None) -> Path:
    import mujoco

    from swarmsim import __version__

    config = SimConfig().to_dict()
    config["duration"] = 1.0  # an unfixed run of a bad summary stays short
    data = {"version": __version__, "mujoco_version": mujoco.__version__, "config": config, "seed": 0}
    if edit is not None:
        edit(data)
    path = tmp_path / "s.json"
    path.write_text(json.dumps(data))
    return path


@pytest.mark.parametrize("how", ["same-path", "relative", "symlink", "hard-link"])
def test_a_replay_refuses_to_write_its_summary_over_the_one_it_checks(tmp_path, how, capsys, monkeypatch):
    recorded = _summary(tmp_path)
    before = recorded.read_text()
    summary = {"same-path": recorded, "relative": Path("s.json"), "symlink": tmp_path / "link.json",
               "hard-link": tmp_path / "hard.json"}[how]
    if how == "symlink":
        summary.symlink_to(recorded)
    if how == "hard-link":
        os.link(recorded, summary)
    monkeypatch.chdir(tmp_path)
    line = _refused_in_process(["--replay", str(recorded), "--summary", str(summary), "--no-rrd", "--quiet"], capsys)
    assert "argument --summary" in line and "--replay" in line and "allowed" in line
    assert recorded.read_text() == before


@pytest.mark.parametrize("name, edit, words", [
    ("no-n_agents", lambda d: d["config"].pop("n_agents"), "lacks n_agents"),
    ("no-swarm.alpha", lambda d: d["config"]["swarm"].pop("alpha"), "lacks swarm.alpha"),
    ("no-testbed", lambda d: d["config"].pop("testbed"), "testbed.profile"),
    ("seed-2**70", lambda d: d.__setitem__("seed", 2 ** 70), "has a bad seed"),
    ("seed-true", lambda d: d.__setitem__("seed", True), "has a bad seed"),
])
def test_a_replay_of_a_damaged_summary_is_refused_before_it_runs(tmp_path, name, edit, words, capsys):
    path = _summary(tmp_path, edit=edit)
    line = _refused_in_process(["--replay", str(path), "--no-rrd", "--quiet"], capsys)
    assert line.startswith("python -m swarmsim.run: error: argument --replay: ") and words in line, line
    assert "allowed" in line


# -- [testbed] errors name the --config file and its key --------------------------------------------------

@pytest.mark.parametrize("toml, flags, words", [
    ('[testbed]\nradio_duplex = "x"\n', [], "testbed.radio_duplex"),
    ('[testbed]\nradio_duplex = "x"\n', ["--testbed", "amlt-gen1"], "testbed.radio_duplex"),
    ('[testbed]\nvehicle = "nope"\n', ["--testbed", "amlt-gen1"], "testbed.vehicle"),
    ('vehicle = "nope"\n', [], ": vehicle: unknown vehicle"),
])
def test_a_testbed_table_error_names_the_config_file_and_its_key(tmp_path, toml, flags, words, capsys):
    path = tmp_path / "lab.toml"
    path.write_text(toml)
    line = _refused_in_process(["--config", str(path), *flags, "--duration", "1", "--no-rrd", "--quiet"], capsys)
    assert f"argument --config: {path}: " in line and words in line, line
    assert "--vehicle" not in line and "argument --testbed" not in line


# -- damaged state files -----------------------------------------------------------------------------------

STATE = {"config": {"run": 5, "mode": "lockstep"}, "station": None, "last_tick": 3, "last_reply": b"ABCDEFGH" * 8}


def _flipped(path: Path) -> None:
    data = bytearray(path.read_bytes())
    at = data.index(b"ABCDEFGH")  # a byte inside the pickle that still unpickles when changed
    data[at] ^= 0x01
    path.write_bytes(bytes(data))


def test_a_flipped_byte_in_a_state_file_is_detected(tmp_path):
    path = tmp_path / "node.state"
    save_state(path, {"run": 5, "tick": 3, "digest": "x"}, STATE)
    assert load_state(path)[1] == STATE
    _flipped(path)
    with pytest.raises(StateError, match="checksum"):
        load_state(path)


def test_a_state_file_without_its_checksum_line_is_refused(tmp_path):
    path = tmp_path / "node.state"
    save_state(path, {"run": 5}, STATE)
    path.write_bytes(path.read_bytes().replace(b"payload_sha256", b"payload_sha257"))
    with pytest.raises(StateError, match="payload_sha256"):
        load_state(path)


def test_a_state_file_of_another_controller_version_is_named_so(tmp_path, monkeypatch):
    """A state written when the controller's state had a field fewer (0.8.0's had no fit_size)
    is intact but no longer unpickles: refused as another version's, not as damaged."""
    import sys
    import types
    from typing import NamedTuple

    module = types.ModuleType("old_controller_state")
    monkeypatch.setitem(sys.modules, module.__name__, module)

    class State(NamedTuple):
        reg_size: int

    State.__module__, State.__qualname__ = module.__name__, "State"
    module.State = State
    path = tmp_path / "node.state"
    save_state(path, {"run": 5, "tick": 3, "digest": "x"}, {"station": State(3)})

    class Grown(NamedTuple):
        reg_size: int
        fit_size: int

    Grown.__module__, Grown.__qualname__ = module.__name__, "State"
    module.State = Grown
    with pytest.raises(StateError, match="another version of controllers/.*TypeError.*remove it"):
        load_state(path)


def test_a_version_1_state_file_is_still_read(tmp_path):
    path = tmp_path / "node.state"
    path.write_bytes(LEGACY_MAGIC + json.dumps({"run": 5, "tick": 3}).encode() + b"\n" + pickle.dumps(STATE))
    assert load_state(path) == ({"run": 5, "tick": 3}, STATE)


@pytest.mark.parametrize("damage", ["garbage", "flipped-byte", "deep-header"])
def test_the_node_refuses_a_damaged_state_file_with_exit_2(tmp_path, damage):
    path = tmp_path / "node.state"
    if damage == "garbage":
        path.write_bytes(b"\x00not a state file")
    elif damage == "deep-header":
        path.write_bytes(LEGACY_MAGIC + b"[" * 5000 + b"\n" + pickle.dumps(STATE))
    else:
        save_state(path, {"run": 5, "tick": 3, "digest": "x"}, STATE)
        _flipped(path)
    proc = cli("controllers.node", ["--listen", f"tcp/127.0.0.1:{free_port()}", "--state", str(path)],
                cwd=tmp_path, timeout=60)
    assert proc.returncode == 2 and proc.stdout == "", (proc.stdout, proc.stderr)
    one_line(proc, "argument --state", str(path))


@pytest.mark.parametrize("make, words", [
    (lambda d: d / "absent.toml", "no such file"),
    (lambda d: d, "is a directory; allowed: a readable TOML file"),
    (lambda d: (d / "bad.toml", (d / "bad.toml").write_text("[x\n"))[0], "is not valid TOML"),
    (lambda d: (d / "bin.toml", (d / "bin.toml").write_bytes(b"\xff\xfe\x00"))[0], "UnicodeDecodeError"),
])
def test_every_commands_config_reader_words_a_bad_file_alike(tmp_path, capsys, make, words):
    """The run, tables, scaling and calibration commands read --config through one reader: the
    same file gives each the same one line after its --config prefix (they had two readers,
    worded differently: "does not exist" against "no such file")."""
    from swarmsim.sweeps import calibration
    from swarmsim.ui import experiments

    path = str(make(tmp_path))
    out = tmp_path / "out"
    tails = []
    for call in (lambda: run_main(["--config", path, "--no-rrd"]),
                 lambda: experiments.main(["tables", "--config", path, "--out", str(out)]),
                 lambda: experiments.main(["scaling", "--config", path, "--out", str(out)]),
                 lambda: calibration.main(["--config", path, "--out", str(out)])):
        try:
            code = call()
        except SystemExit as exit_:
            code = exit_.code
        err = capsys.readouterr().err.strip().splitlines()
        assert code == 2 and len(err) == 1 and words in err[0], err
        tails.append(err[0].partition("--config: ")[2])
    assert len(set(tails)) == 1, tails
    assert not out.exists()


# -- a fourth QA pass: outputs over inputs, flags that were ignored, a fleet through the walls -------------

def test_no_output_may_replace_a_file_the_run_reads(tmp_path, capsys):
    """--summary or --rrd on the --config file, the vehicle file, the --replay summary or the node's
    state file used to overwrite it with exit 0."""
    config = tmp_path / "c.toml"
    config.write_text("[swarm]\nC_o = 0.3\n")
    vehicle = tmp_path / "pm.xml"
    vehicle.write_text((REPO / "models/vehicles/point_mass/point_mass.xml").read_text())
    summary = tmp_path / "s.json"
    assert run_main(["--duration", "0.1", "--no-rrd", "--quiet", "--summary", str(summary)]) == 0
    capsys.readouterr()
    before = {p: p.read_bytes() for p in (config, vehicle, summary)}
    cases = [(["--config", str(config), "--no-rrd", "--summary", str(config)], "--summary", "--config"),
             (["--config", str(config), "--rrd", str(config)], "--rrd", "--config"),
             (["--vehicle", str(vehicle), "--no-rrd", "--summary", str(vehicle)], "--summary", "--vehicle"),
             (["--replay", str(summary), "--rrd", str(summary)], "--rrd", "--replay"),
             (["--controller", "remote", "--node-state", str(summary), "--no-rrd", "--summary", str(summary)],
              "--summary", "--node-state")]
    for argv, out_flag, in_flag in cases:
        line = _refused_in_process(["--duration", "0.1", *argv] if "--replay" not in argv else argv, capsys)
        if in_flag == "--node-state":  # a summary is no node state: refused as that first
            assert "argument --node-state" in line and "not a controller node state file" in line, line
            continue
        assert f"argument {out_flag}" in line and f"the {in_flag} file this run reads" in line, line
    assert {p: p.read_bytes() for p in before} == before
    state = tmp_path / "node.state"  # no file yet: the node this run starts would write it
    for flag in ("--summary", "--rrd"):
        line = _refused_in_process(["--duration", "0.1", "--controller", "remote", "--node-state", str(state),
                                    *(["--no-rrd"] if flag == "--summary" else []), flag, str(state)], capsys)
        assert f"argument {flag}" in line and "the --node-state file this run reads" in line, line
    assert not state.exists()


def test_a_damaged_node_state_is_refused_before_a_node_starts(tmp_path, capsys):
    bad = tmp_path / "bad.state"
    bad.write_text("garbage")
    line = _refused_in_process(["--controller", "remote", "--no-rrd", "--node-state", str(bad)], capsys)
    assert "argument --node-state" in line and "not a controller node state file" in line
    assert "a path with no file yet" in line and bad.read_text() == "garbage"


@pytest.mark.parametrize("argv, words", [
    (["--no-rrd", "--rrd", "x.rrd"], "--no-rrd: not allowed with --rrd"),
    (["--no-rrd", "--spawn"], "--no-rrd: not allowed with --spawn"),
    (["--duration", "0.02", "--no-rrd"], "at least one control step, timestep x control_interval = 0.05"),
    (["--fail-agents", "1@1000", "--duration", "1", "--no-rrd"], "a time in [0, duration = 1) when agents fail"),
    (["--list-vehicles", "--config", "absent.toml"], "--list-vehicles: not allowed with --config"),
])
def test_flags_that_were_accepted_and_ignored_are_refused(tmp_path, capsys, monkeypatch, argv, words):
    """--no-rrd with --rrd recorded nothing, with --spawn opened nothing; a duration below one control
    step ran one whole step (0.05 for 0.02); a failure after the end never happened; --list-vehicles
    listed and never read the --config file it was given."""
    monkeypatch.chdir(tmp_path)
    line = _refused_in_process(argv, capsys)
    assert words in line, line
    assert list(tmp_path.iterdir()) == []


def test_a_replay_is_refused_in_real_time(tmp_path, capsys):
    summary = tmp_path / "s.json"
    assert run_main(["--duration", "0.1", "--no-rrd", "--quiet", "--summary", str(summary)]) == 0
    capsys.readouterr()
    line = _refused_in_process(["--replay", str(summary), "--no-rrd", "--controller", "remote", "--realtime"], capsys)
    assert "--realtime: not allowed with --replay" in line


def test_a_fleet_the_arena_cannot_hold_stops_with_one_line_not_ok(tmp_path, capsys):
    """100 agents in a 1 x 1 arena: packed contacts pushed 63 of them through the walls, some 4.7
    beyond, and the run ended "ok". Now a numerical failure: exit 1, one line, a failed summary."""
    summary = tmp_path / "s.json"
    code = run_main(["--arena", "1", "--agents", "100", "--swarms", "1", "--duration", "0.5", "--no-rrd", "--quiet",
                     "--summary", str(summary)])
    line = one_line(capsys.readouterr().err, "beyond the walls of the arena [0, 1]^2", "of 100 agents out")
    assert code == 1 and re.search(r"position of agent \d+ beyond", line)
    assert json.loads(summary.read_text())["status"] == "failed"


def test_an_empty_out_and_a_preset_that_is_no_name_are_refused(tmp_path, capsys, monkeypatch):
    """--out "" was read as the current folder (tables, calibration wrote their files there); a
    TOML list or table as preset raised TypeError (unhashable) with a 28-line traceback."""
    from swarmsim.sweeps import calibration
    from swarmsim.ui import experiments

    monkeypatch.chdir(tmp_path)
    for call in (lambda: experiments.main(["tables", "--trials", "1", "--out", ""]),
                 lambda: calibration.main(["--out", ""])):
        try:
            code = call()
        except SystemExit as exit_:
            code = exit_.code
        err = capsys.readouterr().err.strip().splitlines()
        assert code == 2 and len(err) == 1 and "the folder path is empty" in err[0], err
    for text in ('preset = ["paper"]\n', "[preset]\nx = 1\n"):
        (tmp_path / "p.toml").write_text(text)
        code = experiments.main(["tables", "--config", "p.toml", "--trials", "1", "--out", "o"])
        err = capsys.readouterr().err.strip().splitlines()
        assert code == 2 and len(err) == 1 and "preset must be one of swarmsim, paper" in err[0], err
    assert sorted(p.name for p in tmp_path.iterdir()) == ["p.toml"]
