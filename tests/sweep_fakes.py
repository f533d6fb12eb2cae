"""Fake trial functions for the sweep tests (importable as ``sweep_fakes`` in workers).

They have run_trial's signature and return shape, are deterministic in (config, seed)
and take microseconds, so the tests exercise the sweep machinery, not the simulation.
"""

from __future__ import annotations

import os
import time
from pathlib import Path

import numpy as np


def fake_trial(cfg, seed):
    """Metrics drawn from the seed (and the swarm count), with NaNs now and then."""
    rng = np.random.default_rng([seed, cfg.n_swarms, cfg.n_targets])
    registered = int(rng.integers(0, 6))
    false = int(rng.integers(0, registered + 1)) if registered else 0
    true = registered - false
    return {
        "metrics": {
            "avg_time": float(rng.uniform(1, 10)) if registered else float("nan"),
            "avg_error": float(rng.uniform(0.05, 0.3)) if true else float("nan"),
            "false_register_pct": 100.0 * false / registered if registered else float("nan"),
            "registered": registered,
            "true_found": true,
            "false_registers": false,
            "time_per_registration": float(cfg.duration) / registered if registered else float("nan"),
            "time_last_per_registration": float(rng.uniform(0.5, 1)) * cfg.duration / registered
            if registered else float("nan"),
            "time_all_found": float("nan"),
            "found_fraction": true / cfg.n_targets,
            "duplicates": int(rng.integers(0, true + 1)),
            "wall_band_found_pct": float(rng.uniform(0, 100)) if seed % 3 else float("nan"),
            "interior_found_pct": float(rng.uniform(0, 100)),
        },
        "sim_steps": int(cfg.duration / cfg.timestep),
        "sim_time": float(cfg.duration),
        "wall_seconds": 0.001,
    }


def failing_trial(cfg, seed, fail_seeds=()):
    """fake_trial, but raises for the seeds in ``fail_seeds``."""
    if seed in set(fail_seeds):
        raise RuntimeError(f"boom at seed {seed}")
    return fake_trial(cfg, seed)


def flaky_trial(cfg, seed, marker_dir, flaky_seeds=()):
    """Fails the first attempt of each seed in ``flaky_seeds`` (a marker file remembers)."""
    if seed in set(flaky_seeds):
        marker = Path(marker_dir) / f"attempted-{seed}"
        if not marker.exists():
            marker.write_text("1")
            raise ValueError("first attempt fails")
    return fake_trial(cfg, seed)


def crashing_trial(cfg, seed, crash_seeds=()):
    """Kills its worker process (as a segfault would) for the seeds in ``crash_seeds``."""
    if seed in set(crash_seeds):
        time.sleep(0.05)
        os._exit(13)
    time.sleep(0.02)
    return fake_trial(cfg, seed)


def slow_trial(cfg, seed):
    """fake_trial after a short sleep (to interrupt a sweep in the middle)."""
    time.sleep(0.15)
    return fake_trial(cfg, seed)


def bad_result_trial(cfg, seed):
    """Returns a result without the metrics: a failure of the trial, not of the sweep."""
    return {"sim_steps": 1}


def pid_trial(cfg, seed):
    """fake_trial plus the worker's pid in sim_steps (to see which process ran it)."""
    out = fake_trial(cfg, seed)
    out["sim_steps"] = os.getpid()
    return out


def mostly_failing_trial(cfg, seed):
    """fake_trial for one seed in 8, an error for the other 7 (a sweep that must not stop early)."""
    if seed % 8 != 1:
        raise RuntimeError(f"boom at seed {seed}")
    return fake_trial(cfg, seed)
