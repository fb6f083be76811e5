"""Bus resolution and opening: flags, python-can configuration, one-line errors."""

from __future__ import annotations

import pytest

from dbc.errors import TransportError
from dbc.transport import (
    DEFAULT_UDP_GROUP,
    DEFAULT_UDP_PORT,
    _check_udp_route,
    open_bus,
    private_udp_endpoint,
    resolve,
)


@pytest.fixture(autouse=True)
def _no_user_config(monkeypatch: pytest.MonkeyPatch, tmp_path: object) -> None:
    for var in ("CAN_INTERFACE", "CAN_CHANNEL", "CAN_BITRATE", "CAN_CONFIG"):
        monkeypatch.delenv(var, raising=False)
    monkeypatch.setenv("HOME", str(tmp_path))  # no ~/.canrc


def test_defaults() -> None:
    config = resolve()
    assert (config.interface, config.channel) == ("udp_multicast", DEFAULT_UDP_GROUP)
    assert config.options == {"port": DEFAULT_UDP_PORT, "fd": False}
    assert resolve(default_interface="virtual").interface == "virtual"


@pytest.mark.parametrize(
    ("flag", "interface", "channel"),
    [
        ("udp", "udp_multicast", DEFAULT_UDP_GROUP),
        ("vcan", "socketcan", "vcan0"),
        ("socketcan", "socketcan", "vcan0"),
        ("virtual", "virtual", "hev_amt"),
    ],
)
def test_aliases_and_default_channels(flag: str, interface: str, channel: str) -> None:
    config = resolve(flag)
    assert (config.interface, config.channel) == (interface, channel)


def test_flags_win_over_python_can_environment(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CAN_INTERFACE", "virtual")
    monkeypatch.setenv("CAN_CHANNEL", "from-env")
    assert resolve().channel == "from-env" and resolve().interface == "virtual"
    assert resolve("socketcan", "can0").channel == "can0"


def test_unknown_configured_interface_is_one_line(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("CAN_INTERFACE", "nope")
    with pytest.raises(TransportError) as info:
        resolve()
    assert "nope" in str(info.value) and "\n" not in str(info.value)


def test_unknown_interface_names_the_valid_ones() -> None:
    with pytest.raises(TransportError, match=r"python-can interfaces: .*udp_multicast") as info:
        open_bus(resolve("nope"))
    assert "\n" not in str(info.value)


def test_virtual_bus_opens() -> None:
    bus = open_bus(resolve("virtual", "transport-test"))
    bus.shutdown()


def test_missing_socketcan_gives_the_fix() -> None:
    with pytest.raises(TransportError) as info:
        open_bus(resolve("socketcan", "vcan-does-not-exist"))
    text = str(info.value)
    assert "\n" not in text
    # either this kernel has no CAN at all, or the interface is missing
    assert "no SocketCAN" in text or "ip link add dev vcan0 type vcan" in text


@pytest.mark.parametrize("channel", ["10.0.0.1", "not-an-address"])
def test_udp_channel_must_be_multicast(channel: str) -> None:
    with pytest.raises(TransportError, match="multicast"):
        open_bus(resolve("udp", channel))


def test_private_endpoints_differ() -> None:
    (g1, p1), (g2, p2) = private_udp_endpoint(1), private_udp_endpoint(2)
    assert g1 != g2 and g1.startswith("239.74.163.")
    assert 0 < p1 < 65536 and 0 < p2 < 65536


@pytest.mark.udp
def test_route_check_passes_on_loopback(udp_endpoint: tuple[str, int]) -> None:
    _check_udp_route(*udp_endpoint)  # inside scripts/isolated-net the route is over lo
