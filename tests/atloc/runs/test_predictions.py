"""``atloc.runs.predictions``: the predictions CSV written and read by one definition."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from atloc.data.aliases import sequence_of_stem, sequence_stem
from atloc.runs.predictions import (
    VALUE_COLUMNS,
    id_column,
    missing_column,
    predicted_pose,
    read_predictions_csv,
    write_predictions_csv,
)


def _poses(n: int, rng: np.random.Generator) -> SimpleNamespace:
    q = rng.normal(size=(2, n, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    return SimpleNamespace(t_true=rng.normal(size=(n, 3)), q_true=q[0], t_pred=rng.normal(size=(n, 3)), q_pred=q[1],
                           t_error_m=rng.random(n), r_error_deg=180 * rng.random(n))


@pytest.mark.parametrize("id_name", ["timestamp", "frame"])
def test_what_is_written_reads_back_to_its_rounding(tmp_path, id_name):
    rng = np.random.default_rng(3)
    poses, ids = _poses(7, rng), np.arange(7) * 62_500 + 1_403_000_000_000_000
    path = tmp_path / "LOOP1_x.csv"
    write_predictions_csv(path, poses, ids, id_name)
    cols = read_predictions_csv(path)
    assert list(cols) == [id_name, *VALUE_COLUMNS] and missing_column(cols) is None
    assert id_column(cols).tolist() == ids.tolist()
    t, q = predicted_pose(cols)
    np.testing.assert_allclose(t, poses.t_pred, atol=5e-7)
    np.testing.assert_allclose(q, poses.q_pred, atol=5e-9)
    np.testing.assert_allclose(cols["r_error_deg"], poses.r_error_deg, atol=5e-7)
    del cols["qz_pred"]
    assert missing_column(cols) == "qz_pred"


@pytest.mark.parametrize("folder,aliases", [("2014-06-23-15-41-25", {"LOOP1": "2014-06-23-15-41-25"}),
                                            ("seq-03", {}), ("seq_03", {"TEST": "seq-04"}),
                                            ("a_b", {"a": "b", "X": "a_b"})])
def test_a_file_stem_names_its_sequence_back(folder, aliases):
    assert sequence_of_stem(sequence_stem(folder, aliases), aliases) == folder
