"""Where the compiled loop's time goes, part by part, and what one Eq. 19 fit costs.

    python benchmarks/loop_breakdown.py              # 5 case-1 trials, no early end
    python benchmarks/loop_breakdown.py --trials 10

(a) Timers inside the loop: a copy of ``controllers/compiled.py`` and of
    ``swarmsim/compiled_loop.py`` is written to a temporary folder with ``clock_gettime``
    calls (libc's, called from compiled code) around each part of a control step, and the
    default world's case-1 trials run through it for the whole duration. The copies are made
    by inserting lines after anchor lines of the real sources; a source edit that moves an
    anchor stops this script with the anchor's text, never a silently wrong figure. Parts, in
    µs per physics step: ``mj_step`` (interval calls), the Eq. 19 fits, the force law, Eq. 20
    with the filters and swarm geometry (``filter_step``), the field of Eq. 1 with the noise,
    the rest of the locating phase (consensus entry, registers, verdicts), steering, the
    adapter with the guard and the write of ``ctrl``; also the fits per trial and their mean
    cost. The timers themselves cost about 0.2 µs per physics step.
(b) One fit in place: the registers the locating swarms fit during ``--trials`` per-step
    runs (recorded by wrapping ``controllers.controller.estimate_target``), solved again by
    the kernel (``estimate_target(fast=True)``) and by ``scipy.optimize.least_squares``
    (``fast=False``), µs per call from Python, and the kernel's evaluations per fit.

The last line printed is JSON.
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import os
import platform
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT))

import controllers.controller as controller_module  # noqa: E402
import swarmsim.loop.stepper as compiled_loop  # noqa: E402
from controllers.fused import LM_FTOL, LM_GTOL, LM_MAX_EVALUATIONS, LM_XTOL, _weighted_centre, lm_solve  # noqa: E402
from controllers.locating import estimate_target  # noqa: E402
from swarmsim.config import SimConfig  # noqa: E402
from swarmsim.loop.simulation import Simulation  # noqa: E402

#: Accumulator slots of the timed copies.
PARTS = {"mj_step": 0, "fits": 1, "force law": 2, "Eq. 20, filters, geometry": 3, "Eq. 1 field and noise": 4,
         "locating phase (rest)": 5, "steering": 6, "adapter, guard, ctrl": 7}
FIT_COUNT = 15

CLOCK = """
from numba import types as _types
_clock = _types.ExternalFunction("clock_gettime", _types.int32(_types.int32, _types.voidptr))


@njit
def now(buf):
    _clock(1, buf.ctypes.data)
    return buf[0] * 1e9 + buf[1]
"""


def _insert(text: str, anchor: str, line: str, before: bool = False) -> str:
    """Insert ``line`` (indented as the anchor line) after (or before) the one line containing ``anchor``."""
    lines = text.split("\n")
    hits = [i for i, s in enumerate(lines) if anchor in s]
    if len(hits) != 1:
        raise SystemExit(f"loop_breakdown: anchor {anchor!r} found {len(hits)} times; update this script")
    i = hits[0]
    indent = lines[i][:len(lines[i]) - len(lines[i].lstrip())]
    lines.insert(i if before else i + 1, indent + line)
    return "\n".join(lines)


def _replace(text: str, old: str, new: str) -> str:
    if text.count(old) != 1:
        raise SystemExit(f"loop_breakdown: {old!r} found {text.count(old)} times; update this script")
    return text.replace(old, new)


def timed_copies(folder: Path):
    """The two modules with timers, imported from ``folder``: (control module, loop module)."""
    ctl = (ROOT / "controllers" / "compiled.py").read_text()
    ctl = _replace(ctl, "from numba import njit\n", "from numba import njit\n" + CLOCK)
    ctl = ctl.replace("@njit(cache=True)", "@njit")
    ctl = _replace(ctl, "rand_pos, valid, scratch, lm_work, forces):", "rand_pos, valid, scratch, lm_work, forces, TB, ACC):")
    ctl = _insert(ctl, "    entering, busy = filter_step(", "t0 = now(TB)", before=True)
    ctl = _insert(ctl, "if entering:  # consensus", f"t1 = now(TB); ACC[{PARTS['Eq. 20, filters, geometry']}] += t1 - t0",
                  before=True)
    ctl = _insert(ctl, "ok, y0, y1, _, _ = fit_target(", "tf = now(TB)", before=True)
    ctl = _insert(ctl, "if ok and math.isfinite(y0)", f"ACC[{PARTS['fits']}] += now(TB) - tf; ACC[{FIT_COUNT}] += 1",
                  before=True)
    ctl = _insert(ctl, "# Lévy turns (Eq. 13), then", f"t2 = now(TB); ACC[{PARTS['locating phase (rest)']}] += t2 - t1",
                  before=True)
    ctl = _insert(ctl, "    swarm_forces(positions, velocities, starts,", f"t3 = now(TB); ACC[{PARTS['steering']}] += t3 - t2",
                  before=True)
    ctl = _replace(ctl, "brake_gain, c.beta, c.C_r, c.l_r, c.C_a, c.l_a, c.speed, forces)\n    return made",
                   "brake_gain, c.beta, c.C_r, c.l_r, c.C_a, c.l_a, c.speed, forces)\n"
                   f"    ACC[{PARTS['force law']}] += now(TB) - t3\n    return made")
    loop = (ROOT / "swarmsim" / "compiled_loop.py").read_text()
    loop = _replace(loop, "from controllers.compiled import CompiledState, control_step, room_for_step",
                    "from controllers.compiled import CompiledState\nfrom timed_compiled import control_step, room_for_step, now")
    loop = loop.replace("@njit(cache=True)", "@njit")
    loop = _replace(loop, "stop_at_detection, guard_on, controller_args):",
                    "stop_at_detection, guard_on, controller_args, TB, ACC):")
    loop = _insert(loop, "        # Eq. 1 with noise", "ta = now(TB)", before=True)
    loop = _insert(loop, "z_row[0] += 1", f"ACC[{PARTS['Eq. 1 field and noise']}] += now(TB) - ta")
    loop = _replace(loop, "reg_time, reg_swarm, rand, rand_pos, valid, scratch, lm_work, forces)\n",
                    "reg_time, reg_swarm, rand, rand_pos, valid, scratch, lm_work, forces, TB, ACC)\n"
                    "        tb = now(TB)\n")
    loop = _insert(loop, "for _ in range(interval):", f"tc = now(TB); ACC[{PARTS['adapter, guard, ctrl']}] += tc - tb",
                   before=True)
    loop = _insert(loop, "sim_steps[0] += interval", f"ACC[{PARTS['mj_step']}] += now(TB) - tc", before=True)
    (folder / "timed_compiled.py").write_text(ctl)
    (folder / "timed_loop.py").write_text(loop)
    sys.path.insert(0, str(folder))
    modules = []
    for name in ("timed_compiled", "timed_loop"):
        spec = importlib.util.spec_from_file_location(name, folder / f"{name}.py")
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
        modules.append(module)
    return modules


def loop_parts(trials: int) -> dict:
    cfg = SimConfig()
    with tempfile.TemporaryDirectory() as tmp:
        _, timed_loop = timed_copies(Path(tmp))
        clock, acc = np.zeros(2, np.int64), np.zeros(16)
        original = compiled_loop.run_steps
        compiled_loop.run_steps = lambda *args: timed_loop.run_steps(*args, clock, acc)
        try:
            compiled_loop.run_compiled(Simulation(cfg, 0), early_end=False)  # compile
            acc[:] = 0.0
            steps, wall = 0, 0.0
            for seed in range(1, trials + 1):
                sim = Simulation(cfg, seed)
                t0 = time.perf_counter()
                compiled_loop.run_compiled(sim, early_end=False)
                wall += time.perf_counter() - t0
                steps += sim.sim_steps
        finally:
            compiled_loop.run_steps = original
    per_step = {name: acc[k] / 1e3 / steps for name, k in PARTS.items()}
    per_step["locating phase (rest)"] -= per_step["fits"]  # its timer spans the fits too
    return {"parts_us_per_physics_step": per_step, "timed_total_us_per_physics_step": wall / steps * 1e6,
            "fits_per_trial": acc[FIT_COUNT] / trials,
            "fit_us_in_loop": acc[PARTS["fits"]] / 1e3 / max(acc[FIT_COUNT], 1)}


def fit_in_place(trials: int) -> dict:
    registers = []
    original = controller_module.estimate_target

    def recording(positions, values, *args, **kwargs):
        registers.append((np.array(positions), np.array(values)))
        return original(positions, values, *args, **kwargs)

    controller_module.estimate_target = recording
    try:
        for seed in range(1, trials + 1):
            Simulation(SimConfig(), seed).run(compiled=False)
    finally:
        controller_module.estimate_target = original
    s = SimConfig().sensor
    result = {"registers": len(registers), "mean_samples": float(np.mean([len(v) for _, v in registers]))}
    for label, fast in (("kernel", True), ("scipy", False)):
        estimate_target(*registers[0], s.peak, s.width, s.rs, fast=fast)
        t0 = time.perf_counter()
        for positions, values in registers:
            estimate_target(positions, values, s.peak, s.width, s.rs, fast=fast)
        result[f"{label}_us_per_fit"] = (time.perf_counter() - t0) / len(registers) * 1e6
    work, evaluations = np.empty(10), 0
    for positions, values in registers:
        c0, c1 = _weighted_centre(positions, values, len(values))
        evaluations += lm_solve(c0, c1, positions, values, len(values), s.peak, s.width, s.rs, LM_FTOL, LM_XTOL,
                                LM_GTOL, LM_MAX_EVALUATIONS, work)[4]
    result["kernel_evaluations_per_fit"] = evaluations / len(registers)
    return result


def main(argv=None) -> dict:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("--trials", type=int, default=5, help="case-1 trials (seeds 1..N) per measurement")
    args = p.parse_args(argv)
    parts = loop_parts(args.trials)
    fits = fit_in_place(args.trials)
    print(f"case 1, {args.trials} trials, whole duration; µs per physics step "
          f"(timed total {parts['timed_total_us_per_physics_step']:.2f}):")
    for name, value in sorted(parts["parts_us_per_physics_step"].items(), key=lambda kv: -kv[1]):
        print(f"  {name:28s} {value:6.2f}")
    print(f"fits: {parts['fits_per_trial']:.0f} per trial, {parts['fit_us_in_loop']:.1f} µs each in the loop; "
          f"from Python on {fits['registers']} recorded registers ({fits['mean_samples']:.0f} samples on average): "
          f"kernel {fits['kernel_us_per_fit']:.1f} µs ({fits['kernel_evaluations_per_fit']:.1f} evaluations), "
          f"scipy.optimize.least_squares {fits['scipy_us_per_fit']:.0f} µs")
    out = {**parts, **fits, "trials": args.trials, "cpus": os.cpu_count(), "machine": platform.machine()}
    print(json.dumps(out))
    return out


if __name__ == "__main__":
    main()
