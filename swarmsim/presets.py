"""Named presets of the algorithm: ``--preset NAME`` on the CLIs, ``preset = "NAME"`` in a config file.

A preset is a set of config values applied to a configuration before the config file's
other keys and the explicit flags (which override it). Presets change only the algorithm;
the world (arena, vehicles and their physics, cruise speed, alpha, beta, the pair force's
constants, r_s, g, the noise, the consensus p, the sensing rate) is the same in all of them,
so their results compare algorithms, never better-sensing or faster agents.

- ``swarmsim`` (default): the project's own algorithm, ``SimConfig()``'s values.
- ``paper``: the algorithm exactly as the paper states it. None of this project's extra rules:
  no minimum of contributing agents (``min_agents = 1``), no duplicate guard
  (``duplicate_radius = 0``), no margin at the walls beyond keeping every agent off them
  (``wall_clearance = 0.5``: the outermost agent, not the centre, decides the turn), no cap on
  the locating phase (``max_duration = 1e6``, beyond any run), no
  CUSUM reset on returning to search (``reset_on_return = false``), no least register size
  beyond the 3 samples a fit needs (``min_samples = 3``). Its open values (the CUSUM
  thresholds Ū and L̄, the Kalman Q, the stabilisation rule's ``window`` and ``tolerance``,
  where each solution of Eq. 19 starts: ``warm_start``)
  were calibrated once against Table 1's row 4* on all three
  metrics together (``python -m swarmsim.sweeps.calibration``, README "The paper preset"),
  then checked, never tuned, on every other row of both tables.

This module is data only: ``swarmsim.config`` applies a preset (``apply_preset``, and
``with_overrides`` for a ``preset`` key, as a TOML file or a summary gives it).
"""

from __future__ import annotations

import copy
from typing import Any

#: The default preset's name (SimConfig()'s values).
DEFAULT_PRESET = "swarmsim"

_SIGMA = 10.0 ** (-10.5 / 20.0)   # the paper's PSNR of 10.5 dB at peak 1
_LLR = _SIGMA**2 / (2 * 0.1)      # one log-likelihood unit of Eq. 6 at B = 0.1, as FilterParams.for_noise uses

#: The paper preset's calibrated values (python -m swarmsim.sweeps.calibration; see README).
PAPER_CALIBRATED: dict[str, Any] = {
    "filters": {"U_bar": 10.0 * _LLR, "L_bar": -8.0 * _LLR, "Q": 0.02595790138195861},
    "locating": {"window": 12, "tolerance": 0.015, "warm_start": False},
}

#: The paper's own rules in place of this project's extra ones (the preset's fixed part).
PAPER_RULES: dict[str, Any] = {
    "locating": {"min_agents": 1, "duplicate_radius": 0.0, "max_duration": 1e6, "reset_on_return": False,
                 "min_samples": 3, "refine": False, "multi_target": False, "leave_unresolved": False},
    # The paper's agents "move freely within the domain": a swarm turns back from a wall only when
    # its outermost agent comes near it, so every point of the domain is searched (the centre rule,
    # wall_margin + radius, is this project's own, stricter one).
    "search": {"wall_clearance": 0.5, "wall_follow": False, "coverage": False, "covered_cut": 0.0,
               "release_fraction": 2.0, "home_in": False, "home_pull": 0.0},
    # None of this project's improvements (issue 15): plain Eq. 11-16, one target per register.
    "swarm": {"wall_repulsion": 0.0},
}


def _merge(a: dict, b: dict) -> dict:
    out = copy.deepcopy(a)
    for key, value in b.items():
        out[key] = _merge(out[key], value) if isinstance(value, dict) and isinstance(out.get(key), dict) else value
    return out


PRESETS: dict[str, dict[str, Any]] = {
    DEFAULT_PRESET: {},
    "paper": _merge(PAPER_RULES, PAPER_CALIBRATED),
}
