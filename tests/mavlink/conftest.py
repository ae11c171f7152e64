"""Fixtures for the MAVLink tests: free loopback ports and fake vehicles that always get closed."""

from __future__ import annotations

from collections.abc import Callable, Iterator

import pytest

from tests.mavlink.fake_vehicle import FakeConfig, FakeVehicle
from tests.ports import free_udp_port


@pytest.fixture
def udp_port() -> int:
    return free_udp_port()


@pytest.fixture
def make_fake() -> Iterator[Callable[..., FakeVehicle]]:
    fakes: list[FakeVehicle] = []

    def make(port: int, **config: object) -> FakeVehicle:
        fake = FakeVehicle(port, FakeConfig(**config))  # type: ignore[arg-type]
        fakes.append(fake)
        return fake

    yield make
    for fake in fakes:
        fake.close()
