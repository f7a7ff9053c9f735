"""The rclpy side of :mod:`dr_common`: QoS profiles, parameter declaration, node runtime."""
