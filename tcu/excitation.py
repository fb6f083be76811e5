"""The TCU's identification mode: an excitation experiment instead of shift control.

``tcu --excite slip|locked`` (run by ``bench identify``) makes the TCU hold its gear and
drive the engine (TSC1 torque override), the clutch (CLU_CMD capacity) and the EM
(MG1_CMD torque) with persistently exciting signals around one operating point of
torque unload and recovery, as a calibration engineer would run it on a real bench.
Everything goes over the bus; the bench records it and identifies the subspace
predictor of the IMSR torque MPC from the log (:mod:`bench.identify`).

* Operating points (:data:`EXPERIMENTS`): ``slip`` -- 5th gear at 40 km/h, the engine
  running 20 rad/s above the input speed, clutch slipping (recovery with a running
  engine closing in; the MPC uses the same predictor with the clutch torque's sign
  flipped when the engine is below the input speed, :mod:`tcu.imsr.torque_mpc`);
  ``locked`` -- the same with the clutch locked (unload with the engine connected,
  recovery after the lock).
* Excitation: multi-level pseudo-random steps, bounded, with random hold times of 10 to
  40 ms (the 10 ms TSC1 cycle is the shortest hold that reaches the engine), on all three
  inputs at once, independent seeds. Slipping, the slip is an integrator: a slow
  proportional loop on the engine torque holds it around its operating point (closed
  loop; the excitation dominates it, so the data stay informative).
* Gear (``tcu --excite POINT --excite-gear N``, :func:`point_in_gear`): the same point
  in another gear at the vehicle speed that gives the same input shaft speed (40 km/h x
  i_5 / i_N), so the engine works where it does in 5th and only the driveline the
  clutch and the EM see changes (its inertia and the shuffle of the low gears). The
  torque MPC uses the predictors of the gear its driveline is in
  (:mod:`tcu.imsr.torque_mpc`).
* Timing: from the first tick, ``release_ms`` with the clutch open and the engine at its
  centre torque (the engine, started locked to the input shaft, falls behind it), then
  the operating point without excitation until ``settle_ms``, then ``duration_s`` of
  excitation; new requests every sample (5 ms, the MPC's), held in between.

The core does no I/O: decoded inputs and the tick in, commands out (the TCU node packs
them as in normal operation).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from dbc.enums import ClutchMode, EmMode, EngineOverrideMode
from tcu.core import TcuOutputs
from tcu.params import GearboxNominal
from tcu.signals import ActuatorCommands, TcuInputs

RAD_S_PER_RPM = math.pi / 30.0
#: the engine request of the slip loop stays in this band, Nm (0: no drag requested;
#: 1500: below the engine's full load at the operating point)
ENGINE_REQUEST_MIN_NM, ENGINE_REQUEST_MAX_NM = 0.0, 1500.0
#: hold times of the random levels, samples of 5 ms: 10..40 ms
HOLD_SAMPLES = (2, 4, 6, 8)


@dataclass(frozen=True)
class OperatingPoint:
    """Where an experiment runs and how hard it excites [C].

    Amplitudes are the half-ranges of the random levels around the centre, Nm: large
    enough that the 0.1 Nm and 3.1 Nm (J1939) resolutions and the feedback quantization
    are small beside the responses, small enough that the regime (slipping with the
    slip of one sign, or locked) holds throughout.
    """

    name: str
    gear: int
    speed_kmh: float
    engine_nm: float
    capacity_nm: float
    em_nm: float
    engine_amp_nm: float
    capacity_amp_nm: float
    em_amp_nm: float
    #: Slip the engine loop holds, rad/s (slipping point only).
    slip_ref_rad_s: float = 0.0
    #: Its gain, Nm per rad/s: J_e times 5 rad/s, below the engine's 20 ms delay + 20 ms
    #: lag + 10 ms TSC1 cycle.
    slip_gain: float = 7.6
    #: Clutch open, engine at its centre torque, from the first tick, ms.
    release_ms: int = 0
    #: Start of the excitation (recording), ms after the first tick.
    settle_ms: int = 300

    @property
    def slipping(self) -> bool:
        """Whether the experiment keeps the clutch slipping (else locked)."""
        return self.slip_ref_rad_s != 0.0


EXPERIMENTS = {
    "slip": OperatingPoint("slip", 5, 40.0, 440.0, 350.0, 300.0, 120.0, 120.0, 150.0,
                           slip_ref_rad_s=20.0, release_ms=100, settle_ms=600),
    "locked": OperatingPoint("locked", 5, 40.0, 350.0, 1500.0, 150.0, 150.0, 0.0, 150.0),
}


def point_in_gear(point: OperatingPoint, gear: int, gearbox: GearboxNominal | None = None
                  ) -> OperatingPoint:
    """``point`` moved to ``gear`` at the vehicle speed that keeps its input shaft speed:
    ``v_N = v i_point / i_N``, km/h rounded to 0.1 (the plant's setting); the torques and
    amplitudes are the point's.

    :param point: an operating point (:data:`EXPERIMENTS`).
    :param gear: gear 1..top.
    :param gearbox: ratios (default: the nominal ones).
    :raises ValueError: a gear out of range.
    """
    g = gearbox or GearboxNominal()
    if not 1 <= gear <= g.top_gear:
        raise ValueError(f"gear must be 1..{g.top_gear}, not {gear!r}")
    if gear == point.gear:
        return point
    speed = round(point.speed_kmh * g.ratio(point.gear) / g.ratio(gear), 1)
    return dataclasses.replace(point, gear=gear, speed_kmh=speed)


def excitation_levels(seed: int, samples: int, holds: Sequence[int] = HOLD_SAMPLES
                      ) -> np.ndarray:
    """Random levels in [-1, 1] held for random numbers of samples, one column per
    input (engine, clutch capacity, EM), each from its own stream of ``seed``.

    :param seed: seed of the generator.
    :param samples: number of samples.
    :param holds: the hold lengths to choose from, samples.
    """
    rng = np.random.default_rng(seed)
    out = np.empty((samples, 3))
    for col in range(3):
        k = 0
        while k < samples:
            hold = int(rng.choice(holds))
            out[k : k + hold, col] = rng.uniform(-1.0, 1.0)
            k += hold
    return out


@dataclass
class ExcitationSample:
    """What the core saw and requested at one recorded sample (for checks)."""

    t_ms: int
    slip_rad_s: float
    request_nm: tuple[float, float, float]


class ExcitationCore:
    """Identification mode of the TCU (same ``update`` as :class:`tcu.core.TcuCore`).

    :param point: the operating point and amplitudes.
    :param duration_s: length of the excitation, s.
    :param seed: seed of the excitation.
    :param sample_ms: sample time, ms (the MPC's).
    :raises ValueError: for a duration or sample time that is not positive.
    """

    def __init__(self, point: OperatingPoint, duration_s: float, seed: int,
                 sample_ms: int = 5) -> None:
        if not (math.isfinite(duration_s) and duration_s > 0.0):
            raise ValueError(f"excitation duration must be > 0 s, not {duration_s!r}")
        if sample_ms <= 0:
            raise ValueError(f"sample time must be > 0 ms, not {sample_ms!r}")
        self.point, self.duration_s, self.seed, self.sample_ms = point, duration_s, seed, sample_ms
        self.n_samples = round(duration_s * 1000 / sample_ms)
        #: the recorded samples as the core saw them (checks of the log replay)
        self.samples: list[ExcitationSample] = []
        self._levels = excitation_levels(seed, self.n_samples)
        self._request = np.array([point.engine_nm, 0.0, point.em_nm])
        self._start_ms: int | None = None

    @classmethod
    def at(cls, point: str, duration_s: float, seed: int, sample_ms: int = 5,
           gear: int | None = None) -> ExcitationCore:
        """The experiment at one of :data:`EXPERIMENTS` by name, in ``gear``
        (:func:`point_in_gear`; ``None``: the point's own gear, 5th).

        :raises KeyError: for an unknown operating point (the message names the valid ones).
        :raises ValueError: see the class; a gear out of range.
        """
        if point not in EXPERIMENTS:
            raise KeyError(f"unknown operating point {point!r}; valid: {', '.join(EXPERIMENTS)}")
        op = EXPERIMENTS[point]
        return cls(op if gear is None else point_in_gear(op, gear), duration_s, seed, sample_ms)

    @property
    def end_ms(self) -> int:
        """Ticks after the first one at which the excitation is over."""
        return self.point.settle_ms + self.n_samples * self.sample_ms

    def sample_times_ms(self) -> list[int]:
        """Ticks (after the first) of the recorded samples."""
        return [self.point.settle_ms + k * self.sample_ms for k in range(self.n_samples)]

    def _new_request(self, inputs: TcuInputs, elapsed_ms: int) -> np.ndarray:
        op = self.point
        if elapsed_ms < op.release_ms:  # clutch open: the engine runs up on its own
            return np.array([op.engine_nm, 0.0, op.em_nm])
        k = (elapsed_ms - op.settle_ms) // self.sample_ms
        request = np.array([op.engine_nm, op.capacity_nm, op.em_nm])
        if 0 <= k < self.n_samples:
            amp = np.array([op.engine_amp_nm, op.capacity_amp_nm, op.em_amp_nm])
            request = request + amp * self._levels[k]
        slip = (inputs.engine_speed_rpm - inputs.input_shaft_speed_rpm) * RAD_S_PER_RPM
        if op.slipping:
            request[0] += op.slip_gain * (op.slip_ref_rad_s - slip)
            request[0] = min(max(request[0], ENGINE_REQUEST_MIN_NM), ENGINE_REQUEST_MAX_NM)
        if 0 <= k < self.n_samples:
            self.samples.append(ExcitationSample(
                elapsed_ms, slip, (float(request[0]), float(request[1]), float(request[2]))))
        return request

    def update(self, inputs: TcuInputs, now_ms: int) -> TcuOutputs:
        """One tick: a new request every sample, the held one in between.

        :param inputs: decoded feedback.
        :param now_ms: tick, ms.
        """
        if self._start_ms is None:
            self._start_ms = now_ms
        elapsed = now_ms - self._start_ms
        if elapsed % self.sample_ms == 0:
            self._request = self._new_request(inputs, elapsed)
        gear = inputs.gear_code if 1 <= inputs.gear_code <= 8 else 0
        engine, capacity, em = (float(v) for v in self._request)
        return TcuOutputs(
            commands=ActuatorCommands(
                engine_override_mode=EngineOverrideMode.TORQUE_CONTROL,
                engine_torque_request_nm=engine,
                em_mode=EmMode.TORQUE,
                em_torque_request_nm=em,
                clutch_mode=ClutchMode.CAPACITY_CONTROL,
                clutch_capacity_request_nm=max(capacity, 0.0),
                shift_motor_enable=False,
            ),
            selected_gear=gear,
            current_gear=gear,
            driveline_engaged=gear != 0,
            input_shaft_speed_rpm=inputs.input_shaft_speed_rpm,
            output_shaft_speed_rpm=inputs.output_shaft_speed_rpm,
        )
