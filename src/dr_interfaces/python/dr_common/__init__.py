"""Definitions the nodes and the offline tools share, with no ROS imports.

Installed by the ``dr_interfaces`` package beside its generated messages, the one
package the plant, the controller and the adaptation packages all depend on:

* :mod:`dr_common.topics`: the topic table (names, message types, QoS as data);
* :mod:`dr_common.wire`: the serialised form of the per-sample messages;
* :mod:`dr_common.messages`: message constants (``AdaptationStatus.EVENT_*``);
* :mod:`dr_common.stamps`: sample index <-> message stamp;
* :mod:`dr_common.parameters`: ROS parameter files <-> the pydantic config models.

The rclpy adapters of these (QoS profiles, parameter declaration, the node runtime) are
the subpackage :mod:`dr_common.ros`, the only part that imports rclpy (ruff's banned-api
rule enforces it, see pyproject.toml).
"""
