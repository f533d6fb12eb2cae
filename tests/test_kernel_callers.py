"""The compiled step's kernels can be called from a user's own ``@njit`` code.

The step (``controllers.step.control_step``) is compiled without reference counting
(``_nrt=False``), and numba caches its callees compiled that way. A callee that *returned* an
array would hand it, uncounted, to a caller that counts references (a plain ``@njit``
function, as a lab writes around the controller), which then releases an array it never owned:
heap corruption ("free(): invalid size"). This was the case for ``adapt`` and ``swarm_forces``
up to 0.7.0; they now write into ``out`` and return nothing. The check runs in a child process,
because a corrupted heap aborts the interpreter; with 0.7.0's kernels the child aborted
(SIGABRT, "free(): invalid pointer").
"""

from __future__ import annotations

import subprocess
import sys
import textwrap
from pathlib import Path

REPO = Path(__file__).resolve().parent.parent

CHILD = textwrap.dedent("""
    import numpy as np
    from numba import njit
    from controllers.adapters import adapt
    from controllers.swarming import pair_count, swarm_forces, swarm_starts
    from swarmsim.config import SimConfig
    from swarmsim.loop.simulation import Simulation

    for vehicle in ("point_mass", "hovercraft"):  # the step's kernels loaded (or compiled) as the loop uses them
        sim = Simulation(SimConfig(duration=1.0, vehicle=vehicle), 0)
        sim.run()
    law = sim.adapter.law

    @njit
    def user_forces(reps, pos, vel, starts, working, one, estimate, heading, work):
        total = 0.0
        for _ in range(reps):
            out = np.empty_like(pos)  # owned, and counted, by this function
            swarm_forces(pos, vel, starts, working, one, one, one, estimate, heading, one, one,
                         0.5, 1.0, 0.5, 0.5, 1.0, 1.4, out, work)
            total += out[0, 0]
        return total

    @njit
    def user_controls(reps, law, force, vel, yaw, rate, k):
        total = 0.0
        for _ in range(reps):
            out = np.empty((force.shape[0], k))
            adapt(law, force, vel, yaw, rate, out)
            total += out[0, 0]
        return total

    rng = np.random.default_rng(0)
    starts = swarm_starts(np.zeros(8, dtype=np.int64))
    pos, vel = rng.uniform(0.0, 3.0, (8, 2)), rng.normal(size=(8, 2))
    a = user_forces(20000, pos, vel, starts, np.ones(8, dtype=bool), np.ones(1), np.zeros((1, 2)),
                    np.array([[1.0, 0.0]]), np.empty(pair_count(starts)))
    n = sim.cfg.n_agents
    b = user_controls(20000, law, rng.normal(size=(n, 2)), rng.normal(size=(n, 2)), np.zeros(n), np.zeros(n),
                      sim.world.n_controls)
    assert np.isfinite(a) and np.isfinite(b)
    print("ok")
""")


def test_step_kernels_called_from_a_reference_counting_njit_function():
    done = subprocess.run([sys.executable, "-c", CHILD], cwd=REPO, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0 and done.stdout.strip() == "ok", (done.returncode, done.stderr[-2000:])
