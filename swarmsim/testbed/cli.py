"""The testbed flags of ``python -m swarmsim.run`` (issue 16); swarmsim/ui/run.py calls these four functions.

    --controller local|remote   the controller in this process (default) or as its own process, the
                                controller node (python -m controllers.node), over Zenoh on loopback
    --node ENDPOINT             use the node already listening at ENDPOINT (tcp/127.0.0.1:PORT) instead of
                                starting one (implies --controller remote)
    --realtime                  run on the wall clock, as a lab does (default with a node: lock-step, which
                                gives the in-process run's numbers)
    --testbed PROFILE           ideal, amlt-gen1 or amlt-gen2 (swarmsim.testbed.profiles); selects the
                                profile's vehicle unless --vehicle is given; also the [testbed] config table
    --node-timeout S            seconds without a command before the node counts as lost (default 5)
    --node-state FILE           the started node's state file: it resumes from FILE and checkpoints to it
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import sys
from pathlib import Path

from controllers.node.state import STATE_ALLOWED, state_path_problem
from controllers.node.transport import ENDPOINT_ALLOWED, check_endpoint
from swarmsim.testbed.link import TestbedError  # noqa: F401  (run.py catches it)
from swarmsim.testbed.profiles import PROFILES, TestbedConfigError

CONTROLLERS = ("local", "remote")


def _endpoint(text: str) -> str:
    try:
        return check_endpoint(text)
    except ValueError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _seconds(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number; allowed: a number of seconds > 0") from None
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"{text!r} is out of range; allowed: a number of seconds > 0")
    return value


def add_arguments(p: argparse.ArgumentParser) -> None:
    g = p.add_argument_group("testbed in the loop (issue 16)")
    g.add_argument("--controller", choices=CONTROLLERS, default=None,
                   help="the controller in this process (local, default) or as the controller node over Zenoh on "
                        "loopback (remote; lock-step unless --realtime)")
    g.add_argument("--node", type=_endpoint, metavar="ENDPOINT",
                   help=f"the controller node listening at ENDPOINT ({ENDPOINT_ALLOWED}) instead of one this run "
                        "starts; implies --controller remote")
    g.add_argument("--realtime", action="store_true",
                   help="run on the wall clock (1 time unit = 1 s) and never wait for the node, as a lab does")
    g.add_argument("--testbed", choices=sorted(PROFILES),
                   help="testbed profile: tracker, radio and vehicle of the lab (default: none, i.e. ideal)")
    g.add_argument("--node-timeout", type=_seconds, metavar="S",
                   help="seconds without a command before the node counts as lost (default 5)")
    g.add_argument("--node-state", type=Path, metavar="FILE",
                   help="state file of the node this run starts (resumed from, checkpointed to)")


def _remote(args) -> bool:
    return args.controller == "remote" or args.node is not None


def check_flags(args: argparse.Namespace, parser: argparse.ArgumentParser) -> None:
    """Combinations of the testbed flags that make no sense: one line, exit 2."""
    if args.node is not None and args.controller == "local":
        parser.error("argument --node: not allowed with --controller local; allowed: --controller remote (or no "
                     "--controller)")
    for flag, given in (("--realtime", args.realtime), ("--node-timeout", args.node_timeout is not None),
                        ("--node-state", args.node_state is not None)):
        if given and not _remote(args):
            parser.error(f"argument {flag}: needs the controller node; allowed with --controller remote or --node")
    if args.node_state is not None and args.node is not None:
        parser.error("argument --node-state: a node given by --node keeps its own state (its --state); allowed: "
                     "--node-state for a node this run starts")
    if args.node_state is not None:
        problem = state_path_problem(args.node_state)
        if problem is not None:  # else the node this run starts fails at its first checkpoint
            parser.error(f"argument --node-state: {problem}; allowed: {STATE_ALLOWED}")
        from controllers.node.state import StateError, load_state

        try:  # the node would refuse it after it started; refused here, before any work
            load_state(args.node_state)
        except StateError as exc:
            parser.error(f"argument --node-state: {str(exc).partition('; allowed: ')[0]}; allowed: a state file "
                         f"a node of this version wrote, or a path with no file yet (the node starts afresh)")


def apply_config(args: argparse.Namespace, parser: argparse.ArgumentParser, cfg, file_keys: set[str] = frozenset()):
    """``cfg`` with --testbed applied (and its vehicle, unless --vehicle is given); the [testbed] table checked.

    ``file_keys``: the dotted keys the --config file set. A profile or a vehicle its [testbed]
    table names selects the vehicle as --testbed does (unless the file's own ``vehicle`` or
    --vehicle chose one): it used to be recorded and then ignored, an unknown name included."""
    testbed = cfg.testbed
    if args.testbed is not None:
        testbed = dataclasses.replace(testbed, profile=args.testbed)
    try:
        profile = testbed.resolved()
    except TestbedConfigError as exc:  # --testbed's choices are argparse's: a bad value is the table's
        if args.config is not None:
            parser.error(f"argument --config: {args.config}: {exc}")
        parser.error(f"argument --scenario: {getattr(args, 'scenario', None) or 'case1'}: {exc}")
    cfg = dataclasses.replace(cfg, testbed=testbed)
    chosen = args.testbed is not None or bool({"testbed.profile", "testbed.vehicle"} & set(file_keys))
    if chosen and args.vehicle is None and "vehicle" not in file_keys and profile.vehicle:
        cfg = dataclasses.replace(cfg, vehicle=profile.vehicle)
    return cfg


def make_controller(args: argparse.Namespace):
    """The link to the controller node for this run (None: the in-process controller). May raise TestbedError."""
    if not _remote(args):
        return None
    from swarmsim.testbed.link import TestbedLink
    from swarmsim.testbed.remote import RemoteClient

    client = RemoteClient(endpoint=args.node, realtime=args.realtime,
                          node_timeout=5.0 if args.node_timeout is None else args.node_timeout,
                          node_state=args.node_state)
    return TestbedLink(client, realtime=args.realtime)


def close_controller(controller) -> None:
    """Stop the link's node (if this run started it) and report a realtime run's late steps."""
    if controller is None:
        return
    controller.close()
    if controller.realtime and controller.late_steps:
        sys.stderr.write(f"realtime: {controller.late_steps} of {controller.k} control steps started more than 1 ms "
                         f"late (worst {1e3 * controller.worst_lateness:.1f} ms)\n")
