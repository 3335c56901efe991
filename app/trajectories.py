"""The Trajectories view's panel: a 3D plot from the explain cache, the Rerun recording, the viser scene."""

from __future__ import annotations

import numpy as np
import plotly.graph_objects as go
import streamlit as st

from app.runs import OpenedRun
from explain.cache import open_sequence, run_labels, sequence_features


def trajectories_panel(opened: list[OpenedRun], seq: str) -> None:
    runs = [o.run for o in opened]
    labels = run_labels(runs)
    fig = go.Figure()
    origin = None
    for run, label in zip(runs, labels):
        f = sequence_features(run, open_sequence(run, seq))
        if origin is None:
            origin = np.round(f.t_true[0])
            gt = f.t_true - origin
            fig.add_trace(go.Scatter3d(x=gt[:, 1], y=gt[:, 0], z=-gt[:, 2] if run.kind == "robotcar" else gt[:, 2],
                                       mode="lines", name="ground truth", line=dict(color="black", width=4)))
        p = f.t_pred - origin
        fig.add_trace(go.Scatter3d(x=p[:, 1], y=p[:, 0], z=-p[:, 2] if run.kind == "robotcar" else p[:, 2],
                                   mode="markers", name=f"{label} (colour: error m)",
                                   marker=dict(size=3, color=f.t_error_m, colorscale="Turbo", showscale=True,
                                               colorbar=dict(title="m", x=1.0 + 0.1 * labels.index(label))),
                                   text=[f"frame {i}: {e:.2f} m" for i, e in enumerate(f.t_error_m)]))
    fig.update_layout(height=600, scene=dict(xaxis_title="east (m)", yaxis_title="north (m)", zaxis_title="up (m)",
                                             aspectmode="data"), margin=dict(l=0, r=0, t=30, b=0))
    st.plotly_chart(fig, width="stretch")
