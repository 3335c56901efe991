"""The demo's explain step on two tiny runs laid out as ``atloc demo`` lays them out."""

from __future__ import annotations


import pytest

import explain.demo as demo
from atloc.errors import AtLocError

from tests.helpers import link_copy


@pytest.mark.slow
def test_build_writes_every_analysis_and_reuses_its_caches(trained_run, trained_basic_run, tmp_path, monkeypatch,
                                                           capsys):
    out = tmp_path / "demo"
    link_copy(trained_run, out / "atloc")
    link_copy(trained_basic_run, out / "atloc-basic")
    built = demo.build(out, progress=False)
    assert set(built) == {"saliency (atloc)", "saliency (atloc-basic)", "saliency on distractors", "attention",
                          "feature distance", "embeddings"}
    for name, files in built.items():
        assert files and all(p.is_file() and p.stat().st_size > 0 for p in files), name
    assert all(str(p).startswith(str(out)) for files in built.values() for p in files)  # nothing outside the runs
    # a second build computes nothing: every forward pass and map comes from the caches
    import explain.cache as cache
    import explain.saliency as sal

    monkeypatch.setattr(cache, "compute_features", lambda *a, **k: pytest.fail("forward pass recomputed"))
    monkeypatch.setattr(sal, "compute_sequence_saliency", lambda *a, **k: pytest.fail("saliency recomputed"))
    assert demo.build(out, progress=False).keys() == built.keys()


def test_build_without_the_runs_says_how_to_make_them(tmp_path, capsys):
    with pytest.raises(AtLocError, match="run `atloc demo --out"):
        demo.build(tmp_path / "nothing")
    assert demo.COMMAND.cli(["--out", str(tmp_path)]) == 2
    assert len(capsys.readouterr().err.strip().splitlines()) == 1
