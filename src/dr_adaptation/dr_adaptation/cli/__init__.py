"""Command-line tools of dr_adaptation (offline: no ROS needed)."""
