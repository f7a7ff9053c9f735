"""plant_sim waits for its peers by name, not by a subscriber count (issue 11, item 1).

Before: ``lockstep.expected_subscribers`` counted any reader of ``displacements``, so
a plain echo stood in for the supervisor and the run went on with g = 0, exit code 0.
And a start whose first command never comes is retried (``lockstep.start_retry``).
"""

from __future__ import annotations

import time
from typing import Any

import pytest

rclpy = pytest.importorskip('rclpy')

from dr_adaptation.experiment import free_domain  # noqa: E402
from dr_common.ros.node_runtime import exit_request  # noqa: E402
from dr_common.ros.topics import ACTUATION, DISPLACEMENTS, LOOP_QOS  # noqa: E402
from dr_controller.controller_node import ControllerNode  # noqa: E402
from dr_plant_sim.plant_sim_node import EXIT_START_TIMEOUT, PlantSimNode  # noqa: E402
from rclpy.context import Context  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402

from dr_interfaces.msg import ActuationCommand, DisplacementSample  # noqa: E402

pytestmark = pytest.mark.ros

START_TIMEOUT_S = 2.0


def spin_until_exit(context: Context, nodes: list[Any],
                    plant: PlantSimNode) -> tuple[int, str] | None:
    """Spin the nodes until the plant asks to exit (or 10 s past its start timeout)."""
    executor = SingleThreadedExecutor(context=context)
    for node in nodes:
        executor.add_node(node)
    deadline = time.monotonic() + START_TIMEOUT_S + 10.0
    while exit_request([plant]) is None and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.02)
    return exit_request([plant])


def start(namespace: str = '/', supervisor_name: str | None = None,
          wait_for: list[str] | None = None, supervisor_namespace: str | None = None,
          ) -> tuple[tuple[int, str] | None, PlantSimNode]:
    """Run a plant (2 subscribers expected), a controller, an echo and maybe a named node."""
    context = Context()
    rclpy.init(context=context, domain_id=free_domain())
    nodes: list[Any] = []
    try:
        overrides = [Parameter('lockstep.start_timeout', value=START_TIMEOUT_S),
                     Parameter('lockstep.expected_subscribers', value=2),
                     Parameter('duration', value=0.05), Parameter('exit_when_done', value=True)]
        if wait_for is not None:
            overrides.append(Parameter('lockstep.wait_for_nodes', value=wait_for))
        plant = PlantSimNode(context=context, namespace=namespace,
                             parameter_overrides=overrides)
        nodes.append(plant)
        nodes.append(ControllerNode(context=context, namespace=namespace,
                                    parameter_overrides=[Parameter('lockstep', value=True)]))
        echo = rclpy.create_node('echo', context=context, namespace=namespace)
        echo.create_subscription(DisplacementSample, DISPLACEMENTS, lambda m: None, LOOP_QOS)
        nodes.append(echo)
        if supervisor_name is not None:
            nodes.append(rclpy.create_node(supervisor_name, context=context,
                                           namespace=supervisor_namespace or namespace))
        return spin_until_exit(context, nodes, plant), plant
    finally:
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown(context=context)


def test_an_echo_does_not_stand_in_for_the_supervisor() -> None:
    request, plant = start()
    assert request is not None and request[0] == EXIT_START_TIMEOUT, request
    assert 'no node adaptation_supervisor in namespace /' in request[1]
    assert plant.published == 0


def test_the_run_starts_with_the_peers_present_by_name_in_its_namespace() -> None:
    # A node of the supervisor's name stands in for it (it sends no status: the
    # lockstep controller goes on without it after its supervisor_timeout, 3 s).
    request, plant = start('/rig1', supervisor_name='adaptation_supervisor')
    assert request == (0, ''), request
    assert plant.published == plant.n_samples


def test_a_peer_in_another_namespace_does_not_count() -> None:
    request, _ = start('/rig1', supervisor_name='adaptation_supervisor',
                       supervisor_namespace='/')
    assert request is not None and 'in namespace /rig1' in request[1]


def test_wait_for_nodes_must_be_node_names() -> None:
    from dr_plant_sim.config import LockstepConfig

    with pytest.raises(ValueError, match="'rig1/dr_controller' is not a ROS node name"):
        LockstepConfig(wait_for_nodes=['rig1/dr_controller'])


def test_a_start_without_a_first_command_is_retried_with_a_new_reader() -> None:
    """The controller's first commands never reach the plant: it retries the start.

    Seen after a plant was SIGKILLed and started again (test_graph_faults): its reader
    of ``actuation`` got nothing, while a new reader did. Here a stand-in controller
    does not answer the first sample 0; the plant replaces its reader, publishes
    sample 0 again after ``lockstep.start_retry`` and the run completes.
    """
    context = Context()
    rclpy.init(context=context, domain_id=free_domain())
    nodes: list[Any] = []
    seen: list[int] = []
    try:
        plant = PlantSimNode(context=context, parameter_overrides=[
            Parameter('lockstep.start_timeout', value=START_TIMEOUT_S),
            Parameter('lockstep.start_retry', value=0.3),
            Parameter('duration', value=0.05), Parameter('exit_when_done', value=True)])
        controller = rclpy.create_node('dr_controller', context=context)
        commands = controller.create_publisher(ActuationCommand, ACTUATION, LOOP_QOS)

        def answer(msg: DisplacementSample) -> None:
            seen.append(msg.sample)
            if len(seen) > 1:  # the first sample 0 goes unanswered
                commands.publish(ActuationCommand(sample=msg.sample, u=0.0))

        controller.create_subscription(DisplacementSample, DISPLACEMENTS, answer, LOOP_QOS)
        nodes = [plant, controller, rclpy.create_node('adaptation_supervisor',
                                                      context=context)]
        assert spin_until_exit(context, nodes, plant) == (0, '')
        assert plant.start_repeats == 1
        assert seen[:2] == [0, 0] and seen[2:] == list(range(1, plant.n_samples))
        assert plant.published == plant.n_samples  # the repeat is not counted twice
    finally:
        for node in nodes:
            node.destroy_node()
        rclpy.try_shutdown(context=context)
