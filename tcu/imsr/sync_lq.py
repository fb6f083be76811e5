"""LQ-optimal P speed control with a disturbance observer (section 3.2, Appendix B).

Model of the input shaft in neutral, clutch open (eq. 17)::

    x' = a x + b u + D,   x = omega_in (rad/s), u = EM torque (Nm)
    a = -c_v / J, b = 1 / J        (J = J_EM + J_AMT, c_v the nominal viscous drag)

and ``D = b D_1`` (the rest of the drag and every unknown torque, in Nm as ``D_1``).

Control (eq. 19, A17)::

    u = -sqrt(q/R) (x - r) - D1_hat - (a/b) r

Closed loop ``e' = alpha e`` with ``alpha = a - b sqrt(q/R)`` (A10), so the time for
the error to fall from ``e0`` to ``E`` is ``t = (ln E - ln|e0|) / alpha`` (A13):
:func:`lq_gain` inverts it, so q/R follows from the wanted synchronization time.

Observer (A15)::

    z' = -L b (z + L x) - L (a x + b u),   D1_hat = z + L x

whose error obeys ``e_d' = -L b e_d - D_1'`` (A16): a constant disturbance is found
with the rate ``L b``. ``z`` is advanced by the exact discretization for ``x`` and
``u`` held over the tick.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from tcu.imsr_params import ImsrParams, SyncLqCalibration
from tcu.params import RAD_S_PER_RPM, TcuParams
from tcu.signals import ActuatorCommands, PhaseInputs, sync_reference_rpm
from tcu.strategies.base import PhaseController
from tcu.supervisor import torque_limits


@dataclass(frozen=True, slots=True)
class LqDesign:
    """Gains of the LQ speed loop and its observer."""

    #: Model coefficients of eq. 17: 1/s and 1/(kg m^2).
    a: float
    b: float
    #: State weight q and control weight R of eq. 18 (q = R k^2).
    q: float
    r: float
    #: Observer gain L of eq. A15, kg m^2/s.
    observer_gain: float

    @property
    def gain(self) -> float:
        """``sqrt(q/R)``, Nm/(rad/s)."""
        return math.sqrt(self.q / self.r)

    @property
    def alpha(self) -> float:
        """Closed-loop pole ``a - b sqrt(q/R)`` (A10), 1/s."""
        return self.a - self.b * self.gain


def time_to_band_s(alpha: float, e0: float, band: float) -> float:
    """Eq. A13: time for ``|e|`` to fall from ``|e0|`` to ``band`` with ``e' = alpha e``.

    :param alpha: closed-loop pole, < 0.
    :param e0: initial error.
    :param band: tolerance band, > 0.
    """
    return (math.log(band) - math.log(abs(e0))) / alpha


def lq_gain(a: float, b: float, time_s: float, e0: float, band: float) -> float:
    """``sqrt(q/R)`` that gives a time to band ``time_s`` (eq. A13 and A10 inverted).

    :param a: model pole, 1/s.
    :param b: input gain.
    :param time_s: wanted time from ``e0`` to ``band``, s.
    :param e0: initial error.
    :param band: tolerance band (< |e0|).
    :raises ValueError: if the wanted time or band make no sense.
    """
    if not (time_s > 0.0 and 0.0 < band < abs(e0)):
        raise ValueError(f"need time > 0 and 0 < band < |e0|, got {time_s}, {band}, {e0}")
    alpha = (math.log(band) - math.log(abs(e0))) / time_s
    return (a - alpha) / b


def design(params: TcuParams, cal: SyncLqCalibration) -> LqDesign:
    """The LQ loop for the nominal input shaft and a calibration.

    :param params: TCU parameters (nominal inertia and drag).
    :param cal: synchronization calibration.
    """
    g = params.plant.gearbox
    a = -g.input_drag_nm_per_rad_s / g.input_inertia_kg_m2
    b = 1.0 / g.input_inertia_kg_m2
    k = lq_gain(a, b, cal.time_to_sync_s, cal.reference_error_rad_s, cal.band_rad_s)
    return LqDesign(a=a, b=b, q=cal.r_weight * k * k, r=cal.r_weight,
                    observer_gain=cal.observer_bandwidth_1_s / b)


class DisturbanceObserver:
    """Eq. A15: estimate of ``D_1`` (Nm) from the speed and the applied torque.

    :param a: model pole, 1/s.
    :param b: input gain.
    :param gain: L.
    """

    __slots__ = ("_estimate", "a", "b", "gain", "z")

    def __init__(self, a: float, b: float, gain: float) -> None:
        self.a, self.b, self.gain = a, b, gain
        self.z = 0.0
        self._estimate = 0.0

    def reset(self, x: float, estimate: float = 0.0) -> None:
        """Start with an estimate.

        :param x: present state.
        :param estimate: initial ``D1_hat``.
        """
        self.z = estimate - self.gain * x
        self._estimate = estimate

    @property
    def estimate(self) -> float:
        """``D1_hat`` without a new measurement (``z + L x`` at the last ``x``)."""
        return self._estimate

    def update(self, x: float, u: float, dt_s: float) -> float:
        """Advance over a tick with ``x`` and ``u`` held; returns ``D1_hat``.

        :param x: measured state.
        :param u: control applied over the tick.
        :param dt_s: tick, s.
        """
        lam = self.gain * self.b
        forcing = -lam * self.gain * x - self.gain * (self.a * x + self.b * u)
        decay = math.exp(-lam * dt_s)
        self.z = decay * self.z + (1.0 - decay) / lam * forcing
        self._estimate = self.z + self.gain * x
        return self._estimate


class LqSpeedControl:
    """The IMSR speed loop (shared by SPEED_SYNC and ENGAGE).

    :param params: TCU parameters.
    :param imsr: IMSR parameters (defaults if ``None``).
    """

    def __init__(self, params: TcuParams, imsr: ImsrParams | None = None) -> None:
        self.params = params
        self.design = design(params, (imsr or ImsrParams()).sync)
        d = self.design
        self.observer = DisturbanceObserver(d.a, d.b, d.observer_gain)
        self.last_torque_nm = 0.0

    def reset(self, inputs: PhaseInputs) -> None:
        """Start: the observer from the nominal drag at the present speed.

        :param inputs: phase inputs.
        """
        x = inputs.tcu.input_shaft_speed_rpm * RAD_S_PER_RPM
        # D_1 includes the drag except the viscous part the model's a already has
        g = self.params.plant.gearbox
        drag = g.input_drag_nm(inputs.tcu.input_shaft_speed_rpm) - g.input_drag_nm_per_rad_s * x
        self.observer.reset(x, -drag)
        self.last_torque_nm = inputs.tcu.em_torque_nm

    def torque_nm(self, inputs: PhaseInputs) -> float:
        """EM torque request of this tick, Nm (eq. A17 within the EM's limits).

        :param inputs: phase inputs (a shift to a gear).
        """
        d = self.design
        x = inputs.tcu.input_shaft_speed_rpm * RAD_S_PER_RPM
        applied = inputs.tcu.em_torque_nm if inputs.tcu.em_valid else self.last_torque_nm
        d1 = self.observer.update(x, applied, inputs.dt_s)
        r = sync_reference_rpm(inputs, self.params) * RAD_S_PER_RPM
        u = -d.gain * (x - r) - d1 - d.a / d.b * r
        limits = torque_limits(inputs.tcu, self.params)
        self.last_torque_nm = min(max(u, limits.em_min_nm), limits.em_max_nm)
        return self.last_torque_nm


class SpeedSyncLq(PhaseController):
    """Phase 3 of ``imsr``: LQ speed control of the EM with the disturbance observer.

    :param loop: the speed loop (shared with ENGAGE).
    """

    def __init__(self, loop: LqSpeedControl) -> None:
        self.loop = loop

    def reset(self, inputs: PhaseInputs) -> None:
        self.loop.reset(inputs)

    def update(self, inputs: PhaseInputs) -> ActuatorCommands:
        return ActuatorCommands(em_torque_request_nm=self.loop.torque_nm(inputs))
