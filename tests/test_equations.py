"""Tests that fail when one of the paper's equations is wrong in the code.

Each test states the defect it catches; where the defect is not obvious from the assertion,
a planted-defect test runs the same check on a deliberately broken variant and asserts that
the check fails there (so the check cannot pass whatever the code does).

- Eq. 20: after a registration the corrected reading near the target is noise, and no second
  locating phase starts there (duplicate guard off, so only Eq. 20 can prevent it).
- Eq. 17-18: dE/dt of a halted swarm equals -beta sum |v|^4 at every step, to the
  integrator's stated error.
- Section 2.1: the Kalman Q and R from the simulator's actual step and noise.
- Section 5 and Eq. 1: sigma from the PSNR and g(r) of both profiles against written numbers.
- Section 3.3, Eq. 14-16: after consensus alpha = C_o = 0, and the centre converges to a fixed
  estimate at the rate the equations give.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from controllers.controller import SwarmController
from controllers.signal_model import CUT_GAUSSIAN, PROFILES, TAPERED_GAUSSIAN, noise_sigma_from_psnr, signal
from controllers.state import LOCATING
from controllers.swarming import locating_energy, pair_count, pair_potential, swarm_forces
from swarmsim.config import LocatingParams, SensorParams, SimConfig, StartParams, SwarmParams
from swarmsim.loop.simulation import Simulation, filter_params, signal_profile
from swarmsim.config import with_overrides
from swarmsim.presets import PRESETS


# --------------------------------------------------------------------------
# Eq. 20: a registered target's signal is subtracted from later readings
# --------------------------------------------------------------------------
EQ20_TARGET = (5.0, 5.0)
#: One swarm of 8 starting on one target, the duplicate guard and the refinement of registrations
#: off: after its first registration only Eq. 20 keeps the swarm from detecting the same target again.
EQ20_CFG = SimConfig(arena_size=10.0, n_agents=8, n_swarms=1, n_targets=1, duration=12.0,
                     locating=dataclasses.replace(LocatingParams(), duplicate_radius=0.0, refine=False,
                                                  multi_target=False),
                     start=StartParams(centres=(EQ20_TARGET,), targets=(EQ20_TARGET,)))


class _UndoEq20:
    """A planted defect: the controller gets the readings with Eq. 20's subtraction undone (the
    registered targets' model signal added back before the compiled step subtracts it), i.e. the
    controller of a code without Eq. 20."""

    def __init__(self, controller: SwarmController, cfg: SimConfig):
        self.controller = controller
        s = cfg.sensor
        self.g = (s.peak, s.width, s.rs, signal_profile(cfg))

    def compute_action(self, t, positions, velocities, readings, valid=None):
        registered = self.controller.registered
        readings = np.array(readings, dtype=float)
        if len(registered):
            d = np.linalg.norm(positions[:, None, :] - registered[None, :, :], axis=2)
            readings += signal(d, *self.g).sum(axis=1)
        return self.controller.compute_action(t, positions, velocities, readings, valid)

    def __getattr__(self, name):
        return getattr(self.controller, name)


def _after_first_registration(eq20: bool, seed: int = 0) -> dict:
    """Run EQ20_CFG (no early end) and report what followed the first registration."""
    sim = Simulation(EQ20_CFG, seed)
    if not eq20:
        sim.controller = _UndoEq20(sim.own_controller, EQ20_CFG)
    st = sim.own_controller.state
    log = []
    result = sim.run(on_step=lambda s, rec: log.append((rec.time, int(st.phase[0]), st.corrected.copy(),
                                                        rec.positions.copy())), early_end=False)
    regs = sim.own_controller.registrations
    assert regs, "the swarm must locate the target it starts on"
    first = regs[0]
    y = np.array(EQ20_TARGET)
    rs = EQ20_CFG.sensor.rs
    after = [entry for entry in log if entry[0] > first.time + 1e-9]
    # Corrected readings (Eq. 20's output, before the Kalman filter) of agents within r_s of the target.
    near = np.concatenate([c[np.linalg.norm(p - y, axis=1) < rs] for _, _, c, p in after])
    # Locating phases that start after the registration with the swarm's centre within 2 r_s of the target.
    restarts = [t for (_, ph0, _, _), (t, ph, _, p) in zip(after, after[1:])
                if ph0 == 0 and ph == LOCATING and np.linalg.norm(p.mean(axis=0) - y) < 2 * rs]
    error = math.hypot(first.x - y[0], first.y - y[1])
    sigma = sim.sensor.sigma
    # The residual g(|x - y|) - g(|x - y_hat|) is at most max|g'| * |y - y_hat| in size; the
    # noise's mean over n independent readings lies within 4 sigma / sqrt(n) (p ~ 6e-5).
    max_slope = EQ20_CFG.sensor.peak * math.exp(-0.5) / EQ20_CFG.sensor.width
    bound = max_slope * error + 4.0 * sigma / math.sqrt(len(near))
    return {"mean": float(near.mean()), "std": float(near.std()), "n": len(near), "bound": bound, "sigma": sigma,
            "restarts": restarts, "registrations": len(regs), "duplicates": result.metrics.duplicates}


def _eq20_holds(r: dict) -> bool:
    return abs(r["mean"]) <= r["bound"] and not r["restarts"] and r["registrations"] == 1 and r["duplicates"] == 0


def test_after_a_registration_the_corrected_reading_near_the_target_is_noise():
    """Eq. 20 on, duplicate guard off: the readings the controller filters near the registered
    target have mean 0 (within the residual of the estimate's error plus 4 sigma/sqrt(n)) and the
    noise's spread, no second locating phase starts there, and the run has one registration
    and no duplicate. Catches Eq. 20 deleted, a wrong sign, or a wrong g subtracted."""
    r = _after_first_registration(eq20=True)
    assert r["n"] >= 50
    assert abs(r["mean"]) <= r["bound"], r
    assert r["std"] == pytest.approx(r["sigma"], rel=0.25)
    assert not r["restarts"], r
    assert _eq20_holds(r)


def test_planted_defect_without_eq20_the_target_is_detected_again():
    """The same check on the controller of a code without Eq. 20 fails: the readings near the
    target keep the target's signal (mean ~0.45) and the swarm locates it again and again. So
    the check above, unlike tests/test_search_e2e.py's, cannot pass with Eq. 20 deleted."""
    r = _after_first_registration(eq20=False)
    assert abs(r["mean"]) > r["bound"] and r["mean"] > 0.2
    assert r["restarts"] and r["registrations"] > 1 and r["duplicates"] >= 1
    assert not _eq20_holds(r)


# --------------------------------------------------------------------------
# Eq. 17-18: the energy of a halted swarm decays at -beta sum |v|^4
# --------------------------------------------------------------------------
def _energy_rate_errors(h: float, alpha: float = 0.0, energy=None, duration: float = 3.0):
    """Integrate a locating swarm (alpha = C_o = 0, Eq. 15-16, the compiled force law, unit mass)
    with RK4 at step h; return (max_k |(E_{k+1} - E_k)/h - trapezoid of -beta sum|v|^4|, the
    tolerance, max |P|).

    (E_{k+1} - E_k)/h is the mean of dE/dt over the step; if dE/dt = P = -beta sum |v|^4
    exactly, it differs from the trapezoid (P_k + P_{k+1})/2 by h^2/12 |P''| at most (the
    trapezoid rule's error), plus RK4's O(h^4): the tolerance is twice h^2/12 max|P''|, with
    P'' from the second differences of P.
    """
    p = SwarmParams()
    n = 8
    rng = np.random.default_rng(3)
    y = np.array([10.0, 10.0])
    x, v = y + rng.uniform(-1.5, 1.5, (n, 2)), rng.normal(0.0, 0.5, (n, 2))
    starts, working, out = np.array([0, n]), np.ones(n, dtype=bool), np.zeros((n, 2))
    one, zero = np.ones(1), np.zeros(1)

    def accel(x, v):
        swarm_forces(x, v, starts, working, alpha * one, zero, p.C_c * one, y[None, :], np.zeros((1, 2)), zero, zero,
                     p.beta, p.C_r, p.l_r, p.C_a, p.l_a, 0.0, out, np.empty(pair_count(starts)))
        return out.copy()

    if energy is None:
        energy = lambda x, v: locating_energy(x, v, 1.0, y, p.C_c, p.C_r, p.l_r, p.C_a, p.l_a)  # noqa: E731
    power = lambda v: -p.beta * float(np.sum(np.einsum("ij,ij->i", v, v) ** 2))  # noqa: E731
    E, P = [energy(x, v)], [power(v)]
    for _ in range(int(round(duration / h))):
        k1x, k1v = v, accel(x, v)
        k2x, k2v = v + 0.5 * h * k1v, accel(x + 0.5 * h * k1x, v + 0.5 * h * k1v)
        k3x, k3v = v + 0.5 * h * k2v, accel(x + 0.5 * h * k2x, v + 0.5 * h * k2v)
        k4x, k4v = v + h * k3v, accel(x + h * k3x, v + h * k3v)
        x = x + h / 6.0 * (k1x + 2 * k2x + 2 * k3x + k4x)
        v = v + h / 6.0 * (k1v + 2 * k2v + 2 * k3v + k4v)
        E.append(energy(x, v))
        P.append(power(v))
    E, P = np.array(E), np.array(P)
    err = np.abs(np.diff(E) / h - 0.5 * (P[1:] + P[:-1])).max()
    tol = 2.0 * h * h / 12.0 * (np.abs(np.diff(P, 2)).max() / (h * h)) + 1e-9
    return err, tol, np.abs(P).max()


def test_energy_rate_is_minus_beta_sum_v4_at_every_step():
    """Eq. 18 at every step, to the stated tolerance, at two step sizes (the error falls as h^2,
    the trapezoid's order). Catches a force law that is not -grad of Eq. 17's potential (a wrong
    pair force or target pull), a drag other than -beta|v|^2 v, and an E of Eq. 17 with the pair
    potential counted twice."""
    errors = []
    for h in (4e-3, 2e-3):
        err, tol, scale = _energy_rate_errors(h)
        assert err <= tol, (h, err, tol)
        assert tol < 1e-3 * scale  # the test has teeth: the tolerance is tiny against the dissipation
        errors.append(err)
    assert errors[1] < 0.35 * errors[0]  # second order


def test_planted_defects_break_the_energy_rate():
    """Self-propulsion left on in the locating phase (alpha = 1), and E with every pair counted
    twice: both fail the check of the test above by orders of magnitude."""
    h = 2e-3
    err, tol, _ = _energy_rate_errors(h, alpha=1.0)
    assert err > 100 * tol
    p, y = SwarmParams(), np.array([10.0, 10.0])

    def doubled(x, v):
        d = np.linalg.norm(x[:, None, :] - x[None, :, :], axis=2)
        upper = np.triu_indices(len(x), 1)
        return (locating_energy(x, v, 1.0, y, p.C_c, p.C_r, p.l_r, p.C_a, p.l_a)
                + float(np.sum(pair_potential(d[upper], p.C_r, p.l_r, p.C_a, p.l_a))))

    err, tol, _ = _energy_rate_errors(h, energy=doubled)
    assert err > 100 * tol


# --------------------------------------------------------------------------
# Section 2.1: Q and R from the simulator's actual step and noise
# --------------------------------------------------------------------------
@pytest.mark.parametrize("profile", sorted(PROFILES))
def test_kalman_q_and_r_come_from_the_simulators_step_and_noise(profile):
    """Q = (max|g'| x cruise speed x control step)^2 and R = sigma^2 (Section 2.1), with the
    control step read off a Simulation (the time one Simulation.step advances, and the world's
    MuJoCo timestep x the interval), sigma the world's noise (the spread of reading - true
    signal it produces, and its sensor's sigma), max|g'| from finite differences of g and the
    speed cross-checked against the swarm's measured speed. Catches a Q from a fixed step length
    (0.05) or the physics timestep, a Q of max|g'| x step (not squared), R = sigma, and a profile
    ignored."""
    cfg = SimConfig(arena_size=20.0, n_agents=8, n_swarms=1, n_targets=0, duration=30.0, timestep=0.02,
                    control_interval=3, sensor=dataclasses.replace(SensorParams(), psnr_db=12.0, profile=profile))
    # The paper's searching phase (no wall-following legs or virtual wall slowing the swarm by the walls),
    # so that the swarm flies at its cruise speed, which the speed check below measures.
    cfg = with_overrides(cfg, {"search": PRESETS["paper"]["search"], "swarm": PRESETS["paper"]["swarm"]})
    sim = Simulation(cfg, 1)
    t0 = sim.time
    sim.step()
    control_dt = sim.time - t0
    assert control_dt == pytest.approx(sim.world.model.opt.timestep * cfg.control_interval, rel=1e-12)
    assert control_dt == pytest.approx(0.06, rel=1e-12)
    noise, speeds = [], []
    for _ in range(400):
        sim.step()
        noise.append(sim.sensor.readings - sim.sensor.true_signal)
        if sim.time > 5.0:
            speeds.append(np.linalg.norm(sim.velocities, axis=1).mean())
    noise = np.concatenate(noise)
    sigma = sim.sensor.sigma
    assert sigma == pytest.approx(0.251188643150958, rel=1e-12)  # 10^(-12/20)
    assert noise.std() == pytest.approx(sigma, abs=4 * sigma / math.sqrt(2 * len(noise)))
    speed = math.sqrt(cfg.swarm.alpha / cfg.swarm.beta)
    assert np.mean(speeds) == pytest.approx(speed, rel=0.05)  # the cruise speed is the speed it searches at
    r = np.linspace(0.0, cfg.sensor.rs, 200001)[:-1]  # inside r_s (the cut profile jumps at r_s)
    g = signal(r, cfg.sensor.peak, cfg.sensor.width, cfg.sensor.rs, PROFILES[profile])
    slope = float(np.max(np.abs(np.diff(g) / np.diff(r))))
    fp = filter_params(cfg)
    assert fp.Q == pytest.approx((slope * speed * control_dt) ** 2, rel=1e-4)
    assert fp.R == pytest.approx(sigma ** 2, rel=1e-12)


# --------------------------------------------------------------------------
# Section 5, Eq. 1: sigma from the PSNR, and g(r)
# --------------------------------------------------------------------------
def test_sigma_from_the_psnr():
    """PSNR = 20 log10(peak / sigma). Catches 10 log10 (sigma 0.0891) and sigma^2 for sigma."""
    assert noise_sigma_from_psnr(1.0, 10.5) == pytest.approx(0.29853826189179596, rel=1e-12)
    assert noise_sigma_from_psnr(2.0, 10.5) == pytest.approx(0.5970765237835919, rel=1e-12)
    assert SimConfig().sensor.sigma == pytest.approx(0.29853826189179596, rel=1e-12)


# (peak, width, r_s): the project's (1, 0.5, 1) and the scaling experiment's shape (2, 1.5, 3).
SHAPES = [(1.0, 0.5, 1.0), (2.0, 1.5, 3.0)]
#: g(0), g(r_s/2), g just inside r_s, as fractions of the peak (r_s = 2 w in both shapes).
VALUES = {CUT_GAUSSIAN: (1.0, 0.6065306597126334, 0.1353352832366127),
          TAPERED_GAUSSIAN: (1.0, 0.4515068902447803, 0.0)}


@pytest.mark.parametrize("profile", [CUT_GAUSSIAN, TAPERED_GAUSSIAN])
@pytest.mark.parametrize("shape", SHAPES)
def test_signal_values_at_0_half_rs_and_rs(profile, shape):
    """CUT_GAUSSIAN: peak exp(-r^2 / 2 w^2), e^-1/2 at r_s/2 = w, e^-2 just inside r_s, 0 from
    r_s on. TAPERED_GAUSSIAN: peak (E - E_s (1 + (r_s^2 - r^2)/2w^2)) / (1 - 3 E_s) with
    E_s = e^-2: 0.4515 of the peak at r_s/2, 0 at r_s. Catches a width w^2 for 2 w^2, a cut at
    r <= r_s kept, and a tapered profile not renormalised to its peak."""
    peak, width, rs = shape
    g0, ghalf, gedge = VALUES[profile]
    g = lambda r: float(signal(r, peak, width, rs, profile))  # noqa: E731
    assert g(0.0) == pytest.approx(peak * g0, rel=1e-12)
    assert g(rs / 2) == pytest.approx(peak * ghalf, rel=1e-12)
    assert g(rs) == 0.0 and g(1.5 * rs) == 0.0
    assert g(rs * (1 - 1e-12)) == pytest.approx(peak * gedge, abs=1e-9)


@pytest.mark.parametrize("shape", SHAPES)
def test_tapered_profile_reaches_zero_at_rs_with_zero_slope(shape):
    """The one-sided difference quotient (g(r_s) - g(r_s - h))/h goes to 0 like h (g ~ (r_s - r)^2),
    while the cut Gaussian's grows like 1/h (its jump). Catches a taper that only reaches 0
    (slope left: quotient constant in h) or is not zero at r_s."""
    peak, width, rs = shape
    tapered = lambda r: float(signal(r, peak, width, rs, TAPERED_GAUSSIAN))  # noqa: E731
    cut = lambda r: float(signal(r, peak, width, rs, CUT_GAUSSIAN))  # noqa: E731
    q = {h: (tapered(rs) - tapered(rs - h)) / h for h in (1e-3 * rs, 1e-4 * rs)}
    assert abs(q[1e-3 * rs]) < 1e-2 * peak / width
    assert abs(q[1e-4 * rs]) < 0.15 * abs(q[1e-3 * rs])  # O(h): zero slope at r_s
    assert (cut(rs) - cut(rs - 1e-4 * rs)) / (1e-4 * rs) < -1e2 * peak / width  # the cut profile jumps
    # and it is decreasing inside
    r = np.linspace(0.0, rs, 1001)
    assert np.all(np.diff(signal(r, peak, width, rs, TAPERED_GAUSSIAN)) <= 0)


# --------------------------------------------------------------------------
# Section 3.3, Eq. 14-16: the locating phase pulls the centre onto a fixed estimate
# --------------------------------------------------------------------------
def _locating_run(tamper=None, duration: float = 30.0, dt: float = 0.002) -> dict:
    """The controller alone, on a swarm of 8 whose agents it does not move itself: we integrate
    x' = v, v' = F (unit mass, semi-implicit Euler at dt) with its forces.

    The swarm starts at rest in the equilibrium shape of Eq. 16's pair and target potentials
    (relaxed beforehand around its own centre), and its two easternmost agents at b = 1 reading
    1.0, the others 0. The first control step's consensus (2 of 8 = p) starts the locating phase
    with the stand-in estimate (the mean of the sensing agents, off the centre); no solution of
    Eq. 19, no registration, no loss, no timeout is allowed, so the estimate y stays fixed.
    ``tamper(state)`` after that first step plants a defect.

    With the pair forces summing to zero, the centre obeys c'' = -beta <|v|^2 v> - C_c (c - y)
    (- the halt brake b c' for halt_time); from an equilibrium shape at rest every agent moves
    with the centre, so this is exact with <|v|^2 v> = |c'|^2 c'. For small velocities it is an
    oscillator of angular frequency sqrt(C_c) whose amplitude A decays by the cubic drag:
    averaging dE/dt = -beta |c'|^4 over a period, A(t) = A_0 / sqrt(1 + (3/4) beta C_c A_0^2 (t - t_0)).
    """
    cfg = SimConfig(arena_size=20.0, n_agents=8, n_swarms=1, n_targets=1,
                    search=dataclasses.replace(SimConfig().search, policy="roam"),
                    locating=dataclasses.replace(LocatingParams(), estimate_interval=1e9, min_samples=1_000_000,
                                                 lost_timeout=1e9, max_duration=1e9))
    sw, n = cfg.swarm, 8
    rng = np.random.default_rng(0)
    x, v = np.array([10.0, 10.0]) + rng.uniform(-1.0, 1.0, (n, 2)), np.zeros((n, 2))
    starts, working, force, one = np.array([0, n]), np.ones(n, dtype=bool), np.zeros((n, 2)), np.ones(1)
    for _ in range(20000):  # relax: Eq. 16 around the swarm's own centre, with a damping brake
        swarm_forces(x, v, starts, working, np.zeros(1), np.zeros(1), sw.C_c * one, x.mean(axis=0)[None, :],
                     np.zeros((1, 2)), np.zeros(1), 2.0 * one, sw.beta, sw.C_r, sw.l_r, sw.C_a, sw.l_a, 0.0, force,
                     np.empty(pair_count(starts)))
        v += 0.01 * force
        x += 0.01 * v
    x += np.array([10.0, 10.0]) - x.mean(axis=0)
    v[:] = 0.0
    ctl = SwarmController(np.zeros(n, dtype=np.int64), np.array([[0.0, 0.0, 20.0, 20.0]]), sw, cfg.search,
                          cfg.locating, filter_params(cfg), cfg.sensor.peak, cfg.sensor.width, cfg.sensor.rs,
                          np.random.default_rng(1), signal_profile(cfg))
    ctl.reset(0.0)
    sensing = np.argsort(x[:, 0])[-2:]
    ctl.state.status_b[sensing] = 1
    readings = np.zeros(n)
    readings[sensing] = 1.0
    st = ctl.state
    centres, first = [], {}
    for k in range(int(round(duration / dt))):
        f = ctl.compute_action(k * dt, x, v, readings)
        if k == 0:
            first = {"phase": int(st.phase[0]), "alpha": float(st.alpha[0]), "C_o": float(st.C_o[0]),
                     "C_c": float(st.C_c[0]), "brake": float(st.brake_gain[0]), "y": st.estimate[0].copy()}
            if tamper is not None:
                tamper(st)
                f = ctl.compute_action(0.0, x, v, readings)  # the first step again, tampered
        v += dt * f
        x += dt * v
        centres.append(x.mean(axis=0))
    y = first["y"]
    # The reduced centre equation, same integrator and step.
    c, cv, reduced = np.array([10.0, 10.0]), np.zeros(2), []
    for k in range(int(round(duration / dt))):
        brake = sw.halt_gain if k * dt < sw.halt_time - 1e-12 else 0.0
        a = -sw.beta * float(cv @ cv) * cv - sw.C_c * (c - y) - brake * cv
        cv = cv + dt * a
        c = c + dt * cv
        reduced.append(c.copy())
    t = dt * np.arange(1, len(centres) + 1)
    d = np.linalg.norm(np.array(centres) - y, axis=1)
    peaks = [i for i in range(1, len(d) - 1) if d[i] >= d[i - 1] and d[i] > d[i + 1] and t[i] > sw.halt_time]
    i0 = int(round(sw.halt_time / dt)) - 1  # the end of the halt
    speed0 = np.linalg.norm(np.array(centres[i0 + 1]) - np.array(centres[i0])) / dt
    A0 = math.hypot(d[i0], speed0 / math.sqrt(sw.C_c))
    envelope = A0 / np.sqrt(1.0 + 0.75 * sw.beta * sw.C_c * A0 ** 2 * (t - t[i0]))
    return {"first": first, "final_state": {"estimate": st.estimate[0].copy(), "phase": int(st.phase[0]),
                                            "registered": int(st.n_registered[0])},
            "cfg": cfg, "offset": float(np.linalg.norm(np.array([10.0, 10.0]) - y)),
            "reduced_error": float(np.abs(np.array(centres) - np.array(reduced)).max()),
            "peak_times": t[peaks], "peak_values": d[peaks], "envelope": envelope[peaks], "A0": A0}


def _locating_checks(r: dict) -> dict:
    sw = r["cfg"].swarm
    gaps = np.diff(r["peak_times"])
    return {"rigid": r["reduced_error"] <= 1e-6 * r["offset"],
            "period": len(gaps) >= 6 and bool(np.all(np.abs(gaps - math.pi / math.sqrt(sw.C_c)) < 0.02 * math.pi)),
            "envelope": bool(np.all(np.abs(r["peak_values"] / r["envelope"] - 1.0) < 0.03)),
            "converges": bool(r["peak_values"][-1] < 0.6 * r["peak_values"][0])}


def test_after_consensus_alpha_and_c_o_are_zero_and_the_centre_converges_at_eq_14_16s_rate():
    """Catches alpha or C_o left on, C_c not switched on or of the wrong strength, a pull toward
    anything but the estimate, pair forces that do not cancel over the swarm, and a drag other
    than -beta |v|^2 v (each breaks the rigid centre equation, the period pi / sqrt(C_c) between
    turning points, or the amplitude's A_0 / sqrt(1 + 3/4 beta C_c A_0^2 t) envelope)."""
    r = _locating_run()
    sw = r["cfg"].swarm
    first = r["first"]
    assert first["phase"] == LOCATING
    assert (first["alpha"], first["C_o"]) == (0.0, 0.0)
    assert (first["C_c"], first["brake"]) == (sw.C_c, sw.halt_gain)
    final = r["final_state"]
    assert final["phase"] == LOCATING and final["registered"] == 0
    np.testing.assert_array_equal(final["estimate"], first["y"])  # the estimate stayed put
    assert r["offset"] > 0.3  # the stand-in estimate is off the centre: there is something to converge
    checks = _locating_checks(r)
    assert checks == {"rigid": True, "period": True, "envelope": True, "converges": True}, (checks, r)


def test_planted_defects_break_the_locating_checks():
    """Self-propulsion left on (alpha = 0.05), and C_c halved: the checks above fail."""
    def alpha_on(st):
        st.alpha[0] = 0.05

    def weak_pull(st):
        st.C_c[0] = 0.5

    c = _locating_checks(_locating_run(alpha_on))
    assert not (c["rigid"] and c["envelope"]), c
    c = _locating_checks(_locating_run(weak_pull))
    assert not c["rigid"] and not c["period"], c
