"""The learned-weight loss against hand-computed values."""

import math

import numpy as np
import pytest
import torch

from atloc import geometry as g
from atloc.losses import AtLocCriterion, AtLocPlusCriterion, build_criterion, load_original_criterion, \
    relative_vectors


def test_atloc_loss_hand_computed():
    pred = torch.tensor([[1.0, 2.0, 3.0, 0.1, 0.2, 0.3], [0.0, 0.0, 0.0, 0.0, 0.0, 0.0]])
    target = torch.tensor([[1.5, 2.0, 2.0, 0.1, 0.0, 0.3], [1.0, -1.0, 0.0, 0.0, 0.1, 0.0]])
    # |t| errors: 0.5 0 1 | 1 1 0 -> mean 3.5/6; |w| errors: 0 0.2 0 | 0 0.1 0 -> mean 0.3/6
    terms = AtLocCriterion()(pred, target)
    assert terms.t_abs.item() == pytest.approx(3.5 / 6)
    assert terms.q_abs.item() == pytest.approx(0.05)
    # beta = 0, gamma = -3: exp(0) * 3.5/6 + 0 + exp(3) * 0.05 - 3
    assert terms.total.item() == pytest.approx(3.5 / 6 + math.exp(3) * 0.05 - 3, rel=1e-6)


def test_weights_are_initialised_learned_and_get_gradients():
    crit = AtLocCriterion()
    assert crit.beta.item() == 0.0 and crit.gamma.item() == -3.0
    assert crit.beta.requires_grad and crit.gamma.requires_grad
    pred = torch.zeros(2, 6, requires_grad=True)
    target = torch.ones(2, 6)
    crit(pred, target).total.backward()
    # d/dbeta = -exp(-beta) * L1_t + 1 = -1 + 1 = 0 at L1_t = 1; d/dgamma = -exp(3) * 1 + 1
    assert crit.beta.grad.item() == pytest.approx(0.0, abs=1e-6)
    assert crit.gamma.grad.item() == pytest.approx(1 - math.exp(3), rel=1e-6)
    fixed = AtLocCriterion(beta=-1.0, gamma=-2.0, learn_weights=False)
    assert not fixed.beta.requires_grad
    assert fixed(torch.zeros(1, 6), torch.ones(1, 6)).total.item() == pytest.approx(math.e - 1 + math.e ** 2 - 2)


def test_atloc_plus_loss_hand_computed():
    # one tuple of 3 frames; translation only differs
    pred = torch.zeros(1, 3, 6)
    target = torch.zeros(1, 3, 6)
    target[0, :, 0] = torch.tensor([0.0, 1.0, 3.0])
    crit = AtLocPlusCriterion()
    terms = crit(pred, target)
    # absolute: |t| errors over 3 frames x 3 axes: (0 + 1 + 3) / 9
    assert terms.t_abs.item() == pytest.approx(4 / 9)
    # relative (difference mode): target vos (1, 2) on x, pred vos 0: (1 + 2) / 6
    assert terms.t_rel.item() == pytest.approx(0.5)
    expected = (4 / 9 + 0 + math.exp(3) * 0 - 3) + (0.5 + 0 + 0 - 3)
    assert terms.total.item() == pytest.approx(expected, rel=1e-6)
    assert {n for n, _ in crit.named_parameters()} == {"beta", "gamma", "beta_rel", "gamma_rel"}


def test_relative_difference_is_the_papers():
    p = torch.randn(2, 3, 6)
    rel = relative_vectors(p, "difference")
    torch.testing.assert_close(rel[:, 0], p[:, 1] - p[:, 0])
    torch.testing.assert_close(rel[:, 1], p[:, 2] - p[:, 1])


def test_relative_pose_mode_is_the_true_relative_pose():
    rng = np.random.default_rng(1)
    q = rng.normal(size=(1, 2, 4))
    q /= np.linalg.norm(q, axis=-1, keepdims=True)
    t = rng.normal(size=(1, 2, 3))
    p = torch.from_numpy(np.concatenate([t, g.qlog(q)], -1))
    rel = relative_vectors(p, "pose")[0, 0].numpy()
    T_a, T_b = g.tq_to_pose(t[0, 0], q[0, 0]), g.tq_to_pose(t[0, 1], q[0, 1])
    expected_t, expected_q = g.pose_to_tq(g.relative_pose(T_a, T_b))
    np.testing.assert_allclose(rel[:3], expected_t, atol=1e-9)
    np.testing.assert_allclose(rel[3:], g.qlog(expected_q), atol=1e-9)
    # identical frames give a zero relative pose, and so zero relative loss terms
    same = p[:, :1].repeat(1, 3, 1)
    torch.testing.assert_close(relative_vectors(same, "pose"), torch.zeros(1, 2, 6, dtype=same.dtype))


def test_relative_pose_of_normalised_translations_is_rotated_in_metres():
    """A car driving 10 m north then turning: with per-axis std (100, 10, 1) the relative translation must be
    de-normalised before rotating, then scaled by one factor for every axis (the mean std, 37)."""
    std = torch.tensor([100.0, 10.0, 1.0], dtype=torch.float64)
    t_m = torch.tensor([[[0.0, 0.0, 0.0], [10.0, 0.0, 0.0]]], dtype=torch.float64)
    yaw90 = torch.tensor(g.qlog(np.array([np.cos(np.pi / 4), 0, 0, np.sin(np.pi / 4)])))  # frame a faces east
    w = torch.stack([yaw90, yaw90]).unsqueeze(0)
    p = torch.cat([t_m / std, w], dim=-1)  # what the network sees: normalised per axis
    rel = relative_vectors(p, "pose", std)[0, 0]
    # 10 m north seen from a camera facing east (x forward = east, y = north... rotated by -90 deg about z)
    expected_m = torch.tensor([0.0, -10.0, 0.0], dtype=torch.float64)
    torch.testing.assert_close(rel[:3], expected_m / std.mean())
    torch.testing.assert_close(rel[3:], torch.zeros(3, dtype=torch.float64), atol=1e-12, rtol=0)
    # rotating the per-axis-normalised vector instead gives another direction and length
    wrong = relative_vectors(p, "pose")[0, 0, :3]
    assert (wrong - expected_m / std.mean()).abs().max() > 0.1
    # the criterion passes its normalisation through
    crit = AtLocPlusCriterion(relative="pose", t_std=std.numpy())
    assert crit.t_std.tolist() == [100.0, 10.0, 1.0] and "t_std" not in crit.state_dict()


def test_build_criterion_and_original_weights():
    assert isinstance(build_criterion("atloc"), AtLocCriterion)
    plus = build_criterion("atloc-plus")
    assert isinstance(plus, AtLocPlusCriterion)
    load_original_criterion(plus, {"sax": -1.0, "saq": -2.0, "srx": 0.5, "srq": -4.0})
    assert (plus.beta.item(), plus.gamma.item(), plus.beta_rel.item(), plus.gamma_rel.item()) == (-1, -2, 0.5, -4)


def test_bad_shapes():
    with pytest.raises(ValueError, match=r"\(B, 6\)"):
        AtLocCriterion()(torch.zeros(2, 7), torch.zeros(2, 7))
    with pytest.raises(ValueError, match="target"):
        AtLocCriterion()(torch.zeros(2, 6), torch.zeros(3, 6))
    with pytest.raises(ValueError, match=r"\(B, T, 6\)"):
        AtLocPlusCriterion()(torch.zeros(2, 6), torch.zeros(2, 6))
    with pytest.raises(ValueError, match="relative mode"):
        AtLocPlusCriterion(relative="vo")
