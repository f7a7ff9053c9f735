"""The project's Fast DDS profile, without importing rclpy.

A process that starts node processes (``dr-experiment``) points them at the profile
before it has imported rclpy itself (that import is a tenth of a second it need not
spend before the nodes start); :mod:`dr_common.ros.node_runtime` re-exports both names.
"""

from __future__ import annotations

import os
from collections.abc import MutableMapping
from pathlib import Path

#: The project's Fast DDS participant defaults (a 3 s lease: see the file).
DDS_PROFILES = Path(__file__).with_name('fastdds_profiles.xml')


def use_project_dds_profile(environ: MutableMapping[str, str] = os.environ) -> bool:
    """Point Fast DDS at :data:`DDS_PROFILES` unless the user chose a profile or rmw.

    Must run before ``rclpy.init``: it sets ``FASTRTPS_DEFAULT_PROFILES_FILE`` in
    ``environ`` (and so for the processes started from here). Returns whether it did.
    """
    rmw = environ.get('RMW_IMPLEMENTATION', 'rmw_fastrtps_cpp')
    if not rmw.startswith('rmw_fastrtps') or 'FASTRTPS_DEFAULT_PROFILES_FILE' in environ:
        return False
    environ['FASTRTPS_DEFAULT_PROFILES_FILE'] = str(DDS_PROFILES)
    return True
