"""Bags of an experiment: rosbag2 (version 9) writing and reading with rosbags, no rclpy.

One concern per module: :mod:`.errors` (:class:`~.errors.BagError`), :mod:`.typestore`
(the message types, topics, QoS records and the CDR time of a message),
:mod:`.provenance` (``scenario.yaml`` and ``provenance.yaml`` beside a bag),
:mod:`.writer` (:class:`~.writer.BagWriter`, closed split files), :mod:`.records` (an
offline run written as an experiment bag) and :mod:`.reader` (what the dr-* tools read).
:mod:`dr_adaptation.bag` re-exports their public names. No ROS imports.
"""
