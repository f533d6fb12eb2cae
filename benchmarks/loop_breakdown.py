"""Where the compiled loop's time goes, part by part, and what one Eq. 19 fit costs.

    python benchmarks/loop_breakdown.py                       # 5 case-1 trials (duration 50), no early end
    python benchmarks/loop_breakdown.py --trials 10
    python benchmarks/loop_breakdown.py --trials 1 --duration 10   # a quick look

The world is SimConfig()'s (the default preset, case 1: 20 targets); seeds 1..``--trials``;
every trial runs for the whole ``--duration`` (no early end), on one core.

(a) Timers inside the loop: copies of ``swarmsim/loop/stepper.py`` (the loop, ``run_steps``,
    and its ``actuate_phase``) and of ``controllers/step.py`` (``control_step`` and
    ``locate``) are written to a temporary folder with ``clock_gettime`` calls (libc's,
    called from compiled code) inserted at anchor lines of the real sources, and
    ``Simulation.run`` is pointed at the copy's ``run_steps``. The kernels the copies call
    (``filters.filter_agents``, ``swarming.swarm_geometry`` / ``swarm_forces`` /
    ``add_wall_forces``, ``locating.fit_target``, ``search.steer_searching``,
    ``adapters.adapt``, ``world.sensing.sense``, MuJoCo's ``mj_step``) are the real ones,
    imported, not copied. A source edit that moves or changes an anchor stops this script
    with the anchor's text, never a silently wrong figure; and every timed trial must end in
    the same bits (final positions, registrations) as the real loop, or the script stops.
    Parts, in µs per physics step (each part's time over the trials / physics steps):

    - ``mj_step``: the ``interval`` calls of each control step;
    - ``sense (state read, Eq. 1 field, noise, dropout)``: ``quiet_phase`` / ``sense_phase``;
    - ``Eq. 20, Kalman, CUSUM (filter_agents)``: with the copy of Eq. 20's skip indices;
    - ``swarm geometry``: ``swarm_geometry`` (centres, radii, counts at b = 1);
    - ``Eq. 19 fits``: the ``fit_target`` call of ``locate`` (count and mean cost reported);
    - ``registration checks (refine, one or two)``: ``settle_registration`` (its own fits
      and pair fits included);
    - ``locating (rest)``: consensus entry and the rest of ``locate`` (register, monitor,
      verdict, return to search), the two parts above subtracted;
    - ``steering (steer_searching)``: Lévy turns, region edges, wall-following, coverage;
    - ``force law (swarm_forces, virtual wall)``;
    - ``adapter, failed agents, guard, write ctrl``: ``actuate_phase`` before ``mj_step``;
    - ``rest``: the timed total (``Simulation.run`` from call to return) less the parts
      above: room checks, early-end bookkeeping, the Python of ``Simulation.run`` around the
      compiled calls (noise and state refills, the result and its metrics at the end), and
      the timers themselves. The untimed loop's total (the real ``run_steps``, the same trials)
      is printed beside the timed one: their difference is the timers' cost.
(b) One fit: the registers the locating swarms fit during the same trials, recorded from
    real runs (``Simulation.step``; at each step where swarm s's fit is due, the step is
    replayed on a copy of the controller state with the verdict held at CONTINUE, so the
    copy keeps the register exactly as ``fit_target`` saw it; checked against the loop's own
    register where the phase goes on), then solved again by the compiled fit
    (``controllers.locating.fit_target``: from a compiled loop over the registers, and from
    Python, call overhead included; best of 3 passes each) and by
    ``controllers.locating.estimate_target`` (``scipy.optimize.least_squares``, the numpy
    reference; one pass), µs per fit; the compiled solver's evaluations per fit; how far the
    two answers lie apart (at most, and on how many registers by over 1e-3: the two solvers
    agree to their tolerance where they reach the same minimum, not to the bit), and on how
    many registers they disagree about success. The registers recorded must be as many as
    the fits (a) counted in the loop, or the script stops.

(c) The same loop split by difference, with no timer inside (so no timer's own cost in any
    part, and nothing left over as "rest"): each trial is recorded once (every
    control step's desired forces and actuator controls), then, back to back in each of 3
    rounds, (1) the real loop (``Simulation.run``), and the time inside its compiled calls;
    (2) a compiled loop that does everything but ``control_step``: the state read, Eq. 1's field,
    the noise and dropout, then the recorded forces through the adapter, the failed agents,
    the guard, the controls and ``mj_step`` (``actuate_phase``); (3) ``mj_step`` alone on the
    recorded controls. (2) and (3) must end on the loop's own trajectory, bit for bit, or the
    script stops. The parts: Python between the compiled calls = (1) less its compiled time;
    the control step = compiled time less (2); sensing, adapter and guard = (2) less (3);
    MuJoCo = (3). Medians of the rounds, µs per physics step.

The last line printed is JSON.
"""

from __future__ import annotations

import dataclasses
import importlib.util
import json
import math
import os
import platform
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
from numba import njit

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import swarmsim.loop.stepper as stepper  # noqa: E402
from controllers.locating import (LM_FTOL, LM_GTOL, LM_MAX_EVALUATIONS, LM_XTOL, MIN_SPREAD_FRACTION,  # noqa: E402
                                  estimate_target, fit_target, lm_solve, register_box, weighted_centre)
from controllers.state import LOCATING, ROOM_OK, grow_state, room_for_step, state_copy  # noqa: E402
from controllers.step import control_step  # noqa: E402
from swarmsim.config import SimConfig, apply_preset  # noqa: E402
from swarmsim.presets import PRESETS  # noqa: E402
from swarmsim.loop.simulation import Simulation, signal_profile  # noqa: E402
from swarmsim.schema import OneLineParser, count_arg  # noqa: E402
from swarmsim.sweeps.runner import progress_bar  # noqa: E402
from step_cost import _replay_steps, add_fault_flags, faults_from, refuse_bad_config  # noqa: E402  (benchmarks/step_cost.py, beside this script)

NO_CHANGE, NO_DAMPING = np.zeros(0, dtype=np.int64), np.zeros((0, 0))  # _replay_steps without damping changes

#: Accumulator slots of the timed copies (ns), in the order printed.
PARTS = {"mj_step": 0, "sense (state read, Eq. 1 field, noise, dropout)": 1,
         "Eq. 20, Kalman, CUSUM (filter_agents)": 2, "swarm geometry": 3, "Eq. 19 fits": 4,
         "registration checks (refine, one or two)": 5, "locating (rest)": 6, "steering (steer_searching)": 7,
         "force law (swarm_forces, virtual wall)": 8, "adapter, failed agents, guard, write ctrl": 9}
FIT_COUNT, SETTLE_COUNT = 14, 15

CLOCK = """
from numba import types as _types
_clock = _types.ExternalFunction("clock_gettime", _types.int32(_types.int32, _types.voidptr))


@njit
def now(buf):
    _clock(1, buf.ctypes.data)  # CLOCK_MONOTONIC
    return buf[0] * 1e9 + buf[1]
"""


def _stop(what: str, anchor: str, count: int) -> None:
    raise SystemExit(f"loop_breakdown: {what} anchor {anchor!r} found {count} times (expected 1); "
                     "the source moved: update this script")


def _insert(text: str, anchor: str, line: str, before: bool = False) -> str:
    """Insert ``line`` on its own line before (or after) the one occurrence of ``anchor`` (which may
    span lines and must start a line's code), indented as the anchor's first line."""
    if text.count(anchor) != 1:
        _stop("insert", anchor, text.count(anchor))
    i = text.index(anchor)
    start = text.rfind("\n", 0, i) + 1
    indent = text[start:i]
    if indent.strip():
        raise SystemExit(f"loop_breakdown: anchor {anchor!r} does not start a line; update this script")
    if before:
        return text[:start] + indent + line + "\n" + text[start:]
    end = text.find("\n", i + len(anchor))
    end = len(text) if end < 0 else end
    return text[:end] + "\n" + indent + line + text[end:]


def _replace(text: str, old: str, new: str) -> str:
    if text.count(old) != 1:
        _stop("replace", old, text.count(old))
    return text.replace(old, new)


def timed_step_source() -> str:
    """controllers/step.py with timers in control_step and locate (extra arguments TB, ACC)."""
    src = (ROOT / "controllers" / "step.py").read_text()
    if "@njit(cache=True)" not in src:
        _stop("decorator", "@njit(cache=True)", 0)
    src = src.replace("@njit(cache=True)", "@njit")
    src = _replace(src, "from numba import njit\n", "from numba import njit\n" + CLOCK)
    P = PARTS
    src = _replace(src, "def control_step(t, positions, velocities, readings, valid, p, st, forces):",
                   "def control_step(t, positions, velocities, readings, valid, p, st, forces, TB, ACC):")
    src = _insert(src, "n_reg = st.n_registered[0]", "t0 = now(TB)", before=True)
    geometry = "swarm_geometry(positions, p.starts, st.working, st.status_b, st.centre, st.radius, st.count)"
    src = _insert(src, geometry, f"t1 = now(TB); ACC[{P['Eq. 20, Kalman, CUSUM (filter_agents)']}] += t1 - t0",
                  before=True)
    src = _insert(src, geometry, f"t2 = now(TB); ACC[{P['swarm geometry']}] += t2 - t1")
    src = _replace(src, "made += locate(s, t, positions, p, st)", "made += locate(s, t, positions, p, st, TB, ACC)")
    src = _insert(src, "steer_searching(t, positions, velocities, p, st)",
                  f"t3 = now(TB); ACC[{P['locating (rest)']}] += t3 - t2", before=True)
    src = _insert(src, "swarm_forces(positions, velocities, p.starts, st.working,",
                  f"t4 = now(TB); ACC[{P['steering (steer_searching)']}] += t4 - t3", before=True)
    src = _replace(src, "p.wall_reach, forces)\n    return made",
                   f"p.wall_reach, forces)\n    ACC[{P['force law (swarm_forces, virtual wall)']}] += now(TB) - t4\n"
                   "    return made")
    src = _replace(src, "def locate(s, t, positions, p, st):", "def locate(s, t, positions, p, st, TB, ACC):")
    fit = ("ok, y0, y1, _, _ = fit_target(st.reg_pos[s], st.reg_val[s], size, p.sig, p.warm_start,\n"
           "                                          st.estimate[s, 0], st.estimate[s, 1], p.min_spread_fraction,\n"
           "                                          st.lm_work, True)")
    src = _insert(src, fit, "tf = now(TB)", before=True)
    src = _insert(src, fit, f"ACC[{P['Eq. 19 fits']}] += now(TB) - tf; ACC[{FIT_COUNT}] += 1")
    settle = "made = settle_registration(s, t, st.mon_recent[s, j, 0], st.mon_recent[s, j, 1], p, st)"
    src = _insert(src, settle, "tr = now(TB)", before=True)
    src = _insert(src, settle, f"ACC[{P['registration checks (refine, one or two)']}] += now(TB) - tr; "
                               f"ACC[{SETTLE_COUNT}] += 1")
    return src


def timed_stepper_source() -> str:
    """swarmsim/loop/stepper.py with timers in run_steps and actuate_phase, calling the timed control step."""
    src = (ROOT / "swarmsim" / "loop" / "stepper.py").read_text()
    if "@njit(cache=True, nogil=True)" not in src:
        _stop("decorator", "@njit(cache=True, nogil=True)", 0)
    src = src.replace("@njit(cache=True, nogil=True)", "@njit(nogil=True)")
    P = PARTS
    src = _replace(src, "from controllers.step import control_step\n", "from timed_step import control_step, now\n")
    src = _replace(src, "state, law, la, settings):", "state, law, la, settings, TB, ACC):")
    src = _insert(src, "if quiet:\n            quiet_phase(", "ta = now(TB)", before=True)
    src = _insert(src, "version = state.reg_version[0]",
                  f"ACC[{P['sense (state read, Eq. 1 field, noise, dropout)']}] += now(TB) - ta", before=True)
    src = _replace(src, "control_step(t, la.positions, la.velocities, readings, valid, params, state, la.forces)",
                   "control_step(t, la.positions, la.velocities, readings, valid, params, state, la.forces, TB, ACC)")
    src = _replace(src, "state.reg_version[0] != version)", "state.reg_version[0] != version, TB, ACC)")
    src = _replace(src, "registered, n_registered, changed):", "registered, n_registered, changed, TB, ACC):")
    src = _insert(src, "adapt(law, la.forces, la.velocities, la.yaw, la.yaw_rate, la.controls)", "td = now(TB)",
                  before=True)
    src = _insert(src, "for _ in range(settings.interval):",
                  f"te = now(TB); ACC[{P['adapter, failed agents, guard, write ctrl']}] += te - td", before=True)
    src = _insert(src, "la.sim_steps[0] += settings.interval", f"ACC[{P['mj_step']}] += now(TB) - te")
    return src


def timed_modules(folder: Path):
    """The timed copies written to ``folder`` and imported; returns the loop module."""
    (folder / "timed_step.py").write_text(timed_step_source())
    (folder / "timed_stepper.py").write_text(timed_stepper_source())
    sys.path.insert(0, str(folder))
    modules = []
    for name in ("timed_step", "timed_stepper"):
        spec = importlib.util.spec_from_file_location(name, folder / f"{name}.py")
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
        modules.append(module)
    return modules[1]


def _outcome(sim: Simulation) -> tuple:
    regs = tuple((r.x, r.y) for r in sim.controller.registrations)
    return sim.loop.positions.tobytes(), sim.world.data.qpos.tobytes(), regs


def loop_parts(cfg: SimConfig, seeds: list[int]) -> dict:
    """Part (a): the timed copies over the trials, and the real loop over the same trials."""
    untimed_wall, reference = 0.0, {}
    Simulation(cfg, seeds[0]).run(early_end=False)  # the real kernels loaded
    for seed in seeds:
        sim = Simulation(cfg, seed)
        t0 = time.perf_counter()
        sim.run(early_end=False)
        untimed_wall += time.perf_counter() - t0
        reference[seed] = _outcome(sim)
    with tempfile.TemporaryDirectory() as tmp:
        timed = timed_modules(Path(tmp))
        clock, acc = np.zeros(2, np.int64), np.zeros(16)
        original = stepper.run_steps
        stepper.run_steps = lambda *args: timed.run_steps(*args, clock, acc)
        try:
            t0 = time.perf_counter()
            Simulation(cfg, seeds[0]).run(early_end=False)  # compiles the copies
            compile_s = time.perf_counter() - t0
            acc[:] = 0.0
            steps, wall = 0, 0.0
            for seed in seeds:
                sim = Simulation(cfg, seed)
                t0 = time.perf_counter()
                sim.run(early_end=False)
                wall += time.perf_counter() - t0
                steps += sim.sim_steps
                if _outcome(sim) != reference[seed]:
                    raise SystemExit(f"loop_breakdown: the timed copy left the real loop's trajectory (seed {seed}); "
                                     "an anchor sits in the wrong place: update this script")
        finally:
            stepper.run_steps = original
    ns = {name: float(acc[k]) for name, k in PARTS.items()}
    rest_loc = ns["locating (rest)"] - ns["Eq. 19 fits"] - ns["registration checks (refine, one or two)"]
    ns["locating (rest)"] = rest_loc  # its timer spans the fits and the registration checks
    per_step = {name: v / 1e3 / steps for name, v in ns.items()}
    total = wall / steps * 1e6
    per_step["rest"] = total - sum(per_step.values())
    n_fits = float(acc[FIT_COUNT])
    return {"parts_us_per_physics_step": {k: round(v, 3) for k, v in per_step.items()},
            "timed_total_us_per_physics_step": round(total, 3),
            "untimed_total_us_per_physics_step": round(untimed_wall / steps * 1e6, 3),
            "physics_steps": steps, "timed_copies_compile_s": round(compile_s, 1),
            "fits": int(n_fits), "fits_per_trial": n_fits / len(seeds),
            "fit_us_in_loop": round(ns["Eq. 19 fits"] / 1e3 / max(n_fits, 1.0), 3),
            "registration_checks_per_trial": float(acc[SETTLE_COUNT]) / len(seeds)}


def record_registers(cfg: SimConfig, seeds: list[int]) -> list[tuple[np.ndarray, np.ndarray]]:
    """The registers (positions (n, 2), values (n,)) that the loop's ``locate`` fits (n >= 3), in order,
    from real runs of ``seeds``: see part (b) of the module docstring."""
    registers = []
    for seed in seeds:
        sim = Simulation(cfg, seed)
        ctl = sim.own_controller
        hold = ctl.params._replace(min_samples=2 ** 62, lost_timeout=math.inf, max_duration=math.inf)
        forces = np.zeros_like(sim.loop.forces)
        spare_rng = np.random.default_rng(0)  # random numbers of the copy: they never reach a register
        for _ in range(sim.n_control_steps):
            st, t = ctl.state, sim.time
            if sim.failure_pending and t >= cfg.faults.fail_time - 1e-9:
                sim.fail_agents()  # as the loop does before this step, so the copy below starts from it
            due = [s for s in range(st.phase.shape[0]) if st.phase[s] == LOCATING and t >= st.next_estimate[s]]
            copy = state_copy(st) if due else None
            sim.step()
            if copy is None:
                continue
            while (need := room_for_step(hold, copy)) != ROOM_OK:
                copy = grow_state(copy, need, spare_rng)
            control_step(t, sim.loop.positions, sim.loop.velocities, sim.sensor.readings, sim.sensor.valid, hold,
                         copy, forces)
            for s in due:
                n = int(copy.reg_size[s])
                if n < 3:
                    continue
                pos, val = copy.reg_pos[s, :n].copy(), copy.reg_val[s, :n].copy()
                live = ctl.state
                if live.phase[s] == LOCATING and not (
                        live.reg_size[s] == n and np.array_equal(live.reg_pos[s, :n], pos)
                        and np.array_equal(live.reg_val[s, :n], val)):
                    raise SystemExit(f"loop_breakdown: the replayed register differs from the loop's (seed {seed}, "
                                     f"t = {t:.3f}, swarm {s})")
                registers.append((pos, val))
    return registers


@njit(cache=True)
def _fit_all(pos, val, sizes, sig, min_spread, work, out):
    """fit_target on every padded register, as ``locate`` calls it; (ok, y0, y1) into out (R, 3)."""
    for r in range(sizes.shape[0]):
        ok, y0, y1, _, _ = fit_target(pos[r], val[r], sizes[r], sig, False, 0.0, 0.0, min_spread, work)
        out[r, 0] = 1.0 if ok else 0.0
        out[r, 1] = y0
        out[r, 2] = y1


def fit_costs(cfg: SimConfig, registers: list, rounds: int = 3) -> dict:
    """Part (b): µs per fit of the compiled fit and of the scipy reference on ``registers``."""
    sig = Simulation(cfg, 0).own_controller.params.sig
    s, profile = cfg.sensor, signal_profile(cfg)
    R = len(registers)
    sizes = np.array([len(v) for _, v in registers], dtype=np.int64)
    result = {"registers": R, "mean_samples": round(float(sizes.mean()), 1), "max_samples": int(sizes.max())}
    pos = np.zeros((R, sizes.max(), 2))
    val = np.zeros((R, sizes.max()))
    for r, (p_, v_) in enumerate(registers):
        pos[r, :len(v_)], val[r, :len(v_)] = p_, v_
    work, out = np.zeros(10), np.zeros((R, 3))
    _fit_all(pos[:1], val[:1], sizes[:1], sig, MIN_SPREAD_FRACTION, work, out[:1])  # compiled / loaded
    best = math.inf
    for _ in range(rounds):
        t0 = time.perf_counter()
        _fit_all(pos, val, sizes, sig, MIN_SPREAD_FRACTION, work, out)
        best = min(best, time.perf_counter() - t0)
    result["kernel_us_per_fit"] = round(best / R * 1e6, 3)
    fit_target(*registers[0], len(registers[0][1]), sig, False, 0.0, 0.0, MIN_SPREAD_FRACTION, work)  # its entry
    best = math.inf
    for _ in range(rounds):
        t0 = time.perf_counter()
        for p_, v_ in registers:
            fit_target(p_, v_, len(v_), sig, False, 0.0, 0.0, MIN_SPREAD_FRACTION, work)
        best = min(best, time.perf_counter() - t0)
    result["kernel_from_python_us_per_fit"] = round(best / R * 1e6, 3)
    scipy_out = []
    t0 = time.perf_counter()
    for p_, v_ in registers:
        scipy_out.append(estimate_target(p_, v_, s.peak, s.width, s.rs, profile=profile))
    result["scipy_us_per_fit"] = round((time.perf_counter() - t0) / R * 1e6, 1)
    # The compiled solver's evaluations: fit_target without a start runs lm_solve once, from the
    # f-weighted centre clipped into the register's box grown by r_s.
    evaluations = 0
    for p_, v_ in registers:
        n = len(v_)
        _, lx, ly, ux, uy = register_box(p_, v_, n, sig.rs)
        c0, c1 = weighted_centre(p_, v_, n)
        e = 1e-9 * sig.rs
        c0, c1 = min(max(c0, lx + e), ux - e), min(max(c1, ly + e), uy - e)
        evaluations += lm_solve(c0, c1, p_, v_, n, sig, LM_FTOL, LM_XTOL, LM_GTOL, LM_MAX_EVALUATIONS, work)[4]
    result["kernel_evaluations_per_fit"] = round(evaluations / R, 2)
    both = [(out[r, 1:], y) for r, (y, ok) in enumerate(scipy_out) if ok and out[r, 0] == 1.0]
    result["ok_disagreements"] = int(sum((out[r, 0] == 1.0) != ok for r, (_, ok) in enumerate(scipy_out)))
    distances = [float(np.hypot(*(a - b))) for a, b in both]
    result["max_kernel_scipy_distance"] = max(distances, default=0.0)
    result["kernel_scipy_over_1e-3_apart"] = sum(d > 1e-3 for d in distances)
    return result


@njit(nogil=True)
def _loop_without_controller(start, stop, model_address, data_address, qpos, qvel, ctrl, warnings, seen, index, z,
                             drop, lookup, sig, sigma, dropout, disabled, true_signal, readings, valid, law, la,
                             settings, forces_seq, registered):
    """Control steps start..stop-1 of ``run_steps`` with the recorded forces in place of ``control_step``."""
    for k in range(start, stop):
        t = la.sim_steps[0] * settings.timestep
        if t < settings.warmup - 1e-9:
            stepper.quiet_phase(qpos, qvel, index, true_signal, readings, valid, la)
        else:
            stepper.sense_phase(qpos, qvel, index, z, drop, k, lookup, sig, sigma, dropout, disabled, true_signal,
                                readings, valid, la)
        for i in range(forces_seq.shape[1]):
            la.forces[i, 0] = forces_seq[k, i, 0]
            la.forces[i, 1] = forces_seq[k, i, 1]
        stepper.actuate_phase(model_address, data_address, qpos, qvel, ctrl, warnings, seen, index, law, la, settings,
                              registered, 0, False)


def _without_controller(cfg: SimConfig, seed: int, record: dict, physics_only: bool) -> float:
    """Seconds of (2) (or, ``physics_only``, (3)) of part (c) for one recorded trial."""
    sim = Simulation(cfg, seed)
    w, sen, g = sim.world, sim.sensor, sim.guard
    forces, controls = record["forces"], record["controls"]
    n = forces.shape[0]
    rng = np.random.default_rng(seed)  # stand-in draws: the recorded forces, not the readings, drive the trial
    z = sim.sensor.noise.standard(rng, (n, cfg.n_agents))
    drop = rng.random((n, cfg.n_agents)) if cfg.faults.sensor_dropout > 0 else np.ones((n, cfg.n_agents))
    fail_at = record["fail_at"]
    segments = [(0, fail_at), (fail_at, n)] if 0 <= fail_at < n else [(0, n)]
    elapsed = 0.0
    for a, b in segments:
        if a == fail_at and a > 0:
            sim.fail_agents()
        settings = sim._settings(False)
        t0 = time.perf_counter()
        if physics_only:  # step_cost's replay (the failure's damping set above, between the segments)
            _replay_steps(w.model._address, w.data._address, w.data.ctrl, w.model.dof_damping, controls[a:b],
                          settings.interval, NO_CHANGE, NO_DAMPING)
        else:
            _loop_without_controller(a, b, w.model._address, w.data._address, w.data.qpos, w.data.qvel, w.data.ctrl,
                                     g.warnings, g.seen, w.index, z, drop, sen.lookup, sen.sig, sen.sigma, sen.dropout,
                                     sen.disabled, sen.true_signal, sen.readings, sen.valid, sim.adapter.law,
                                     sim.loop, settings, forces, sim.own_controller.state.registered)
        elapsed += time.perf_counter() - t0
    if not np.array_equal(w.data.qpos, record["qpos"]):
        raise SystemExit(f"loop_breakdown: the loop without its controller left the trajectory (seed {seed})")
    return elapsed


def loop_by_difference(cfg: SimConfig, seeds: list[int], rounds: int = 3) -> dict:
    """Part (c): the loop split by difference, no timer inside (see the module docstring)."""
    records = {}
    for seed in seeds:
        sim = Simulation(cfg, seed)
        forces, controls, fail_at = [], [], -1
        for k in range(sim.n_control_steps):
            if sim.failure_pending and sim.time >= cfg.faults.fail_time - 1e-9:
                fail_at = k
            sim.step()
            forces.append(sim.loop.forces.copy())
            controls.append(sim.world.data.ctrl.copy())
        records[seed] = {"forces": np.array(forces), "controls": np.array(controls), "fail_at": fail_at,
                         "qpos": sim.world.data.qpos.copy(), "steps": sim.sim_steps}
    steps = sum(r["steps"] for r in records.values())
    inside = [0.0]
    original = stepper.run_steps

    def counted(*args):
        t0 = time.perf_counter()
        out = original(*args)
        inside[0] += time.perf_counter() - t0
        return out

    per = {"loop": [], "compiled": [], "without_controller": [], "physics": []}
    for seed in seeds[:1]:  # every kernel of (2) and (3) loaded
        _without_controller(cfg, seed, records[seed], False)
        _without_controller(cfg, seed, records[seed], True)
    stepper.run_steps = counted
    try:
        for _ in range(rounds):
            total = dict.fromkeys(per, 0.0)
            inside[0] = 0.0
            for seed in seeds:
                sim = Simulation(cfg, seed)
                t0 = time.perf_counter()
                sim.run(early_end=False)
                total["loop"] += time.perf_counter() - t0
                total["without_controller"] += _without_controller(cfg, seed, records[seed], False)
                total["physics"] += _without_controller(cfg, seed, records[seed], True)
            total["compiled"] = inside[0]
            for k in per:
                per[k].append(total[k] / steps * 1e6)
    finally:
        stepper.run_steps = original
    med = {k: statistics.median(v) for k, v in per.items()}
    return {"by_difference_us_per_physics_step": {
        "Python between the compiled calls": round(med["loop"] - med["compiled"], 3),
        "control_step": round(med["compiled"] - med["without_controller"], 3),
        "sensing, adapter, guard, controls": round(med["without_controller"] - med["physics"], 3),
        "mj_step on the loop's trajectory": round(med["physics"], 3)},
        "by_difference_total_us_per_physics_step": round(med["loop"], 3)}


def main(argv=None) -> dict:
    p = OneLineParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--trials", type=count_arg(1, 10_000), default=5,
                   help="case-1 trials (seeds 1..N) per measurement, at most 10000 (default 5)")
    p.add_argument("--duration", type=float, default=None, help="override SimConfig.duration (default 50: case 1)")
    p.add_argument("--timestep", type=float, default=None, help="override SimConfig.timestep (default 0.025)")
    p.add_argument("--control-interval", type=int, default=None, help="override SimConfig.control_interval (default 2)")
    p.add_argument("--vehicle", default=None, help="override SimConfig.vehicle (default point_mass)")
    p.add_argument("--preset", choices=sorted(PRESETS), default=None, help="the algorithm's preset (default swarmsim)")
    add_fault_flags(p)
    args = p.parse_args(argv)
    cfg = SimConfig()
    if args.duration is not None:
        cfg = dataclasses.replace(cfg, duration=args.duration)
    if args.timestep is not None:
        cfg = dataclasses.replace(cfg, timestep=args.timestep)
    if args.control_interval is not None:
        cfg = dataclasses.replace(cfg, control_interval=args.control_interval)
    if args.vehicle is not None:
        cfg = dataclasses.replace(cfg, vehicle=args.vehicle)
    if args.preset is not None:
        cfg = apply_preset(cfg, args.preset)
    cfg = dataclasses.replace(cfg, faults=faults_from(args))
    refuse_bad_config(p, cfg)
    seeds = list(range(1, args.trials + 1))
    bar = progress_bar(4, "loop_breakdown", unit="part")  # (a), the registers, the fits, (c)
    parts = loop_parts(cfg, seeds)
    bar.update()
    registers = record_registers(cfg, seeds)
    bar.update()
    if len(registers) != parts["fits"]:  # counts, not the per-trial mean times the trials (float rounding)
        raise SystemExit(f"loop_breakdown: {len(registers)} registers recorded, but the loop made "
                         f"{parts['fits']} fits: update this script")
    fits = fit_costs(cfg, registers) if registers else {"registers": 0}
    bar.update()
    split = loop_by_difference(cfg, seeds)
    bar.update()
    bar.close()
    print(f"world: {cfg.n_agents} {cfg.vehicle} agents, {cfg.n_swarms} swarms, {cfg.n_targets} targets, duration "
          f"{cfg.duration}, timestep {cfg.timestep}, control_interval {cfg.control_interval}, {cfg.faults}; seeds "
          f"{seeds}, no early end; {parts['physics_steps']} physics steps; {os.cpu_count()} CPUs")
    print(f"µs per physics step (timed total {parts['timed_total_us_per_physics_step']:.2f}, untimed loop "
          f"{parts['untimed_total_us_per_physics_step']:.2f}):")
    for name, value in sorted(parts["parts_us_per_physics_step"].items(), key=lambda kv: -kv[1]):
        print(f"  {name:48s} {value:7.3f}")
    print(f"fits: {parts['fits_per_trial']:.0f} per trial, {parts['fit_us_in_loop']:.2f} µs each in the loop; "
          f"registration checks: {parts['registration_checks_per_trial']:.1f} per trial")
    if registers:
        print(f"one fit, on {fits['registers']} recorded registers ({fits['mean_samples']:.0f} samples on average, "
              f"at most {fits['max_samples']}): compiled fit_target {fits['kernel_us_per_fit']:.2f} µs "
              f"({fits['kernel_from_python_us_per_fit']:.2f} µs called from Python; "
              f"{fits['kernel_evaluations_per_fit']:.1f} evaluations), estimate_target (scipy least_squares) "
              f"{fits['scipy_us_per_fit']:.0f} µs; answers at most {fits['max_kernel_scipy_distance']:.1e} apart "
              f"({fits['kernel_scipy_over_1e-3_apart']} over 1e-3), {fits['ok_disagreements']} disagreements on ok")
    else:
        print("one fit: no register was fitted in these trials (try more trials or a longer duration)")
    print(f"the loop by difference, no timer inside (total {split['by_difference_total_us_per_physics_step']:.2f}):")
    for name, value in split["by_difference_us_per_physics_step"].items():
        print(f"  {name:48s} {value:7.3f}")
    out = {**parts, **fits, **split, "trials": args.trials, "duration": cfg.duration, "vehicle": cfg.vehicle,
           "faults": dataclasses.asdict(cfg.faults), "cpus": os.cpu_count(),
           "machine": platform.machine(), "processor": platform.processor() or platform.machine()}
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    from _cli import run  # benchmarks/_cli.py: one line and 130 / 143 on a signal

    run(main)
