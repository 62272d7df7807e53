from __future__ import annotations

import pytest

from .synthetic import synthetic_dataset


@pytest.fixture(scope="session")
def synthetic():
    return synthetic_dataset()
