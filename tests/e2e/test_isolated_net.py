"""``scripts/isolated-net`` as an unprivileged user: an unprivileged user namespace
with its own network namespace (only lo, multicast routed over it), or one line and
exit 3 where the system refuses it. As root it keeps ``ip netns`` (every udp test
that runs under it covers that way)."""

from __future__ import annotations

import os
import shutil
import subprocess
import tempfile
from collections.abc import Iterator
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "scripts" / "isolated-net"
NOBODY = 65534

#: opens a UDP multicast socket on 239.x, sends to itself, prints what it received
MULTICAST_SELF_TEST = """
import socket, struct
group, port = "239.74.163.201", 45871
rx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM, socket.IPPROTO_UDP)
rx.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
rx.bind(("", port))
mreq = struct.pack("4sl", socket.inet_aton(group), socket.INADDR_ANY)
rx.setsockopt(socket.IPPROTO_IP, socket.IP_ADD_MEMBERSHIP, mreq)
rx.settimeout(5)
tx = socket.socket(socket.AF_INET, socket.SOCK_DGRAM, socket.IPPROTO_UDP)
tx.sendto(b"frame over lo", (group, port))
print("received", rx.recv(64).decode())
"""


def _unprivileged() -> list[str]:
    """The prefix that runs a command as an unprivileged user: none when the tests
    already run as one; as root ``setpriv`` to nobody (skipped without it)."""
    if os.geteuid() != 0:
        return []
    if Path("/proc/self/uid_map").read_text().split() != ["0", "0", "4294967295"]:
        pytest.skip(
            "root of a user namespace only (under isolated-net as a normal user): no "
            "unprivileged user is mapped here; run this test outside isolated-net"
        )
    if shutil.which("setpriv") is None:
        pytest.skip("running as root and no setpriv (util-linux) to become an unprivileged user")
    return ["setpriv", f"--reuid={NOBODY}", f"--regid={NOBODY}", "--clear-groups"]


def _run(*argv: str, env: dict[str, str] | None = None) -> subprocess.CompletedProcess[str]:
    return subprocess.run(  # noqa: PLW1510 - the return code is asserted
        [*_unprivileged(), *argv], capture_output=True, text=True, timeout=60, cwd="/",
        env=env,
    )


@pytest.fixture
def userns() -> None:
    """Skips, with the reason, where an unprivileged user cannot run the script or
    the system refuses unprivileged user namespaces."""
    if shutil.which("ip") is None or shutil.which("unshare") is None:
        pytest.skip("needs iproute2 (ip) and util-linux (unshare)")
    if _run("test", "-x", str(SCRIPT)).returncode != 0:
        pytest.skip(f"an unprivileged user cannot run {SCRIPT} (a folder not readable by others)")
    probe = _run("unshare", "--user", "--map-root-user", "--net", "true")
    if probe.returncode != 0:
        pytest.skip(f"unprivileged user namespaces refused here: {probe.stderr.strip()}")


@pytest.fixture
def shared_dir() -> Iterator[Path]:
    """A folder the unprivileged user may write to (pytest's tmp_path is root's only)."""
    path = Path(tempfile.mkdtemp(prefix="isolated-net-"))
    path.chmod(0o777)
    try:
        yield path
    finally:
        shutil.rmtree(path, ignore_errors=True)


@pytest.mark.usefixtures("userns")
def test_multicast_reaches_the_same_namespace_as_an_unprivileged_user() -> None:
    proc = _run(str(SCRIPT), "python3", "-c", MULTICAST_SELF_TEST)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.strip() == "received frame over lo"


@pytest.mark.usefixtures("userns")
def test_the_namespace_has_only_lo_and_files_belong_to_the_user(shared_dir: Path) -> None:
    out = shared_dir / "written-inside"
    proc = _run(str(SCRIPT), "sh", "-c", f"ip -o link; ip route; id -u; touch {out}")
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    links = [line.split(":")[1].strip() for line in lines if ": " in line and "link/" in line]
    assert links == ["lo"], proc.stdout  # nothing that leads off the machine
    assert any(line.startswith("224.0.0.0/4 dev lo") for line in lines), proc.stdout
    assert lines[-1] == "0"  # root inside the namespace only
    expected = NOBODY if os.geteuid() == 0 else os.geteuid()
    assert out.stat().st_uid == expected


@pytest.mark.usefixtures("userns")
def test_exit_status_of_the_command_is_kept() -> None:
    assert _run(str(SCRIPT), "sh", "-c", "exit 7").returncode == 7


def test_refused_user_namespaces_give_one_line_and_exit_3(shared_dir: Path) -> None:
    if _run("test", "-x", str(SCRIPT)).returncode != 0:
        pytest.skip(f"an unprivileged user cannot run {SCRIPT}")
    if shutil.which("ip") is None:
        pytest.skip("needs iproute2 (ip)")
    fake = shared_dir / "unshare"
    fake.write_text(
        "#!/bin/sh\necho 'unshare: unshare failed: Operation not permitted' >&2\nexit 1\n"
    )
    fake.chmod(0o755)
    env = {"PATH": f"{shared_dir}:/usr/sbin:/usr/bin:/sbin:/bin"}
    proc = _run(str(SCRIPT), "true", env=env)
    assert proc.returncode == 3
    assert proc.stdout == ""
    [line] = proc.stderr.splitlines()
    assert line.startswith("isolated-net: not root and this system refuses unprivileged user")
    assert "Operation not permitted" in line and "run it as root" in line
    assert line.endswith("not run")
