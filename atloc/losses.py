"""The learned-weight pose loss of AtLoc and the AtLoc+ temporal criterion (docs/design.md §3).

``L = exp(-beta) |t_hat - t|_1 + beta + exp(-gamma) |w_hat - w|_1 + gamma``

with mean-reduced L1 terms (as ``nn.L1Loss()``), ``t`` the normalised
translation and ``w`` the log-quaternion. ``beta`` and ``gamma`` are learned
(initial 0 and -3). They must not get weight decay: the trainer gives the
criterion's parameters their own optimiser group without it (the original
decayed them too).
"""

from __future__ import annotations

from typing import Literal, NamedTuple

import torch
from torch import nn

from atloc.geometry import qexp, qlog, quat_conjugate, quat_multiply, quat_to_matrix

RelativeMode = Literal["difference", "pose"]


class LossTerms(NamedTuple):
    """The total loss and its parts, for logging. All scalars."""

    total: torch.Tensor
    t_abs: torch.Tensor  # mean L1 of the translation
    q_abs: torch.Tensor  # mean L1 of the log-quaternion
    t_rel: torch.Tensor | None = None
    q_rel: torch.Tensor | None = None


def _check_pose_vectors(pred: torch.Tensor, target: torch.Tensor, rank: int) -> None:
    want = "(B, 6)" if rank == 2 else "(B, T, 6)"
    if pred.ndim != rank or pred.shape[-1] != 6:
        raise ValueError(f"prediction: expected shape {want}, got {tuple(pred.shape)}")
    if target.shape != pred.shape:
        raise ValueError(f"target: expected shape {tuple(pred.shape)} like the prediction, got {tuple(target.shape)}")


def weighted_pose_loss(pred: torch.Tensor, target: torch.Tensor, beta: torch.Tensor, gamma: torch.Tensor
                       ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """Learned-weight L1 of 6-vectors. (..., 6) x2, scalars -> (total, t L1, q L1)."""
    t_l1 = (pred[..., :3] - target[..., :3]).abs().mean()
    q_l1 = (pred[..., 3:] - target[..., 3:]).abs().mean()
    total = torch.exp(-beta) * t_l1 + beta + torch.exp(-gamma) * q_l1 + gamma
    return total, t_l1, q_l1


class AtLocCriterion(nn.Module):
    """AtLoc's loss. ``forward(pred (B, 6), target (B, 6)) -> LossTerms``."""

    def __init__(self, beta: float = 0.0, gamma: float = -3.0, learn_weights: bool = True):
        super().__init__()
        self.beta = nn.Parameter(torch.tensor(float(beta)), requires_grad=learn_weights)
        self.gamma = nn.Parameter(torch.tensor(float(gamma)), requires_grad=learn_weights)

    def forward(self, pred: torch.Tensor, target: torch.Tensor) -> LossTerms:
        _check_pose_vectors(pred, target, 2)
        pred, target = pred.float(), target.float()
        return LossTerms(*weighted_pose_loss(pred, target, self.beta, self.gamma))


def relative_vectors(poses: torch.Tensor, mode: RelativeMode = "difference",
                     t_std: torch.Tensor | None = None) -> torch.Tensor:
    """Relative poses between consecutive tuple members. (B, T, 6) -> (B, T-1, 6).

    ``difference`` (the paper's code): the plain difference of consecutive
    6-vectors, ``p[:, i+1] - p[:, i]``.
    ``pose``: the true relative pose of frame i+1 in the frame of i:
    rotation ``log(q_i^-1 q_{i+1})`` and translation ``R_i^T (t_{i+1} - t_i)``.
    The input translation is normalised per axis (``(t - mean) / t_std``), so
    it is first scaled back to metres with ``t_std`` (3,) (rotating
    per-axis-scaled vectors would mix the axes wrongly: RobotCar's std is
    111 / 98.5 / 1.4 m); the rotated translation is then divided by the mean
    of ``t_std``, one scale for every axis, to keep the term's size near that
    of the normalised targets. Without ``t_std`` the input is taken as metres.
    """
    if mode == "difference":
        return poses[:, 1:] - poses[:, :-1]
    if mode != "pose":
        raise ValueError(f"relative mode must be 'difference' or 'pose', got {mode!r}")
    t, q = poses[..., :3], qexp(poses[..., 3:])
    if t_std is not None:
        t = t * t_std
    q_a, q_b = q[:, :-1], q[:, 1:]
    q_rel = quat_multiply(quat_conjugate(q_a), q_b)
    R_a = quat_to_matrix(q_a)
    t_rel = (R_a.transpose(-1, -2) @ (t[:, 1:] - t[:, :-1]).unsqueeze(-1)).squeeze(-1)
    if t_std is not None:
        t_rel = t_rel / t_std.mean()
    return torch.cat([t_rel, qlog(q_rel)], dim=-1)


class AtLocPlusCriterion(nn.Module):
    """AtLoc+'s loss: the absolute term over all frames plus the same form over relative poses.

    ``forward(pred (B, T, 6), target (B, T, 6)) -> LossTerms``. The relative
    term has its own learned weights (initial 0 and -3).
    """

    def __init__(self, beta: float = 0.0, gamma: float = -3.0, beta_rel: float = 0.0, gamma_rel: float = -3.0,
                 learn_weights: bool = True, relative: RelativeMode = "difference", t_std=None):
        super().__init__()
        if relative not in ("difference", "pose"):
            raise ValueError(f"relative mode must be 'difference' or 'pose', got {relative!r}")
        self.relative = relative
        # the translation normalisation, for relative="pose" (a buffer: not learned, not in the state dict)
        std = torch.ones(3) if t_std is None else torch.as_tensor(t_std, dtype=torch.float32).reshape(3)
        self.register_buffer("t_std", std, persistent=False)
        self.beta = nn.Parameter(torch.tensor(float(beta)), requires_grad=learn_weights)
        self.gamma = nn.Parameter(torch.tensor(float(gamma)), requires_grad=learn_weights)
        self.beta_rel = nn.Parameter(torch.tensor(float(beta_rel)), requires_grad=learn_weights)
        self.gamma_rel = nn.Parameter(torch.tensor(float(gamma_rel)), requires_grad=learn_weights)

    def forward(self, pred: torch.Tensor, target: torch.Tensor) -> LossTerms:
        _check_pose_vectors(pred, target, 3)
        if pred.shape[1] < 2:
            raise ValueError(f"AtLoc+ needs tuples of at least 2 frames, got T={pred.shape[1]}")
        pred, target = pred.float(), target.float()
        abs_total, t_abs, q_abs = weighted_pose_loss(pred, target, self.beta, self.gamma)
        rel_total, t_rel, q_rel = weighted_pose_loss(
            relative_vectors(pred, self.relative, self.t_std), relative_vectors(target, self.relative, self.t_std),
            self.beta_rel, self.gamma_rel)
        return LossTerms(abs_total + rel_total, t_abs, q_abs, t_rel, q_rel)


#: Parameter names of the original release's criterion (``criterion_state_dict``).
ORIGINAL_NAMES = {"sax": "beta", "saq": "gamma", "srx": "beta_rel", "srq": "gamma_rel"}


def build_criterion(model_name: str, **kwargs) -> nn.Module:
    """The criterion that trains ``model_name``: AtLoc+'s for ``atloc-plus``, AtLoc's otherwise."""
    return AtLocPlusCriterion(**kwargs) if model_name == "atloc-plus" else AtLocCriterion(**kwargs)


def load_original_criterion(criterion: nn.Module, values: dict[str, float]) -> None:
    """Set loss weights from an original checkpoint's ``criterion_state_dict`` (``sax``, ``saq``, ...)."""
    with torch.no_grad():
        for old, new in ORIGINAL_NAMES.items():
            if old in values and hasattr(criterion, new):
                getattr(criterion, new).fill_(values[old])
