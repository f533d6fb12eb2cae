"""A run with its Rerun recording and progress bar (used by ``swarmsim.run``)."""

from __future__ import annotations

import errno
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np

from swarmsim.config import SimConfig
from swarmsim.loop.simulation import RunResult, Simulation
from swarmsim.sweeps.files import remove_stale_temporaries, written_in_place


def partial_path(rrd: Path) -> Path:
    """The temporary name ``rrd`` is recorded under until the run completes (then renamed, or
    copied into a device or FIFO, whose folder, /dev say, need not take new files)."""
    name = f".{rrd.stem}.partial{os.getpid()}.rrd"  # the PID: remove_stale_temporaries knows a killed run's
    return Path(tempfile.gettempdir()) / name if written_in_place(rrd) else rrd.with_name(name)


def run_with_recording(cfg: SimConfig, seed: int, rrd: Path | None, spawn: bool = False, progress: bool = False,
                       controller=None) -> RunResult:
    """Run one simulation, logging to ``rrd`` (written to a temporary name, renamed when complete;
    a device or FIFO gets the complete recording written into it).

    If the run raises (e.g. :class:`swarmsim.loop.guards.NumericalError`), the partial recording is
    removed and the exception propagates: ``rrd`` is only ever a whole recording.
    """
    sim = Simulation(cfg, seed, controller=controller)  # controller: e.g. the controller node's link (issue 16)
    recorder = None
    tmp = None
    if rrd is not None:
        from swarmsim.ui.recording import SwarmRecording

        rrd.parent.mkdir(parents=True, exist_ok=True)
        tmp = partial_path(rrd)
        remove_stale_temporaries(tmp.parent, f".{rrd.stem}.partial", ".rrd")  # those of killed runs
        recorder = SwarmRecording(tmp, cfg.arena_size, sim.swarm_of_agent,
                                  sim.regions if cfg.search.policy == "divide" else None, sim.targets,
                                  cfg.sensor.rs, sim.filters.B, traced_agents=(0, 1, 2),
                                  wall_thickness=sim.world.wall_thickness,
                                  agent_radius=float(sim.world.model.geom_size[sim.world.model.ngeom - 1, 0]),
                                  recording_id=f"swarmsim-seed{seed}")
    bar = None
    if progress:
        from tqdm import tqdm

        bar = tqdm(total=sim.n_control_steps, unit="step", desc="simulating", file=sys.stderr, mininterval=0.5)
    frame_every = max(1, round(cfg.log_interval / cfg.control_dt))
    state = {"logged_regs": 0, "k": 0}

    def on_step(sim: Simulation, record) -> None:
        c = sim.controller
        if recorder is not None:
            recorder.log_sensor(record.time, record.readings, c.kalman_f, c.status_b, record.true_signal)
            if state["k"] % frame_every == 0:
                recorder.log_frame(record.time, record.positions, sim.world.read_yaw(), c.heading, c.centre,
                                   c.locating_mask, c.status_b, c.estimate)
            new = c.registrations[state["logged_regs"]:]
            for reg in new:
                false = not np.any(np.linalg.norm(sim.targets - [reg.x, reg.y], axis=1) < cfg.sensor.rs) \
                    if len(sim.targets) else True
                recorder.log_registration(reg.time, reg.x, reg.y, reg.swarm, bool(false))
            state["logged_regs"] += len(new)
        state["k"] += 1
        if bar is not None and state["k"] % 20 == 0:
            bar.update(20)

    def on_progress(done: int, total: int) -> None:
        if bar is not None:
            bar.update(done - bar.n)

    finished = False
    try:
        # Without a recording nothing needs each step: the compiled loop runs (where it covers the world).
        result = sim.run(on_step=on_step) if recorder is not None else sim.run(progress=on_progress)
        finished = True
    finally:
        if bar is not None:
            bar.close()
        try:
            if recorder is not None:
                recorder.close()
        except RuntimeError as exc:  # the SDK's file writer stopped: a full disk, say
            tmp.unlink(missing_ok=True)
            raise OSError(errno.EIO, f"the recording could not be written: {exc}; is the disk full?", str(rrd)) from None
        if not finished and tmp is not None:  # a failed run (e.g. NumericalError) leaves no partial recording
            tmp.unlink(missing_ok=True)
    if tmp is not None:
        if written_in_place(rrd):
            try:
                with open(tmp, "rb") as recording, open(rrd, "wb") as device:
                    shutil.copyfileobj(recording, device)
            except OSError as exc:
                raise OSError(exc.errno, exc.strerror, str(rrd)) from None
            finally:
                tmp.unlink(missing_ok=True)
        else:
            os.replace(tmp, rrd)
        if spawn:
            viewer = shutil.which("rerun") or str(Path(sys.executable).parent / "rerun")
            subprocess.Popen([viewer, str(rrd)])
    return result
