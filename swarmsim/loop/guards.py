"""Numerical guards of the step loop (issue 8): stop a run the moment its numbers go bad.

Once per control step, just before the controls are written, :meth:`NumericsGuard.check`
makes one compiled call over MuJoCo's whole state (``qpos``, ``qvel``), the controls about
to be written and MuJoCo's warning counters (``data.warning.number``, a live view into
MjData). Any non-finite value, or any warning counter that has moved (MuJoCo warns, then
silently resets the whole state to the model's reference pose, on a bad qpos, qvel or
qacc), raises :class:`NumericalError` naming the quantity, the agent and the time, e.g.
``non-finite qvel of agent 3 (joint y) at t=12.35``. Only then are the model's names
looked up. The check costs 1.5-2.5 µs per control step, about 1% of the loop's CPU time
(``python benchmarks/step_cost.py`` against ``--no-guard``: 88.5 vs 87.7 µs CPU per physics step,
case 1, 2-core machine).
"""

from __future__ import annotations

import mujoco
import numpy as np
from numba import njit

#: Codes of :func:`first_bad`.
OK, BAD_WARNING, BAD_QPOS, BAD_QVEL, BAD_CONTROL = 0, 1, 2, 3, 4


class NumericalError(RuntimeError):
    """A run whose state, controls or MuJoCo's own checks went bad; the message is one line."""

    def __init__(self, message: str, time: float, agent: int | None, quantity: str):
        super().__init__(message)
        self.time, self.agent, self.quantity = time, agent, quantity


@njit(cache=True)
def first_bad(warnings, warnings_seen, qpos, qvel, controls):
    """(code, index) of the first bad number: a warning counter above ``warnings_seen``, then a
    non-finite qpos, qvel or control (controls flattened row-major); (0, -1) if all is well."""
    for k in range(warnings.shape[0]):
        if warnings[k] != warnings_seen[k]:
            return BAD_WARNING, k
    for i in range(qpos.shape[0]):
        if not np.isfinite(qpos[i]):
            return BAD_QPOS, i
    for i in range(qvel.shape[0]):
        if not np.isfinite(qvel[i]):
            return BAD_QVEL, i
    for i in range(controls.shape[0]):
        if not np.isfinite(controls[i]):
            return BAD_CONTROL, i
    return OK, -1


def _agent_of(name: str | None) -> tuple[int | None, str]:
    """``"agent3/y"`` -> (3, "y"); anything else -> (None, name)."""
    if name and name.startswith("agent") and "/" in name:
        head, _, rest = name.partition("/")
        if head[5:].isdigit():
            return int(head[5:]), rest
    return None, name or "?"


class NumericsGuard:
    """The per-control-step check of one world's MjData and controls (see the module docstring)."""

    def __init__(self, model: mujoco.MjModel, data: mujoco.MjData, controls: np.ndarray):
        self.model, self.data = model, data
        self.warnings = data.warning.number           # a live view: MuJoCo increments it in place
        self.seen = self.warnings.copy()
        self._qpos, self._qvel = data.qpos, data.qvel  # MjData's arrays never move
        self._controls = controls.reshape(-1)          # a view of the caller's (N, k) control buffer
        self._n_controls = controls.shape[1] if controls.ndim == 2 else 1

    def check(self, t: float, controls: bool = True) -> None:
        """Raise :class:`NumericalError` if anything is bad now (the state at time ``t``, the
        controls about to be written unless ``controls`` is False, warnings since the last check)."""
        code, index = first_bad(self.warnings, self.seen, self._qpos, self._qvel,
                                self._controls if controls else self._controls[:0])
        if code != OK:
            raise self._error(code, index, t)

    # -- the slow path: only once, when something is bad -----------------------------------
    def _joint_of_qpos(self, i: int) -> int:
        adr = self.model.jnt_qposadr
        return int(np.flatnonzero(adr <= i)[np.argmax(adr[adr <= i])])

    def _joint_name(self, j: int) -> str | None:
        return mujoco.mj_id2name(self.model, mujoco.mjtObj.mjOBJ_JOINT, int(j))

    def _error(self, code: int, index: int, t: float) -> NumericalError:
        m = self.model
        where = f"at t={t:.2f}"
        if code == BAD_WARNING:
            info = int(self.data.warning.lastinfo[index])
            self.seen[:] = self.warnings
            kind = mujoco.mjtWarning(index)
            text = mujoco.mju_warningText(kind, info).rstrip(".")
            agent, part = None, None
            if kind in (mujoco.mjtWarning.mjWARN_BADQVEL, mujoco.mjtWarning.mjWARN_BADQACC) and 0 <= info < m.nv:
                agent, part = _agent_of(self._joint_name(m.dof_jntid[info]))
                part = f"joint {part}"
            elif kind == mujoco.mjtWarning.mjWARN_BADQPOS and 0 <= info < m.nq:
                agent, part = _agent_of(self._joint_name(self._joint_of_qpos(info)))
                part = f"joint {part}"
            elif kind == mujoco.mjtWarning.mjWARN_BADCTRL and 0 <= info < m.nu:
                agent, part = _agent_of(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_ACTUATOR, info))
                part = f"actuator {part}"
            name = kind.name.removeprefix("mjWARN_")
            who = f" of agent {agent} ({part})" if agent is not None else ""
            return NumericalError(f"MuJoCo warning {name}{who} {where}: {text}", t, agent,
                                  f"warning {name}")
        if code == BAD_QPOS:
            agent, part = _agent_of(self._joint_name(self._joint_of_qpos(index)))
            quantity, detail = "qpos", f"joint {part}"
        elif code == BAD_QVEL:
            agent, part = _agent_of(self._joint_name(m.dof_jntid[index]))
            quantity, detail = "qvel", f"joint {part}"
        else:
            agent, detail = index // self._n_controls, f"control {index % self._n_controls}"
            quantity = "control"
        who = f"agent {agent} ({detail})" if agent is not None else detail
        return NumericalError(f"non-finite {quantity} of {who} {where}", t, agent, quantity)
