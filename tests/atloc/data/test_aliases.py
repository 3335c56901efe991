from hypothesis import given
from hypothesis import strategies as st

from atloc.data.aliases import PAPER_ALIASES, PAPER_SPLITS, SEVENSCENES_SPLITS, resolve_sequences


def test_paper_aliases_and_splits():
    assert PAPER_ALIASES == {
        "LOOP1": "2014-06-23-15-41-25", "LOOP2": "2014-06-23-15-36-04",
        "FULL1": "2014-12-09-13-21-02", "FULL2": "2014-12-12-10-45-15",
    }
    assert PAPER_SPLITS["loop"] == {"train": ["2014-06-26-08-53-56", "2014-06-26-09-24-58"], "test": ["LOOP1", "LOOP2"]}
    assert PAPER_SPLITS["full"] == {"train": ["2014-11-28-12-07-13", "2014-12-02-15-30-08"], "test": ["FULL1", "FULL2"]}
    assert resolve_sequences(PAPER_SPLITS["loop"]["test"]) == ["2014-06-23-15-41-25", "2014-06-23-15-36-04"]


def test_sevenscenes_official_splits():
    assert set(SEVENSCENES_SPLITS) == {"chess", "fire", "heads", "office", "pumpkin", "redkitchen", "stairs"}
    assert SEVENSCENES_SPLITS["chess"] == {"train": [1, 2, 4, 6], "test": [3, 5]}
    assert SEVENSCENES_SPLITS["heads"] == {"train": [2], "test": [1]}
    assert SEVENSCENES_SPLITS["redkitchen"]["test"] == [3, 4, 6, 12, 14]
    for scene, s in SEVENSCENES_SPLITS.items():
        assert not set(s["train"]) & set(s["test"]), scene


def test_dataset_aliases_take_precedence_and_unknown_names_pass_through():
    declared = {"LOOP1": "seq-test-a"}
    assert resolve_sequences(["LOOP1", "LOOP2", "my-folder"], declared) == ["seq-test-a", "2014-06-23-15-36-04", "my-folder"]
    assert resolve_sequences(["loop1"], declared) == ["seq-test-a"]  # case-insensitive fallback
    assert resolve_sequences(["LOOP1"], {}, paper={}) == ["LOOP1"]


@given(st.lists(st.text(alphabet="abcdefgh-0123456789", min_size=1, max_size=12), max_size=6))
def test_names_that_are_no_alias_are_unchanged(names):
    assert resolve_sequences(names, {}) == names
