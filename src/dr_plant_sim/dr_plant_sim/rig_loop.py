"""``rig_loop``: ``hardware_bridge`` and ``dr_controller`` composed in one process.

The rig's fast path is sample in (UDP) -> controller -> command out (UDP). As two
processes it crosses DDS twice between processes and wakes five threads a sample (the
bridge's reader, then the DDS receive and executor threads of each node); composed on
one executor, as ros2_control's controller_manager holds the hardware interface and
the controllers, the messages stay inside the process (Fast DDS delivers them to the
readers of the same participant directly) and two threads wake a sample: the bridge's
reader and the executor. The nodes, their names, topics, parameters and diagnostics
are exactly those of the two executables, so the supervisor, the recorder and
``ros2 param`` see the same graph (bench/bench_rig_latency.py measures both layouts).

Parameters come as for the two executables (``--ros-args --params-file`` sections
``dr_controller`` and ``hardware_bridge``); a ``-p name:=value`` applies to every node
of the process that declares ``name`` (only ``sample_rate_hz`` is declared by both).
"""

from __future__ import annotations

from collections.abc import Sequence

from dr_common.ros.node_runtime import run
from dr_controller.controller_node import ControllerNode

from .hardware_bridge_node import HardwareBridge


def main(args: Sequence[str] | None = None) -> int:
    """Entry point of ``ros2 run dr_plant_sim rig_loop``."""
    return run([ControllerNode, HardwareBridge], args)


if __name__ == '__main__':
    raise SystemExit(main())
