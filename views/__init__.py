"""3D trajectory views of runs and datasets: a Rerun recording and a viser scene (docs/design.md §8).

- ``views.frames``: the world and camera conventions (RobotCar body and
  optical frames, the left-handed (northing, easting, altitude) triple shown
  as east-north-up), frustum geometry. Pure and batched.
- ``views.trajectory``: what both viewers show, loaded once per sequence
  (``SequenceView``): from a run (ground truth, the prediction and errors of
  its predictions CSV, images, cached saliency and attention summaries) or
  from a dataset alone.
- ``views.rerun_view``: ``atloc view rerun`` / ``python -m views.rerun_view``.
- ``views.viser_view``: ``atloc view viser`` / ``python -m views.viser_view``.
- ``views.flags``: the viewers' flags, defined once for both spellings.
- ``views.demo``: the recordings ``atloc demo`` writes for its runs.

Dependencies point one way: views -> explain -> atloc (``atloc.cli`` imports
views lazily, as the entry layer; docs/design.md §1).
"""
