"""The control runs of the sanity checks: the run trained again with the next seed, and on permuted poses.

``--train-controls`` trains them from the run's own config (so at its scale:
the demo's for a demo run) into ``RUN/explain/sanity/controls/`` (``CONTROLS``),
where later calls find them; ``--seed-run`` and ``--permuted-run`` name
others. A control must be of the run's family and crop.
"""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

from atloc.errors import AtLocError
from atloc.runs import Run, open_run
from atloc.runs.config import TrainConfig
from atloc.train import concurrent

#: Where ``--train-controls`` puts the control runs, under the run's folder, and their names.
CONTROLS = Path("explain") / "sanity" / "controls"
SEED_CONTROL, PERMUTED_CONTROL = "seed-{seed}", "permuted-poses"


def control_dir(run: Run, name: str) -> Path:
    """Where the control run ``name`` of ``run`` is trained: ``RUN/explain/sanity/controls/<name>``."""
    return run.dir.path / CONTROLS / name


def control_configs(run: Run) -> dict[str, TrainConfig]:
    """The configs of the controls: the run's own with the next seed, and with its training poses permuted."""
    cfg = TrainConfig.load(run.dir.config)
    seed = cfg.seed + 1
    return {SEED_CONTROL.format(seed=seed): replace(cfg, seed=seed, resume=False,
                                                    out=control_dir(run, SEED_CONTROL.format(seed=seed))),
            PERMUTED_CONTROL: replace(cfg, data=replace(cfg.data, permute_poses=cfg.seed), resume=False,
                                      out=control_dir(run, PERMUTED_CONTROL))}


def find_control(run: Run, name: str) -> Path | None:
    """The control run ``name`` under the run's folder, if trained (it has a last checkpoint)."""
    path = control_dir(run, name)
    return path if (path / "checkpoints" / "last.pt").is_file() else None


def train_missing_controls(run: Run, progress: bool = True) -> list[Path]:
    """Train the controls that are missing (two at once where the machine allows); returns their folders."""
    todo = [cfg for name, cfg in control_configs(run).items() if find_control(run, name) is None]
    for cfg in todo:
        cfg.out.parent.mkdir(parents=True, exist_ok=True)
    if todo:
        print(f"training {len(todo)} control run(s) with the run's config: {', '.join(str(c.out) for c in todo)}")
        concurrent.train_runs(todo, progress=progress)
    return [Path(c.out) for c in control_configs(run).values()]


def control_run(run: Run, given: Path | None, name: str, checkpoint: str, root: Path | None) -> Run | None:
    """The control given on the command line, else the one trained under the run's folder, else None."""
    path = given if given is not None else find_control(run, name)
    if path is None:
        return None
    other = open_run(path, checkpoint if given is not None else "last", root)
    if other.model_name != run.model_name or other.config.data.crop_size != run.config.data.crop_size:
        raise AtLocError(f"{path}: a {other.model_name} run at {other.config.data.crop_size} px; the control of "
                         f"{run.dir.path} must be a {run.model_name} at {run.config.data.crop_size} px")
    return other
