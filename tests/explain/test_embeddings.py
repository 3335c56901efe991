"""explain.embeddings: the maps, the figure and the side-by-side table, the cache, the CLI and its errors."""

from __future__ import annotations

import json
import logging
import shutil

import numpy as np
import pandas as pd
import pytest
from matplotlib.figure import Figure

from atloc.errors import AtLocError
from atloc.runs import open_run
from scipy.spatial.distance import pdist
from scipy.stats import spearmanr
from sklearn.manifold import trustworthiness as sklearn_trustworthiness

from explain import embedding_metrics as em
from explain import embedding_maps as maps
from explain import embeddings as emb
from explain.split_features import split_features

from tests.helpers import count_calls, direct_own_group_share, direct_trustworthiness, link_copy, loop_poses

# ---------------------------------------------------------------- pure functions, known answers


def test_tsne_adapts_its_perplexity_to_a_small_split_and_refuses_a_tiny_one(caplog):
    rng = np.random.default_rng(4)
    with caplog.at_level(logging.INFO, logger="explain.embedding_maps"):
        coords, params = maps.embed(rng.normal(size=(12, 6)), "tsne", seed=0)
    assert coords.shape == (12, 2) and np.isfinite(coords).all()
    assert params["perplexity"] == pytest.approx(11 / 3)
    assert "perplexity lowered" in caplog.text
    with pytest.raises(AtLocError, match="at least 5 frames, got 4"):
        maps.embed(rng.normal(size=(4, 6)), "tsne")


def test_bad_names_list_what_exists():
    with pytest.raises(AtLocError, match="methods: tsne, umap"):
        maps.check_methods(["pca"])
    assert maps.check_methods(["umap", "tsne", "umap"]) == ["umap", "tsne"]


def fake_table() -> tuple[pd.DataFrame, dict]:
    t, _ = loop_poses(20)
    rows = []
    for run in ("atloc", "atloc-basic"):
        for s in ("LOOP1", "LOOP2"):
            rows.append(pd.DataFrame({"run": run, "sequence": s, "x": t[:, 0], "y": t[:, 1], "z": t[:, 2],
                                      "route_position_m": np.arange(20.0), "tsne_x": t[:, 0], "tsne_y": t[:, 1]}))
    metrics = {r: {"route_length_m": 20.0, "route_closed": True, "trust_map_tsne": 0.9, "split": "test",
                   "feature": "attended", "retrieval_t_median_m": 1.0, "regression_t_median_m": 2.0,
                   "spearman_rho": 0.5, "trust_features_positions": 0.9} for r in ("atloc", "atloc-basic")}
    return pd.concat(rows, ignore_index=True), metrics


def test_figure_is_a_row_per_run_without_pyplot():
    import matplotlib.pyplot as plt

    table, metrics = fake_table()
    before = plt.get_fignums()
    fig = emb.embedding_figure(table, metrics, ["tsne", "umap"], kind="robotcar")
    assert isinstance(fig, Figure)
    assert plt.get_fignums() == before
    panels = [ax for ax in fig.axes if ax.get_label() != "<colorbar>"]
    assert len(panels) == 2 * 3  # umap is not in the table: route + t-SNE by place + t-SNE by sequence
    assert "atloc-basic" in panels[3].get_title() and "retrieval 1.00 m" in panels[3].get_title()


def test_metrics_table_puts_runs_side_by_side():
    metrics = {"atloc": {"frames": 24, "retrieval_t_median_m": 1.5, "trust_n_neighbors": 10,
                         "trust_features_positions": 0.9, "spearman_rho": 0.4, "spearman_pairs": 276},
               "atloc-basic": {"frames": 24, "retrieval_t_median_m": 2.5, "trust_n_neighbors": 10,
                               "trust_features_positions": 0.8, "spearman_rho": 0.3, "spearman_pairs": 276}}
    frame = emb.metrics_table(metrics)
    assert list(frame.columns) == ["atloc", "atloc-basic"]
    assert frame.loc["retrieval position error, median (m)"].tolist() == [1.5, 2.5]
    assert "(k=10)" in " ".join(frame.index) and "276 pairs" in " ".join(frame.index)
    text = emb.format_table(frame)
    assert "1.500" in text and "2.500" in text


# ---------------------------------------------------------------- on trained runs


@pytest.fixture(scope="module")
def runs(trained_run, trained_basic_run, tmp_path_factory):
    """Private copies of the session's two runs (``link_copy``: caches land in the copies)."""
    root = tmp_path_factory.mktemp("emb-runs")
    out = []
    for src in (trained_run, trained_basic_run):
        dst = root / src.name
        out.append(link_copy(src, dst))
    return out


@pytest.fixture
def counting(monkeypatch):
    """Counts of t-SNE fits and metric computations made through explain.embeddings."""
    calls = {"tsne": 0, "metrics": 0}

    class CountingTSNE(maps.TSNE):
        def fit_transform(self, *args, **kwargs):
            calls["tsne"] += 1
            return super().fit_transform(*args, **kwargs)

    monkeypatch.setattr(maps, "TSNE", CountingTSNE)
    count_calls(monkeypatch, calls, "metrics", maps, "retrieval_errors")
    return calls


def test_cache_is_reused_and_invalidated(runs, counting):
    run = open_run(runs[0])
    shutil.rmtree(maps.cache_dir(run), ignore_errors=True)
    first = maps.analyse_run(run, "atloc", "test", ["tsne"], seed=0)
    assert counting == {"tsne": 1, "metrics": 1}
    again = maps.analyse_run(open_run(runs[0]), "atloc", "test", ["tsne"], seed=0)
    assert counting == {"tsne": 1, "metrics": 1}  # nothing recomputed
    pd.testing.assert_frame_equal(first.table, again.table)
    assert first.metrics == again.metrics

    maps.analyse_run(run, "atloc", "test", ["tsne"], seed=1)
    assert counting == {"tsne": 2, "metrics": 1}  # another seed: a new map, the same numbers
    maps.analyse_run(run, "atloc", "test", ["tsne"], feature="encoder")
    assert counting == {"tsne": 3, "metrics": 2}
    maps.analyse_run(run, "atloc", "test", ["tsne"], seed=0, overwrite=True)
    assert counting == {"tsne": 4, "metrics": 3}
    maps.analyse_run(run, "atloc", "test", ["tsne"], seed=0)
    assert counting == {"tsne": 4, "metrics": 3}


def test_cache_keys_name_everything_a_map_depends_on(runs):
    run = open_run(runs[0])
    data = split_features(run, "test")
    base = maps.embedding_key(data, "tsne", 0)
    assert base != maps.embedding_key(data, "umap", 0)
    assert base != maps.embedding_key(data, "tsne", 1)
    assert base != maps.embedding_key(split_features(run, "test", "encoder"), "tsne", 0)
    assert base != maps.embedding_key(split_features(run, "train"), "tsne", 0)
    assert [s["frames"] for s in base["sequences"]] == [len(r) for r in data.refs]
    assert all(s["digest"] == run.digest for s in base["sequences"])  # a retrained run never reads it
    path = maps.embedding_path(data, "tsne", 0)
    assert path.parent == runs[0] / "explain" / run.digest / "embeddings"


def test_train_split_matches_other_sequences_only(runs, counting):
    result = maps.analyse_run(open_run(runs[1]), "atloc-basic", "train", ["tsne"])
    table = result.table
    assert len(table) == result.metrics["frames"] == result.metrics["reference_frames"]
    data = split_features(open_run(runs[1]), "train")
    found = maps.split_metrics(data, data)
    assert not np.any(data.sequence[found["nn_index"]] == data.sequence)
    assert (table["nn_t_error_m"] > 0).all()


def test_cli_with_only_runs_writes_figure_table_and_metrics(runs, capsys):
    rc = emb.COMMAND.cli(["--run", str(runs[0]), "--run", str(runs[1]), "--method", "tsne", "--no-progress"])
    assert rc == 0
    out_dir = runs[0] / "explain" / "embeddings"
    files = emb.output_paths(out_dir, "test", "attended")
    for path in files.values():
        assert path.is_file() and path.stat().st_size > 0, path
    printed = capsys.readouterr().out
    assert "atloc-basic" in printed and str(files["figure"]) in printed
    assert "retrieval position error, median (m)" in printed

    n_frames = len(split_features(open_run(runs[0]), "test"))
    table = pd.read_csv(files["table"])
    assert table.groupby("run").size().to_dict() == {"atloc": n_frames, "atloc-basic": n_frames}
    for col in ("sequence", "frame", "frame_id", "x", "y", "z", "route_position_m", "tsne_x", "tsne_y"):
        assert table[col].notna().all(), col
    assert "umap_x" not in table.columns
    assert table.groupby("run")["frame_id"].apply(lambda f: f.is_unique).all()

    saved = json.loads(files["metrics"].read_text())
    assert set(saved["runs"]) == {"atloc", "atloc-basic"}
    side = pd.read_csv(files["metrics_table"], index_col=0)
    assert list(side.columns) == ["atloc", "atloc-basic"]
    for label, run_dir in zip(("atloc", "atloc-basic"), runs):
        m = saved["runs"][label]
        assert m["frames"] == n_frames and m["split"] == "test"
        # the numbers against sklearn and scipy, and the ones sklearn cannot give against their definition
        # written out point by point (tests/helpers.py), on the features read here
        data = split_features(open_run(run_dir), "test")
        k = min(10, (n_frames - 1) // 2)
        sizes = np.bincount(data.sequence)
        k_other = min(10, (n_frames - sizes.max()) // 2)  # half the fewest frames of other sequences
        assert len(sizes) == 2 and m["trust_groups"] == "sequences"
        assert m["trust_n_neighbors"] == k and m["trust_other_n_neighbors"] == k_other
        assert m["trust_features_positions"] == pytest.approx(
            sklearn_trustworthiness(data.t_true, data.features.astype(np.float64), n_neighbors=k), abs=1e-12)
        assert m["trust_features_positions_other_sequences"] == pytest.approx(
            direct_trustworthiness(data.t_true, data.features, k_other, data.sequence), abs=1e-12)
        assert m["own_sequence_neighbour_share"] == pytest.approx(
            direct_own_group_share(data.features, data.sequence, k), abs=1e-12)
        fraction = (data.frame / (sizes[data.sequence] - 1))[:, None]  # place along its own sequence, no image
        assert m["trust_control_positions"] == pytest.approx(
            sklearn_trustworthiness(data.t_true, fraction, n_neighbors=k), abs=1e-12)
        # the fraction has ties (the same row in both sequences), which a definition leaves open: the score
        # with other sequences only is checked against ours on the control made here
        assert m["trust_control_positions_other_sequences"] == pytest.approx(
            em.trustworthiness(data.t_true, fraction, k_other, data.sequence), abs=1e-12)
        assert m["spearman_rho"] == pytest.approx(
            spearmanr(pdist(data.features.astype(np.float64)), pdist(data.t_true)).statistic, abs=1e-12)
        coords = table.loc[table["run"] == label, ["tsne_x", "tsne_y"]].to_numpy()
        assert m["trust_map_tsne"] == pytest.approx(
            sklearn_trustworthiness(data.features.astype(np.float64), coords, n_neighbors=k), abs=1e-6)
        column = side[label]
        assert column.filter(like="neighbours from other sequences only").iloc[0] == pytest.approx(
            m["trust_features_positions_other_sequences"])
        assert f"(k={k_other})" in " ".join(side.index)
    assert "groups: sequences" in printed


@pytest.mark.parametrize("args, says", [
    (["--method", "pca"], "method 'pca' does not exist; methods: tsne, umap"),
    (["--feature", "resnet"], "feature 'resnet' does not exist; features: attended, encoder"),
    (["--split", "val"], "split 'val' does not exist; splits: test, train"),
])
def test_bad_names_exit_2_with_one_line(runs, capsys, args, says):
    assert emb.COMMAND.cli(["--run", str(runs[0]), *args]) == 2
    err = capsys.readouterr().err
    assert err.strip().splitlines() == [f"python -m explain.embeddings: error: {says}"]


def test_no_run_and_no_demo_is_one_line(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)
    assert emb.COMMAND.cli(["--method", "tsne"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "runs/demo/atloc" in err[0]


def test_umap_is_imported_only_when_asked_for():
    import ast
    import inspect

    tree = ast.parse(inspect.getsource(emb))
    top = [n for n in tree.body if isinstance(n, (ast.Import, ast.ImportFrom))]
    names = [a.name for n in top if isinstance(n, ast.Import) for a in n.names]
    names += [n.module for n in top if isinstance(n, ast.ImportFrom)]
    assert names and not any(str(n).split(".")[0] == "umap" for n in names)


@pytest.mark.slow
def test_umap_map_and_figure(runs, tmp_path):
    paths = emb.main([runs[0]], method=["umap", "tsne"], out=tmp_path, progress=False)
    table = pd.read_csv(paths["table"])
    assert {"umap_x", "umap_y", "tsne_x", "tsne_y"} <= set(table.columns)
    assert np.isfinite(table[["umap_x", "umap_y"]].to_numpy()).all()
    saved = json.loads(paths["metrics"].read_text())
    assert 0 <= saved["runs"]["atloc"]["trust_map_umap"] <= 1
    again = maps.analyse_run(open_run(runs[0]), "atloc", "test", ["umap"])  # cached: no second numba fit
    np.testing.assert_allclose(again.table[["umap_x", "umap_y"]].to_numpy(), table[["umap_x", "umap_y"]].to_numpy())
