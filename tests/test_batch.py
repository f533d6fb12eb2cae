"""swarmsim.loop.batch: several trials on the threads of one process give the numbers each gives alone."""

from __future__ import annotations

import dataclasses

import pytest

from swarmsim.loop import stepper as compiled_loop
from swarmsim.loop.batch import run_batch
from swarmsim.config import FaultParams, SimConfig
from swarmsim.loop.simulation import run_trial


def _alone(jobs):
    return [run_trial(cfg, seed) for cfg, seed in jobs]


def _numbers(results):
    return [(r["metrics"], r["sim_steps"], r["sim_time"]) for r in results]


def test_a_batched_trial_gives_the_same_metrics_as_alone():
    base = dataclasses.replace(SimConfig(), duration=12.0)
    # Compiled trials of the tables' worlds, one of 16 swarms, and one the per-step loop runs
    # (sensor dropout), mixed so that threads step different worlds at once.
    jobs = [(base, 0), (base, 1), (dataclasses.replace(base, n_swarms=16), 2), (base, 3),
            (dataclasses.replace(base, faults=FaultParams(sensor_dropout=0.1)), 4), (base, 5)]
    alone = _alone(jobs)
    batched = run_batch(jobs, threads=3)
    assert _numbers(batched) == _numbers(alone)
    assert sum(r["metrics"]["registered"] for r in alone) > 0  # the runs register: the comparison has teeth
    assert _numbers(run_batch(jobs[:2], threads=1)) == _numbers(alone[:2])


def test_the_compiled_loop_releases_the_gil():
    # Without nogil the threads of a batch (or of a Dask worker) would take turns.
    assert compiled_loop.run_steps.targetoptions.get("nogil") is True


@pytest.mark.parametrize("threads", [0, -1, 1.5, "2"])
def test_bad_thread_counts_are_refused(threads):
    with pytest.raises(ValueError, match="threads must be an integer >= 1"):
        run_batch([(SimConfig(), 0)], threads=threads)


def test_an_error_in_a_trial_is_raised():
    def trial(cfg, seed):
        if seed == 1:
            raise RuntimeError("trial 1 failed")
        return {"seed": seed}

    with pytest.raises(RuntimeError, match="trial 1 failed"):
        run_batch([(SimConfig(), s) for s in range(3)], threads=2, trial=trial)
    assert run_batch([(SimConfig(), s) for s in (0, 2)], threads=2, trial=trial) == [{"seed": 0}, {"seed": 2}]
