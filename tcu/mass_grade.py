"""Vehicle mass and road grade from the bus while driving (recursive least squares).

AMT TCUs estimate the mass (and the grade) from the longitudinal dynamics: the driver's
torque changes are the excitation. With the driveline engaged and the clutch locked
(or open, in EV), everything behind the gearbox input moves together, and summed over
the input side, the output shaft and the vehicle (the driveline spring's torque
cancels in the sum)::

    F_drive - F_aero - m_rot dv/dt = m dv/dt + m g (f cos(alpha) + sin(alpha))

    F_drive = i_g i_fd (T_in - T_drag,in) / R_w          (traction force, N)
    m_rot   = (J_wheels + (J_out + J_in i_g^2) i_fd^2) / R_w^2   (known inertias, kg)

with ``v`` the output shaft speed as a vehicle speed (``omega_out R_w / i_fd``),
``T_in`` the torque at the gearbox input the TCU computes (EM plus engine through the
locked clutch), ``J_in`` the input side (``J_EM + J_AMT``, plus ``J_e`` with the clutch
locked). It is linear in ``theta = (m, c)`` with ``c = m g (f cos(alpha) +
sin(alpha))``: ``y = phi' theta``, ``phi = (dv/dt, 1)``.

* Both sides pass the same low-pass (2nd order, :attr:`MassGradeCalibration.filter_hz`),
  which leaves a linear relation linear; the filter's derivative output is the
  acceleration (no raw differentiation of a 0.125 rpm speed). The filters start from
  zero at the start of each *segment* (a stretch of time gated on), with the speed
  taken relative to its value then, so that the relation holds exactly from the first
  sample (the constant regressor 1 is filtered too): no settling time is lost. The
  shuffle of the driveline (1.7-15 Hz by gear) is attenuated by the filter.
* Gated on only while the driveline is engaged, no shift runs (IDLE), the clutch is
  locked or open (not slipping: its torque is then only the capacity), the feedback
  is valid and the vehicle moves; any change of gear or clutch state starts a new
  segment. Gated off, the estimate is held.
* RLS with exponential forgetting (:attr:`MassGradeCalibration.memory_s`), applied
  only while the acceleration moves (the excitation), so that steady driving does not
  wind the covariance up in the direction it does not see; the covariance is also
  bounded by the prior's (a reset-free bound).
* ``converged``: the mass's standard error (residual spread times the covariance) is
  within :attr:`MassGradeCalibration.converged_fraction` of the estimate; until then
  the user of the estimate is to use its nominal mass and say so, unless
* ``lighter_bound_kg``: before convergence, an estimate already within
  :attr:`MassGradeCalibration.usable_fraction` whose upper bound (``lighter_sigmas``
  standard errors above it) is still under the prior mass says "a lighter truck than
  nominal"; a jerk bound then uses that upper bound (:func:`jerk_bound_mass_kg`):
  never keener than the nominal mass, and on a 9 t truck 0.5 s after a tip-in some
  2.5 times gentler. It is an upper bound on the noise only: an early estimate also
  carries the tip-in's bias (on the robustness grid the bound was 0.75-1.34 times the
  truth where it was used), which errs gentle when it reads light.

No I/O, time passed in (:meth:`MassGradeEstimator.update`).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from dbc.enums import ClutchState, MassEstimateState
from tcu.params import RAD_S_PER_RPM, TcuParams, VehicleNominal
from tcu.signals import MassGradeEstimate, TcuInputs, input_torque_estimate_nm

#: RLS units: tonnes and kilonewtons (both parameters of order 1-30).
_KG_PER_T = 1000.0
_N_PER_KN = 1000.0


@dataclass(frozen=True, slots=True)
class MassGradeCalibration:
    """Filter, forgetting, gates and the prior of the estimator [C]."""

    #: Low-pass on both sides of the regression, Hz (2nd order, damping 0.7): below the
    #: lowest shuffle mode (1.7 Hz in 1st; 4.4 Hz in 4th, 6.1 Hz in 5th), above the
    #: 0.25 s demand ramps that excite the mass.
    filter_hz: float = 0.8
    filter_damping: float = 0.7
    #: RLS update period, ms: the feedback speeds come every 5-10 ms.
    update_ms: int = 10
    #: Memory of the forgetting, s: the mass changes only at stops, the grade along the
    #: road over hundreds of metres (at 15 m/s, 60 s is 900 m).
    memory_s: float = 60.0
    #: Forgetting only while the filtered acceleration departs from its slow mean by at
    #: least this, m/s^2 (time constant :attr:`excitation_time_s`).
    excitation_m_s2: float = 0.05
    excitation_time_s: float = 3.0
    #: Prior: mass and its standard deviation, kg (the nominal 25 t, 15 t: 10-40 t at
    #: one sigma), and the resistance c = m g (f cos + sin) at zero grade, std 30 kN (a
    #: 40 t truck on 8 deg).
    prior_mass_kg: float = 25_000.0
    prior_mass_std_kg: float = 15_000.0
    prior_resistance_std_n: float = 30_000.0
    #: Spread of y assumed for the prior's weight and as the floor of the residual
    #: spread, N (torque feedback quantization 3 Nm is 50 N in 4th; the shuffle left
    #: after the filter some 100 N).
    noise_floor_n: float = 200.0
    #: Gates: the vehicle at least this fast, m/s (7 km/h: rolling resistance fully
    #: developed, speed resolution 0.1 % of the speed).
    min_speed_m_s: float = 2.0
    #: Converged when the mass's standard error is within this fraction of it, at
    #: least :attr:`min_excited_s` of excitation went in, and the mass is inside the
    #: plausible range; lost again at twice the fraction. The standard error counts
    #: the noise, not a model error: the excitation time guards against trusting the
    #: first transient alone (the start of a run from zero torque at speed reads
    #: 25.4 t for 25 t after 0.5 s, 1.5 % after 1 s: tests/node_pair).
    converged_fraction: float = 0.03
    min_excited_s: float = 1.0
    #: Before convergence: an estimate whose standard error is within this fraction
    #: of it (and plausible) is usable on the light side: when its value plus
    #: :attr:`lighter_sigmas` standard errors is under :attr:`prior_mass_kg`, that
    #: upper bound is :attr:`MassGradeEstimate.lighter_bound_kg`. 10 %: bench-accel's
    #: EV launch gives 386 +- 4090 kg at its 1->2 (the speed gate opens late), which
    #: must not count; the robustness grid's launches give 1.2-1.6 % (upshift-2-3)
    #: and 6.3-6.9 % (downshift-5-4) at 0.5 s. The standard error counts only the
    #: noise, not the tip-in's bias: on the grid the bound was 0.75-1.34 times the
    #: truth where it was used (downshift-5-4 braking: 28 t on +8 deg read 18.7 +-
    #: 1.2 t, a gentler bound than exact; 9 t on -8 deg 10.6 +- 0.7 t, 1.34 times
    #: keener than exact, where the nominal 25 t was 2.8 times). 2 sigmas (the
    #: campaign's 300 imsr shifts 85.0 -> 95.7 % under 10 m/s^3, docs/robustness.md).
    usable_fraction: float = 0.10
    lighter_sigmas: float = 2.0
    min_mass_kg: float = 4_000.0
    max_mass_kg: float = 70_000.0


@dataclass(frozen=True, slots=True)
class LongitudinalSample:
    """One tick's longitudinal signals, from the bus (see :func:`tcu.core`'s wiring).

    :param drive_force_n: ``i_g i_fd (T_in - T_drag,in) / R_w``, N.
    :param speed_m_s: wheel-based vehicle speed, m/s.
    :param output_speed_m_s: output shaft speed as vehicle speed ``omega_out R_w / i_fd``.
    :param rotating_mass_kg: the known inertias turning with the output shaft (input
        side and output shaft), at the wheel, kg (the wheels' own, with the vehicle
        speed, are the estimator's :attr:`VehicleNominal.wheel_inertia_kg_m2`).
    :param segment: what must not change within a segment (gear, clutch state).
    """

    drive_force_n: float
    speed_m_s: float
    output_speed_m_s: float
    rotating_mass_kg: float
    segment: tuple[int, int]


class _Filter2:
    """2nd-order low-pass as a state-variable filter: ``x`` = H u, ``dx`` = s H u
    (semi-implicit Euler: ``x`` is the exact discrete integral of ``dx``)."""

    __slots__ = ("dx", "w", "x", "z")

    def __init__(self, hz: float, damping: float) -> None:
        self.w = 2.0 * math.pi * hz
        self.z = damping
        self.x = self.dx = 0.0

    def reset(self) -> None:
        self.x = self.dx = 0.0

    def step(self, u: float, h: float) -> None:
        w = self.w
        self.dx += h * (w * w * (u - self.x) - 2.0 * self.z * w * self.dx)
        self.x += h * self.dx


class MassGradeEstimator:
    """RLS with forgetting on the longitudinal dynamics (module docstring).

    :param vehicle: the TCU's nominal road-load data.
    :param wheel_radius_m: R_w (the wheels' inertia as a mass).
    :param cal: calibration.
    """

    def __init__(
        self,
        vehicle: VehicleNominal,
        wheel_radius_m: float,
        cal: MassGradeCalibration | None = None,
    ) -> None:
        self.vehicle = vehicle
        self.cal = cal or MassGradeCalibration()
        c = self.cal
        self._wheel_mass_t = vehicle.wheel_inertia_kg_m2 / wheel_radius_m**2 / _KG_PER_T
        self._lam = math.exp(-c.update_ms * 1e-3 / c.memory_s)
        self._f_force = _Filter2(c.filter_hz, c.filter_damping)
        self._f_speed = _Filter2(c.filter_hz, c.filter_damping)
        self._f_one = _Filter2(c.filter_hz, c.filter_damping)
        self._f_rot = _Filter2(c.filter_hz, c.filter_damping)
        self.reset()

    def reset(self) -> None:
        """Back to the prior (a new trip: the mass may have changed at the stop)."""
        c, v = self.cal, self.vehicle
        m0 = c.prior_mass_kg / _KG_PER_T
        self._theta = [m0, m0 * v.gravity_m_s2 * v.rolling_resistance]  # t, kN
        s = c.noise_floor_n / _N_PER_KN
        self._p0 = [[(c.prior_mass_std_kg / _KG_PER_T / s) ** 2, 0.0],
                    [0.0, (c.prior_resistance_std_n / _N_PER_KN / s) ** 2]]
        self._p = [row[:] for row in self._p0]
        self._p_trace_max = self._p0[0][0] + self._p0[1][1]
        self._residual_var = s * s  # kN^2
        self._segment: tuple[int, int] | None = None
        self._segment_ms = 0
        self._v0 = self._v_out0 = 0.0
        self._last_ms: int | None = None
        self._next_update_ms = 0
        self._accel_slow = 0.0
        self._converged = False
        self._updates = 0
        self._excited_ms = 0
        self._estimate = self._make_estimate()

    @property
    def estimate(self) -> MassGradeEstimate:
        return self._estimate

    def _start_segment(self, sample: LongitudinalSample, now_ms: int) -> None:
        self._segment = sample.segment
        self._segment_ms = now_ms
        self._v0 = sample.speed_m_s
        self._v_out0 = sample.output_speed_m_s
        for f in (self._f_force, self._f_speed, self._f_one, self._f_rot):
            f.reset()
        self._accel_slow = 0.0
        self._next_update_ms = now_ms

    def update(self, now_ms: int, sample: LongitudinalSample | None) -> MassGradeEstimate:
        """One tick.

        :param now_ms: time, ms (monotonic).
        :param sample: the signals while the gates are open, ``None`` when gated off
            (the estimate is held, the segment ends).
        """
        dt_ms = 1 if self._last_ms is None else max(now_ms - self._last_ms, 1)
        self._last_ms = now_ms
        if sample is None or abs(sample.speed_m_s) < self.cal.min_speed_m_s:
            self._segment = None
            return self._estimate
        if self._segment != sample.segment:
            self._start_segment(sample, now_ms)
        h = dt_ms * 1e-3
        v = sample.speed_m_s
        force = sample.drive_force_n - self.vehicle.aero_drag_n(v)
        self._f_force.step(force / _N_PER_KN, h)
        self._f_speed.step(v - self._v0, h)
        self._f_one.step(1.0, h)
        # the known inertias: m_rot dv_out/dt, filtered as rotating_mass (s H v_out)
        self._f_rot.step(
            sample.rotating_mass_kg / _KG_PER_T * (sample.output_speed_m_s - self._v_out0), h
        )
        a = self._f_speed.dx
        k = min(h / self.cal.excitation_time_s, 1.0)
        self._accel_slow += k * (a - self._accel_slow)
        if now_ms >= self._next_update_ms:
            self._next_update_ms = now_ms + self.cal.update_ms
            excited = abs(a - self._accel_slow) >= self.cal.excitation_m_s2
            y = self._f_force.x - self._f_rot.dx - self._wheel_mass_t * a
            self._rls(a, self._f_one.x, y, excited)
            if excited:
                self._excited_ms += self.cal.update_ms
            self._estimate = self._make_estimate()
        return self._estimate

    def _rls(self, a: float, one: float, y: float, forget: bool) -> None:
        p = self._p
        th = self._theta
        # P phi, phi' P phi
        p0 = p[0][0] * a + p[0][1] * one
        p1 = p[1][0] * a + p[1][1] * one
        lam = self._lam if forget else 1.0
        denom = lam + a * p0 + one * p1
        err = y - (th[0] * a + th[1] * one)
        g0, g1 = p0 / denom, p1 / denom
        th[0] += g0 * err
        th[1] += g1 * err
        q00 = (p[0][0] - g0 * p0) / lam
        q01 = (p[0][1] - g0 * p1) / lam
        q11 = (p[1][1] - g1 * p1) / lam
        trace = q00 + q11
        if trace > self._p_trace_max:  # the covariance bound: never above the prior's
            scale = self._p_trace_max / trace
            q00, q01, q11 = q00 * scale, q01 * scale, q11 * scale
        self._p = [[q00, q01], [q01, q11]]
        # a posteriori residual spread, forgotten like the data
        post = y - (th[0] * a + th[1] * one)
        self._residual_var = self._lam * self._residual_var + (1.0 - self._lam) * post * post
        self._updates += 1

    def _make_estimate(self) -> MassGradeEstimate:
        c, v = self.cal, self.vehicle
        m_t, r_kn = self._theta
        mass = m_t * _KG_PER_T
        spread = max(self._residual_var, (c.noise_floor_n / _N_PER_KN) ** 2)
        std = math.sqrt(spread * max(self._p[0][0], 0.0)) * _KG_PER_T
        # c / (m g) = f cos(alpha) + sin(alpha) = sqrt(1 + f^2) sin(alpha + atan f)
        f = v.rolling_resistance
        grade = 0.0
        if mass > 0.0:
            s = r_kn * _N_PER_KN / (mass * v.gravity_m_s2) / math.sqrt(1.0 + f * f)
            grade = math.asin(max(-1.0, min(1.0, s))) - math.atan(f)
        plausible = c.min_mass_kg <= mass <= c.max_mass_kg
        limit = c.converged_fraction * (2.0 if self._converged else 1.0)
        excited = self._excited_ms * 1e-3 >= c.min_excited_s
        self._converged = plausible and excited and std <= limit * mass
        upper = mass + c.lighter_sigmas * std
        lighter = (not self._converged and plausible and self._updates > 0
                   and std <= c.usable_fraction * mass and upper < c.prior_mass_kg)
        return MassGradeEstimate(
            mass_kg=mass,
            grade_rad=grade,
            mass_std_kg=std,
            converged=self._converged,
            updates=self._updates,
            excited_s=self._excited_ms * 1e-3,
            lighter_bound_kg=upper if lighter else None,
        )


def jerk_bound_mass_kg(estimate: MassGradeEstimate | None, nominal_mass_kg: float) -> float:
    """The mass a jerk bound is to use: the estimate once converged; before that its
    upper bound where the data already show a lighter truck
    (:attr:`MassGradeEstimate.lighter_bound_kg`, never above the nominal mass); else
    the nominal mass (TCU_VEH EstState says which).

    :param estimate: the estimate at the shift's start, ``None`` if there is none.
    :param nominal_mass_kg: the nominal mass.
    """
    if estimate is not None and estimate.converged:
        return estimate.mass_kg
    if estimate is not None and estimate.lighter_bound_kg is not None:
        return min(estimate.lighter_bound_kg, nominal_mass_kg)
    return nominal_mass_kg


def estimate_state(estimate: MassGradeEstimate) -> MassEstimateState:
    """TCU_VEH EstState of an estimate: which mass a jerk bound takes from it
    (:func:`jerk_bound_mass_kg`)."""
    if estimate.converged:
        return MassEstimateState.CONVERGED
    if estimate.lighter_bound_kg is not None:
        return MassEstimateState.LIGHTER
    return MassEstimateState.NOMINAL


def longitudinal_sample(
    inputs: TcuInputs, params: TcuParams, shifting: bool
) -> LongitudinalSample | None:
    """The estimator's signals from the decoded bus, or ``None`` where the gates are
    shut: a shift (or the safe state) runs, no gear is engaged, the clutch slips, or a
    feedback group it reads is invalid. Reads EEC1 (engine torque), MG1_STAT (EM
    torque), CLU_STAT (clutch state) and EMT_SENS2 (gear, shaft speeds) only.

    :param inputs: decoded feedback.
    :param params: TCU parameters (ratios, wheel radius, inertias, drag).
    :param shifting: the sequencer is not in IDLE.
    """
    if shifting or not (inputs.gearbox_valid and inputs.em_valid and inputs.clutch_valid
                        and inputs.vehicle_valid):
        return None
    gear = inputs.gear_code
    g = params.plant.gearbox
    if not 1 <= gear <= g.top_gear:
        return None
    state = inputs.clutch_state
    if state is ClutchState.SLIPPING or (state is ClutchState.LOCKED and not inputs.engine_valid):
        return None
    locked = state is ClutchState.LOCKED
    j_in = g.input_inertia_kg_m2 + (params.plant.engine.inertia_kg_m2 if locked else 0.0)
    i_g, i_fd, r_w = g.ratio(gear), g.final_drive_ratio, g.wheel_radius_m
    v = params.plant.vehicle
    torque = input_torque_estimate_nm(inputs) - g.input_drag_nm(inputs.input_shaft_speed_rpm)
    return LongitudinalSample(
        drive_force_n=torque * i_g * i_fd / r_w,
        speed_m_s=inputs.vehicle_speed_kmh / 3.6,
        output_speed_m_s=inputs.output_shaft_speed_rpm * RAD_S_PER_RPM * r_w / i_fd,
        rotating_mass_kg=(v.output_inertia_kg_m2 + j_in * i_g * i_g) * i_fd * i_fd / (r_w * r_w),
        segment=(gear, int(state)),
    )
