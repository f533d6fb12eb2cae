"""Testbed profiles: what a lab's tracker, radio and vehicles deliver to the controller (issue 16).

A profile is the world-side description of a testbed in the loop: how an overhead camera
tracker sees the cars (rate, latency, noise, dropped frames), how the radio carries
readings up and commands down (rate, latency, loss, one-way or two-way), which vehicle it
drives, and how long a car holds its last command before it stops on its own. The models
that apply it are in :mod:`swarmsim.testbed.channels`; the controller-side coping
(extrapolated poses, skipped readings, held commands) is in ``controllers.testbed``. Every
field is declared once (``swarmsim.schema.param``), like the rest of the config.

The lab modelled is the paper's own (the UCLA Applied Mathematics Laboratory Testbed,
AMLT): Hsieh et al., ACC 2006 (generation 1); Leung et al., ACC 2007 (generation 2);
Gonzalez et al. 2011 (generation 3, not modelled: it runs the controller on board).
Published: generation 1 cars have three discrete steering states and a single speed, no
on-board processing and a slow one-way radio link at 13 Hz; generation 2 has two-way
communication at 30 Hz, on-board processing and range sensing, and adds a tank-like
tracked platform; the motion planning runs off-board from overhead-camera tracking in
both. **Every other number below is chosen, not published**, and is a field, so a lab
that knows its own numbers sets them in ``[testbed]``.

Units: the simulation's. At the microcar scale (models/vehicles/microcar/README.md) one
length unit is 0.5 m and one time unit is 1 s, so a rate in "per time unit" is in Hz and
a latency in time units is in seconds.

Time is sampled at the control ticks (every ``control_dt`` = 0.05, 20 Hz, by default): a
rate above the control rate acts as the control rate, and a latency takes effect as the
nearest whole number of ticks (0.03 -> 1 tick, 0.02 -> 0 ticks). This module imports
nothing of the simulator, so ``swarmsim.config`` can hold a :class:`TestbedParams`.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

from swarmsim.schema import ConfigError, param, validate_fields

DUPLEX = ("two-way", "one-way")
_PROFILE = "the profile's value"


@dataclass(frozen=True)
class TestbedProfile:
    """Every number of a testbed, resolved (see :class:`TestbedParams` for each field's meaning)."""

    __test__ = False  # not a pytest test class, whatever its name

    tracker_rate: float
    tracker_latency: float
    tracker_pos_noise: float
    tracker_heading_noise: float
    tracker_drop: float
    tracker_miss: float
    tracker_velocity: bool
    radio_rate: float
    radio_latency: float
    radio_loss: float
    radio_duplex: str
    command_timeout: float
    stop_gain: float
    track_alpha: float
    track_beta: float
    extrapolate_max: float
    vehicle: str


#: The built-in profiles. ``ideal``: the simulator as it is (the identity: a run through it
#: gives the in-process run's numbers, bit for bit).
PROFILES: dict[str, TestbedProfile] = {
    "ideal": TestbedProfile(
        tracker_rate=0.0, tracker_latency=0.0, tracker_pos_noise=0.0, tracker_heading_noise=0.0,
        tracker_drop=0.0, tracker_miss=0.0, tracker_velocity=True,
        radio_rate=0.0, radio_latency=0.0, radio_loss=0.0, radio_duplex="two-way",
        command_timeout=0.25, stop_gain=4.0, track_alpha=1.0, track_beta=1.0, extrapolate_max=0.5,
        vehicle=""),
    # Generation 1 (2005-06): toy RC cars, three steering states, one speed, no processor; the
    # tracker's computer computes the readings ("virtual sensors") and the one-way 13 Hz radio
    # (published) carries commands only.
    "amlt-gen1": TestbedProfile(
        tracker_rate=30.0, tracker_latency=0.05, tracker_pos_noise=0.01, tracker_heading_noise=0.05,
        tracker_drop=0.02, tracker_miss=0.01, tracker_velocity=False,
        radio_rate=13.0, radio_latency=0.03, radio_loss=0.05, radio_duplex="one-way",
        command_timeout=0.5, stop_gain=4.0, track_alpha=0.5, track_beta=0.25, extrapolate_max=0.5,
        vehicle="microcar_gen1"),
    # Generation 2 (2006-07): on-board processing and range sensing, two-way 30 Hz radio
    # (published); the tank-like tracked platform, which steers like the differential-drive
    # microcar; the readings come up the radio from the cars' own sensors.
    "amlt-gen2": TestbedProfile(
        tracker_rate=30.0, tracker_latency=0.05, tracker_pos_noise=0.01, tracker_heading_noise=0.05,
        tracker_drop=0.02, tracker_miss=0.01, tracker_velocity=False,
        radio_rate=30.0, radio_latency=0.02, radio_loss=0.02, radio_duplex="two-way",
        command_timeout=0.3, stop_gain=4.0, track_alpha=0.5, track_beta=0.25, extrapolate_max=0.5,
        vehicle="microcar"),
}


@dataclass(frozen=True)
class TestbedParams:
    """The ``[testbed]`` config table: a built-in profile and any of its numbers overridden.

    None (every field's default) takes the profile's value; at the defaults (profile
    ``ideal``, no override) a run has no testbed at all and is the in-process run.

    profile: ``ideal``, ``amlt-gen1`` or ``amlt-gen2`` (:data:`PROFILES`).
    tracker_rate: frames per time unit of the overhead tracker; 0 = one at every control tick.
        Chosen for both generations: 30 (a video camera's frame rate; acts as 20 at the
        default control rate).
    tracker_latency: capture to delivery, time units. Chosen: 0.05 (grab, blob search, send).
    tracker_pos_noise: per-axis Gaussian sigma of a tracked position, length units. Chosen:
        0.01 (5 mm at 0.5 m per unit: a pixel or two of an overhead camera over a few metres).
    tracker_heading_noise: sigma of a tracked heading, radians. Chosen: 0.05 (3 degrees).
    tracker_drop: probability that a whole frame is lost. Chosen: 0.02.
    tracker_miss: probability that one car is not found in a frame that arrives. Chosen: 0.01.
    tracker_velocity: the tracker also delivers velocities (only the ideal one, the
        simulator's own); otherwise the controller estimates them from the positions.
    radio_rate: packets per time unit on each link (13 for generation 1, 30 for 2: published);
        0 = one at every control tick.
    radio_latency: send to receipt, time units. Chosen: 0.03 (gen 1), 0.02 (gen 2).
    radio_loss: probability that one car's packet is lost, each direction. Chosen: 0.05, 0.02.
    radio_duplex: ``two-way`` (readings come up the radio from the cars' sensors) or
        ``one-way`` (commands only; the readings are computed by the tracking computer and
        come with the frames, so a dropped frame or a missed car loses its reading too).
    command_timeout: a car whose newest command is older than this stops on its own (a
        generation-1 car has no processor: its transmitter bridge stops relaying old commands
        and sends stop). Chosen: 0.25 (ideal), 0.5 (gen 1: 6.5 radio periods), 0.3 (gen 2: 9).
    stop_gain: the safe stop of a force-commanded vehicle, a brake force -stop_gain * v from
        its own odometry (4, the halt brake of the locating phase); a discrete car's stop is
        throttle off (its drive servo brakes it).
    track_alpha, track_beta: the controller's alpha-beta tracker of each car's position and
        heading (1, 1 with measured velocities, which are then used as they are). Chosen: 0.5,
        0.25 (a steady-state filter that halves the position noise and follows a turn within
        a few frames).
    extrapolate_max: a pose is extrapolated along its estimated velocity for at most this
        long past its last frame, then held. Chosen: 0.5.
    vehicle: the vehicle the profile drives (``--testbed`` selects it unless ``--vehicle`` is
        given; in a TOML file set ``vehicle`` beside ``[testbed]``). "" = any.
    """

    __test__ = False

    profile: str = param("ideal", choices=tuple(PROFILES))
    tracker_rate: float | None = param(None, ge=0.0, le=1e4, unit="per time unit; 0: every control tick",
                                       unset=_PROFILE)
    tracker_latency: float | None = param(None, ge=0.0, le=1e3, unit="time units", unset=_PROFILE)
    tracker_pos_noise: float | None = param(None, ge=0.0, le=1e3, unit="length units", unset=_PROFILE)
    tracker_heading_noise: float | None = param(None, ge=0.0, le=10.0, unit="radians", unset=_PROFILE)
    tracker_drop: float | None = param(None, ge=0.0, lt=1.0, unset=_PROFILE)
    tracker_miss: float | None = param(None, ge=0.0, lt=1.0, unset=_PROFILE)
    tracker_velocity: bool | None = param(None, unset=_PROFILE)
    radio_rate: float | None = param(None, ge=0.0, le=1e4, unit="per time unit; 0: every control tick",
                                     unset=_PROFILE)
    radio_latency: float | None = param(None, ge=0.0, le=1e3, unit="time units", unset=_PROFILE)
    radio_loss: float | None = param(None, ge=0.0, lt=1.0, unset=_PROFILE)
    radio_duplex: str | None = param(None, choices=DUPLEX, unset=_PROFILE)
    command_timeout: float | None = param(None, gt=0.0, le=1e3, unit="time units", unset=_PROFILE)
    stop_gain: float | None = param(None, gt=0.0, le=1e4, unset=_PROFILE)
    track_alpha: float | None = param(None, gt=0.0, le=1.0, unset=_PROFILE)
    track_beta: float | None = param(None, ge=0.0, le=2.0, unset=_PROFILE)
    extrapolate_max: float | None = param(None, ge=0.0, le=1e3, unit="time units", unset=_PROFILE)
    vehicle: str | None = param(None, text="a vehicle name, or \"\" for any", unset=_PROFILE)

    @property
    def active(self) -> bool:
        """False at the defaults: no testbed in the loop (the simulator as it always was)."""
        return self != TestbedParams()

    def resolved(self) -> TestbedProfile:
        """The profile's numbers with this table's overrides (validated)."""
        self.validate()
        base = PROFILES[self.profile]
        changes = {f.name: getattr(self, f.name) for f in dataclasses.fields(TestbedProfile)
                   if getattr(self, f.name) is not None}
        return dataclasses.replace(base, **changes)

    def validate(self) -> None:
        """Raise :class:`~swarmsim.schema.ConfigError` naming the first field off its declaration."""
        validate_fields(self, "testbed.")


#: A ``[testbed]`` value outside its declaration (one line): the schema's error.
TestbedConfigError = ConfigError
