"""The declared config schema (swarmsim.schema, declarations in swarmsim/config.py).

One declaration per field gives its type, range and allowed values; the same declaration
checks a config built in code, a TOML file, a replayed summary and a command-line flag.
"""

from __future__ import annotations

import argparse
import dataclasses
import itertools
import math

import pytest

from swarmsim.config import (ConfigError, FaultParams, FilterConfig, SearchParams, SensorParams, SimConfig,
                             StartParams, SwarmParams, from_dict, with_overrides)
from swarmsim.loop.simulation import filter_params
from swarmsim.scenarios import SCENARIOS
from swarmsim.schema import arg_type, check_value, iter_specs, spec_of

# Digests of swarmsim 0.8.1's configs (recorded sweeps resume by them): the schema's declarations
# add only metadata, so building, validating and rebuilding a config must not change them. (0.1.0's,
# before the schema, were the same values with the schema; 0.2.0 added fields and the version;
# 0.3.0 changed the control step and the wall defaults; 0.4.0 added search.wall_leg_weight and wall_leg_agents;
# 0.5.0 computes the pair force with one exp per pair and the hovercraft's heading error with one atan2;
# 0.6.0 added locating.beside_radius and leave_unresolved; 0.7.0 sums Eq. 19's registers in vector lanes;
# 0.7.1 changes no number: its kernels return nothing, and the version is in the digest;
# 0.8.0 added locating.warm_start; 0.8.1 locating.fresh_data.)
DIGESTS = {
    "default": "99d9699f510a9a01",
    "case2": "6e75fa4940ead164",
    "flyover": "6e082394b251f232",
    "filters": "d05f680fe37a6dfb",
    "faults": "4e586b9072c09a2e",
    "psnr-roam-8": "819a17fbd9077385",
}


def _variants() -> dict[str, SimConfig]:
    d = SimConfig()
    return {
        "default": d,
        "case2": SCENARIOS["case2"](),
        "flyover": SCENARIOS["flyover"](),
        "filters": dataclasses.replace(d, filters=FilterConfig(B=0.2, Q=0.01)),
        "faults": dataclasses.replace(d, faults=FaultParams(fail_agents=2, fail_time=10.0, noise="laplace")),
        "psnr-roam-8": dataclasses.replace(d, sensor=SensorParams(psnr_db=12.0), n_swarms=8,
                                           search=SearchParams(policy="roam")),
    }


@pytest.mark.parametrize("name", sorted(DIGESTS))
def test_digest_is_unchanged_by_the_schema(name):
    cfg = _variants()[name]
    cfg.validate()
    assert cfg.digest() == DIGESTS[name]
    assert from_dict(cfg.to_dict()) == cfg  # a summary's config rebuilds the same config
    assert from_dict(cfg.to_dict()).digest() == DIGESTS[name]


def test_digest_changes_with_the_swarmsim_version(monkeypatch):
    import swarmsim

    before = SimConfig().digest()
    monkeypatch.setattr(swarmsim, "__version__", "9.9.9")
    assert SimConfig().digest() != before  # a new algorithm's trials never resume an old sweep's


def test_every_field_is_declared():
    specs = list(iter_specs(SimConfig))
    assert len(specs) == len({s.key for s in specs})
    for spec in specs:
        if spec.kind in ("float", "int"):
            b = spec.bounds
            assert (b.gt is not None or b.ge is not None) and (b.lt is not None or b.le is not None), spec.key
    # every default is allowed by its own declaration
    for spec in specs:
        assert check_value(spec, _value(SimConfig(), spec.key)) is None, spec.key


def _value(cfg, key):
    for part in key.split("."):
        cfg = getattr(cfg, part)
    return cfg


@pytest.mark.parametrize("overrides, key", [
    ({"swarm": {"l_r": 0.0}}, "swarm.l_r"),
    ({"swarm": {"l_a": 0.0}}, "swarm.l_a"),
    ({"filters": {"Q": 0.0, "R": 0.0}}, "filters.R"),
    ({"filters": {"R": 0.0}}, "filters.R"),
    ({"filters": {"B": "abc"}}, "filters.B"),
    ({"locating": {"window": 0}}, "locating.window"),
    ({"locating": {"min_samples": 0}}, "locating.min_samples"),
    ({"sensor": {"peak": 0.0}}, "sensor.peak"),
    ({"sensor": {"peak": -1}}, "sensor.peak"),
    ({"sensor": {"width_factor": 1e-300}}, "sensor.width_factor"),
    ({"sensor": {"psnr_db": 1e300}}, "sensor.psnr_db"),
    ({"sensor": {"psnr_db": -7000}}, "sensor.psnr_db"),
    ({"sensor": {"rs": 1e300}}, "sensor.rs"),
    ({"start": {"heading_deg": "north"}}, "start.heading_deg"),
    ({"start": {"centres": [[1, 2]]}}, "start.centres"),
    ({"start": {"centres": [[1, 2], [3]]}}, "start.centres"),
    ({"arena_size": 1e300}, "arena_size"),
    ({"search": {"mu": 1.0000001}}, "search.mu"),
    ({"n_agents": 30}, "n_swarms"),
    ({"n_agents": True}, "n_agents"),
    ({"faults": {"fail_agents": 8}}, "faults.fail_agents"),
])
def test_bad_values_are_refused_naming_the_key(overrides, key):
    with pytest.raises(ConfigError) as info:
        with_overrides(SimConfig(), overrides).validate()
    assert info.value.key == key
    message = str(info.value)
    assert message.startswith(f"{key} must be ") and "\n" not in message


def test_a_field_that_defaults_to_none_is_type_checked_when_set_in_code_too():
    with pytest.raises(ConfigError, match=r"^filters\.B must be a finite number"):
        dataclasses.replace(SimConfig(), filters=FilterConfig(B="abc")).validate()
    with pytest.raises(ConfigError, match=r"^start\.heading_deg must be"):
        dataclasses.replace(SimConfig(), start=StartParams(heading_deg=math.nan)).validate()
    dataclasses.replace(SimConfig(), filters=FilterConfig(B=0.2), start=StartParams(heading_deg=90)).validate()


def test_toml_ints_become_floats_and_points_tuples():
    cfg = with_overrides(SimConfig(), {"arena_size": 30, "n_swarms": 2,
                                       "start": {"centres": [[1, 2], [3, 4.5]], "heading_deg": 0}})
    assert cfg.arena_size == 30.0 and isinstance(cfg.arena_size, float)
    assert cfg.start.centres == ((1.0, 2.0), (3.0, 4.5)) and cfg.start.heading_deg == 0.0
    cfg.validate()


def test_unknown_keys_name_the_allowed_ones():
    with pytest.raises(ConfigError, match=r"unknown config key 'foo' in \[sensor\]; allowed: peak, profile, psnr_db, rs"):
        with_overrides(SimConfig(), {"sensor": {"foo": 1}})


def _corners() -> list[SimConfig]:
    """Every combination of the extreme declared values of what the derived quantities use."""
    keys = ["sensor.peak", "sensor.psnr_db", "sensor.width_factor", "sensor.rs", "swarm.alpha", "swarm.beta",
            "timestep", "control_interval"]
    ends = []
    for key in keys:
        b = spec_of(SimConfig, key).bounds
        lo = b.ge if b.ge is not None else b.gt * (1 + 1e-12) + 1e-300
        hi = b.le if b.le is not None else b.lt * (1 - 1e-12)
        ends.append((lo, hi))
    out = []
    for combo in itertools.product(*ends):
        cfg = SimConfig(duration=1e6)  # at least one control step at the largest (0.1 x 1000)
        for key, value in zip(keys, combo):
            head, _, rest = key.partition(".")
            if rest:
                cfg = dataclasses.replace(cfg, **{head: dataclasses.replace(getattr(cfg, head), **{rest: value})})
            else:
                cfg = dataclasses.replace(cfg, **{head: value})
        out.append(cfg)
    return out


def test_declared_bounds_keep_the_derived_quantities_finite_and_nonzero():
    """Eq. 1 (sigma), Eq. 2-9 (Q, R, B, thresholds), Eq. 11 (cruise speed), Eq. 12 (C/l) at every corner."""
    for cfg in _corners():
        cfg.validate()
        f = filter_params(cfg)
        for name in ("B", "U_bar", "L_bar", "Q", "R"):
            assert math.isfinite(getattr(f, name)), (name, cfg)
        assert f.R > 0 and f.Q + f.R > 0 and cfg.sensor.sigma > 0 and cfg.sensor.width > 0
        assert 0 < cfg.swarm.cruise_speed < math.inf
    sw = spec_of(SimConfig, "swarm.l_r").bounds
    assert spec_of(SimConfig, "swarm.C_r").bounds.le / sw.ge < 1e300
    # the Lévy draw t_min u^(-1/(mu-1)) at the smallest u of a double (2^-53) and the smallest mu
    mu = spec_of(SimConfig, "search.mu").bounds.ge
    assert math.isfinite(spec_of(SimConfig, "search.min_flight").bounds.le * (2.0 ** -53) ** (-1.0 / (mu - 1.0)))


def test_argparse_types_come_from_the_declaration():
    rs = arg_type(spec_of(SimConfig, "sensor.rs"))
    assert rs("2.5") == 2.5
    for bad in ("0", "1e300", "nan", "inf", "abc"):
        with pytest.raises(argparse.ArgumentTypeError, match=r"allowed: a finite number in \[0\.001, 10000\]"):
            rs(bad)
    pct = arg_type(spec_of(SimConfig, "locating.consensus"), scale=100.0, unit="%")
    assert pct("25") == 0.25
    with pytest.raises(argparse.ArgumentTypeError, match=r"allowed: a percentage in \[0\.01, 100\]"):
        pct("150")
    agents = arg_type(spec_of(SimConfig, "n_agents"), tighten={"ge": 2})
    with pytest.raises(argparse.ArgumentTypeError, match=r"\[2, 10000\]"):
        agents("1")
    with pytest.raises(argparse.ArgumentTypeError, match="is not an integer"):
        agents("2.5")


def test_sub_configs_are_checked_as_sections():
    with pytest.raises(ConfigError, match=r"^swarm must be a SwarmParams section"):
        dataclasses.replace(SimConfig(), swarm=SearchParams()).validate()
    dataclasses.replace(SimConfig(), swarm=SwarmParams(C_r=3.0)).validate()
