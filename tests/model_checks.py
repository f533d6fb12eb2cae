"""Menagerie-style checks shared by the model and vehicle tests."""

from __future__ import annotations

import mujoco
import numpy as np

WARNINGS = [w for name, w in mujoco.mjtWarning.__members__.items() if name != "mjNWARNING"]


def step_random_controls(model: mujoco.MjModel, data: mujoco.MjData, seconds: float, seed: int) -> None:
    """Step ``seconds`` of uniformly random controls within each actuator's range (±1 if unlimited)."""
    rng = np.random.default_rng(seed)
    lo = np.where(model.actuator_ctrllimited, model.actuator_ctrlrange[:, 0], -1.0)
    hi = np.where(model.actuator_ctrllimited, model.actuator_ctrlrange[:, 1], 1.0)
    for _ in range(round(seconds / model.opt.timestep)):
        data.ctrl[:] = rng.uniform(lo, hi)
        mujoco.mj_step(model, data)


def warning_counts(data: mujoco.MjData) -> dict[str, int]:
    """MuJoCo's warning counters by name, every kind included."""
    return {w.name: int(data.warning[int(w)].number) for w in WARNINGS}
