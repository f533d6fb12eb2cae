"""The one typed configuration of a simulation run.

Every model parameter lives here with its default and the reason for it (README,
"Parameters" mirrors this file). The paper gives the arena, the agent and target
counts, r_s, the PSNR, the consensus fraction and the model *forms*; it leaves the
time step, the signal width, the filter thresholds and the swarm coefficients open,
and those are our documented choices.

Configs are frozen dataclasses: build variants with :func:`dataclasses.replace` or
:func:`with_overrides` (which takes a nested dict, as read from a TOML file).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import math
from dataclasses import dataclass, field
from typing import Any

from swarmsim.testbed.profiles import TestbedParams

SOLVERS = ("kernel", "scipy")
POLICIES = ("divide", "roam")


@dataclass(frozen=True)
class SwarmParams:
    """Coefficients of the swarming force law, Eq. 11-12 and 14-16.

    alpha, beta: self-propulsion and drag; the cruise speed is sqrt(alpha / beta).
    C_r, l_r, C_a, l_a: repulsive and attractive strength and length of Eq. 12
        (C = C_r/C_a = 2 > 1, l = l_r/l_a = 0.5 < 1, C*l^2 = 0.5 < 1: D'Orsogna's
        catastrophic regime VI, which flocks thanks to the alignment C_o, Section 6.1).
    C_o: velocity alignment of Eq. 11 (a sum over the swarm, so its effect grows with N).
        0.2: with 0.05 a tightly packed swarm of 8 flies apart before alignment holds it
        (tests/test_flocking.py), and on 20 seeds of case 1 the average error drops from
        0.186 to 0.160.
    C_c: strength of the target potential of Eq. 14 in the locating phase.
    heading_gain: gain of the steering force k (v0 h - v) that imposes a swarm's commanded
        heading h during search (Section 3.2 says only that the swarm is "commanded to turn").
        2 per time unit: a reversal then overshoots about v0 (1 - ln 2) / k = 0.3 length units,
        so with wall_margin 0.8 no agent touches a wall (closest 0.36 over 12 runs).
    halt_gain, halt_time: the halt command of Section 3.3, a brake force -halt_gain * v applied
        for halt_time after the swarm enters the locating phase.
    """

    alpha: float = 1.0
    beta: float = 0.25
    C_r: float = 2.0
    l_r: float = 0.5
    C_a: float = 1.0
    l_a: float = 1.0
    C_o: float = 0.2
    C_c: float = 1.0
    heading_gain: float = 2.0
    halt_gain: float = 4.0
    halt_time: float = 0.5

    @property
    def cruise_speed(self) -> float:
        return math.sqrt(self.alpha / self.beta)


@dataclass(frozen=True)
class SearchParams:
    """The searching phase of Section 3.2: Lévy flights inside a region.

    mu: exponent of P(dt) ~ dt^-mu (Eq. 13), 1 < mu < 3. The paper recommends mu close to 1
        for destructive search; 1.5 keeps flights long without most of them being
        cut by walls in a 20 x 20 arena.
    min_flight: the smallest flight time (the distribution's lower cut-off), in time units.
    wall_margin: a swarm turns back inward when its centre comes within
        wall_margin + its own radius of a wall, so no agent ever reaches one.
    region_margin: at a border with a neighbour's region (divide-and-conquer) it turns back
        within this distance, more than its steering overshoot (0.3): its centre stays in its
        region while its agents sense across the border, so no strip between regions goes
        unsearched (with the wall rule there, 16 swarms of 2 left the corners of every 5 x 5
        region out of reach).
    """

    policy: str = "divide"
    mu: float = 1.5
    min_flight: float = 1.0
    wall_margin: float = 0.8
    region_margin: float = 0.5


@dataclass(frozen=True)
class SensorParams:
    """Targets, their signal g(r) and the sensor noise (Eq. 1, 20; Section 5).

    rs: sensing radius r_s (paper: 1).
    psnr_db: peak signal-to-noise ratio 20 log10(peak / sigma) (paper: about 10.5 dB).
    peak: g(0). Only the ratio to the noise matters; 1 keeps numbers readable.
    width_factor: Gaussian width of g as a fraction of r_s. 0.5 puts the cut-off at two
        widths, where g has fallen to exp(-2) = 0.135 of its peak: smooth inside, small jump.
    target_margin: targets are drawn uniformly in [margin, L - margin]^2; 0 = the whole arena.
    """

    rs: float = 1.0
    psnr_db: float = 10.5
    peak: float = 1.0
    width_factor: float = 0.5
    target_margin: float = 0.0

    @property
    def width(self) -> float:
        return self.width_factor * self.rs

    @property
    def sigma(self) -> float:
        return self.peak / 10.0 ** (self.psnr_db / 20.0)


@dataclass(frozen=True)
class FilterConfig:
    """Kalman (Eq. 2-3) and CUSUM (Eq. 7-9) settings; None derives the value from the noise.

    See ``controllers.filters.FilterParams.for_noise`` for the derivation and the measured
    false-alarm rate and detection delay.
    """

    B: float | None = None
    U_bar: float | None = None
    L_bar: float | None = None
    Q: float | None = None
    R: float | None = None


@dataclass(frozen=True)
class LocatingParams:
    """Consensus switch (Section 3.3) and target locating (Section 4).

    consensus: fraction p of a swarm's agents with b = 1 that starts the locating phase.
    estimate_interval: time between least-squares solutions of Eq. 19.
    min_samples, window, tolerance: a swarm registers its estimate once its register holds
        min_samples readings and the last `window` estimates lie within `tolerance` of their mean.
        80 readings and 0.04 were chosen on 20 seeds of case 1 (4 x 8, divide): 30 / 0.05 gave
        an average error of 0.24, 80 / 0.04 gives 0.175 (paper 0.158) for 5% more search time.
    min_agents: readings from at least this many distinct agents (or the whole swarm, if
        smaller) before registering: Section 5 notes that triangulation needs three agents, and
        a register fed by two agents on one side of a target stabilises on a biased estimate.
    lost_timeout: with no agent at b = 1 for this long the target is lost (no registration).
    max_duration: a locating phase that has not stabilised after this long ends without one.
    duplicate_radius: (ours, not the paper's) an estimate this close to one already
        registered is not registered again; Eq. 20's subtraction leaves a residual when the
        first estimate was off, which can otherwise be re-detected.
    solver: how Eq. 19 is solved. "kernel" (default): Levenberg-Marquardt in a numba kernel
        (``controllers.fused.fit_target``) with ``scipy.optimize.least_squares``' stopping
        tolerances, about 11 µs a fit instead of about 1.7 ms, and the only solver the compiled
        loop (``swarmsim.loop.stepper``) can call; tests hold it to least_squares' answers.
        "scipy": ``scipy.optimize.least_squares(method="lm")`` itself (MINPACK), run by the
        per-step loop. The cost of Eq. 19 steps where a sample crosses r_s, so the two can stop
        in neighbouring local minima: the metrics agree statistically, not run for run.
    """

    consensus: float = 0.25
    estimate_interval: float = 0.1
    min_samples: int = 80
    window: int = 5
    tolerance: float = 0.04
    min_agents: int = 3
    lost_timeout: float = 1.0
    max_duration: float = 10.0
    duplicate_radius: float = 0.5
    solver: str = "kernel"


@dataclass(frozen=True)
class StartParams:
    """How a run starts and when it may stop early (defaults: the paper's Section 5 set-up).

    at_centre: every swarm starts at the arena centre (Section 6.2's set-up) instead of a
        random point of its region.
    centres: explicit start centres ((x, y), ...), one per swarm, overriding both of the above.
    heading_deg: a fixed initial heading for every swarm (degrees from +x) instead of random ones.
    targets: explicit target positions ((x, y), ...) replacing the n_targets random draws.
    stop_at_detection: end the run at the first consensus switch (Section 6.2's time T).
    """

    at_centre: bool = False
    centres: tuple = ()
    heading_deg: float | None = None
    targets: tuple = ()
    stop_at_detection: bool = False


NOISE_FAMILIES = ("gaussian", "student-t", "laplace")


@dataclass(frozen=True)
class FaultParams:
    """Fault injection (issue 8): agents that fail, readings that are lost, heavy-tailed noise.

    None of this is the paper's; the defaults inject nothing, and a config at these defaults
    has the same :meth:`SimConfig.digest` as before the section existed.

    fail_agents, fail_time: at time fail_time, fail_agents agents of *every* swarm fail: the
        last fail_agents of each swarm's contiguous block (agents are numbered within a swarm
        in the order of their i.i.d. random start positions, so this is a random choice in
        effect, made without drawing from any random stream: the other draws of the run are
        those of the fault-free run). A failed agent gets zero actuation, gives no readings
        (valid False), casts no vote in the consensus and is dropped from its swarm's centre,
        radius and force law (its team-mates no longer receive its broadcast state, so they
        neither avoid nor follow it); it stays in the arena as a passive MuJoCo body that
        the others can bump into. Must be < agents per swarm (a swarm keeps one agent).
    fail_damping: a failed vehicle's passive drag per unit mass (1/time) on its planar
        joints (and per unit yaw inertia on a yaw hinge) from fail_time on: a dead vehicle's
        motors and wheels brake it, so it comes to rest within about 1/fail_damping time
        units and stays there as an obstacle, moved only when another agent bumps it (the
        point mass has no physical drag at all: Eq. 11's drag is a term of the control law,
        and with 0 it would coast across the arena at cruise speed). 0 = coast.
    sensor_dropout: probability P in [0, 1) that a reading is lost, independently per agent
        per sensing step. The draws come from a child Generator of the sensor's own stream
        (``Generator.spawn``), so the noise values themselves are those of the run without
        dropout. The filters treat a lost reading as missing (Kalman: predict only; CUSUM:
        unchanged), never as zero.
    noise, noise_nu: the family of the sensor noise n_i(t_k) of Eq. 1, always with the
        variance sigma^2 that the PSNR prescribes: "gaussian" (the paper's), "student-t"
        (nu = noise_nu > 2 degrees of freedom, scaled by sqrt((nu - 2)/nu)), "laplace"
        (scale sigma/sqrt(2)).
    """

    fail_agents: int = 0
    fail_time: float = 0.0
    fail_damping: float = 5.0
    sensor_dropout: float = 0.0
    noise: str = "gaussian"
    noise_nu: float = 3.0

    @property
    def active(self) -> bool:
        return self.fail_agents > 0 or self.sensor_dropout > 0 or self.noise != "gaussian"


@dataclass(frozen=True)
class SimConfig:
    """A whole run. Defaults are the paper's case 1 with 4 swarms of 8 under divide-and-conquer.

    timestep: MuJoCo's physics step. 0.025 resolves the fastest dynamics of the force law
        (repulsion stiffness C_r / l_r^2 = 8 with unit mass: period about 2.2) ninety-fold and
        the steering (gain 2) twenty-fold; on 20 seeds of case 1 it gives the same metrics as
        0.01 within their confidence intervals, for 23% less CPU per simulated time unit
        (benchmarks/timestep_eval.py). Contacts are softened to MuJoCo's safe minimum time
        constant 2 * timestep, which matters only when agents of different swarms bump.
    control_interval: physics steps per sensing/control step. The paper senses "once per time
        step"; we read, filter and command every 0.05 time units (20 Hz), holding the
        actuator controls in between, as a real vehicle's control loop does.
    log_interval: time between Rerun frames (10 Hz keeps the default recording small).
    """

    arena_size: float = 20.0
    n_agents: int = 32
    n_swarms: int = 4
    n_targets: int = 20
    duration: float = 50.0
    timestep: float = 0.025
    control_interval: int = 2
    vehicle: str = "point_mass"
    log_interval: float = 0.1
    swarm: SwarmParams = field(default_factory=SwarmParams)
    search: SearchParams = field(default_factory=SearchParams)
    sensor: SensorParams = field(default_factory=SensorParams)
    filters: FilterConfig = field(default_factory=FilterConfig)
    locating: LocatingParams = field(default_factory=LocatingParams)
    start: StartParams = field(default_factory=StartParams)
    faults: FaultParams = field(default_factory=FaultParams)
    testbed: TestbedParams = field(default_factory=TestbedParams)  # issue 16: swarmsim/testbed/profiles.py

    @property
    def agents_per_swarm(self) -> int:
        return self.n_agents // self.n_swarms

    @property
    def control_dt(self) -> float:
        return self.timestep * self.control_interval

    def validate(self) -> None:
        """Raise ConfigError naming the first bad field and what is allowed."""
        checks = [
            (self.arena_size > 0 and math.isfinite(self.arena_size), "arena_size", "a finite number > 0"),
            (self.n_agents >= 1, "n_agents", "an integer >= 1"),
            (self.n_swarms >= 1, "n_swarms", "an integer >= 1"),
            (self.n_swarms >= 1 and self.n_agents % self.n_swarms == 0, "n_swarms", f"a divisor of n_agents={self.n_agents}"),
            (self.n_targets >= 0, "n_targets", "an integer >= 0"),
            (self.duration > 0 and math.isfinite(self.duration), "duration", "a finite number > 0"),
            (0 < self.timestep <= 0.1, "timestep", "a number in (0, 0.1]"),
            (self.control_interval >= 1, "control_interval", "an integer >= 1"),
            (self.log_interval > 0, "log_interval", "a number > 0"),
            (self.search.policy in POLICIES, "policy", "one of " + ", ".join(POLICIES)),
            (1 < self.search.mu < 3, "mu", "a number in the open interval (1, 3)"),
            (self.search.min_flight > 0, "min_flight", "a number > 0"),
            (self.sensor.rs > 0 and math.isfinite(self.sensor.rs), "rs", "a finite number > 0"),
            (math.isfinite(self.sensor.psnr_db), "psnr", "a finite number (dB)"),
            (self.sensor.width_factor > 0, "width_factor", "a number > 0"),
            (0 <= self.sensor.target_margin < self.arena_size / 2, "target_margin", "a number in [0, arena_size/2)"),
            (self.locating.solver in SOLVERS, "solver", "one of " + ", ".join(SOLVERS)),
            (0 < self.locating.consensus <= 1, "consensus", "a fraction in (0, 1] (percent in (0, 100] on the CLI)"),
            (self.swarm.alpha >= 0 and self.swarm.beta > 0, "alpha/beta", "alpha >= 0 and beta > 0"),
            (all(len(p) == 2 and all(0 <= c <= self.arena_size for c in p) for p in self.start.targets),
             "targets", "a list of [x, y] points inside the arena"),
            (not self.start.centres or len(self.start.centres) == self.n_swarms, "centres",
             f"a list of n_swarms={self.n_swarms} [x, y] points"),
            (0 <= self.faults.fail_agents < max(1, self.agents_per_swarm), "fail_agents",
             f"an integer in [0, agents per swarm = {self.agents_per_swarm})"),
            (0 <= self.faults.fail_time and math.isfinite(self.faults.fail_time), "fail_time", "a finite number >= 0"),
            (0 <= self.faults.fail_damping and math.isfinite(self.faults.fail_damping), "fail_damping",
             "a finite number >= 0"),
            (0 <= self.faults.sensor_dropout < 1, "sensor_dropout", "a probability in [0, 1)"),
            (self.faults.noise in NOISE_FAMILIES, "noise", "one of " + ", ".join(NOISE_FAMILIES)),
            (self.faults.noise != "student-t" or (self.faults.noise_nu > 2 and math.isfinite(self.faults.noise_nu)),
             "noise_nu", "a finite number > 2 (Student-t degrees of freedom)"),
        ]
        for ok, name, allowed in checks:
            if not ok:
                raise ConfigError(f"{name} must be {allowed} (got {_field_value(self, name)!r})")

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def digest(self) -> str:
        """A stable hash of every parameter, identifying a configuration across runs.

        The ``faults`` section is left out while it is at its defaults (no fault), so configs
        keep the digests they had before fault injection existed (recorded sweeps resume).
        """
        data = self.to_dict()
        if self.faults == FaultParams():
            del data["faults"]
        if self.testbed == TestbedParams():  # likewise the testbed (issue 16)
            del data["testbed"]
        text = json.dumps(data, sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()[:16]


class ConfigError(ValueError):
    """A configuration value outside what the model allows."""


def _field_value(cfg: SimConfig, name: str) -> Any:
    for obj in (cfg, cfg.search, cfg.sensor, cfg.locating, cfg.swarm, cfg.start, cfg.faults):
        if hasattr(obj, name):
            return getattr(obj, name)
    if name == "policy":
        return cfg.search.policy
    if name == "psnr":
        return cfg.sensor.psnr_db
    return None


def with_overrides(cfg: SimConfig, overrides: dict[str, Any]) -> SimConfig:
    """Return ``cfg`` with a nested dict of overrides applied (TOML sections = sub-configs).

    Unknown keys raise ConfigError naming the key and the allowed names.
    """
    changes: dict[str, Any] = {}
    fields = {f.name: f for f in dataclasses.fields(cfg)}
    for key, value in overrides.items():
        if key not in fields:
            raise ConfigError(f"unknown config key {key!r}; allowed: {', '.join(sorted(fields))}")
        current = getattr(cfg, key)
        if dataclasses.is_dataclass(current):
            if not isinstance(value, dict):
                raise ConfigError(f"config section {key!r} must be a table of values")
            changes[key] = with_overrides(current, value)
        else:
            if isinstance(value, dict):
                raise ConfigError(f"config key {key!r} is a value, not a table")
            changes[key] = _coerce(key, current, value)
    return dataclasses.replace(cfg, **changes)


def _coerce(key: str, current: Any, value: Any) -> Any:
    if isinstance(current, tuple):
        try:
            return tuple(tuple(float(c) for c in point) for point in value)
        except (TypeError, ValueError):
            raise ConfigError(f"config key {key!r} must be a list of [x, y] pairs (got {value!r})") from None
    if current is None or value is None:
        return value
    if isinstance(current, bool):
        if not isinstance(value, bool):
            raise ConfigError(f"config key {key!r} must be true or false (got {value!r})")
        return value
    if isinstance(current, int) and not isinstance(current, bool):
        if isinstance(value, bool) or not isinstance(value, int):
            raise ConfigError(f"config key {key!r} must be an integer (got {value!r})")
        return value
    if isinstance(current, float):
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ConfigError(f"config key {key!r} must be a number (got {value!r})")
        return float(value)
    if isinstance(current, str):
        if not isinstance(value, str):
            raise ConfigError(f"config key {key!r} must be a string (got {value!r})")
        return value
    return value


def from_dict(data: dict[str, Any]) -> SimConfig:
    """Rebuild a SimConfig from :meth:`SimConfig.to_dict` output (e.g. a summary's ``config``)."""
    return with_overrides(SimConfig(), data)
