"""atloc.data.readers: which sequences a scene holds and by which names, as the readers resolve them."""

from __future__ import annotations

import pytest

from atloc.data.aliases import PAPER_ALIASES
from atloc.data.index import DatasetMetadata
from atloc.data.readers import is_sequence_folder, scene_aliases, sequence_folders, sequence_names, unknown_sequence
from atloc.errors import DatasetError


def _robotcar_scene(tmp_path, folders, aliases=None):
    scene = tmp_path / "loop"
    for name in folders:
        (scene / name).mkdir(parents=True)
        (scene / name / "stereo.timestamps").write_text("1 1\n")
    (scene / "not-a-sequence").mkdir(parents=True)  # a folder without stereo.timestamps
    (scene / ".hidden").mkdir()
    if aliases is not None:
        DatasetMetadata(format="robotcar", aliases=aliases).write(scene)
    return scene


def test_robotcar_names_are_the_papers_aliases_then_the_folders(tmp_path):
    loop1, loop2 = PAPER_ALIASES["LOOP1"], PAPER_ALIASES["LOOP2"]
    scene = _robotcar_scene(tmp_path, [loop2, loop1, "2014-06-26-08-53-56"])
    assert sequence_folders("robotcar", scene) == sorted([loop1, loop2, "2014-06-26-08-53-56"])
    names = sequence_names("robotcar", scene)
    # aliases name only folders that are there, in the folders' order; then every folder
    assert names == ["LOOP2", "LOOP1", *sorted([loop1, loop2, "2014-06-26-08-53-56"])]
    assert "FULL1" not in names and "not-a-sequence" not in names and ".hidden" not in names


def test_a_scenes_own_aliases_win_over_the_papers(tmp_path):
    scene = _robotcar_scene(tmp_path, ["seq-a", "seq-b"], aliases={"LOOP1": "seq-b", "PROBE": "seq-a"})
    table = scene_aliases("robotcar", scene)
    assert table["LOOP1"] == "seq-b" and table["PROBE"] == "seq-a" and table["LOOP2"] == PAPER_ALIASES["LOOP2"]
    assert sequence_names("robotcar", scene) == ["PROBE", "LOOP1", "seq-a", "seq-b"]


def test_sevenscenes_takes_no_paper_aliases(tmp_path):
    scene = tmp_path / "chess"
    for n in (3, 1):
        (scene / f"seq-{n:02d}").mkdir(parents=True)
        (scene / f"seq-{n:02d}" / "frame-000000.pose.txt").write_text("")
    (scene / "seq-09").mkdir()  # no pose files: not a sequence
    assert scene_aliases("7scenes", scene) == {}
    assert sequence_names("7scenes", scene) == ["seq-01", "seq-03"]
    assert is_sequence_folder("7scenes", scene / "seq-01") and not is_sequence_folder("7scenes", scene / "seq-09")
    assert not is_sequence_folder("robotcar", scene / "seq-01")


def test_unknown_sequence_lists_what_is_there_in_one_line(tmp_path):
    scene = _robotcar_scene(tmp_path, [PAPER_ALIASES["LOOP1"]])
    err = unknown_sequence("robotcar", scene, "LOOP9")
    assert str(err) == f"sequence 'LOOP9' is not in {scene}: sequences there: LOOP1, {PAPER_ALIASES['LOOP1']}"
    empty = tmp_path / "empty"
    empty.mkdir()
    assert str(unknown_sequence("7scenes", empty, "seq-01")).endswith("sequences there: none")


def test_a_damaged_metadata_file_is_its_one_line_error(tmp_path):
    scene = _robotcar_scene(tmp_path, ["a"])
    (scene / "atloc_dataset.json").write_text("{not json")
    with pytest.raises(DatasetError, match="atloc_dataset.json: not a valid dataset metadata file"):
        sequence_names("robotcar", scene)
