"""The AtLoc workbench app: ``atloc app [--runs DIR]`` (or ``streamlit run app/main.py [-- --runs DIR]``).

A thin layer over ``explain`` (and the viewers): every number and figure is
computed there, cached in the runs, and only shown here. Views:

- Runs: accuracy tables across runs and sequences, training curves;
- Frames: a frame's image with two runs' saliency, its distractor share,
  attention matrix, errors, place on the route and nearest training frames;
- Feature distance: the paper's Fig. 8 profile from a chosen start frame;
- Embeddings: interactive t-SNE/UMAP maps with the separation numbers;
- Trajectories: ground truth against prediction in 3D, the Rerun recording
  and the viser scene.
"""

from __future__ import annotations

import sys
from pathlib import Path

import streamlit as st

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # `streamlit run app/main.py` from a checkout

from app import pages  # noqa: E402
from atloc.errors import AtLocError  # noqa: E402
from app.runs import default_runs_folder, find_runs, open_app_run, reachable_from_other_machines  # noqa: E402

VIEWS = {"Runs": pages.runs_view, "Frames": pages.frames_view, "Feature distance": pages.feature_distance_view,
         "Embeddings": pages.embeddings_view, "Trajectories": pages.trajectories_view}


def main() -> None:
    st.set_page_config(page_title="AtLoc workbench", layout="wide")
    try:
        folder = default_runs_folder(sys.argv[1:])
    except AtLocError as exc:  # `-- --runs` without a folder
        st.error(str(exc))
        return
    names = find_runs(folder)
    st.sidebar.title("AtLoc workbench")
    st.sidebar.caption(f"runs folder: {folder.resolve()}")
    address = st.get_option("server.address")
    if reachable_from_other_machines(address):
        st.sidebar.warning(f"Served on {address or 'every network interface'}: other machines can read these runs. "
                           "`atloc app` binds 127.0.0.1 from any folder (as `streamlit run` does from the "
                           "repository, through its .streamlit/config.toml).")
    if not names:
        st.title("No runs yet")
        st.markdown(f"There is no run under `{folder.resolve()}`. Make the demo's two runs with\n\n"
                    f"```\natloc demo --out {folder / 'demo'}\n```\n\nor train one with `atloc train --out "
                    f"{folder / 'NAME'}`, then reload this page (or start the app with `-- --runs DIR`).")
        return
    view = st.sidebar.radio("view", list(VIEWS), key="view")
    default = [n for n in names if n.endswith("atloc")][:1] or names[:1]
    first = st.sidebar.selectbox("run", names, index=names.index(default[0]), key="run")
    others = ["(none)"] + [n for n in names if n != first]
    basic = [n for n in others if n.endswith("atloc-basic")]
    second = st.sidebar.selectbox("compare with", others, index=others.index(basic[0]) if basic else 0, key="run2")
    opened = [open_app_run(folder, first)] + ([open_app_run(folder, second)] if second != "(none)" else [])
    for o in opened:
        if o.error:
            st.error(f"{o.name}: {o.error}")
    good = [o for o in opened if o.run is not None]
    if view == "Runs":
        pages.runs_view(folder, names)
    elif not good:
        st.info("Choose a run that opens to see this view.")
    else:
        VIEWS[view](good)


main()
