"""The scalars a saliency map explains: one number per frame computed from the network's output (docs/design.md §7).

Targets (``TARGETS``): the position components and their norm (normalised
units: on RobotCar relative to the training positions' mean and in their
std, on 7-Scenes, whose poses are not normalised, the world frame in
metres), the log-quaternion components, the rotation magnitude, and the pose
error against the ground truth (Euclidean norms of the position and
log-quaternion errors, summed). The default, ``t_norm``, is a poor one for a
route: around a loop the mean is the loop's centre, so |t| is the distance
from it (the demo's LOOP1, a route sweeping 352°: 1.40 ± 0.20 std for its
192 true positions, 1.24 ± 0.35 predicted by the demo's AtLoc) and its
gradient is what moves the prediction towards or away from the centre, not
along the route; on 7-Scenes it is the distance from wherever the world
origin lies. It stays the default because every earlier figure was made
with it; for a claim about what places a frame along a route, ask for the
position components (``x``, ``y``), or ``pose_error`` for what the error
depends on.

``RELEASE_TARGET`` is no target a user picks: the scalar of the original
release's map (``explain.saliency_methods.Release``), fixed by that method.
"""

from __future__ import annotations

import torch

from atloc.errors import AtLocError

#: ``release``'s scalar, fixed by the method: the mean of a frame's six normalised outputs (the release's
#: ``pose.mean()`` on a batch of one). Not in ``TARGETS``: the other methods do not take it.
RELEASE_TARGET = "output_mean"
#: The target of the methods that take one, when none is given.
DEFAULT_TARGET = "t_norm"
TARGETS = ("x", "y", "z", "t_norm", "wx", "wy", "wz", "rotation", "pose_error")
TARGET_HELP = {
    "x": "predicted position x (normalised)", "y": "predicted position y", "z": "predicted position z",
    "t_norm": "|t| of the normalised predicted position: on RobotCar its distance from the training positions' "
              "mean in their std (around a loop, from its centre: nearly constant along it), on 7-Scenes (poses "
              "not normalised) from the world origin, in metres",
    "wx": "log-quaternion x", "wy": "log-quaternion y", "wz": "log-quaternion z",
    "rotation": "rotation magnitude |log q|",
    "pose_error": "|t - t_true|_2 + |log q - log q_true|_2 (normalised units; Euclidean norms, where the training "
                  "loss takes L1 distances with learned weights)",
}


def check_target(target: str | None) -> str:
    """A target a user may pick (``DEFAULT_TARGET`` when None), or a one-line error naming ``TARGETS``.

    Examples:
        >>> check_target(None), check_target("x")
        ('t_norm', 'x')
    """
    if target is None:
        return DEFAULT_TARGET
    if target not in TARGETS:
        raise AtLocError(f"target {target!r} does not exist; targets: {', '.join(TARGETS)}")
    return target


def target_values(outputs: torch.Tensor, target: str, truth: torch.Tensor | None = None) -> torch.Tensor:
    """The scalar ``target`` of each frame.

    Args:
        outputs: network outputs [t (3), log q (3)], shape (B, 6).
        target: one of ``TARGETS`` or ``RELEASE_TARGET``.
        truth: the normalised ground truth, shape (B, 6); ``pose_error`` needs it.

    Returns:
        one value per frame, shape (B,).

    Examples:
        >>> out = torch.tensor([[3.0, 4.0, 0.0, 0.0, 0.0, 0.0]])
        >>> target_values(out, "t_norm").tolist(), target_values(out, "x").tolist()
        ([5.0], [3.0])
        >>> target_values(out, "output_mean").tolist(), target_values(out, "pose_error", torch.zeros(1, 6)).tolist()
        ([1.1666666269302368], [5.0])
    """
    t, w = outputs[:, :3], outputs[:, 3:]
    simple = {"x": lambda: t[:, 0], "y": lambda: t[:, 1], "z": lambda: t[:, 2], "t_norm": lambda: t.norm(dim=1),
              "wx": lambda: w[:, 0], "wy": lambda: w[:, 1], "wz": lambda: w[:, 2],
              "rotation": lambda: w.norm(dim=1), RELEASE_TARGET: lambda: outputs.mean(dim=1)}
    if target in simple:
        return simple[target]()
    if target == "pose_error":
        if truth is None:
            raise AtLocError("target pose_error needs the ground truth")
        return (t - truth[:, :3]).norm(dim=1) + (w - truth[:, 3:]).norm(dim=1)
    raise AtLocError(f"target {target!r} does not exist; targets: {', '.join(TARGETS)}")
