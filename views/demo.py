"""The Rerun recordings of the demo's runs, written by ``atloc demo`` after training."""

from __future__ import annotations

from pathlib import Path

from atloc.demo.defaults import DEFAULT_OUT, MODELS, demo_runs
from atloc.errors import AtLocError
from atloc.runs import open_run
from views import rerun_view
from views.trajectory import open_run_view, predicted_sequences


def build_demo_views(out: Path = DEFAULT_OUT, progress: bool = True) -> dict[str, list[Path]]:
    """The Rerun recordings of the demo's runs (``<out>/<model>/views/<seq>.rrd``), for ``atloc demo``.

    One file per run and evaluated sequence; returns them under a name that
    says how to open them (``rerun FILE ...``; ``atloc view viser RUN`` for the viser scene).
    """
    written: list[Path] = []
    runs = [p for p in demo_runs(out) if p.is_dir()]
    if not runs:
        raise AtLocError(f"{out}: no demo runs ({', '.join(MODELS)}); run `atloc demo --out {out}` first")
    for path in runs:
        opened = open_run(path, "last", load_model=False)
        for name in predicted_sequences(opened):
            view = open_run_view(opened, name)
            written.append(rerun_view.write_recording(view, opened.dir.path / "views" / f"{view.stem}.rrd",
                                                      progress=progress))
    key = f"rerun recordings (open: rerun FILE.rrd; the 3D scene: atloc view viser {runs[0]})"
    return {key: written}
