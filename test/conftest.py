"""Fixtures shared by every test of the workspace."""

from __future__ import annotations

import os
from collections.abc import Iterator

import pytest

# ROS 2 domain IDs that are safe on Linux with the default port mapping are 0..101;
# 0 is every ROS 2 process's default, so tests stay off it.
_ROS_DOMAIN_IDS = 101


@pytest.fixture(scope='session', autouse=True)
def isolated_ros_environment() -> Iterator[dict[str, str]]:
    """Give this test session its own ROS 2 graph.

    Sets, for the whole session and every process it starts, a ``ROS_DOMAIN_ID`` in
    1..101 derived from the pid (two sessions running side by side do not see each
    other's nodes) and localhost-only discovery.

    Yields
    ------
    dict of str to str
        The variables set.
    """
    values = {
        'ROS_DOMAIN_ID': str(1 + os.getpid() % _ROS_DOMAIN_IDS),
        'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST',
    }
    with pytest.MonkeyPatch.context() as patch:
        for name, value in values.items():
            patch.setenv(name, value)
        # An inherited static peer list would reach beyond localhost.
        patch.delenv('ROS_STATIC_PEERS', raising=False)
        yield values
