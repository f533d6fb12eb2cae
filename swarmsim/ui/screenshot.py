"""Screenshot of the Rerun viewer on the default run: ``python -m swarmsim.ui.screenshot``.

Runs the default simulation (``python -m swarmsim.run`` defaults, seed 0), opens its recording
in a headless Rerun viewer (``rerun --headless``: no window and no X server, but a Vulkan
driver; Mesa's lavapipe renders on the CPU), moves the time cursor to ``--time`` (25) and saves
the whole viewer to ``--out`` (docs/figures/viewer.png), as README shows it.

Needs the Vulkan loader and a Vulkan driver, e.g. on Debian/Ubuntu
``apt-get install libvulkan1 mesa-vulkan-drivers``; without them it exits 2 with one line
saying so.  ``--rrd FILE`` takes a recording already made instead of running the simulation.
"""

from __future__ import annotations

import argparse
import ctypes.util
import glob
import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

__all__ = ["main", "missing_graphics", "take_screenshot", "INSTALL_HINT"]

INSTALL_HINT = "install the Vulkan loader and Mesa's software driver, e.g. apt-get install libvulkan1 mesa-vulkan-drivers"
DEFAULT_OUT = Path("docs/figures/viewer.png")
WINDOW_SIZE = "1600x1000"
_ICD_DIRS = ("/usr/share/vulkan/icd.d", "/usr/local/share/vulkan/icd.d", "/etc/vulkan/icd.d")


class GraphicsMissing(RuntimeError):
    """No Vulkan loader / driver (the viewer cannot render)."""


def rerun_executable() -> str | None:
    """The ``rerun`` CLI next to this interpreter, else on PATH."""
    here = Path(sys.executable).parent / "rerun"
    return str(here) if here.exists() else shutil.which("rerun")


def _icd_files() -> list[str]:
    listed = os.environ.get("VK_DRIVER_FILES") or os.environ.get("VK_ICD_FILENAMES")
    if listed:
        return [f for f in listed.split(os.pathsep) if os.path.isfile(f)]
    dirs = list(_ICD_DIRS)
    for base in (os.environ.get("XDG_DATA_DIRS") or "").split(os.pathsep):
        if base:
            dirs.append(os.path.join(base, "vulkan", "icd.d"))
    return sorted({f for d in dirs for f in glob.glob(os.path.join(d, "*.json"))})


def missing_graphics() -> str | None:
    """Why the headless viewer cannot render here (None when it can)."""
    if rerun_executable() is None:
        return "the rerun CLI is not installed (pip install -e .)"
    if ctypes.util.find_library("vulkan") is None:
        return "no Vulkan loader (libvulkan.so.1) found"
    if not _icd_files():
        return "no Vulkan driver (ICD file) found"
    return None


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _wait(what: str, check, timeout: float, viewer: subprocess.Popen, log: Path):
    t_end = time.monotonic() + timeout
    last: Exception | None = None
    while time.monotonic() < t_end:
        if viewer.poll() is not None:
            text = log.read_text(errors="replace")
            if "adapter" in text.lower() or "vulkan" in text.lower():
                raise GraphicsMissing("the viewer found no graphics adapter")
            raise RuntimeError(f"the viewer exited ({viewer.returncode}) while waiting for {what}: "
                               + (text.strip().splitlines() or ["no output"])[-1])
        try:
            value = check()
            if value:
                return value
        except Exception as exc:  # the viewer is not answering yet
            last = exc
        time.sleep(0.25)
    raise RuntimeError(f"timed out after {timeout:g} s waiting for {what}" + (f" ({last})" if last else ""))


def take_screenshot(rrd: Path, out: Path, t: float, window_size: str = WINDOW_SIZE, timeout: float = 60.0) -> Path:
    """Open ``rrd`` in a headless viewer, set the time cursor of ``sim_time`` to ``t``, save ``out``."""
    from rerun.experimental import ViewerClient

    from swarmsim.ui.recording import TIMELINE

    why = missing_graphics()
    if why:
        raise GraphicsMissing(why)
    out = out.resolve()
    out.parent.mkdir(parents=True, exist_ok=True)
    port = _free_port()
    env = dict(os.environ, WGPU_BACKEND="vulkan")
    with tempfile.TemporaryDirectory(prefix="swarmsim-viewer-") as tmp:
        log = Path(tmp) / "viewer.log"
        with open(log, "wb") as log_file:
            viewer = subprocess.Popen(
                [rerun_executable(), "--headless", "--window-size", window_size, "--port", str(port),
                 "--hide-welcome-screen", "--renderer", "vulkan"],
                stdout=log_file, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL, env=env,
                start_new_session=True,
            )
        try:
            client = _wait("the viewer to start", lambda: _connected(ViewerClient, port), timeout, viewer, log)
            client.open(str(rrd.resolve()))
            _wait("the recording to load", lambda: _loaded(client, TIMELINE, t), timeout, viewer, log)
            client.set_time(TIMELINE, duration=float(t), play_state="paused")
            time.sleep(1.0)  # let it paint the new time before the shot
            tmp_out = out.with_name(f".{out.stem}.partial{os.getpid()}.png")
            client.save_screenshot(str(tmp_out))
            _wait("the screenshot", lambda: tmp_out.is_file() and tmp_out.stat().st_size > 0, timeout, viewer, log)
            os.replace(tmp_out, out)
        finally:
            stop_process_group(viewer)
    return out


def stop_process_group(proc: subprocess.Popen, grace: float = 10.0) -> None:
    """Stop ``proc`` and every process of its group (it was started with ``start_new_session``):
    SIGTERM, then SIGKILL after ``grace`` seconds. The ``rerun`` next to a virtual environment's
    interpreter is a Python launcher whose child is the viewer, so stopping the launcher alone
    would leave the viewer running."""
    def signal_group(sig) -> bool:
        try:
            os.killpg(proc.pid, sig)
        except ProcessLookupError:
            return False
        return True

    for sig, wait in ((signal.SIGTERM, grace), (signal.SIGKILL, 5.0)):
        signal_group(sig)
        deadline = time.monotonic() + wait
        while time.monotonic() < deadline:
            proc.poll()  # reap the leader, or the group never empties
            if not signal_group(0):
                return
            time.sleep(0.02)
    proc.wait()


def _connected(viewer_client, port: int):
    client = viewer_client(f"rerun+http://127.0.0.1:{port}/proxy")
    client.get_state()
    return client


def _loaded(client, timeline: str, t: float) -> bool:
    state = client.get_state()
    if state.loading or not state.recordings:
        return False
    lines = [tl for r in state.recordings for tl in r.timelines if tl.name == timeline]
    return bool(lines) and lines[0].end is not None and lines[0].end >= int(t * 1e9) * 0.99


def _window_size(text: str) -> str:
    """``--window-size``: WIDTHxHEIGHT in points, each an integer in [64, 8192]."""
    width, sep, height = text.partition("x")
    if not (sep and width.isdigit() and height.isdigit() and 64 <= int(width) <= 8192 and 64 <= int(height) <= 8192):
        raise argparse.ArgumentTypeError(
            f"{text!r} is not allowed; allowed: WIDTHxHEIGHT, each an integer in [64, 8192]")
    return f"{int(width)}x{int(height)}"


def _out_problem(out: Path, rrd: Path | None) -> str | None:
    """Why the PNG cannot be written at ``out`` (one line), or None; checked before any work."""
    allowed = "allowed: a .png path in a folder this user can write"
    if out.is_dir():
        return f"{out} is a directory; {allowed}"
    if rrd is not None and out.exists() and os.path.samefile(out, rrd):
        return f"{out} is the --rrd recording, which the screenshot would replace; {allowed}"
    folder = out.parent
    while not folder.exists() and folder != folder.parent:
        folder = folder.parent
    if not folder.is_dir():
        return f"{folder} is not a folder; {allowed}"
    probe = folder / f".{out.name}.probe{os.getpid()}"  # the file system's own answer: /proc, read-only mounts
    try:
        os.close(os.open(probe, os.O_WRONLY | os.O_CREAT | os.O_EXCL, 0o600))
        probe.unlink()
    except OSError as exc:
        return f"cannot write in {folder} ({exc.strerror or type(exc).__name__}); {allowed}"
    return None


def main(argv: list[str] | None = None) -> int:
    from swarmsim.schema import SEED_SPEC, Bounds, OneLineParser, Spec, arg_type

    p = OneLineParser(prog="python -m swarmsim.ui.screenshot", description=__doc__.split("\n\n")[0])
    p.add_argument("--out", type=Path, default=DEFAULT_OUT, help=f"PNG to write (default {DEFAULT_OUT})")
    p.add_argument("--time", type=arg_type(Spec("time", "float", False, Bounds(ge=0.0, le=1e6))), default=25.0,
                   help="simulation time to show (default 25)")
    p.add_argument("--seed", type=arg_type(SEED_SPEC), default=0, help="seed of the default run (default 0)")
    p.add_argument("--rrd", type=Path, help="screenshot this recording instead of running the simulation")
    p.add_argument("--window-size", type=_window_size, default=WINDOW_SIZE,
                   help=f"viewer size in points, WIDTHxHEIGHT (default {WINDOW_SIZE})")
    args = p.parse_args(argv)
    if args.rrd is not None:
        if "--seed" in (argv if argv is not None else sys.argv[1:]) or any(
                a.startswith("--seed=") for a in (argv if argv is not None else sys.argv[1:])):
            p.error("argument --seed: not allowed with --rrd, whose recording is of a run already made; allowed: "
                    "one of them")
        if not args.rrd.is_file():
            p.error(f"argument --rrd: no recording at {args.rrd}; allowed: an .rrd file that python -m swarmsim.run "
                    f"wrote")
    problem = _out_problem(args.out, args.rrd)
    if problem:
        p.error(f"argument --out: {problem}")
    if args.rrd is None:
        from swarmsim.config import SimConfig

        duration = SimConfig().duration
        if args.time > duration:
            p.error(f"argument --time: {args.time:g} is past the default run's end; "
                    f"allowed: a number in [0, {duration:g}]")

    why = missing_graphics()
    if why:
        print(f"swarmsim.ui.screenshot: {why}; {INSTALL_HINT}", file=sys.stderr)
        return 2
    t0 = time.monotonic()
    try:
        with tempfile.TemporaryDirectory(prefix="swarmsim-shot-") as tmp:
            rrd = args.rrd
            if rrd is None:
                from swarmsim.config import SimConfig
                from swarmsim.ui.live import run_with_recording

                rrd = Path(tmp) / f"run_seed{args.seed}.rrd"
                run_with_recording(SimConfig(), args.seed, rrd)
            out = take_screenshot(rrd, args.out, args.time, args.window_size)
    except GraphicsMissing as exc:
        print(f"swarmsim.ui.screenshot: {exc}; {INSTALL_HINT}", file=sys.stderr)
        return 2
    except (RuntimeError, OSError) as exc:  # the viewer stopped, or never showed the time asked (past the recording's end)
        print(f"python -m swarmsim.ui.screenshot: error: {' '.join(str(exc).split())}"
              f"{' (is --time within the recording?)' if args.rrd is not None else ''}", file=sys.stderr)
        return 1
    print(f"screenshot: {out} (t = {args.time:g}, {time.monotonic() - t0:.0f} s)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
