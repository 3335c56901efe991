"""AtLoc: attention-guided camera pose regression (Wang et al., AAAI 2020).

The training stack: geometry, models, losses, datasets, training and evaluation.
It never imports ``explain`` or ``app``.
"""

__version__ = "0.1.0"
