"""The embedded default scenes: rendered with known pinhole geometry and poses, written in the real formats.

- ``street``: a street loop in the Oxford RobotCar layout (``atloc synth street``).
- ``indoor``: a furnished room in the 7-Scenes layout (``atloc synth indoor``).

Both are ray cast with NumPy, textured with scikit-image's sample
photographs, and carry moving distractors, illumination change and glare
(more in the test sequences). ``load_annotations`` reads what the renderer
knows about each frame. See ``docs/synthetic.md``.
"""

from atloc.data.synth.annotations import load_annotations

__all__ = ["load_annotations"]
