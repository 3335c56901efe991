"""atloc demo on a tiny pre-generated street: both models trained, evaluated on LOOP1/LOOP2, compared."""

import json

from atloc.cli import main
from atloc.runs import RunDir


def test_demo_pipeline(tiny_street, tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("ATLOC_CACHE_DIR", str(tmp_path / "cache"))
    out = tmp_path / "demo"
    args = ["demo", "--out", str(out), "--data", str(tiny_street), "--epochs", "1", "--batch-size", "8",
            "--resize", "48", "--crop-size", "32", "--no-indoor", "--no-progress"]
    assert main(args) == 0
    printed = capsys.readouterr().out
    comparison = json.loads((out / "comparison.json").read_text())
    assert set(comparison["models"]) == {"atloc", "atloc-basic"}
    for model in ("atloc", "atloc-basic"):
        m = comparison["models"][model]
        assert m["frames"] > 0 and m["baseline_median_t_m"] > 0
        aliases = {s["alias"] for s in comparison["sequences"][model].values()}
        assert aliases == {"LOOP1", "LOOP2"}
        assert RunDir(out / model).last.is_file()
    ratio = comparison["models"]["atloc"]["median_t_m"] / comparison["models"]["atloc"]["baseline_median_t_m"]
    assert comparison["atloc_over_baseline"] == ratio
    assert "AtLoc/baseline" in printed and "demo took" in printed
    # a second demo reuses the trained runs
    before = RunDir(out / "atloc").last.stat().st_mtime_ns
    assert main(args) == 0
    assert RunDir(out / "atloc").last.stat().st_mtime_ns == before
