"""Several independent trials run together on the threads of one process.

    from swarmsim.loop.batch import run_batch
    results = run_batch([(cfg, seed) for seed in range(8)], threads=2)

Each trial keeps its own world (MjModel and MjData), sensor, controller and random streams,
so a trial gives the same numbers in a batch as alone, bit for bit (tests/test_batch.py).
What the threads share is the process: the compiled step loop (``swarmsim.loop.stepper``)
releases Python's GIL for the whole of each call, ``mj_step`` included, so T threads step T
trials at once; only the set-up and the short Python refills between compiled calls take
turns. A threaded Dask worker runs its trials this way too.

Why not one MjModel with B arenas side by side, the other way to batch: it steps 5% cheaper
per trial-step (``benchmarks/batch_eval.py``), but its arenas lie at different world
coordinates and the contact geometry rounds differently with the offset: replaying a
default trial's controls in a 3-arena model, the offset arenas' states differed from the
trial alone by 6e-14 after the first step (its agents start in contact), and even the
arena at the origin parted after 389 control steps. The runs then diverge, so the metrics
differ; and a trial that ends early would keep its agents in the shared step.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from concurrent.futures import ThreadPoolExecutor

from swarmsim.config import SimConfig
from swarmsim.loop.simulation import run_trial


def run_batch(jobs: Sequence[tuple[SimConfig, int]], threads: int = 2,
              trial: Callable[[SimConfig, int], dict] = run_trial) -> list[dict]:
    """``trial(cfg, seed)`` for every ``(cfg, seed)`` in ``jobs`` on ``threads`` threads; results in job order.

    ``trial`` is :func:`swarmsim.loop.simulation.run_trial` unless given (any function of a config
    and a seed that builds its own simulation). An exception in a trial is raised here.
    """
    if not (isinstance(threads, int) and threads >= 1):
        raise ValueError(f"threads must be an integer >= 1, got {threads!r}")
    jobs = list(jobs)
    if threads == 1 or len(jobs) <= 1:
        return [trial(cfg, seed) for cfg, seed in jobs]
    with ThreadPoolExecutor(max_workers=min(threads, len(jobs)), thread_name_prefix="swarmsim-trial") as pool:
        return list(pool.map(lambda job: trial(*job), jobs))
