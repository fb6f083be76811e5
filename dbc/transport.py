"""Opening a CAN bus from flags or python-can's own configuration.

Resolution order (python-can's, with the project's defaults last):

1. ``--interface`` / ``--channel`` flags (and extra options such as ``port``);
2. python-can configuration: ``CAN_INTERFACE``, ``CAN_CHANNEL``, ``CAN_CONFIG``
   environment variables, ``~/.canrc`` / ``can.conf`` files;
3. defaults: ``udp_multicast`` across processes (no kernel module, no root),
   ``virtual`` inside one process, ``vcan0`` for ``socketcan``.

A bus that cannot be opened raises :class:`~dbc.errors.TransportError` whose
message is one line naming the problem and its fix; callers print it and
exit non-zero, never a traceback.
"""

from __future__ import annotations

import errno
import ipaddress
import os
import socket
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

import can

from dbc.errors import TransportError

#: Names accepted for the transport besides python-can's interface names.
ALIASES = {"udp": "udp_multicast", "vcan": "socketcan"}
#: Default multicast group: python-can's IPv4 default (administratively scoped
#: 239/8, never routed off the site; python-can sends with TTL 1, so not even
#: off the local link).
DEFAULT_UDP_GROUP = "239.74.163.2"
DEFAULT_UDP_PORT = 43113
#: Environment variable that lets udp_multicast frames leave the host. Off by
#: default: a bench run stays on this machine unless asked otherwise.
ALLOW_LAN_ENV = "HEVAMT_UDP_ALLOW_LAN"
DEFAULT_VIRTUAL_CHANNEL = "hev_amt"
DEFAULT_SOCKETCAN_CHANNEL = "vcan0"
#: the block private run groups are chosen from (:func:`private_udp_endpoint`)
PRIVATE_UDP_BLOCK = "239.74.163.0/24"
BITRATE = 1_000_000  # bit/s, the private powertrain bus of the contract

VCAN_FIX = (
    "create it with 'sudo modprobe vcan && sudo ip link add dev vcan0 type vcan && "
    "sudo ip link set up vcan0', or use --interface udp_multicast"
)


@dataclass(frozen=True)
class BusConfig:
    """A resolved bus configuration: python-can interface, channel and options."""

    interface: str
    channel: str
    options: Mapping[str, Any] = field(default_factory=dict)

    def describe(self) -> str:
        """Short human-readable form, e.g. ``udp_multicast 239.74.163.2:43113``."""
        if self.interface == "udp_multicast":
            return f"udp_multicast {self.channel}:{self.options.get('port', DEFAULT_UDP_PORT)}"
        return f"{self.interface} {self.channel}"

    def with_options(self, **options: Any) -> BusConfig:
        merged = dict(self.options)
        merged.update(options)
        return BusConfig(self.interface, self.channel, merged)


def _default_channel(interface: str) -> str:
    return {
        "udp_multicast": DEFAULT_UDP_GROUP,
        "virtual": DEFAULT_VIRTUAL_CHANNEL,
        "socketcan": DEFAULT_SOCKETCAN_CHANNEL,
    }.get(interface, "")


def _python_can_configured() -> bool:
    """True if python-can's environment or config files name an interface."""
    sources = [can.util.load_environment_config(), can.util.load_file_config()]
    return any(src.get("interface") or src.get("bustype") for src in sources)


def resolve(
    interface: str | None = None,
    channel: str | None = None,
    options: Mapping[str, Any] | None = None,
    default_interface: str = "udp_multicast",
) -> BusConfig:
    """Resolve the bus to open from flags, python-can configuration and defaults.

    :param interface: python-can interface name or an alias (``udp``, ``vcan``).
    :param channel: channel (multicast group, ``vcan0``, ``PCAN_USBBUS1`` ...).
    :param options: extra keyword arguments for :class:`can.Bus` (``port``, ``bitrate``).
    :param default_interface: used when neither flags nor configuration name one.
    :raises TransportError: if python-can's configuration names an unknown interface.
    """
    extra = dict(options or {})
    if interface is None and _python_can_configured():
        try:
            config = can.util.load_config()
        except can.CanInterfaceNotImplementedError as exc:
            raise TransportError(f"python-can configuration: {exc}") from None
        configured = config.get("interface")
        if configured:
            interface = str(configured)
            if channel is None and config.get("channel") is not None:
                channel = str(config["channel"])
            for key, value in config.items():
                if key not in ("interface", "channel") and value is not None:
                    extra.setdefault(key, value)
    name = ALIASES.get(interface or default_interface, interface or default_interface)
    if not channel:
        channel = _default_channel(name)
    if name == "udp_multicast":
        extra.setdefault("port", DEFAULT_UDP_PORT)
        extra.setdefault("fd", False)  # classic CAN, as the contract
    return BusConfig(name, channel, extra)


def daq_config(control: BusConfig, channel: str, port: int | None = None) -> BusConfig:
    """The second bus of ``--daq-channel``: the control bus's interface and options on
    ``channel`` (a multicast group for udp, e.g. ``vcan1`` for socketcan); for udp on
    ``port``, by default the control port + 1 (python-can binds the port on every
    address, so a second group on the same port would hear the control bus too).

    :raises TransportError: the same channel as the control bus, or a port given for
        an interface without ports, or the control bus's udp port (one line).
    """
    if control.interface == "udp_multicast":
        control_port = int(control.options.get("port", DEFAULT_UDP_PORT))
        daq_port = port if port is not None else control_port + 1
        if daq_port == control_port:
            raise TransportError(
                f"--daq-port {daq_port} is the control bus's port: udp_multicast binds the "
                "port on every group, so the DAQ channel needs a port of its own"
            )
        if not 1 <= daq_port <= 65535:
            raise TransportError(f"--daq-port {daq_port}: not a udp port (1..65535)")
        return BusConfig(control.interface, channel, {**control.options, "port": daq_port})
    if port is not None:
        raise TransportError("--daq-port is for udp_multicast; other buses take --daq-channel only")
    if channel == control.channel:
        raise TransportError(
            f"--daq-channel {channel} is the control bus itself: give a second channel "
            "(e.g. vcan1 beside vcan0, can1 beside can0)"
        )
    return BusConfig(control.interface, channel, dict(control.options))


def _check_udp_route(group: str, port: int) -> None:
    """Fail early, without sending anything, if the multicast group has no route."""
    try:
        address = ipaddress.ip_address(group)
    except ValueError:
        raise TransportError(
            f"udp_multicast channel must be a multicast IP address, got {group!r} "
            f"(e.g. --channel {DEFAULT_UDP_GROUP})"
        ) from None
    if not address.is_multicast:
        raise TransportError(f"{group} is not a multicast address (use 224.0.0.0/4 or ff00::/8)")
    family = socket.AF_INET if address.version == 4 else socket.AF_INET6
    probe = socket.socket(family, socket.SOCK_DGRAM)
    try:
        probe.connect((group, port))  # a route lookup only: UDP connect sends nothing
        local = ipaddress.ip_address(probe.getsockname()[0])
    except OSError as exc:
        raise TransportError(
            f"no route for multicast group {group} ({exc.strerror}): run inside "
            "scripts/isolated-net, or add one with 'ip route add 224.0.0.0/4 dev lo'"
        ) from None
    finally:
        probe.close()
    # on a multicast route over lo the kernel picks no source address (0.0.0.0)
    if not (local.is_loopback or local.is_unspecified) and os.environ.get(ALLOW_LAN_ENV) != "1":
        # the advice fits the group in use: one of the private run groups changes every
        # run, so the route to add is their whole block
        target = PRIVATE_UDP_BLOCK if address in ipaddress.ip_network(PRIVATE_UDP_BLOCK) else group
        raise TransportError(
            f"multicast group {group} would leave this host (route via {local}): run inside "
            f"scripts/isolated-net, or route it over loopback ('ip route add {target} dev lo'), "
            f"or set {ALLOW_LAN_ENV}=1 to share the bus with other hosts"
        )


def open_bus(config: BusConfig) -> can.BusABC:
    """Open the bus described by ``config``.

    :raises TransportError: one line with the reason and the fix.
    """
    options = dict(config.options)
    if config.interface == "udp_multicast":
        _check_udp_route(config.channel, int(options.get("port", DEFAULT_UDP_PORT)))
    try:
        bus = can.Bus(interface=config.interface, channel=config.channel, **options)
    except can.CanInterfaceNotImplementedError as exc:
        known = ", ".join(sorted(can.VALID_INTERFACES))
        raise TransportError(
            f"cannot use interface {config.interface!r}: {exc} (python-can interfaces: {known})"
        ) from None
    except (OSError, can.CanError) as exc:
        raise TransportError(_explain(config, exc)) from None
    except (ValueError, TypeError, ImportError) as exc:
        raise TransportError(f"cannot open {config.describe()}: {exc}") from None
    if config.interface == "udp_multicast":
        _enlarge_receive_buffer(bus)
    return bus


#: Receive buffer asked for udp_multicast sockets, bytes: about 10 000 frames, so a
#: node descheduled for a few hundred ms on a busy machine loses none.
UDP_RECEIVE_BUFFER = 8 * 1024 * 1024


def _enlarge_receive_buffer(bus: can.BusABC) -> None:
    """Give a udp_multicast bus a large socket receive buffer.

    python-can does not expose the option; the socket is reached through its
    ``_multicast._socket`` attribute (python-can 4.x). The kernel caps
    ``SO_RCVBUF`` at ``net.core.rmem_max``; root may exceed it with
    ``SO_RCVBUFFORCE``. Failure leaves the default buffer (and frame loss is still
    detected by the E2E counters and recovered from by the lockstep resend).
    """
    sock = getattr(getattr(bus, "_multicast", None), "_socket", None)
    if not isinstance(sock, socket.socket):
        return
    force = getattr(socket, "SO_RCVBUFFORCE", None)
    for option in (force, socket.SO_RCVBUF):
        if option is None:
            continue
        try:
            sock.setsockopt(socket.SOL_SOCKET, option, UDP_RECEIVE_BUFFER)
            return
        except OSError:
            continue


def _explain(config: BusConfig, exc: Exception) -> str:
    code = exc.errno if isinstance(exc, OSError) else None
    text = str(exc).replace("\n", " ")
    if config.interface == "socketcan":
        if code == errno.EAFNOSUPPORT or "Address family not supported" in text:
            return (
                "this kernel has no SocketCAN (address family AF_CAN not supported): "
                "use --interface udp_multicast, or a Linux kernel with the vcan module"
            )
        if code == errno.ENODEV or "No such device" in text:
            return f"SocketCAN interface {config.channel} does not exist: {VCAN_FIX}"
        if code == errno.ENETDOWN or "Network is down" in text:
            return f"SocketCAN interface {config.channel} is down: ip link set up {config.channel}"
    if config.interface == "udp_multicast" and code == errno.EADDRINUSE:
        return f"udp port {config.options.get('port')} is in use without SO_REUSEPORT: pick another"
    return f"cannot open {config.describe()}: {text}"


def private_udp_endpoint(seed: int | None = None) -> tuple[str, int]:
    """A multicast group and port for one run, so parallel runs never mix.

    The port is one the kernel reports free right now; the group's last octet
    varies with ``seed`` (the process id by default) within 239.74.163.0/24.
    """
    probe = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        probe.bind(("", 0))
        port = int(probe.getsockname()[1])
    finally:
        probe.close()
    octet = 1 + ((seed if seed is not None else os.getpid()) % 254)
    return str(ipaddress.ip_network(PRIVATE_UDP_BLOCK)[octet]), port
