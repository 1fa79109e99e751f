"""Shared fixtures for the core tests (no bpy here; see tests/blender/)."""
import os

import pytest

from xs_testutil import SHARED_DATA, room_cloud


@pytest.fixture
def room():
    return room_cloud()


@pytest.fixture
def shared_data():
    if not os.path.isdir(SHARED_DATA):
        pytest.skip(f"shared data not present at {SHARED_DATA} (only in the project's CI)")
    return SHARED_DATA
