"""``python -m swarmsim.scaling``: the Section 6 scaling quantities (Eq. 22, 25, 26) as JSON."""

from __future__ import annotations

import argparse
import json
import math
import sys
from typing import Sequence

from swarmsim.analysis.scaling import diameter_upper_bound, optimal_diameter


# --------------------------------------------------------------------------
class _OneLineParser(argparse.ArgumentParser):
    """ArgumentParser whose errors are one stderr line (no usage block), exit 2."""

    def error(self, message):  # noqa: D401 - argparse API
        self.exit(2, f"{self.prog}: error: {message} (see --help)\n")


def _finite_float(text: str) -> float:
    try:
        x = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(x):
        raise argparse.ArgumentTypeError(f"{text!r} is not finite")
    return x


def _positive(text: str) -> float:
    x = _finite_float(text)
    if x <= 0.0:
        raise argparse.ArgumentTypeError(f"{text!r} is not > 0")
    return x


def _rs_arg(text: str) -> float:
    try:
        return _positive(text)
    except argparse.ArgumentTypeError as e:
        raise argparse.ArgumentTypeError(f"{e}; allowed: a finite number > 0") from None


def _area_arg(text: str) -> float:
    try:
        return _positive(text)
    except argparse.ArgumentTypeError as e:
        raise argparse.ArgumentTypeError(f"{e}; allowed: a finite number > 0") from None


def _p_arg(text: str) -> float:
    allowed = "allowed: a number with 0 < P < 1"
    try:
        x = _finite_float(text)
    except argparse.ArgumentTypeError as e:
        raise argparse.ArgumentTypeError(f"{e}; {allowed}") from None
    if not 0.0 < x < 1.0:
        raise argparse.ArgumentTypeError(f"{text!r} is outside (0, 1); {allowed}")
    return x


def _build_parser() -> argparse.ArgumentParser:
    parser = _OneLineParser(
        prog="python -m swarmsim.scaling",
        description=(
            "Scaling theory of Section 6 (Eq. 21-26): for target sensing radius RS "
            "and swarm consensus fraction P, print as one JSON object the upper bound "
            "on the swarm diameter (Eq. 22: D <= 2 RS / sqrt(P)), the optimal swarm "
            "diameter D_opt maximising the detection distance d_max of Eq. 25, and "
            "the Eq. 26 factor T/tau = A/(pi d_max^2) - 1 at D_opt for field area A."
        ),
    )
    parser.add_argument("--rs", type=_rs_arg, required=True, metavar="R",
                        help="target sensing radius r_s (> 0)")
    parser.add_argument("--p", type=_p_arg, default=0.25, metavar="P",
                        help="swarm consensus fraction, 0 < P < 1 (default 0.25)")
    parser.add_argument("--field-area", type=_area_arg, default=400.0, metavar="A",
                        help="search-field area A_field (> 0; default 400, a 20 x 20 field)")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """CLI entry point: print the Section 6 scaling quantities as JSON."""
    args = _build_parser().parse_args(argv)
    D_opt, d_opt = optimal_diameter(args.rs, args.p)
    result = {
        "rs": args.rs,
        "p": args.p,
        "field_area": args.field_area,
        "D_upper": diameter_upper_bound(args.rs, args.p),
        "D_opt": D_opt,
        "D_opt_over_rs": D_opt / args.rs,
        "d_max_at_opt": d_opt,
        "T_over_tau_at_opt": args.field_area / (math.pi * d_opt**2) - 1.0,
    }
    json.dump(result, sys.stdout)
    sys.stdout.write("\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
