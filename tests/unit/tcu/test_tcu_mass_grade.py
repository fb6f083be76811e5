"""The mass and grade estimator (tcu.mass_grade) on closed-form data.

The data are the estimator's own model solved the other way round: the vehicle speed
is prescribed in closed form (a mean acceleration plus tip-ins and tip-outs as
sines), the traction force that gives it follows from the longitudinal equation with
the true mass and grade. Noise is added to the force, the speed is quantized as the
bus carries it (LMC_STAT 0.01 km/h), so the estimate is only as good as the filter
and the RLS make it.
"""

from __future__ import annotations

import math
import random
from dataclasses import dataclass

import pytest

from dbc.enums import ClutchState, MassEstimateState
from tcu.imsr.torque_mpc import torque_rate_nm_s
from tcu.imsr_params import TorqueMpcCalibration
from tcu.mass_grade import (
    LongitudinalSample,
    MassGradeCalibration,
    MassGradeEstimate,
    MassGradeEstimator,
    estimate_state,
    jerk_bound_mass_kg,
    longitudinal_sample,
)
from tcu.params import RAD_S_PER_RPM, TcuParams
from tcu.signals import TcuInputs

P = TcuParams()
VEH = P.plant.vehicle
GB = P.plant.gearbox
ROT_4TH = (VEH.output_inertia_kg_m2 + (GB.input_inertia_kg_m2 + P.plant.engine.inertia_kg_m2)
           * GB.ratio(4) ** 2) * GB.final_drive_ratio**2 / GB.wheel_radius_m**2
WHEELS = VEH.wheel_inertia_kg_m2 / GB.wheel_radius_m**2


@dataclass(frozen=True)
class Drive:
    """Closed-form speed: v0 + a_mean t + sum of sines (tip-in/tip-out)."""

    mass_kg: float
    grade_deg: float
    v0_m_s: float = 11.0
    a_mean_m_s2: float = 0.02
    #: (amplitude of the acceleration m/s^2, period s) of each sine
    waves: tuple[tuple[float, float], ...] = ((0.3, 6.0), (0.1, 2.3))

    def speed(self, t: float) -> float:
        v = self.v0_m_s + self.a_mean_m_s2 * t
        for amp, period in self.waves:
            w = 2.0 * math.pi / period
            v += amp / w * (1.0 - math.cos(w * t))
        return v

    def accel(self, t: float) -> float:
        a = self.a_mean_m_s2
        for amp, period in self.waves:
            a += amp * math.sin(2.0 * math.pi / period * t)
        return a

    def force_n(self, t: float) -> float:
        """Traction force the model needs: (m + m_wheels + m_rot) a + c + aero."""
        al = math.radians(self.grade_deg)
        c = self.mass_kg * VEH.gravity_m_s2 * (VEH.rolling_resistance * math.cos(al)
                                               + math.sin(al))
        return ((self.mass_kg + WHEELS + ROT_4TH) * self.accel(t) + c
                + VEH.aero_drag_n(self.speed(t)))


def quantized_kmh(v_m_s: float) -> float:
    return round(v_m_s * 3.6 / 0.01) * 0.01 / 3.6


def drive(est: MassGradeEstimator, d: Drive, t0_ms: int, t1_ms: int, noise_n: float,
          seed: int = 1, segment: tuple[int, int] = (4, int(ClutchState.LOCKED))
          ) -> list[tuple[int, MassGradeEstimate]]:
    """Feed 1 ms samples from t0 to t1; the estimate every 100 ms."""
    rng = random.Random(seed)
    out = []
    for k in range(t0_ms, t1_ms):
        t = k * 1e-3
        v = quantized_kmh(d.speed(t))
        sample = LongitudinalSample(d.force_n(t) + rng.gauss(0.0, noise_n), v, v, ROT_4TH,
                                    segment)
        e = est.update(k, sample)
        if k % 100 == 0:
            out.append((k, e))
    return out


def estimator() -> MassGradeEstimator:
    return MassGradeEstimator(VEH, GB.wheel_radius_m)


@pytest.mark.parametrize(("mass", "grade"), [(9_200.0, 5.0), (25_000.0, 5.0),
                                             (40_000.0, -3.0), (15_000.0, 0.0)])
def test_converges_on_closed_form_data(mass: float, grade: float) -> None:
    """Within 3 s it says it has converged (standard error within 3 %); from then on
    the mass is within 3 standard errors and 5 % of the truth and the grade within
    0.2 deg; after 10 s within 0.5 % and 0.05 deg (noise 300 N on the force, about a
    tenth of the force swings at 9.2 t)."""
    est = estimator()
    trace = drive(est, Drive(mass, grade), 0, 20_000, noise_n=300.0)
    first = next(k for k, e in trace if e.converged)
    assert first <= 3_000
    for k, e in trace:
        if k >= first:
            assert e.converged, k
            assert abs(e.mass_kg - mass) <= 3.0 * e.mass_std_kg, k
            assert e.mass_kg == pytest.approx(mass, rel=0.05), k
            assert e.grade_deg == pytest.approx(grade, abs=0.2), k
            if k >= 10_000:
                assert e.mass_kg == pytest.approx(mass, rel=0.005), k
                assert e.grade_deg == pytest.approx(grade, abs=0.05), k


@pytest.mark.parametrize(("mass", "grade"), [(9_200.0, 5.0), (9_200.0, -5.0), (15_000.0, 0.0),
                                             (25_000.0, 5.0), (40_000.0, -3.0)])
def test_lighter_bound_before_convergence(mass: float, grade: float) -> None:
    """Before convergence (the first excited second) a truck the data already place
    under the prior gets an upper bound, the estimate plus two standard errors: on this
    closed-form drive it comes 0.6-0.7 s in, over the truth (here the error is noise
    only; on the plant an early estimate also carries the tip-in's bias, which the
    standard error does not count: docs/tcu.md), and goes when the estimate converges;
    a truck at or over the prior gets none on this drive. EstState says Lighter
    exactly while the bound is set."""
    est = estimator()
    trace = drive(est, Drive(mass, grade), 0, 4_000, noise_n=300.0)
    first = next(k for k, e in trace if e.converged)
    bounded = [(k, e) for k, e in trace if e.lighter_bound_kg is not None]
    if mass >= MassGradeCalibration().prior_mass_kg:
        assert not bounded
        return
    assert bounded and bounded[0][0] <= 700
    for k, e in bounded:
        assert k < first and not e.converged
        assert e.lighter_bound_kg == pytest.approx(e.mass_kg + 2.0 * e.mass_std_kg)
        assert mass <= e.lighter_bound_kg < MassGradeCalibration().prior_mass_kg, k
        assert jerk_bound_mass_kg(e, 25_000.0) == e.lighter_bound_kg
    for _, e in trace:
        expected = (MassEstimateState.CONVERGED if e.converged
                    else MassEstimateState.LIGHTER if e.lighter_bound_kg is not None
                    else MassEstimateState.NOMINAL)
        assert estimate_state(e) is expected
    assert {estimate_state(e) for _, e in trace} >= {MassEstimateState.CONVERGED}


def test_jerk_bound_takes_the_lighter_bound_never_above_nominal() -> None:
    unsure = MassGradeEstimate(9_000.0, 0.0, 300.0, converged=False, lighter_bound_kg=9_600.0)
    assert jerk_bound_mass_kg(unsure, 25_000.0) == 9_600.0
    assert jerk_bound_mass_kg(unsure, 8_000.0) == 8_000.0  # a nominal under it wins
    # converged wins over a bound (the estimator never sets both; the rule's order)
    both = MassGradeEstimate(9_000.0, 0.0, 100.0, converged=True, lighter_bound_kg=9_200.0)
    assert jerk_bound_mass_kg(both, 25_000.0) == 9_000.0
    assert estimate_state(both) is MassEstimateState.CONVERGED
    assert estimate_state(unsure) is MassEstimateState.LIGHTER


def test_no_lighter_bound_from_a_vague_estimate() -> None:
    """An estimate whose standard error is over a tenth of it gives no bound, however
    light it reads (bench-accel's EV launch read 386 +- 4090 kg at its 1->2)."""
    est = estimator()
    trace = drive(est, Drive(9_200.0, 5.0), 0, 4_000, noise_n=300.0)
    for _, e in trace:
        if e.mass_std_kg > 0.1 * e.mass_kg:
            assert e.lighter_bound_kg is None


def test_not_converged_without_excitation() -> None:
    """Steady speed: the mass is not observable (only m a + c is); the estimator must
    not claim it, and the nominal mass is what a user takes."""
    est = estimator()
    trace = drive(est, Drive(9_200.0, 5.0, a_mean_m_s2=0.0, waves=()), 0, 20_000, 300.0)
    assert not any(e.converged for _, e in trace)
    assert jerk_bound_mass_kg(trace[-1][1], 25_000.0) == 25_000.0


def test_held_while_gated_off_and_resumes_in_a_new_segment() -> None:
    d = Drive(9_200.0, 5.0)
    est = estimator()
    drive(est, d, 0, 8_000, 300.0)
    held = est.estimate
    assert held.converged
    # a shift: gated off for 0.8 s, every tick
    for k in range(8_000, 8_800):
        assert est.update(k, None) == held
    # a sample below the speed gate holds too
    assert est.update(8_800, LongitudinalSample(5e4, 0.5, 0.5, ROT_4TH, (5, 2))) == held
    # a new segment (5th gear, same physics here): filters restart from zero, so the
    # first samples do not move the estimate by more than its noise
    trace = drive(est, d, 8_801, 14_000, 300.0, seed=2, segment=(5, int(ClutchState.LOCKED)))
    for _, e in trace:
        assert e.mass_kg == pytest.approx(9_200.0, rel=0.02)
        assert e.converged


def test_covariance_bounded_and_no_drift_in_steady_driving() -> None:
    """After convergence, two minutes of steady speed (no excitation): no forgetting
    wind-up (the mass's standard error stays under the prior's), no drift."""
    est = estimator()
    drive(est, Drive(25_000.0, 3.0), 0, 10_000, 300.0)
    before = est.estimate
    steady = Drive(25_000.0, 3.0, v0_m_s=Drive(25_000.0, 3.0).speed(10.0), a_mean_m_s2=0.0,
                   waves=())
    rng = random.Random(5)
    for k in range(10_000, 130_000):
        v = quantized_kmh(steady.speed(0.0))
        est.update(k, LongitudinalSample(steady.force_n(0.0) + rng.gauss(0, 300.0), v, v,
                                         ROT_4TH, (4, 2)))
    after = est.estimate
    assert after.mass_kg == pytest.approx(before.mass_kg, rel=0.005)
    assert after.mass_std_kg <= MassGradeCalibration().prior_mass_std_kg
    assert after.converged  # forgetting only with excitation: still known after 2 min
    assert after.grade_deg == pytest.approx(3.0, abs=0.1)


def test_reset_returns_to_the_prior() -> None:
    est = estimator()
    drive(est, Drive(9_200.0, 5.0), 0, 5_000, 300.0)
    est.reset()
    e = est.estimate
    assert (e.mass_kg, e.converged, e.updates) == (25_000.0, False, 0)
    assert e.grade_deg == pytest.approx(0.0, abs=1e-12)


def _inputs(**changes: object) -> TcuInputs:
    base: dict[str, object] = {
        "engine_speed_rpm": 1600.0, "engine_torque_nm": 640.0, "em_torque_nm": 160.0,
        "clutch_state": ClutchState.LOCKED, "input_shaft_speed_rpm": 1600.0,
        "output_shaft_speed_rpm": 1600.0 / GB.ratio(4), "gear_code": 4,
        "vehicle_speed_kmh": 40.0, "engine_valid": True, "em_valid": True,
        "clutch_valid": True, "gearbox_valid": True, "vehicle_valid": True,
        "actuator_valid": True}
    base.update(changes)
    return TcuInputs(**base)  # type: ignore[arg-type]


def test_sample_from_the_bus_signals() -> None:
    s = longitudinal_sample(_inputs(), P, shifting=False)
    assert s is not None
    drag = GB.input_drag_nm(1600.0)
    k = GB.ratio(4) * GB.final_drive_ratio / GB.wheel_radius_m
    assert s.drive_force_n == pytest.approx((800.0 - drag) * k)
    assert s.speed_m_s == pytest.approx(40.0 / 3.6)
    assert s.output_speed_m_s == pytest.approx(
        1600.0 / GB.ratio(4) * RAD_S_PER_RPM * GB.wheel_radius_m / GB.final_drive_ratio)
    assert s.rotating_mass_kg == pytest.approx(ROT_4TH)
    # clutch open (EV): the EM's torque alone, no engine inertia
    ev = longitudinal_sample(_inputs(clutch_state=ClutchState.OPEN), P, shifting=False)
    assert ev is not None and ev.drive_force_n == pytest.approx((160.0 - drag) * k)
    assert ev.rotating_mass_kg < s.rotating_mass_kg
    assert ev.segment != s.segment


@pytest.mark.parametrize("changes", [
    {"clutch_state": ClutchState.SLIPPING},
    {"gear_code": 0}, {"gear_code": 9}, {"gear_code": 10},
    {"gearbox_valid": False}, {"vehicle_valid": False}, {"em_valid": False},
    {"engine_valid": False},  # locked clutch: the engine torque is needed
])
def test_gates_shut(changes: dict[str, object]) -> None:
    assert longitudinal_sample(_inputs(**changes), P, shifting=False) is None


def test_gate_shut_while_shifting() -> None:
    assert longitudinal_sample(_inputs(), P, shifting=True) is None


def test_jerk_bound_uses_a_converged_estimate_and_not_an_unsure_one() -> None:
    cal = TorqueMpcCalibration()
    nominal = torque_rate_nm_s(P, cal, 4)
    light = MassGradeEstimate(9_200.0, 0.087, 100.0, converged=True)
    unsure = MassGradeEstimate(9_200.0, 0.087, 3_000.0, converged=False)
    assert jerk_bound_mass_kg(None, cal.nominal_mass_kg) == cal.nominal_mass_kg
    assert jerk_bound_mass_kg(unsure, cal.nominal_mass_kg) == cal.nominal_mass_kg
    assert jerk_bound_mass_kg(light, cal.nominal_mass_kg) == 9_200.0
    rate = torque_rate_nm_s(P, cal, 4, jerk_bound_mass_kg(light, cal.nominal_mass_kg))
    assert rate == pytest.approx(nominal * 9_200.0 / 25_000.0)
