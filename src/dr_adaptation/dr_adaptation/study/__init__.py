"""The robustness study (``dr-study``): a family of random cases through the offline loop.

One job per module: :mod:`.config` (the study file), :mod:`.family` (drawing a case and
building its scenario), :mod:`.labels` (spectral labels and the schedule of a case),
:mod:`.outcome` (what a run says about a case), :mod:`.execute` (chunks, backends,
resuming), :mod:`.outputs` (``study.json``, ``cases.csv``) and :mod:`.figures`.
No ROS imports.
"""
