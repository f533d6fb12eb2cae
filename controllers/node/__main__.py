"""``python -m controllers.node``: the swarm controller as its own process (issue 16).

    python -m controllers.node --listen tcp/127.0.0.1:7447 [--fleet NAME] [--state FILE]
                               [--checkpoint-every K] [--exit-with-parent] [--fault crash@K|stall@K]

Listens on the loopback endpoint (Zenoh peer, no scouting), waits for a configure query on
``swarmsim/FLEET/configure``, then answers every clock tick with a command (key
expressions and message layouts: controllers/node/transport.py, controllers/node/schema.py,
README "Testbed in the loop"). Prints ``ready ENDPOINT fleet NAME`` on stdout once it
serves; rejected messages get one line each on stderr. ``--state FILE``: resume from FILE
if it exists, and checkpoint to it every K ticks (and before any new registration goes
out). ``--fault``: fault injection for tests and drills: at control tick K the node exits at
once (crash, status 70) or stops answering while it keeps running (stall). Imports neither
the simulator nor MuJoCo.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from controllers.node.transport import ENDPOINT_ALLOWED, FLEET_ALLOWED, check_endpoint, check_fleet

PROG = "python -m controllers.node"


class _OneLineParser(argparse.ArgumentParser):
    def error(self, message: str):  # noqa: D401 - argparse API
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(2)


def _typed(check, allowed):
    def parse(text: str):
        try:
            return check(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f"{text!r}; allowed: {allowed}") from None
    return parse


def _positive_int(text: str) -> int:
    value = int(text)
    if value < 1:
        raise ValueError(text)
    return value


FAULT_ALLOWED = "crash@K or stall@K with an integer tick K >= 0"


def _fault(text: str) -> tuple[str, int]:
    kind, at, tick = text.partition("@")
    if kind not in ("crash", "stall") or not at or not tick.isdigit():
        raise ValueError(text)
    return kind, int(tick)


def parser() -> argparse.ArgumentParser:
    p = _OneLineParser(prog=PROG, description=__doc__.split("\n\n")[0])
    p.add_argument("--listen", type=_typed(check_endpoint, ENDPOINT_ALLOWED), default="tcp/127.0.0.1:7447",
                   help="loopback endpoint to listen on (default tcp/127.0.0.1:7447)")
    p.add_argument("--fleet", type=_typed(check_fleet, FLEET_ALLOWED), default="fleet",
                   help="the fleet name in the key expressions swarmsim/FLEET/... (default fleet)")
    p.add_argument("--state", type=Path, help="state file: resumed from if it exists, checkpointed to")
    p.add_argument("--checkpoint-every", type=_typed(_positive_int, "an integer >= 1"), default=None, metavar="K",
                   help="control ticks between checkpoints of --state (default 20; only with --state)")
    p.add_argument("--exit-with-parent", action="store_true", help="exit when the process that started it exits")
    p.add_argument("--fault", type=_typed(_fault, FAULT_ALLOWED), metavar="KIND@K",
                   help="fault injection: crash (exit at once) or stall (stop answering) at control tick K")
    return p


def main(argv: list[str] | None = None) -> int:
    args = parser().parse_args(argv)
    if args.checkpoint_every is not None and args.state is None:
        parser().error("argument --checkpoint-every: sets how often the --state file is written, and no --state "
                       "is given; allowed: --checkpoint-every with --state")
    args.checkpoint_every = 20 if args.checkpoint_every is None else args.checkpoint_every
    if args.state is not None:
        from controllers.node.state import STATE_ALLOWED, state_path_problem

        problem = state_path_problem(args.state)
        if problem is not None:  # refused now, not at the first checkpoint, mid-run
            parser().error(f"argument --state: {problem}; allowed: {STATE_ALLOWED}")
    from controllers.node.server import main as serve

    return serve(args)


if __name__ == "__main__":
    raise SystemExit(main())
