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

from controllers.state import MAX_AGENTS
from swarmsim.presets import PRESETS
from swarmsim.testbed.profiles import TestbedParams
from swarmsim.schema import ConfigError, Points, Spec, coerce, param, short_repr, specs, validate_fields

SOLVERS = ("kernel",)
POLICIES = ("divide", "roam")
SIGNAL_PROFILES = ("tapered-gaussian", "cut-gaussian")
#: The presets of swarmsim.presets (the first is the default).
PRESET_NAMES = tuple(PRESETS)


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
    wall_repulsion, wall_reach: (ours) a virtual wall, a force wall_repulsion (wall_reach - d)
        away from each wall an agent is nearer than wall_reach (controllers.swarming
        .wall_force_numpy), so no agent touches a wall even while its swarm locates a target by
        one. 0: none (the paper's force law).
    """

    alpha: float = param(1.0, ge=1e-4, le=1e4)
    beta: float = param(0.25, ge=1e-4, le=1e4)
    C_r: float = param(2.0, ge=0.0, le=1e4)
    l_r: float = param(0.5, ge=1e-3, le=1e3)
    C_a: float = param(1.0, ge=0.0, le=1e4)
    l_a: float = param(1.0, ge=1e-3, le=1e3)
    C_o: float = param(0.2, ge=0.0, le=1e4)
    C_c: float = param(1.0, ge=0.0, le=1e4)
    heading_gain: float = param(2.0, ge=0.0, le=1e4)
    halt_gain: float = param(4.0, ge=0.0, le=1e4)
    halt_time: float = param(0.5, ge=0.0, le=1e6)
    wall_repulsion: float = param(200.0, ge=0.0, le=1e4)
    wall_reach: float = param(0.3, ge=0.0, le=1e3)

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
    wall_clearance: (ours) > 0: a swarm turns back from a wall when its outermost agent comes
        within this distance of it, instead of its centre within wall_margin + its radius, so
        its agents sense right up to the wall. 0: the centre rule.
    wall_follow: (ours) a swarm that reaches a wall whose band (the row of coverage cells along
        it) is uncovered ahead follows the wall, its outermost agent held at wall_clearance, round
        corners, until the band ahead is covered. Needs coverage and wall_clearance > 0.
    follow_gain: how hard a wall-following swarm corrects its distance to the wall (per unit).
    wall_leg_weight: (ours) a Lévy turn counts each uncovered cell of the wall band its flight
        would follow this many times against one of open ground: a pass along a wall senses the
        band, the strip within r_s of the wall, while the swarm's own sensing circle, held
        wall_clearance off the wall, covers the band's width only in part on an ordinary flight.
        With 1 the band's targets are found less often than the rest in case 1 (86% against 93%
        with 4 swarms of 8 under divide); with 4, 93% against 90% (README, Beyond the paper).
    wall_leg_agents: a swarm of n < wall_leg_agents agents weighs the band wall_leg_weight x n /
        wall_leg_agents times (at least once): a swarm of 2 or 4 finds the band's targets as often
        as the rest with weight 1 to 2 already, and a larger weight only costs it interior targets.
    coverage: (ours; the paper's future work) each swarm keeps a map of the cells of side
        coverage_cell its agents have been in (controllers.coverage). A Lévy turn picks the best
        of coverage_candidates evenly spaced headings by the uncovered cells its flight would
        cross; a flight that has crossed covered ground for covered_cut ends early (0: never);
        a swarm whose assigned region is covered to release_fraction searches the whole arena
        from then on (> 1: never).
    home_in: (ours) a searching swarm some of whose agents sense a target (b = 1) heads for them,
        with no Lévy turn meanwhile, so that a quarter of its agents come over the target and the
        consensus switches (a wide swarm would otherwise fly past a target few of its agents sense);
        with home_pull > 0 the target potential of Eq. 14, of that strength, pulls it onto them.
    """

    policy: str = param("divide", choices=POLICIES)
    mu: float = param(1.5, ge=1.1, lt=3.0)
    min_flight: float = param(1.0, ge=1e-3, le=1e6)
    wall_margin: float = param(0.8, ge=0.0, le=1e4)
    region_margin: float = param(0.5, ge=0.0, le=1e4)
    wall_clearance: float = param(0.2, ge=0.0, le=1e4)
    wall_follow: bool = param(True)
    follow_gain: float = param(2.0, ge=0.0, le=1e4)
    wall_leg_weight: float = param(4.0, ge=1.0, le=1e3)
    wall_leg_agents: int = param(8, ge=1, le=10_000)
    coverage: bool = param(True)
    coverage_cell: float = param(1.0, ge=1e-3, le=1e4)
    coverage_candidates: int = param(12, ge=1, le=360)
    covered_cut: float = param(1.0, ge=0.0, le=1e6)
    release_fraction: float = param(0.9, ge=0.0, le=2.0)
    home_in: bool = param(True)
    home_pull: float = param(1.0, ge=0.0, le=1e4)


@dataclass(frozen=True)
class SensorParams:
    """Targets, their signal g(r) and the sensor noise (Eq. 1, 20; Section 5).

    rs: sensing radius r_s (paper: 1).
    psnr_db: peak signal-to-noise ratio 20 log10(peak / sigma) (paper: about 10.5 dB).
    peak: g(0). Only the ratio to the noise matters; 1 keeps numbers readable.
    width_factor: Gaussian width of g as a fraction of r_s. 0.5 puts r_s at two widths, where
        the Gaussian has fallen to exp(-2) = 0.135 of its peak.
    target_margin: targets are drawn uniformly in [margin, L - margin]^2; 0 = the whole arena.
    profile: the form of g (``controllers.signal_model``). "tapered-gaussian" (default, every
        preset: it is the world's signal): the Gaussian less its first-order expansion at r_s,
        renormalised, so g is smooth and reaches 0 at r_s with zero slope, as the paper says
        ("isotropic, smooth, decaying ... drops to zero at some r_s") while Section 5 calls the
        signals Gaussian. "cut-gaussian": the Gaussian cut to 0 at r_s (a jump of 0.135 peak
        there), this project's earlier reading.
    """

    rs: float = param(1.0, ge=1e-3, le=1e4)
    psnr_db: float = param(10.5, ge=-100.0, le=200.0, unit="dB")
    peak: float = param(1.0, ge=1e-6, le=1e6)
    width_factor: float = param(0.5, ge=1e-3, le=1e3)
    target_margin: float = param(0.0, ge=0.0, le=1e4)
    profile: str = param("tapered-gaussian", choices=SIGNAL_PROFILES)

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
    false-alarm rate and detection delay. R must be > 0: the filter starts at P = R and Eq. 2-3
    divide by P + R. Q may be 0 (a constant signal).
    """

    B: float | None = param(None, unset="derived from the noise", ge=0.0, le=1e12)
    U_bar: float | None = param(None, unset="derived from the noise", ge=0.0, le=1e12)
    L_bar: float | None = param(None, unset="derived from the noise", ge=-1e12, le=0.0)
    Q: float | None = param(None, unset="derived from the noise", ge=0.0, le=1e12)
    R: float | None = param(None, unset="derived from the noise", gt=0.0, le=1e12)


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
        first estimate was off, which can otherwise be re-detected. 0 turns the guard off.
    reset_on_return: (ours, not the paper's) a swarm returning to search restarts its agents'
        CUSUM (U = L = 0, b = 0); otherwise agents still at b = 1 over the residual of the
        target just left can trip the consensus again at once.
    refine, refine_radius: (ours) a swarm that starts locating within refine_radius + r_s of a
        registered target j (a consensus forms up to r_s from the target it reads) re-examines j:
        its agents leave j out of Eq. 20 until the phase ends, so they read j's own signal, and
        an estimate within refine_radius of j refines j (moves it) instead of adding a
        registration (controllers.step.settle_registration). An imprecise first estimate, whose
        Eq. 20 residual would otherwise be detected and registered again, is corrected instead.
    multi_target, min_separation: (ours; the paper's future work, "to find multiple overlapping
        targets at the same time") a register is fitted with one and with two targets and the
        two are registered when a likelihood-ratio test prefers them and they lie min_separation
        apart. The test counts split_correlation register samples as one independent error: the
        samples are Kalman outputs, each a smoothed run of readings.
    beside_radius, leave_unresolved: (ours, with refine) another target that a re-examination
        of j finds beside it (by the likelihood-ratio test: not j's residual) is registered
        unless it lies within beside_radius of a registration; 0.3 = min_separation, the
        resolution of the one-or-two test. With duplicate_radius instead (0.5.0's rule) targets
        0.3-0.5 apart stayed one registration, re-examined again and again: 17.33 targets found
        per case-1 run against 17.90 (benchmarks/locating_phases.py, 30 runs). Closer than
        beside_radius, with j kept where it is, the pair is unresolved: with leave_unresolved
        the swarm does not start locating again until its centre lies more than r_s + its radius
        from where that phase ended. Locating phases that start again where the swarm's last one
        changed nothing: 139 -> 66 in those 30 runs (177 -> 91 swarm time units), with as many
        targets found (17.90 -> 17.93).
    warm_start: how each solution of Eq. 19 starts, which the paper leaves open. False (ours):
        from the register's f-weighted centre every time, so an answer depends on the register
        alone. True: from the swarm's previous estimate of the phase (the first from the centre),
        as an estimator that tracks its answer would; where the cut-off leaves the cost flat
        it can stay in a local minimum as the register grows, and stabilise there.
    fresh_data: when Eq. 19 is solved, which the paper leaves open ("data from agents within
        the sensing radius is used to continually estimate"). False: every ``estimate_interval``
        while the register holds 3 samples. True: only when the register grew since the last
        solution, so that a register no agent adds to any more (its agents back at b = 0) gives
        no new estimates and cannot stabilise by repeating one answer.
    solver: how Eq. 19 is solved: "kernel", Levenberg-Marquardt in the compiled control step
        (``controllers.locating.fit_target``) with ``scipy.optimize.least_squares``' stopping
        tolerances; tests hold it to least_squares' answers (tests/test_oracle.py). It is the
        only solver: the control step is one compiled path for every configuration.
    """

    consensus: float = param(0.25, ge=1e-4, le=1.0)
    estimate_interval: float = param(0.1, ge=1e-3, le=1e6)
    min_samples: int = param(80, ge=1, le=1_000_000)
    window: int = param(5, ge=1, le=10_000)
    tolerance: float = param(0.04, gt=0.0, le=1e4)
    min_agents: int = param(3, ge=1, le=10_000)
    lost_timeout: float = param(1.0, gt=0.0, le=1e6)
    max_duration: float = param(10.0, gt=0.0, le=1e6)
    duplicate_radius: float = param(0.5, ge=0.0, le=1e4)
    reset_on_return: bool = param(True)
    refine: bool = param(True)
    refine_radius: float = param(1.5, ge=0.0, le=1e4)
    multi_target: bool = param(True)
    min_separation: float = param(0.3, ge=0.0, le=1e4)
    split_correlation: float = param(10.0, ge=1.0, le=1e6)
    beside_radius: float = param(0.3, ge=0.0, le=1e4)
    leave_unresolved: bool = param(True)
    warm_start: bool = param(False)
    fresh_data: bool = param(False)
    solver: str = param("kernel", choices=SOLVERS)


@dataclass(frozen=True)
class StartParams:
    """How a run starts and when it may stop early (defaults: the paper's Section 5 set-up).

    at_centre: every swarm starts at the arena centre (Section 6.2's set-up) instead of a
        random point of its region.
    centres: explicit start centres ((x, y), ...), one per swarm, overriding both of the above.
    heading_deg: a fixed initial heading for every swarm (degrees from +x) instead of random ones.
    targets: explicit target positions ((x, y), ...) replacing the n_targets random draws.
    stop_at_detection: end the run at the first consensus switch (Section 6.2's time T).
    warmup: for this long every sensor reads exactly 0 (no target, no noise), so the swarm
        settles to its steady shape before it can detect anything; detection times count from
        its end (Section 6.2 treats D and l as constant in time).
    """

    at_centre: bool = param(False)
    centres: Points = param(())
    heading_deg: float | None = param(None, ge=-360.0, le=360.0, unit="degrees", unset="a random heading per swarm")
    targets: Points = param(())
    stop_at_detection: bool = param(False)
    warmup: float = param(0.0, ge=0.0, le=1e6)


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

    fail_agents: int = param(0, ge=0, le=10_000)
    fail_time: float = param(0.0, ge=0.0, le=1e6)
    fail_damping: float = param(5.0, ge=0.0, le=1e4)
    sensor_dropout: float = param(0.0, ge=0.0, lt=1.0)
    noise: str = param("gaussian", choices=NOISE_FAMILIES)
    noise_nu: float = param(3.0, gt=2.0, le=1e6)

    @property
    def active(self) -> bool:
        return self.fail_agents > 0 or self.sensor_dropout > 0 or self.noise != "gaussian"


@dataclass(frozen=True)
class SimConfig:
    """A whole run. Defaults are the paper's case 1 with 4 swarms of 8 under divide-and-conquer.

    timestep: MuJoCo's physics step. 0.025 resolves the fastest dynamics of the force law
        (repulsion stiffness C_r / l_r^2 = 8 with unit mass: period about 2.2) ninety-fold and
        the steering (gain 2) twenty-fold; on 20 seeds of case 1 it gives the same metrics as
        0.01, each difference within its 95% interval (the largest, avg_time's, 1.6 standard
        errors), for half the CPU per simulated time unit
        (benchmarks/timestep_eval.py --seeds 20). Contacts are softened to MuJoCo's safe minimum time
        constant 2 * timestep, which matters only when agents of different swarms bump.
    control_interval: physics steps per sensing/control step. The paper senses "once per time
        step"; we read, filter and command every 0.05 time units (20 Hz), holding the
        actuator controls in between, as a real vehicle's control loop does.
    log_interval: time between Rerun frames (10 Hz keeps the default recording small).
    preset: the preset (``swarmsim.presets``) these values started from, recorded with the run.
    """

    arena_size: float = param(20.0, ge=1.0, le=1e4)
    n_agents: int = param(32, ge=1, le=MAX_AGENTS)
    n_swarms: int = param(4, ge=1, le=10_000)
    n_targets: int = param(20, ge=0, le=10_000)
    duration: float = param(50.0, gt=0.0, le=1e6)
    timestep: float = param(0.025, ge=1e-5, le=0.1)
    control_interval: int = param(2, ge=1, le=1000)
    vehicle: str = param("point_mass", text="a built-in vehicle name or a path to a vehicle .xml file")
    log_interval: float = param(0.1, gt=0.0, le=1e6)
    preset: str = param("swarmsim", choices=PRESET_NAMES)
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
        """Raise ConfigError naming the first bad field (its dotted key) and what is allowed.

        Every field is checked against its declaration (type, range, finiteness, choices:
        :mod:`swarmsim.schema`), then the rules between fields. The declared bounds keep every
        derived quantity finite and non-zero where a model equation divides by it (the noise
        sigma and R = sigma^2, the signal width, the cruise speed and so the Kalman Q, the
        Lévy draw t_min u^(-1/(mu-1)), Eq. 12's exp(-r/l) / l); tests/test_config_schema.py checks
        the corners.
        """
        validate_fields(self)
        for key, related, ok, allowed in self._cross_field_rules():
            if not ok:
                raise ConfigError(f"{key} must be {allowed} (got {short_repr(field_value(self, key))})", key, related)

    def _cross_field_rules(self):
        """(dotted key, the other keys involved, holds, allowed values) of the rules between fields."""
        L, start = self.arena_size, self.start
        inside = lambda points: all(0 <= x <= L and 0 <= y <= L for x, y in points)  # noqa: E731
        return [
            ("n_swarms", ("n_agents",), self.n_agents % self.n_swarms == 0, f"a divisor of n_agents = {self.n_agents}"),
            ("start.centres", ("n_swarms",), not start.centres or len(start.centres) == self.n_swarms,
             f"empty or n_swarms = {self.n_swarms} [x, y] points (one per swarm)"),
            ("start.centres", ("arena_size",), inside(start.centres), f"[x, y] points inside the arena [0, {L:g}]^2"),
            ("start.targets", ("arena_size",), inside(start.targets), f"[x, y] points inside the arena [0, {L:g}]^2"),
            ("start.targets", (), len(start.targets) <= 10_000, "at most 10000 [x, y] points"),
            ("sensor.target_margin", ("arena_size",), self.sensor.target_margin < L / 2,
             f"a number in [0, arena_size/2 = {L / 2:g})"),
            ("faults.fail_agents", ("n_agents", "n_swarms"), self.faults.fail_agents < self.agents_per_swarm,
             f"an integer in [0, agents per swarm = {self.agents_per_swarm}) (a swarm keeps one agent)"),
            ("start.warmup", ("duration",), start.warmup < self.duration,
             f"a number in [0, duration = {self.duration:g})"),
            # A run steps whole control steps and ends at the first at or after the duration.
            ("duration", ("timestep", "control_interval"), self.duration >= self.timestep * self.control_interval * (1 - 1e-9),
             f"at least one control step, timestep x control_interval = {self.timestep * self.control_interval:g}"),
            ("faults.fail_time", ("duration", "faults.fail_agents"),
             self.faults.fail_agents == 0 or self.faults.fail_time < self.duration,
             f"a time in [0, duration = {self.duration:g}) when agents fail (faults.fail_agents > 0)"),
        ]

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)

    def digest(self) -> str:
        """A stable hash of every parameter and of the swarmsim version, identifying a trial's
        configuration across runs: a recorded sweep resumes only with the same values under the
        same algorithm (a new version's trials never mix with an old one's).

        The ``faults`` section is left out while it is at its defaults (no fault).
        """
        from swarmsim import __version__  # noqa: PLC0415 (the package imports this module)

        data = self.to_dict()
        if self.faults == FaultParams():
            del data["faults"]
        if self.testbed == TestbedParams():  # likewise the testbed (issue 16)
            del data["testbed"]
        data["swarmsim_version"] = __version__
        text = json.dumps(data, sort_keys=True, separators=(",", ":"))
        return hashlib.sha256(text.encode()).hexdigest()[:16]


def field_value(cfg: Any, key: str) -> Any:
    """The value of the dotted ``key`` (e.g. ``"sensor.rs"``) of ``cfg``."""
    for part in key.split("."):
        cfg = getattr(cfg, part)
    return cfg


def first_key_set(overrides: dict, keys) -> str | None:
    """The first of the dotted ``keys`` that the nested ``overrides`` (a --config file's) set, or None."""
    for key in keys:
        section, _, name = key.rpartition(".")
        table = overrides.get(section, {}) if section else overrides
        if isinstance(table, dict) and name in table:
            return key
    return None


def _dotted(table: dict, prefix: str = "") -> dict[str, Any]:
    out: dict[str, Any] = {}
    for key, value in table.items():
        if isinstance(value, dict):
            out.update(_dotted(value, f"{prefix}{key}."))
        else:
            out[f"{prefix}{key}"] = value
    return out


def _nested(dotted: dict[str, Any]) -> dict:
    out: dict = {}
    for key, value in dotted.items():
        *parents, last = key.split(".")
        table = out
        for part in parents:
            table = table.setdefault(part, {})
        table[last] = value
    return out


def preset_values(name: str) -> dict:
    """Every value any preset sets, as preset ``name`` has it (the defaults, ``SimConfig()``'s,
    where it sets none): so a preset gives the same algorithm whatever config it is applied to
    (``--preset swarmsim`` on a scenario built with the paper preset restores the defaults)."""
    if not isinstance(name, str) or name not in PRESETS:  # a TOML list or table is no name (and unhashable)
        raise ConfigError(f"preset must be one of {', '.join(PRESETS)} (got {short_repr(name)})", "preset")
    defaults = SimConfig()
    keys = sorted({key for table in PRESETS.values() for key in _dotted(table)})
    values = {key: field_value(defaults, key) for key in keys}
    values.update(_dotted(PRESETS[name]))
    return _nested(values)


def apply_preset(cfg: SimConfig, name: str) -> SimConfig:
    """``cfg`` with preset ``name``'s values (:func:`preset_values`) and ``preset = name`` recorded."""
    return dataclasses.replace(with_overrides(cfg, preset_values(name)), preset=name)


def with_overrides(cfg: Any, overrides: dict[str, Any], prefix: str = "") -> Any:
    """Return ``cfg`` with a nested dict of overrides applied (TOML sections = sub-configs).

    A top-level ``preset`` key applies that preset first (:func:`apply_preset`), then the
    other keys. Each value is type-checked against its declaration and converted (an integer
    for a float field, lists of pairs for points); ranges and cross-field rules are
    :meth:`SimConfig.validate`'s. Unknown keys raise ConfigError naming the key and the allowed
    names.
    """
    if not isinstance(overrides, dict):
        raise ConfigError(f"config section {prefix.rstrip('.') or '(top level)'} must be a table of values", prefix)
    if not prefix and isinstance(cfg, SimConfig) and "preset" in overrides:
        name = overrides["preset"]
        if not isinstance(name, str):
            raise ConfigError(f"preset must be one of {', '.join(PRESETS)} (got {short_repr(name)})", "preset")
        cfg = apply_preset(cfg, name)
        overrides = {k: v for k, v in overrides.items() if k != "preset"}
    changes: dict[str, Any] = {}
    declared = specs(type(cfg))
    for key, value in overrides.items():
        if key not in declared:
            where = f" in [{prefix.rstrip('.')}]" if prefix else ""
            raise ConfigError(f"unknown config key {key!r}{where}; allowed: {', '.join(sorted(declared))}", prefix + key)
        spec = declared[key]
        if not isinstance(spec, Spec):
            if not isinstance(value, dict):
                raise ConfigError(f"config section {prefix}{key} must be a table of values (got {short_repr(value)})", prefix + key)
            changes[key] = with_overrides(getattr(cfg, key), value, f"{prefix}{key}.")
        else:
            if isinstance(value, dict):
                raise ConfigError(f"config key {prefix}{key} is a value, not a table; allowed: {spec.allowed()}",
                                  prefix + key)
            changes[key] = coerce(dataclasses.replace(spec, key=prefix + key), value)
    return dataclasses.replace(cfg, **changes)


def from_dict(data: dict[str, Any]) -> SimConfig:
    """Rebuild a SimConfig from :meth:`SimConfig.to_dict` output (e.g. a summary's ``config``)."""
    return with_overrides(SimConfig(), data)


if __name__ == "__main__":  # python -m swarmsim.config: every key, its type, allowed values and default
    from swarmsim.schema import OneLineParser, describe

    from swarmsim.ui import signals

    def _listing() -> int:
        OneLineParser(prog="python -m swarmsim.config",
                      description="Every config key, its type, its allowed values and its default.").parse_args()
        print("\n".join(describe(SimConfig)))
        return 0

    raise SystemExit(signals.entry("python -m swarmsim.config", lambda: _listing))
