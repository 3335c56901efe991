"""Every view of the app through streamlit's AppTest, with interactions; no runs; a broken run; run names."""

from __future__ import annotations

import shutil

import pytest

from app.runs import default_runs_folder, find_runs, open_app_run, resolve_run
from atloc.errors import AtLocError

from tests.helpers import link_copy


def _types(at) -> list[str]:
    out = []

    def walk(node):
        out.append(getattr(node, "type", ""))
        children = getattr(node, "children", None)
        if isinstance(children, dict):
            for c in children.values():
                walk(c)
    walk(at._tree)
    return out


def _ok(at):
    assert not at.exception, [e.value for e in at.exception]
    assert not at.error, [e.value for e in at.error]


def test_runs_view_opens_on_the_demo_runs_with_tables_and_curves(app_test):
    at = app_test()
    _ok(at)
    assert at.header[0].value == "Runs"
    table = at.dataframe[0].value
    assert set(table["run"]) == {"demo/atloc", "demo/atloc-basic"}
    assert {"LOOP1", "LOOP2", "overall"} <= set(table["sequence"])
    # the training curves: loss, validation error and the three attention diagnostics
    assert _types(at).count("vega_lite_chart") == 5
    assert any("Attention diagnostics" in c.value for c in at.caption)
    assert at.sidebar.selectbox(key="run").value == "demo/atloc"
    assert at.sidebar.selectbox(key="run2").value == "demo/atloc-basic"


def test_frames_view_scrubber_and_selectors(app_test):
    at = app_test()
    at.sidebar.radio(key="view").set_value("Frames").run()
    _ok(at)
    assert _types(at).count("image") >= 4  # the frame, two overlays, the attention matrix
    captions = " ".join(c.value for c in at.caption)
    assert "saliency on distractors" in captions and "error" in captions
    assert "sanity check of gradxinput of t_norm: not run for this checkpoint (`atloc explain sanity" in captions
    nearest = at.dataframe[0].value
    assert len(nearest) == 5 and (nearest["rank"] == [1, 2, 3, 4, 5]).all()
    at.slider(key="frame").set_value(3).run()
    _ok(at)
    assert "frame 3" in " ".join(c.value for c in at.caption) or any("frame 3" in str(i.proto) for i in at.get("image"))
    at.selectbox(key="method").set_value("gradcam").run()
    at.selectbox(key="target").set_value("pose_error").run()
    _ok(at)
    assert "gradcam of pose_error" in str([i.proto for i in at.get("image")])
    at.sidebar.selectbox(key="seq").set_value("LOOP2").run()
    _ok(at)


def test_frames_view_offers_the_releases_map_with_its_own_target(app_test):
    at = app_test()
    at.sidebar.radio(key="view").set_value("Frames").run()
    assert "release" in at.selectbox(key="method").options
    at.selectbox(key="method").set_value("release").run()
    _ok(at)
    fixed = at.selectbox(key="release_target")
    assert fixed.options == ["output_mean"] and fixed.disabled  # shown, not chosen
    assert "release of output_mean, min-max per frame" in str([i.proto for i in at.get("image")])
    at.selectbox(key="method").set_value("gradxinput").run()
    _ok(at)
    assert at.selectbox(key="target").value == "t_norm"


def test_a_view_computes_what_is_missing_through_explain_and_caches_it(app_test, app_runs, tmp_path):
    from atloc.runs import open_run
    from explain.cache import is_cached, split_sequences

    folder = tmp_path / "runs"
    link_copy(app_runs, folder, ignore=shutil.ignore_patterns("explain"))
    run = open_run(folder / "demo" / "atloc")
    assert not any(is_cached(run, s) for s in split_sequences(run, "train"))
    at = app_test(folder)
    at.sidebar.radio(key="view").set_value("Feature distance").run()
    _ok(at)
    assert all(is_cached(run, s) for s in split_sequences(run, "train") + ["LOOP1"])


def test_feature_distance_view_with_a_start_frame(app_test):
    at = app_test()
    at.sidebar.radio(key="view").set_value("Feature distance").run()
    _ok(at)
    summary = at.dataframe[0].value
    assert list(summary.index) == ["atloc", "atloc-basic"]
    at.number_input(key="fd_start").set_value(2).run()
    at.selectbox(key="fd_feature").set_value("encoder").run()
    _ok(at)
    assert "image" in _types(at)  # the figure


def test_embeddings_view_and_switching_runs(app_test):
    at = app_test()
    at.sidebar.radio(key="view").set_value("Embeddings").run()
    _ok(at)
    assert _types(at).count("vega_lite_chart") == 2  # one map per run
    metrics = at.dataframe[0].value
    assert list(metrics.columns) == ["atloc", "atloc-basic"]
    at.sidebar.selectbox(key="run2").set_value("(none)").run()
    _ok(at)
    assert _types(at).count("vega_lite_chart") == 1
    at.sidebar.selectbox(key="run").set_value("demo/atloc-basic").run()
    _ok(at)
    assert list(at.dataframe[0].value.columns) == ["atloc-basic"]


def test_trajectories_view_writes_the_recording_and_starts_viser_locally(app_test, app_runs):
    import urllib.request

    at = app_test()
    at.sidebar.radio(key="view").set_value("Trajectories").run()
    _ok(at)
    assert "plotly_chart" in _types(at)
    at.button(key="rrd_write").click().run()
    _ok(at)
    written = list((app_runs / "demo" / "atloc" / "views").glob("LOOP1_*.rrd"))
    assert len(written) == 1 and written[0].stat().st_size > 0
    assert "download_button" in _types(at)
    at.button(key="viser_start").click().run()
    _ok(at)
    servers = at.session_state["viser_servers"]
    (scene,) = servers.values()
    try:
        assert scene.url.startswith("http://127.0.0.1:")
        assert any(scene.url in m.value for m in at.markdown)
        with urllib.request.urlopen(scene.url, timeout=10) as r:
            assert r.status == 200
    finally:
        scene.stop()


def test_no_runs_says_how_to_make_one(app_test, tmp_path):
    at = app_test(tmp_path)
    assert not at.exception
    assert at.title[0].value == "No runs yet" and "atloc demo --out" in at.markdown[0].value


def test_a_broken_run_shows_its_error_and_the_rest_works(app_test, app_runs, tmp_path):
    folder = tmp_path / "runs"
    link_copy(app_runs, folder)
    for ck in (folder / "demo" / "atloc-basic" / "checkpoints").iterdir():
        ck.unlink()
    at = app_test(folder)
    assert not at.exception
    assert at.dataframe[0].value is not None  # the Runs table still draws
    assert any("no such checkpoint" in e.value for e in at.error)
    at.sidebar.radio(key="view").set_value("Feature distance").run()
    assert not at.exception
    assert list(at.dataframe[0].value.index) == ["atloc"]  # the working run alone


@pytest.mark.parametrize("damaged, says", [("metrics.json", "not JSON"), ("metrics.jsonl", "line 1 is not JSON")])
def test_a_run_with_damaged_numbers_shows_one_line_and_the_others_draw(app_test, app_runs, tmp_path, damaged, says):
    folder = link_copy(app_runs, tmp_path / "runs")
    target = folder / "demo" / "atloc-basic" / damaged
    target.write_text("{damaged\n" + target.read_text())
    before = {p: p.read_bytes() for p in folder.rglob("*") if p.is_file() and p.suffix != ".pt"}
    at = app_test(folder)
    assert not at.exception, [e.value for e in at.exception]
    assert [e.value for e in at.error] == [next(e.value for e in at.error if str(target) in e.value)]
    assert says in at.error[0].value
    table = at.dataframe[0].value
    assert "demo/atloc" in set(table["run"])
    assert {p: p.read_bytes() for p in before} == before  # the app changed nothing it read


def test_runs_flag_without_a_folder_is_one_line(app_test, monkeypatch):
    monkeypatch.setattr("sys.argv", ["app/main.py", "--runs"])
    at = app_test()
    assert not at.exception and [e.value for e in at.error] == ["--runs needs a folder"]


def test_run_names_stay_inside_the_runs_folder(app_runs, tmp_path):
    assert find_runs(app_runs) == ["demo/atloc", "demo/atloc-basic"]
    assert resolve_run(app_runs, "demo/atloc") == (app_runs / "demo" / "atloc").resolve()
    for name in ("../../etc", "/etc", "demo/../../x", ".."):
        with pytest.raises(AtLocError, match="outside the runs folder|inside"):
            resolve_run(app_runs, name)
    (tmp_path / "link").symlink_to(app_runs / "demo")
    outside = tmp_path / "runs"
    outside.mkdir()
    (outside / "escape").symlink_to(tmp_path / "link")
    with pytest.raises(AtLocError, match="outside the runs folder"):
        resolve_run(outside, "escape/atloc")
    assert open_app_run(app_runs, "../../etc").error.endswith("refused")
    assert default_runs_folder(["--runs", "x"]) .as_posix() == "x"
    assert default_runs_folder([], {"ATLOC_APP_RUNS": "y"}).as_posix() == "y"
    assert default_runs_folder([], {}).as_posix() == "runs"
