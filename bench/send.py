"""``bench send`` and ``bench shift GEAR``: drive a realtime TCU and plant from outside.

The bench's commands without a scenario: BENCH_CTRL (run state Run, drive mode, pedal,
driver torque demand) and TC1 (requested gear), packed by the project's
:class:`dbc.codec.Packer` under the bench's source address (0xF9, so the counters and
CRCs are the project's) and sent at their DBC cycle times (TC1 50 ms, BENCH_CTRL 100 ms)
for a given duration. BENCH_CTRL goes first at every common tick: the TCU takes a TC1
only once BENCH_CTRL says the run is running (docs/design.md section 10).

Only the realtime clock can be driven this way: in lockstep the nodes step on the
plant's SIM_SYNC frames and the bench takes part as a lockstep participant
(``bench run --attach --session N``). A SIM_SYNC heard on the bus stops the send with
one line.

While it sends it reads ETC2 off the bus: ``bench shift`` exits 0 once the run it drove
reports the requested gear as the current one (and keeps sending until the end of the
duration), 1 when it does not within the duration.
"""

from __future__ import annotations

import argparse
import math
import sys
import time
from collections.abc import Callable
from dataclasses import dataclass, replace

import can

from bench.node import bench_ctrl_signals, tc1_signals
from dbc import database
from dbc.cli_common import add_bus_location_arguments, bus_options
from dbc.codec import Packer
from dbc.database import Contract
from dbc.enums import (
    DriveMode,
    RunState,
)
from dbc.errors import BusLayerError
from dbc.runtime import StopFlag
from dbc.transport import open_bus, resolve

#: what ``bench send`` sends, in the order sent at a common tick
SENT = ("BENCH_CTRL", "TC1")
#: the gears a request may name (0 = neutral)
GEARS = range(0, 9)
#: ``bench send`` without ``--gear`` waits this long for ETC2 to learn the present gear, s
PRESENT_GEAR_WAIT_S = 1.5
DEFAULT_DEMAND_NM = 800.0  # the scenarios' driver torque demand (bench.scenarios.Settings)

MODES = {"ev": DriveMode.EV, "hybrid": DriveMode.HYBRID, "engine": DriveMode.ENGINE}


class SendError(Exception):
    """``bench send`` could not do what it was asked; the message is one line."""


@dataclass(frozen=True)
class Command:
    """The content of the frames sent: TC1's request, BENCH_CTRL's run and driver.

    :param gear: TC1 TransRequestedGear (0 = neutral, 1..8).
    :param mode: BENCH_CTRL DriveModeReq.
    :param demand_nm: BENCH_CTRL DriverTorqueDemand, Nm at the gearbox input.
    :param pedal_pct: BENCH_CTRL PedalPosition, %.
    :param disengage: TC1 DisengageDrivelineRequest.
    :param run_state: BENCH_CTRL BenchRunState.
    """

    gear: int
    mode: DriveMode = DriveMode.HYBRID
    demand_nm: float = DEFAULT_DEMAND_NM
    pedal_pct: float = 0.0
    disengage: bool = False
    run_state: RunState = RunState.RUN

    def signals(self, name: str) -> dict[str, float]:
        """The physical signal values of ``name`` (``BENCH_CTRL`` or ``TC1``)."""
        if name == "BENCH_CTRL":
            return bench_ctrl_signals(self.run_state, self.mode, self.pedal_pct, self.demand_nm)
        if name == "TC1":
            return tc1_signals(self.gear, self.disengage)
        raise KeyError(f"bench send does not send {name}")


class CommandFrames:
    """The frames of a :class:`Command` due at a time, with the bench's counters."""

    def __init__(self, contract: Contract) -> None:
        self.packer = Packer(contract, "BENCH")
        self.cycles_ms = {name: contract.message(name).cycle_ms for name in SENT}
        self.period_ms = math.gcd(*self.cycles_ms.values())

    def due(self, t_ms: int, command: Command) -> list[can.Message]:
        """The frames due at ``t_ms`` (a multiple of :attr:`period_ms`), BENCH_CTRL first."""
        return [
            self.packer.pack(name, command.signals(name))
            for name in SENT
            if t_ms % self.cycles_ms[name] == 0
        ]


@dataclass
class SendOutcome:
    """What a send did and heard."""

    frames_sent: int = 0
    duration_s: float = 0.0
    #: ETC2 TransCurrentGear, the latest heard (``None``: no ETC2 heard)
    current_gear: int | None = None
    #: seconds from the first frame sent until ETC2 first reported the requested gear
    gear_reached_s: float | None = None
    interrupted: bool = False


class _Listener:
    """ETC2's current gear, and the lockstep SIM_SYNC, from the frames heard."""

    def __init__(self, contract: Contract) -> None:
        self.etc2 = contract.message("ETC2")
        self.sim_sync = contract.message("SIM_SYNC")
        self.gear: int | None = None

    def hear(self, msg: can.Message) -> None:
        if msg.is_error_frame or msg.is_remote_frame or not msg.is_extended_id:
            return
        pgn = (msg.arbitration_id >> 8) & 0x3FFFF
        if pgn == self.sim_sync.pgn:
            raise SendError(
                "the bus runs in lockstep (SIM_SYNC heard): bench send drives realtime "
                "nodes only (tcu/plant-node --clock realtime); in lockstep use bench run "
                "--attach --session N"
            )
        if pgn == self.etc2.pgn and len(msg.data) == self.etc2.dlc:
            try:
                signals = self.etc2.message.decode(bytes(msg.data), decode_choices=False)
            except Exception:  # garbage is never acted on
                return
            if isinstance(signals, dict):
                value = signals["TransCurrentGear"]
                if not isinstance(value, int | float):
                    return
                gear = int(value)
                self.gear = gear if gear in GEARS else self.gear


def present_gear(bus: can.BusABC, contract: Contract, wait_s: float = PRESENT_GEAR_WAIT_S) -> int:
    """The gear ETC2 reports within ``wait_s``.

    :raises SendError: no ETC2 heard, or the bus is in lockstep.
    """
    listener = _Listener(contract)
    end = time.monotonic() + wait_s
    while (left := end - time.monotonic()) > 0:
        msg = bus.recv(timeout=left)
        if msg is not None:
            listener.hear(msg)
            if listener.gear is not None:
                return listener.gear
    raise SendError(
        f"no ETC2 heard in {wait_s:g} s to learn the present gear: is a realtime TCU on "
        "this bus? (or give --gear N)"
    )


def send(
    bus: can.BusABC,
    contract: Contract,
    command: Command,
    duration_s: float,
    *,
    end: bool = False,
    stop: StopFlag | None = None,
    clock: Callable[[], float] = time.monotonic,
) -> SendOutcome:
    """Send ``command`` at the DBC cycle times for ``duration_s``, reading ETC2 meanwhile.

    :param end: send BENCH_CTRL End once at the end (realtime ``tcu`` and ``plant-node``
        exit on it).
    :param stop: set by SIGINT/SIGTERM: stops early (``interrupted``).
    :raises SendError: the bus runs in lockstep (SIM_SYNC heard).
    :raises can.CanError: a frame could not be sent.
    """
    frames = CommandFrames(contract)
    listener = _Listener(contract)
    outcome = SendOutcome()
    period_s = frames.period_ms / 1000.0
    ticks = max(1, math.ceil(duration_s * 1000.0 / frames.period_ms))
    t0 = clock()
    for k in range(ticks):
        deadline = t0 + k * period_s
        while (left := deadline - clock()) > 0:  # listen until the frame is due
            msg = bus.recv(timeout=min(left, 0.01))
            if msg is not None:
                _heard(listener, msg, command, outcome, clock() - t0)
            if stop:
                break
        if stop:
            outcome.interrupted = True
            break
        for msg in frames.due(k * frames.period_ms, command):
            bus.send(msg)
            outcome.frames_sent += 1
    # the last cycle's listening time
    last = t0 + ticks * period_s
    while not stop and (left := last - clock()) > 0:
        msg = bus.recv(timeout=min(left, 0.01))
        if msg is not None:
            _heard(listener, msg, command, outcome, clock() - t0)
    if end:
        ended = replace(command, run_state=RunState.END)
        bus.send(frames.packer.pack("BENCH_CTRL", ended.signals("BENCH_CTRL")))
        outcome.frames_sent += 1
    outcome.duration_s = clock() - t0
    return outcome


def _heard(
    listener: _Listener, msg: can.Message, command: Command, outcome: SendOutcome, t_s: float
) -> None:
    listener.hear(msg)
    outcome.current_gear = listener.gear
    if outcome.gear_reached_s is None and listener.gear == command.gear:
        outcome.gear_reached_s = t_s


# ------------------------------------------------------------------ command line

_LOCKSTEP_NOTE = (
    "Drives a TCU and plant on the wall clock (tcu --clock realtime, plant-node --clock "
    "realtime) in place of the bench: TC1 and BENCH_CTRL (run state Run) under the "
    "bench's address 0xF9, with the project's counters and CRCs, at their DBC cycle "
    "times (TC1 50 ms, BENCH_CTRL 100 ms; a receiver times a message out after 3 cycles) "
    "for --duration seconds. A bench in lockstep cannot be driven this way: lockstep "
    "nodes step on the plant's SIM frames, and a bench takes part with bench run --attach "
    "--session N. Do not run it beside a bench run on the same bus: two senders under "
    "0xF9 are an address conflict. Exit status: 0 done (shift: the gear reached), "
    "1 a bus that cannot be opened, a lockstep bus, no ETC2, the gear not reached, "
    "2 a bad argument, 130 interrupted. The frames are documented in docs/e2e.md."
)


def _number(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{text!r} is not a number") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"{text!r} is not finite")
    return value


def _add_common(parser: argparse.ArgumentParser) -> None:
    add_bus_location_arguments(parser, "bus (as tcu and plant-node take it)")
    parser.add_argument(
        "--mode",
        choices=list(MODES),
        default="hybrid",
        help="BENCH_CTRL drive mode request (default hybrid)",
    )
    parser.add_argument(
        "--demand",
        type=_number,
        default=DEFAULT_DEMAND_NM,
        metavar="NM",
        help=f"driver torque demand at the gearbox input, Nm (default {DEFAULT_DEMAND_NM:g})",
    )
    parser.add_argument(
        "--pedal", type=_number, default=0.0, metavar="PCT", help="pedal position, %% (default 0)"
    )
    parser.add_argument(
        "--duration",
        type=_number,
        default=3.0,
        metavar="S",
        help="seconds to keep sending (default 3)",
    )
    parser.add_argument(
        "--end",
        action="store_true",
        help="send BENCH_CTRL End at the end: realtime tcu and plant-node exit on it",
    )


def add_parsers(sub: argparse._SubParsersAction) -> None:
    """Register ``send`` and ``shift`` on the ``bench`` command line."""
    send_p = sub.add_parser(
        "send",
        help="send TC1 and BENCH_CTRL to a realtime TCU and plant (in place of the bench)",
        description=_LOCKSTEP_NOTE,
    )
    send_p.add_argument(
        "--gear",
        type=int,
        metavar="N",
        help="requested gear 0..8 (default: the present one, read from ETC2)",
    )
    send_p.add_argument("--disengage", action="store_true", help="TC1 disengage request")
    _add_common(send_p)
    send_p.set_defaults(handler=_cmd_send)
    shift = sub.add_parser(
        "shift",
        help="GEAR: request a gear from a realtime TCU and wait until ETC2 reports it",
        description=_LOCKSTEP_NOTE,
    )
    shift.add_argument("gear", type=int, help="the gear to shift to, 0..8 (0 = neutral)")
    _add_common(shift)
    shift.set_defaults(handler=_cmd_shift, disengage=False)


def _check(args: argparse.Namespace, contract: Contract) -> None:
    """:raises ValueError: one line naming the flag, the value and the allowed range."""
    if args.gear is not None and args.gear not in GEARS:
        raise ValueError(f"gear {args.gear}: out of range, allowed 0..8 (0 = neutral)")
    if args.duration <= 0 or args.duration > 86_400:
        raise ValueError(f"--duration {args.duration:g}: out of range, allowed 0 < S <= 86400")
    ranges = database.signal_ranges(contract.message("BENCH_CTRL").message)
    for flag, signal, value in (
        ("--demand", "DriverTorqueDemand", args.demand),
        ("--pedal", "PedalPosition", args.pedal),
    ):
        low, high = ranges[signal]
        if not low <= value <= high:
            raise ValueError(f"{flag} {value:g}: out of range, allowed {low:g}..{high:g}")


def _say(line: str) -> None:
    """One line on stderr."""
    sys.stderr.write(line + "\n")


def _cmd_send(args: argparse.Namespace) -> int:
    return _run(args, prog="bench send", wait_for_gear=False)


def _cmd_shift(args: argparse.Namespace) -> int:
    return _run(args, prog="bench shift", wait_for_gear=True)


def _run(args: argparse.Namespace, *, prog: str, wait_for_gear: bool) -> int:
    contract = database.load()
    try:
        _check(args, contract)
    except ValueError as exc:
        _say(f"{prog}: {exc}")
        return 2
    stop = StopFlag().install()
    try:
        config = resolve(args.interface, args.channel, bus_options(args))
        bus = open_bus(config)
    except BusLayerError as exc:
        stop.restore()
        _say(f"{prog}: {exc}")
        return 1
    try:
        gear = args.gear if args.gear is not None else present_gear(bus, contract)
        command = Command(
            gear=gear,
            mode=MODES[args.mode],
            demand_nm=args.demand,
            pedal_pct=args.pedal,
            disengage=args.disengage,
        )
        _say(f"{prog}: {config.describe()}: gear {gear}, {args.mode}, {args.demand:g} Nm, "
             f"for {args.duration:g} s")
        outcome = send(bus, contract, command, args.duration, end=args.end, stop=stop)
    except SendError as exc:
        _say(f"{prog}: {exc}")
        return 1
    except can.CanError as exc:
        _say(f"{prog}: cannot send on {config.describe()}: {exc}".replace("\n", " "))
        return 1
    finally:
        stop.restore()
        bus.shutdown()
    heard = "no ETC2 heard" if outcome.current_gear is None else f"ETC2 gear {outcome.current_gear}"
    _say(f"{prog}: sent {outcome.frames_sent} frames in {outcome.duration_s:.1f} s; {heard}")
    if outcome.interrupted:
        _say(f"{prog}: interrupted")
        return 130
    if wait_for_gear:
        if outcome.gear_reached_s is None:
            _say(f"{prog}: the TCU did not report gear {gear} within {args.duration:g} s "
                 f"(ETC2: {outcome.current_gear})")
            return 1
        sys.stdout.write(f"gear {gear} after {outcome.gear_reached_s:.2f} s\n")
    return 0
