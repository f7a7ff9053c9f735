"""Node start-up: the project's DDS profile, and what a killed node costs the graph.

A node that dies without leaving (SIGKILL) stays in the graph, matched by every writer,
until its DDS participant lease runs out: 20 s by Fast DDS's default, during which the
lockstep loop ran at 800-1,800 samples/s instead of ~6,000 (issue 11, item 3). The
node executables announce a 3 s lease (dr_common/ros/fastdds_profiles.xml), so the
others drop a killed node within that lease.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

rclpy = pytest.importorskip('rclpy')

from dr_adaptation.experiment import free_domain  # noqa: E402
from dr_common.ros.node_runtime import DDS_PROFILES, use_project_dds_profile  # noqa: E402
from rclpy.context import Context  # noqa: E402

pytestmark = pytest.mark.ros

BIN = Path(sys.executable).parent
#: The profile's lease [s] and what a loaded machine may add before the others notice.
LEASE_S = 3.0
SLACK_S = 5.0
#: Fast DDS's default lease [s]: what the killed node would cost without the profile.
DEFAULT_LEASE_S = 20.0


def test_the_profile_is_used_unless_the_user_chose_one() -> None:
    environ: dict[str, str] = {}
    assert use_project_dds_profile(environ)
    assert environ['FASTRTPS_DEFAULT_PROFILES_FILE'] == str(DDS_PROFILES)
    assert DDS_PROFILES.is_file() and '<sec>3</sec>' in DDS_PROFILES.read_text()
    mine = {'FASTRTPS_DEFAULT_PROFILES_FILE': '/etc/my_profiles.xml'}
    assert not use_project_dds_profile(mine) and mine['FASTRTPS_DEFAULT_PROFILES_FILE'] == \
        '/etc/my_profiles.xml'
    assert not use_project_dds_profile({'RMW_IMPLEMENTATION': 'rmw_cyclonedds_cpp'})


def test_a_killed_node_leaves_the_graph_within_its_lease() -> None:
    domain = free_domain()
    env = {key: value for key, value in os.environ.items()
           if key != 'FASTRTPS_DEFAULT_PROFILES_FILE'}
    env['ROS_DOMAIN_ID'] = str(domain)
    node = subprocess.Popen([str(BIN / 'adaptation_supervisor')], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    context = Context()
    rclpy.init(context=context, domain_id=domain)
    try:
        observer = rclpy.create_node('lease_observer', context=context)

        def present() -> bool:
            return 'adaptation_supervisor' in observer.get_node_names()

        deadline = time.monotonic() + 30.0
        while not present():
            assert time.monotonic() < deadline, 'the node never showed up'
            time.sleep(0.05)
        time.sleep(1.0)  # past its start-up
        node.send_signal(signal.SIGKILL)
        node.wait(timeout=10.0)
        killed = time.monotonic()
        while present() and time.monotonic() - killed < DEFAULT_LEASE_S:
            time.sleep(0.05)
        gone_after = time.monotonic() - killed
        assert not present(), 'still in the graph after the default lease'
        assert gone_after < LEASE_S + SLACK_S, gone_after
    finally:
        if node.poll() is None:
            node.kill()
        rclpy.try_shutdown(context=context)
