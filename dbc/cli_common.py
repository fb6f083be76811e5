"""Command-line pieces shared by the three programs (bench, tcu, plant-node)."""

from __future__ import annotations

import argparse
import enum


class Clock(enum.StrEnum):
    """Which clock a node runs on (the node runtime's drivers)."""

    LOCKSTEP = "lockstep"  # the plant is the time master, SIM_SYNC/SIM_ACK (simulation)
    REALTIME = "realtime"  # each node on the wall clock (HIL)


CLOCKS = tuple(c.value for c in Clock)


def add_bus_location_arguments(
    parser: argparse.ArgumentParser, title: str = "bus"
) -> argparse._ArgumentGroup:
    """``--interface``, ``--channel``, ``--port`` and ``--bitrate``: where the bus is
    (read by :func:`bus_options` and :func:`dbc.transport.resolve`).

    :returns: the argument group, for callers that add more to it.
    """
    group = parser.add_argument_group(title)
    group.add_argument(
        "--interface",
        help="python-can interface: udp_multicast (alias udp; default), socketcan (alias vcan), "
        "virtual, pcan, kvaser, vector, ...; else python-can's CAN_INTERFACE / ~/.canrc",
    )
    group.add_argument(
        "--channel",
        help="channel: multicast group for udp (default 239.74.163.2), vcan0/can0 for socketcan",
    )
    group.add_argument("--port", type=int, help="udp_multicast port (default 43113)")
    group.add_argument("--bitrate", type=int, help="bit rate of a real CAN card (bit/s)")
    return group


def add_daq_arguments(parser: argparse.ArgumentParser, title: str = "DAQ channel") -> None:
    """``--daq-channel`` and ``--daq-port``: a second bus for the DAQ stream
    (:func:`dbc.transport.daq_config`; docs/design.md section 3)."""
    group = parser.add_argument_group(title)
    group.add_argument(
        "--daq-channel",
        metavar="CH",
        help="send the DAQ stream on a second bus of the same interface: a multicast group "
        "for udp, vcan1/can1 for socketcan (lockstep: with a copy of each SIM_SYNC as its "
        "tick); default: DAQ on the control bus",
    )
    group.add_argument(
        "--daq-port",
        type=int,
        metavar="P",
        help="udp_multicast port of the DAQ channel (default: the control port + 1)",
    )


def add_bus_arguments(parser: argparse.ArgumentParser) -> None:
    """The bus (:func:`add_bus_location_arguments`), ``--clock``, the lockstep
    time-outs, ``--session`` and ``--stats-file``: what a node process takes."""
    group = add_bus_location_arguments(parser)
    group.add_argument(
        "--clock",
        choices=CLOCKS,
        default="lockstep",
        help="lockstep: the plant is the time master (simulation); realtime: wall clock (HIL)",
    )
    group.add_argument(
        "--lockstep-timeout",
        type=float,
        default=2.0,
        metavar="S",
        help="seconds of wall time to wait for a lockstep partner (default 2)",
    )
    group.add_argument(
        "--stats-file",
        metavar="PATH",
        help="write the runtime's figures (ticks, CPU, lateness, deadline misses) as JSON",
    )
    group.add_argument(
        "--session",
        metavar="N",
        help="lockstep: the run's session value, 1..65535 (bench run gives its nodes one per "
        "run; with bench run --attach use the one given there); default $HEVAMT_SESSION, else "
        "none (0: takes part only with nodes started without one)",
    )
    group.add_argument(
        "--join-timeout",
        type=float,
        default=30.0,
        metavar="S",
        help="seconds to wait for every lockstep node to join at start-up (default 30)",
    )


def bus_options(args: argparse.Namespace) -> dict[str, int]:
    """Extra python-can keyword arguments from the parsed bus flags."""
    options: dict[str, int] = {}
    if args.port is not None:
        options["port"] = args.port
    if args.bitrate is not None:
        options["bitrate"] = args.bitrate
    return options
