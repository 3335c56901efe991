"""The Trajectories view's panel: a 3D plot from the explain cache, the Rerun recording, the viser scene."""

from __future__ import annotations

import numpy as np
import plotly.graph_objects as go
import streamlit as st

from app.runs import OpenedRun
from explain.cache import open_sequence, run_labels, sequence_features
from views.frames import display_frame, display_positions
from views.rerun_view import write_recording
from views.trajectory import open_run_view
from views.viser_view import main as viser_main


def trajectories_panel(opened: list[OpenedRun], seq: str) -> None:
    runs = [o.run for o in opened]
    labels = run_labels(runs)
    fig = go.Figure()
    feats = [sequence_features(run, open_sequence(run, seq)) for run in runs]
    top = float(max(np.percentile(f.t_error_m, 95) for f in feats))  # one colour scale for every run
    origin = np.round(feats[0].t_true[0])
    kind = runs[0].kind
    names = display_frame(kind).axis_names  # the display world of views.frames (RobotCar: east, north, up)

    def enu(t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        d = display_positions(kind, t - origin)
        return d[:, 0], d[:, 1], d[:, 2]

    x, y, z = enu(feats[0].t_true)
    fig.add_trace(go.Scatter3d(x=x, y=y, z=z, mode="lines", name="ground truth", line=dict(color="black", width=5)))
    for k, (f, label) in enumerate(zip(feats, labels)):
        x, y, z = enu(f.t_pred)
        fig.add_trace(go.Scatter3d(
            x=x, y=y, z=z, mode="markers", name=f"{label} prediction",
            marker=dict(size=3, symbol=["circle", "diamond", "square"][k % 3], color=f.t_error_m, cmin=0, cmax=top,
                        colorscale="Turbo", showscale=k == 0, colorbar=dict(title="error (m)", x=1.02)),
            text=[f"{label}, frame {i}: {e:.2f} m, {r:.1f}°" for i, (e, r) in enumerate(zip(f.t_error_m,
                                                                                           f.r_error_deg))]))
    east, north, _ = enu(feats[0].t_true)
    span, height = np.ptp(east) or 1.0, np.ptp(north) or 1.0
    fig.update_layout(height=620, legend=dict(x=0, y=1),
                      scene=dict(xaxis_title=f"{names[0]} (m)", yaxis_title=f"{names[1]} (m)",
                                 zaxis_title=f"{names[2]} (m)",
                                 aspectmode="manual", aspectratio=dict(x=1, y=height / span, z=0.25),
                                 camera=dict(eye=dict(x=0.2, y=-1.1, z=1.4))),
                      margin=dict(l=0, r=0, t=30, b=0))
    st.plotly_chart(fig, width="stretch")


def recording_panel(opened: list[OpenedRun], seq: str) -> None:
    """The Rerun recording of the first run's sequence (written once into the run's views/), for download."""
    run = opened[0].run
    ref = open_sequence(run, seq)
    path = run.dir.path / "views" / f"{ref.stem}.rrd"
    if not path.is_file():
        if st.button("write the Rerun recording", key="rrd_write"):
            with st.spinner(f"logging {ref.label} to {path.name}"):
                write_recording(open_run_view(run, seq), path, progress=False)
    if path.is_file():
        st.download_button(f"download {path.name} ({path.stat().st_size / 1e6:.1f} MB; open with `rerun FILE`)",
                           path.read_bytes(), file_name=path.name, key="rrd_download")


def viser_panel(opened: list[OpenedRun], seq: str) -> None:
    """Start the viser scene of the runs on 127.0.0.1 (a free port) and link to it; it runs until the app stops."""
    servers = st.session_state.setdefault("viser_servers", {})
    key = (str(opened[0].run.dir.path), seq)
    if key not in servers and st.button("start the 3D scene (viser, 127.0.0.1)", key="viser_start"):
        compare = opened[1].run.dir.path if len(opened) > 1 else None
        with st.spinner("starting viser"):
            servers[key] = viser_main([opened[0].run.dir.path], seq, host="127.0.0.1", port=0, compare=compare,
                                      block=False)
    if key in servers:
        url = servers[key].url
        st.markdown(f"viser scene: [{url}]({url})")
