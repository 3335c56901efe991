"""atloc demo on a tiny pre-generated street: planned, both models trained, evaluated on LOOP1/LOOP2, compared."""

import json
import subprocess
from pathlib import Path

import pytest

from atloc.cli import main
from atloc.runs import RunDir, TrainConfig

pytestmark = pytest.mark.slow


def test_demo_pipeline(tiny_street, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("ATLOC_CACHE_DIR", str(tmp_path / "cache"))
    monkeypatch.setenv("RERUN_ANALYTICS", "off")
    out = tmp_path / "demo"
    # the tiny street has 4 x 16 training frames: --max-images 64 plans one epoch of 8 batches
    args = ["demo", "--out", str(out), "--data", str(tiny_street), "--max-images", "64", "--batch-size", "8",
            "--resize", "48", "--crop-size", "32", "--no-indoor", "--no-progress", "--precision", "fp32"]
    assert main(args) == 0
    printed = capsys.readouterr().out
    comparison = json.loads((out / "comparison.json").read_text())
    assert set(comparison["models"]) == {"atloc", "atloc-basic"}
    plan = comparison["plan"]
    assert plan["epochs"] == 1 and plan["images_per_model"] == 64 and plan["precision"] == "fp32"
    assert plan["images_per_s"] > 0 and plan["cpu"] == comparison["cpu"] and comparison["cpu"]
    assert any("--max-images 64" in n for n in plan["notes"])
    assert printed.startswith("plan: ") and "training images/s measured" in printed
    for model in ("atloc", "atloc-basic"):
        m = comparison["models"][model]
        assert m["frames"] > 0 and m["baseline_median_t_m"] > 0
        aliases = {s["alias"] for s in comparison["sequences"][model].values()}
        assert aliases == {"LOOP1", "LOOP2"}
        assert comparison["trained"][model]["epochs"] == 1 and comparison["trained"][model]["images"] == 64
        assert comparison["trained"][model]["precision"] == "fp32"
        run = RunDir(out / model)
        assert run.last.is_file() and not run.best.exists()  # the demo holds out no frames
        cfg = TrainConfig.load(run.config)
        assert cfg.optim.epochs == 1 and cfg.max_minutes is None  # the schedule is planned, never cut
    ratio = comparison["models"]["atloc"]["median_t_m"] / comparison["models"]["atloc"]["baseline_median_t_m"]
    assert comparison["atloc_over_baseline"] == ratio
    assert "AtLoc/baseline" in printed and "each model trained 64 images (1 epoch, fp32" in printed
    # the explain outputs were planned in and built inside the runs, and the demo says where they are
    assert plan["explain_s"] > 0 and comparison["timings_s"]["explain_s"] > 0
    assert {"attention", "feature distance", "embeddings", "saliency on distractors"} <= set(comparison["explain"])
    for files in comparison["explain"].values():
        assert all(str(f).startswith(str(out)) and (tmp_path / f).is_file() for f in files)
    assert "explain outputs (open the PNGs" in printed
    # and the Rerun recordings of both runs' test sequences, with the command that opens them
    (rrd_key,) = [k for k in comparison["explain"] if k.startswith("rerun recordings")]
    rrds = [Path(f) for f in comparison["explain"][rrd_key]]
    assert sorted((f.parent.parent.name, f.name.split("_")[0]) for f in rrds) == [
        ("atloc", "LOOP1"), ("atloc", "LOOP2"), ("atloc-basic", "LOOP1"), ("atloc-basic", "LOOP2")]
    assert all(f.parent == out / f.parent.parent.name / "views" and f.suffix == ".rrd" for f in rrds)
    verify = subprocess.run(["rerun", "rrd", "verify", *map(str, rrds)], capture_output=True, text=True)
    assert verify.returncode == 0, verify.stderr
    assert f"open: rerun FILE.rrd; the 3D scene: atloc view viser {out / 'atloc'}" in printed
    assert str(rrds[0]) in printed
    # a second demo reuses the trained runs and does not plan again
    before = RunDir(out / "atloc").last.stat().st_mtime_ns
    assert main(args) == 0
    assert RunDir(out / "atloc").last.stat().st_mtime_ns == before
    assert json.loads((out / "comparison.json").read_text())["plan"] is None
    assert not capsys.readouterr().out.startswith("plan: ")
