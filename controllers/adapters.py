"""Adapters: a desired planar force per agent -> one vehicle class's actuator controls.

The swarm algorithm outputs forces (Eq. 11, 15); each vehicle class turns them into
its own controls, so selecting a vehicle never changes the algorithm. The vehicle file
names its adapter (``<custom><text name="swarmsim_adapter" data="..."/>``).
"""

from __future__ import annotations

import numpy as np


def holonomic_controls(force: np.ndarray, out: np.ndarray, limit: np.ndarray | float = np.inf) -> np.ndarray:
    """Point mass: one force motor per axis, so the controls are the force, saturated per axis."""
    np.clip(force, -limit, limit, out=out)
    return out


ADAPTERS = {"holonomic": holonomic_controls}
