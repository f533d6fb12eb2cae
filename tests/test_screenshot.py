"""python -m swarmsim.ui.screenshot: one clear line and exit 2 without a Vulkan driver (runs
everywhere), and a real headless screenshot where one is installed (skipped otherwise, as in CI)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from swarmsim.ui import screenshot
from swarmsim.ui.recording import SWARM_PALETTE, SwarmRecording


def test_without_a_vulkan_driver_it_says_what_to_install(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("VK_ICD_FILENAMES", str(tmp_path / "no-such-driver.json"))
    rrd = tmp_path / "x.rrd"
    rrd.write_bytes(b"")
    assert screenshot.main(["--rrd", str(rrd), "--out", str(tmp_path / "shot.png")]) == 2
    err = capsys.readouterr().err
    assert len(err.strip().splitlines()) == 1, err
    assert "apt-get install" in err and "mesa-vulkan-drivers" in err
    assert not (tmp_path / "shot.png").exists()


@pytest.mark.skipif(screenshot.missing_graphics() is not None,
                    reason=f"no headless viewer here: {screenshot.missing_graphics()}")
def test_screenshot_shows_the_arena_y_up(tmp_path):
    """A blue agent at the top left and an orange one at the bottom right of a roam arena:
    in the PNG the blue one is above and left of the orange one (catches a y-down view)."""
    import matplotlib.image

    rrd = tmp_path / "run.rrd"
    L = 20.0
    with SwarmRecording(rrd, L, np.array([0, 1]), None, np.zeros((0, 2)), 1.0, 0.1, traced_agents=(),
                        agent_radius=1.0) as rec:
        for k in range(11):
            pos = np.array([[3.0, 17.0], [17.0, 3.0]])
            rec.log_frame(0.5 * k, pos, None, np.array([[1.0, 0.0], [1.0, 0.0]]), pos,
                          np.array([False, False]), np.zeros(2), np.full((2, 2), np.nan))
    out = tmp_path / "shot.png"
    assert screenshot.take_screenshot(rrd, out, 4.0, window_size="1000x700") == out.resolve()
    img = (matplotlib.image.imread(out)[..., :3] * 255).astype(int)
    assert img.shape[:2] == (700, 1000)
    arena = img[:, : int(0.72 * img.shape[1])]  # the arena view; the key panel is on the right

    def centroid(rgb):
        ys, xs = np.nonzero(np.abs(arena - np.asarray(rgb, int)).sum(axis=2) < 40)
        assert ys.size > 300, f"colour {rgb} barely drawn ({ys.size} px)"
        return ys.mean(), xs.mean()

    (by, bx), (oy, ox) = centroid(SWARM_PALETTE[0]), centroid(SWARM_PALETTE[1])
    assert by < oy and bx < ox, ((by, bx), (oy, ox))


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
        stat = Path(f"/proc/{pid}/stat").read_text()
    except (ProcessLookupError, FileNotFoundError):  # gone, or reaped between the two looks
        return False
    return not stat.split(") ")[-1].startswith("Z")


@pytest.mark.skipif(not sys.platform.startswith("linux"), reason="reads /proc")
def test_stopping_the_viewer_stops_its_launchers_child(tmp_path):
    """The ``rerun`` of a virtual environment is a launcher whose child is the viewer: stopping
    the launcher alone (what ``take_screenshot`` did) leaves the child running, and each test run
    left a headless viewer behind; stopping the group ends both."""
    def launch():
        pid_file = tmp_path / f"child{len(list(tmp_path.iterdir()))}"
        proc = subprocess.Popen(["sh", "-c", f"sleep 300 & echo $! > {pid_file}; wait"], start_new_session=True)
        while not (pid_file.exists() and pid_file.read_text().strip()):
            time.sleep(0.01)
        return proc, int(pid_file.read_text())

    proc, child = launch()
    proc.terminate()
    proc.wait(timeout=10)
    assert _alive(child)  # the old way: the launcher ends, its child does not
    os.kill(child, signal.SIGKILL)

    proc, child = launch()
    screenshot.stop_process_group(proc, grace=5.0)
    deadline = time.monotonic() + 5.0
    while _alive(child) and time.monotonic() < deadline:
        time.sleep(0.02)
    assert proc.returncode is not None and not _alive(child)


@pytest.mark.parametrize("args, words", [
    (["--rrd", "{tmp}/absent.rrd"], "argument --rrd: no recording at"),
    (["--rrd", "{tmp}/x.rrd", "--seed", "3"], "argument --seed: not allowed with --rrd"),
    (["--out", "{tmp}"], "argument --out:"),
    (["--rrd", "{tmp}/x.rrd", "--out", "{tmp}/x.rrd"], "is the --rrd recording"),
    (["--out", "/proc/x.png"], "argument --out: cannot write in /proc"),
])
def test_bad_input_is_refused_before_any_run_or_viewer(tmp_path, capsys, monkeypatch, args, words):
    """--out was first checked when the viewer saved its PNG, after the whole run (a traceback for
    /proc, the recording replaced for --out = --rrd); a missing --rrd was a line without 'error:'."""
    (tmp_path / "x.rrd").write_bytes(b"RRF2")
    started = []
    monkeypatch.setattr(screenshot, "take_screenshot", lambda *a, **k: started.append(a))
    monkeypatch.setattr(screenshot, "missing_graphics", lambda: None)
    with pytest.raises(SystemExit) as exit_:
        screenshot.main([a.format(tmp=tmp_path) for a in args])
    err = capsys.readouterr().err.strip().splitlines()
    assert exit_.value.code == 2 and len(err) == 1 and words in err[0] and "error:" in err[0], err
    assert started == [] and (tmp_path / "x.rrd").read_bytes() == b"RRF2"


def test_a_viewer_failure_is_one_line_and_exit_1(tmp_path, capsys, monkeypatch):
    (tmp_path / "x.rrd").write_bytes(b"RRF2")

    def fails(*args, **kwargs):
        raise RuntimeError("timed out after 60 s waiting for the time cursor")

    monkeypatch.setattr(screenshot, "take_screenshot", fails)
    monkeypatch.setattr(screenshot, "missing_graphics", lambda: None)
    assert screenshot.main(["--rrd", str(tmp_path / "x.rrd"), "--out", str(tmp_path / "s.png"), "--time", "900"]) == 1
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "timed out" in err[0] and "within the recording" in err[0], err
