"""The error colour scale of the viewers and the app (views.error_scale)."""

from __future__ import annotations

import numpy as np

from views.error_scale import ErrorScale, nice_ceiling


def test_error_scale():
    assert [nice_ceiling(x) for x in (0.7, 1.0, 1.3, 2.2, 3.0, 7.0, 42.0)] == [1.0, 1.0, 2.0, 2.5, 5.0, 10.0, 50.0]
    scale = ErrorScale.for_errors(np.r_[np.linspace(0, 9, 99), 500.0])  # one outlier does not set the top
    assert scale.vmax == 10.0
    c = scale.colors(np.array([0.0, 10.0, 1000.0, np.nan]))
    assert (c[0] != c[1]).any() and (c[1] == c[2]).all() and (c[2] == c[3]).all()
    assert scale.levels(np.array([0.0, 4.99, 10.0, 99.0]), 10).tolist() == [0, 4, 9, 9]
    legend = scale.legend_image()
    assert legend.ndim == 3 and legend.dtype == np.uint8
    assert "10 m+" in scale.legend_markdown("path")
