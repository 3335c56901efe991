"""The Oxford RobotCar centre camera: its intrinsics, and where its optical frame lies in the vehicle body frame
(docs/design.md §4).

The reader (``atloc.data.robotcar``) gives a scene these intrinsics when its ``atloc_dataset.json`` declares none;
the street generator (``atloc.data.synth.street``) renders through the same camera, scaled to its image size, and
places the camera in the body frame as ``OPTICAL_TO_BODY`` says.
"""

from __future__ import annotations

from atloc.data.index import Intrinsics

#: Bumblebee XB3 stereo_narrow_left (the centre camera) at 1280x960, from the SDK's camera models.
CENTRE_INTRINSICS = Intrinsics(fx=964.828979, fy=964.828979, cx=643.788025, cy=484.407990, width=1280, height=960)
#: Columns: the optical x (right), y (down), z (forward) axes in body coordinates (x forward, y right, z down):
#: optical x = body y, optical y = body z, optical z = body x.
OPTICAL_TO_BODY = ((0.0, 0.0, 1.0), (1.0, 0.0, 0.0), (0.0, 1.0, 0.0))
