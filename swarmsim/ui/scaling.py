"""``python -m swarmsim.scaling``: the Section 6 scaling quantities (Eq. 22, 25, 26) as JSON."""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import sys
from typing import Sequence

from swarmsim.analysis.scaling import diameter_upper_bound, optimal_diameter
from swarmsim.config import SimConfig
from swarmsim.schema import Bounds, OneLineParser, Spec, arg_type, spec_of


# --------------------------------------------------------------------------
#: The flags take their ranges from the simulator's declarations (swarmsim/config.py): r_s is
#: sensor.rs, P is locating.consensus (but < 1), and A_field is at most the largest arena's area.
_RS = spec_of(SimConfig, "sensor.rs")
_CONSENSUS = spec_of(SimConfig, "locating.consensus")
_P = dataclasses.replace(_CONSENSUS, key="p", bounds=dataclasses.replace(_CONSENSUS.bounds, le=None, lt=1.0))
_AREA = Spec("field_area", "float", False, Bounds(gt=0.0, le=spec_of(SimConfig, "arena_size").bounds.le ** 2))
_rs_arg = arg_type(_RS)
_p_arg = arg_type(_P)
_area_arg = arg_type(_AREA)


def _build_parser() -> argparse.ArgumentParser:
    parser = OneLineParser(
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
                        help=f"target sensing radius r_s: {_RS.allowed()}")
    parser.add_argument("--p", type=_p_arg, default=0.25, metavar="P",
                        help=f"swarm consensus fraction: {_P.allowed()} (default 0.25)")
    parser.add_argument("--field-area", type=_area_arg, default=400.0, metavar="A",
                        help=f"search-field area A_field: {_AREA.allowed()} (default 400, a 20 x 20 field)")
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    """CLI entry point: print the Section 6 scaling quantities as JSON."""
    parser = _build_parser()
    args = parser.parse_args(argv)
    D_opt, d_opt = optimal_diameter(args.rs, args.p)
    if args.field_area <= math.pi * d_opt**2:  # Eq. 26 needs a field larger than the detection disc
        parser.error(f"argument --field-area: {args.field_area:g} is not larger than the detection disc pi d_max^2 = "
                     f"{math.pi * d_opt**2:.6g} at D_opt for --rs {args.rs:g}; allowed: a larger field area")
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
