"""Constants of the project's messages, as the ``.msg`` files define them (no ROS).

``test/dr_interfaces/test_common.py`` reads them back from ``src/dr_interfaces/msg``.
"""

from __future__ import annotations

#: ``AdaptationStatus.EVENT_*``: why the supervisor looked at the data.
EVENT_MONITOR = 0
EVENT_DR_ON = 1
EVENT_CORRECTION = 2
EVENT_START = 3  #: the supervisor (re)started; no data used yet
