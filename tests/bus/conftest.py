"""Fixtures of the bus tests: a namespace nobody else uses (removed afterwards), the channel table."""

from __future__ import annotations

import contextlib
import os
import uuid
from collections.abc import Iterator

import pytest
from bus_helpers import CHANNELS_YAML

from ballu_rt.bus import Bus, ChannelTable, SegmentNotFound


@pytest.fixture
def ns() -> Iterator[str]:
    name = f"pytest-{os.getpid()}-{uuid.uuid4().hex[:8]}"
    yield name
    with contextlib.suppress(SegmentNotFound):
        Bus.remove(name)


@pytest.fixture(scope="session")
def table() -> ChannelTable:
    return ChannelTable.load(CHANNELS_YAML)
