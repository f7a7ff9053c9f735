"""``rig_loop``: ``hardware_bridge`` and ``dr_controller`` in one process, the law in the loop.

The rig's fast path is sample in (UDP) -> controller -> command out (UDP). As
ros2_control's controller_manager calls read, update and write of the hardware and the
controllers in one loop and leaves topics to the observers, ``rig_loop`` (the default
layout, ``in_loop``) runs the law on the bridge's receive thread: each sample goes
straight to the ``DelayedFeedbackController`` that the ``dr_controller`` node holds and
configures (:meth:`ControllerNode.take_sample`), and the command goes out at once, with
no DDS, no executor and no other thread between them. ``displacements`` and
``actuation`` are still published, every sample and command, from an executor timer
that empties a bounded queue (``observer_queue``, ``observer_period``); a full queue is
counted and reported, never waited for. The ``dr_controller`` node keeps its name, its
parameters (``gain``, ``delay``, ``enabled``, ``pair_from_sample``...), their
validation and its status subscription: the supervisor sets the pair through the
parameter service as before, atomically, and the loop takes it at a sample boundary
from the law's lock-free queue (:mod:`dr_controller.feedback_controller`).

``rig_loop --layout topics`` is the earlier composed layout: the same two nodes on one
executor talking over the topics inside the process. ``hardware_bridge`` and
``dr_controller`` as two processes remain the third (bench/bench_rig_latency.py
measures all of them).

``hardware_bridge`` is a lifecycle node: it waits unconfigured for ``configure`` and
``activate`` (``dr-experiment --plant rig`` sends them) unless ``autostart`` is true.
Parameters come as for the two executables (``--ros-args --params-file`` sections
``dr_controller`` and ``hardware_bridge``); a ``-p name:=value`` applies to every node
of the process that declares ``name`` (only ``sample_rate_hz`` is declared by both).
"""

from __future__ import annotations

import sys
from collections.abc import Callable, Sequence

from dr_common.ros.node_runtime import run
from dr_controller.controller_node import ControllerNode
from rclpy.node import Node

from .hardware_bridge_node import HardwareBridge

LAYOUTS = ('in_loop', 'topics')
#: [s] GIL switch interval of the loop process: a receive thread that wakes while the
#: executor publishes for the observers waits at most about this long for the GIL
#: (Python's default, 5 ms, is five sample periods at 1 kHz).
SWITCH_INTERVAL = 1e-4


def loop_factories(layout: str = 'in_loop') -> list[Callable[[], Node]]:
    """Return the node factories of a rig loop: the controller first, then the bridge."""
    if layout not in LAYOUTS:
        msg = f'layout must be one of {", ".join(LAYOUTS)} (got {layout!r})'
        raise ValueError(msg)
    if layout == 'topics':
        return [ControllerNode, HardwareBridge]
    made: list[ControllerNode] = []

    def controller() -> Node:
        made.append(ControllerNode(in_loop=True))
        return made[-1]

    def bridge() -> Node:
        return HardwareBridge(loop=made[-1])

    return [controller, bridge]


def _split_layout(args: Sequence[str]) -> tuple[str, list[str]]:
    """``--layout NAME`` (before ``--ros-args``) and the rest of the arguments."""
    rest = list(args)
    layout = 'in_loop'
    if '--layout' in rest:
        at = rest.index('--layout')
        ros = rest.index('--ros-args') if '--ros-args' in rest else len(rest)
        if at < ros and at + 1 < len(rest):
            layout = rest[at + 1]
            del rest[at:at + 2]
    return layout, rest


def main(args: Sequence[str] | None = None) -> int:
    """Entry point of ``ros2 run dr_plant_sim rig_loop [--layout in_loop|topics]``."""
    layout, rest = _split_layout(sys.argv if args is None else args)
    if layout not in LAYOUTS:
        print(f'error: rig_loop --layout must be one of {", ".join(LAYOUTS)} '
              f'(got {layout!r})', file=sys.stderr)
        return 2
    sys.setswitchinterval(SWITCH_INTERVAL)
    return run(loop_factories(layout), rest)


if __name__ == '__main__':
    raise SystemExit(main())
