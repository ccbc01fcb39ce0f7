"""Fixtures of the SITL tests: a running server and a UDP ground station on free ports."""

from __future__ import annotations

from collections.abc import Iterator

import pytest

from sitl_stub.config import SitlConfig
from sitl_stub.server import SitlServer
from tests.conftest import free_port
from tests.sitl_stub.helpers import UdpClient


@pytest.fixture
def gcs_port() -> int:
    return free_port()


@pytest.fixture
def gcs(gcs_port: int) -> Iterator[UdpClient]:
    client = UdpClient(gcs_port)
    yield client
    client.close()


@pytest.fixture
def vehicle(gcs: UdpClient, gcs_port: int) -> Iterator[SitlServer]:
    server = SitlServer(SitlConfig(mavlink=f"udpout:127.0.0.1:{gcs_port}", speedup=5.0)).start()
    yield server
    server.stop()
    assert server.error is None
