"""Fixtures shared by every test of the workspace."""

from __future__ import annotations

import os
from collections.abc import Callable, Iterator
from typing import Any

import pytest

# ROS 2 domain IDs that are safe on Linux with the default port mapping are 0..101;
# 0 is every ROS 2 process's default, so tests stay off it.
_ROS_DOMAIN_IDS = 101


@pytest.fixture(scope='session', autouse=True)
def isolated_ros_environment() -> Iterator[dict[str, str]]:
    """Give this test session its own ROS 2 graph.

    Sets, for the whole session and every process it starts, a ``ROS_DOMAIN_ID`` in
    1..101 where no other node was seen (two sessions running side by side do not see
    each other's nodes) and localhost-only discovery.

    Yields
    ------
    dict of str to str
        The variables set.
    """
    _use_the_project_dds_profile()
    values = {
        'ROS_DOMAIN_ID': str(_session_domain()),
        'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST',
    }
    with pytest.MonkeyPatch.context() as patch:
        for name, value in values.items():
            patch.setenv(name, value)
        # An inherited static peer list would reach beyond localhost.
        patch.delenv('ROS_STATIC_PEERS', raising=False)
        yield values


def _use_the_project_dds_profile() -> None:
    """Use the nodes' Fast DDS profile in this session too (its in-process graphs)."""
    try:
        from dr_common.ros.node_runtime import use_project_dds_profile
    except ImportError:  # no rclpy: the ROS-free tests
        return
    use_project_dds_profile()


def _session_domain() -> int:
    """Pick a ROS domain where no other participant runs, else one from the pid.

    Two sessions on one machine would share a pid-derived domain about once in 101;
    dr_adaptation.experiment.free_domain sees the other session's participants (their
    bound RTPS ports) and moves on. If it fails, the pid decides.
    """
    try:
        from dr_adaptation.experiment import free_domain
    except ImportError:
        return 1 + os.getpid() % _ROS_DOMAIN_IDS
    previous = os.environ.get('ROS_AUTOMATIC_DISCOVERY_RANGE')
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    try:
        return free_domain()
    except Exception:  # noqa: BLE001 -- no middleware here: the pid decides
        return 1 + os.getpid() % _ROS_DOMAIN_IDS
    finally:
        if previous is None:
            os.environ.pop('ROS_AUTOMATIC_DISCOVERY_RANGE', None)
        else:
            os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = previous


@pytest.fixture
def closing() -> Iterator[Callable[[Any], Any]]:
    """Register test objects (node harnesses, loops, graphs) to be closed at teardown.

    ``closing(item)`` returns ``item``; every registered item's ``close()`` is called
    after the test, in the order they were made, whether the test passed or not.
    """
    made: list[Any] = []

    def register(item: Any) -> Any:
        made.append(item)
        return item

    try:
        yield register
    finally:
        for item in made:
            item.close()
