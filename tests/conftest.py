"""Shared fixtures."""

from __future__ import annotations

import itertools
import os

import pytest

from dbc.errors import TransportError
from dbc.transport import _check_udp_route, private_udp_endpoint

_runs = itertools.count()


@pytest.fixture
def udp_endpoint() -> tuple[str, int]:
    """A private multicast group and port for one test (parallel runs never mix).

    Needs a multicast route (``scripts/isolated-net`` gives one). Without it the
    test is skipped, unless ``HEVAMT_REQUIRE_UDP=1`` (set by ``.ci/run``) makes
    the missing route a failure.
    """
    group, port = private_udp_endpoint(os.getpid() + next(_runs))
    try:
        _check_udp_route(group, port)
    except TransportError as exc:
        if os.environ.get("HEVAMT_REQUIRE_UDP") == "1":
            pytest.fail(f"udp_multicast unavailable: {exc}")
        pytest.skip(f"udp_multicast unavailable (run inside scripts/isolated-net): {exc}")
    return group, port
