"""The controller and its station from a configure message: the one place that maps the message to objects.

The configure message (JSON, ``schema`` = ``swarmsim.testbed/1``) carries every number the
controller needs, so the node knows nothing of the simulator::

    {"schema": "swarmsim.testbed/1", "kind": "configure", "run": <uint64>, "mode": "lockstep" | "realtime",
     "controller": {"params": {...},
                    "rng": <numpy bit_generator.state: {"bit_generator": "PCG64", "state": {...}, ...}>},
     "reset": {"t": f, "heading_angle": f | null},
     "station": {"track_alpha": f, "track_beta": f, "extrapolate_max": f},
     "vehicle": {"command": "force" | "discrete", "ctrl_lo": [[f, f], ...], "ctrl_hi": [[f, f], ...]}}

``params`` is the control step's :class:`controllers.state.ControlParams` as plain numbers and
lists (``controllers.state.params_to_message``): every parameter, built once from the
simulator's configuration, so the node runs the very step the simulator would. ``rng`` is
the state of the controller's random generator, so the node draws the same numbers.
"""

from __future__ import annotations

import math

import numpy as np

from controllers.adapters import DiscreteSteeringAdapter
from controllers.controller import SwarmController
from controllers.node.schema import CONFIG_SCHEMA, MAX_AGENTS, MAX_TIME, SchemaError
from controllers.state import params_from_message
from controllers.testbed import ControlStation, PoseEstimator

MODES = ("lockstep", "realtime")
BIT_GENERATORS = ("PCG64", "PCG64DXSM", "Philox", "SFC64", "MT19937")


def _need(table: dict, key: str, kind, where: str):
    if not isinstance(table, dict) or key not in table:
        raise SchemaError(f"configure message lacks {where}{key}; allowed: the fields of schema {CONFIG_SCHEMA}")
    value = table[key]
    if kind is float:
        ok = isinstance(value, (int, float)) and not isinstance(value, bool)
    else:
        ok = isinstance(value, kind) and not (kind is int and isinstance(value, bool))
    if not ok:
        raise SchemaError(f"configure message field {where}{key} is {type(value).__name__}; allowed: "
                          f"{getattr(kind, '__name__', kind)}")
    return value


def make_generator(state: dict) -> np.random.Generator:
    """A Generator whose bit generator is in ``state`` (``Generator.bit_generator.state``)."""
    name = state.get("bit_generator") if isinstance(state, dict) else None
    if name not in BIT_GENERATORS:
        raise SchemaError(f"configure message rng.bit_generator {name!r}; allowed: {', '.join(BIT_GENERATORS)}")
    bit_generator = getattr(np.random, name)()
    try:
        bit_generator.state = state
    except Exception as exc:  # noqa: BLE001 - numpy raises TypeError, ValueError, KeyError, IndexError, OverflowError
        raise SchemaError(f"configure message controller.rng is not a {name} state ({type(exc).__name__}: "
                          f"{str(exc).splitlines()[0] if str(exc) else ''}); allowed: numpy's "
                          f"Generator.bit_generator.state of a {name}") from None
    return np.random.Generator(bit_generator)


#: The keys of a configure message (another key is a sender's mistake, never ignored).
MESSAGE_KEYS = {"schema", "kind", "run", "mode", "controller", "reset", "station", "vehicle"}


def _finite(value) -> bool:
    try:
        return math.isfinite(value) and abs(value) <= MAX_TIME
    except OverflowError:  # an integer of hundreds of digits
        return False


def check_configure(message: dict) -> dict:
    """The message if its structure is that of a configure message (SchemaError naming the first problem)."""
    unknown = sorted(set(message) - MESSAGE_KEYS)
    if unknown:
        raise SchemaError(f"configure message has the key {unknown[0]!r}; allowed: {', '.join(sorted(MESSAGE_KEYS))}")
    if message.get("kind") != "configure":
        raise SchemaError(f"configure message of kind {message.get('kind')!r}; allowed: 'configure'")
    run = _need(message, "run", int, "")
    if not 0 <= run < 2 ** 64:
        raise SchemaError(f"configure message run {run}; allowed: an unsigned 64-bit integer")
    if message.get("mode") not in MODES:
        raise SchemaError(f"configure message mode {message.get('mode')!r}; allowed: {', '.join(MODES)}")
    c = _need(message, "controller", dict, "")
    _need(c, "params", dict, "controller.")
    _need(c, "rng", dict, "controller.")
    reset = _need(message, "reset", dict, "")
    t = _need(reset, "t", float, "reset.")
    heading = reset.get("heading_angle")
    if not _finite(t) or not (heading is None or (
            isinstance(heading, (int, float)) and not isinstance(heading, bool) and _finite(heading))):
        raise SchemaError(f"configure message reset {reset!r}; allowed: t a finite time within ±{MAX_TIME:g}, "
                          f"heading_angle a finite angle (radians) or null")
    station = _need(message, "station", dict, "")
    for key in ("track_alpha", "track_beta", "extrapolate_max"):
        if not _finite(_need(station, key, float, "station.")):
            raise SchemaError(f"configure message station.{key} is not a finite number; allowed: a finite number")
    vehicle = _need(message, "vehicle", dict, "")
    if vehicle.get("command") not in ("force", "discrete"):
        raise SchemaError(f"configure message vehicle.command {vehicle.get('command')!r}; allowed: force, discrete")
    return message


def build_controller(message: dict) -> SwarmController:
    """The ``SwarmController`` a configure message describes (SchemaError if it cannot be built)."""
    check_configure(message)
    c = message["controller"]
    rng = make_generator(c["rng"])
    try:
        params = params_from_message(c["params"])
    except KeyError as exc:
        raise SchemaError(f"configure message lacks controller.params.{exc.args[0]}; allowed: every field of "
                          f"controllers.state.ControlParams") from None
    except (TypeError, ValueError) as exc:
        raise SchemaError(f"configure message controller.params.{str(exc).splitlines()[0]}") from None
    if params.n_agents > MAX_AGENTS:
        raise SchemaError(f"configure message for {params.n_agents} cars; allowed: 1-{MAX_AGENTS} (what a per-tick "
                          f"message can carry)")
    try:
        return SwarmController.from_params(params, rng)
    except (AttributeError, KeyError, TypeError, ValueError, IndexError) as exc:
        raise SchemaError(f"configure message cannot build a controller: {str(exc).splitlines()[0] if str(exc) else type(exc).__name__}") from None


def build_station(message: dict, controller: SwarmController | None = None) -> ControlStation:
    """The node's :class:`~controllers.testbed.ControlStation` for a configure message (controller built if not given)."""
    if controller is None:
        controller = build_controller(message)
    st, vehicle = message["station"], message["vehicle"]
    n = controller.n_agents
    try:
        estimator = PoseEstimator(n, float(st["track_alpha"]), float(st["track_beta"]), float(st["extrapolate_max"]))
    except ValueError as exc:
        raise SchemaError(f"configure message station: {exc}") from None
    commander = None
    if vehicle["command"] == "discrete":
        try:
            commander = DiscreteSteeringAdapter(n, {"ctrl_lo": np.asarray(vehicle["ctrl_lo"], dtype=float),
                                                    "ctrl_hi": np.asarray(vehicle["ctrl_hi"], dtype=float)})
        except (KeyError, TypeError, ValueError, OverflowError) as exc:
            raise SchemaError(f"configure message vehicle: {exc}; allowed: ctrl_lo and ctrl_hi, finite [drive, "
                              f"steer] rows") from None
    station = ControlStation(controller, estimator, commander)
    reset = message["reset"]
    heading = reset.get("heading_angle")
    station.reset(float(reset["t"]), None if heading is None else float(heading))
    return station
