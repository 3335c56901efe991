"""The demo's plan: how many images to train each model on, from the throughput measured on this machine.

The recipe (``atloc.demo.recipe``) reaches its target with about
``IMAGES_NEEDED`` images per model; more helps up to about ``IMAGES_MOST``.
The demo has ``BUDGET_MINUTES`` for everything. ``plan_demo`` turns a
measured images/s into whole epochs of the cosine schedule, so the schedule
is fitted to the machine in advance and never cut part-way:

- a machine that trains more than ``IMAGES_NEEDED`` in its share of the
  budget trains as many as fit, up to ``IMAGES_MOST``;
- a machine that cannot still trains ``IMAGES_NEEDED`` (a model that
  localises is worth the wait) and says so, with its estimate, before it
  starts, unless ``--max-minutes`` caps the demo: then the plan fits the cap
  and says the target may be missed;
- ``--max-images`` caps the images per model (with ``--precision fp32`` it
  reproduces a slow CPU on a fast one).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

#: Minutes the demo plans for, everything included, when --max-minutes is not given.
BUDGET_MINUTES = 10.0
#: Images per model the recipe needs to reach the target ratio (docs/demo.md: the curve behind it).
IMAGES_NEEDED = 5760
#: Images per model beyond which the recipe gains little (docs/demo.md).
IMAGES_MOST = 21000
#: Seconds per model outside the training epochs: image store, statistics, model build, checkpoints.
SETUP_S_PER_MODEL = 8.0
#: Test frames are predicted about this many times faster than they train (forward only, no optimiser).
EVAL_SPEEDUP = 3.0
#: Seconds of the explain outputs beyond their forward and backward passes (t-SNE, figures, CSVs), both models.
EXPLAIN_FIXED_S = 40.0


@dataclass
class DemoPlan:
    """What the demo will train, and why."""

    cpu: str
    precision: str
    images_per_s: float  # measured training throughput of one model (with its share of the cores if at_once > 1)
    train_frames: int  # images per epoch
    epochs: int
    images_per_model: int
    train_s_per_model: float  # estimated
    total_s: float  # estimated, everything included
    budget_s: float
    reaches_target: bool  # whether the plan trains the images the recipe needs
    notes: list[str] = field(default_factory=list)
    explain_s: float = 0.0  # estimated, within total_s
    at_once: int = 1  # models trained at the same time (one process each)

    def to_dict(self) -> dict:
        return asdict(self)

    def summary(self) -> str:
        together = f" per model, {self.at_once} models at once" if self.at_once > 1 else ""
        lines = [f"plan: {self.cpu}, {self.precision}, {self.images_per_s:.0f} training images/s measured{together}; "
                 f"{self.epochs} epochs of {self.train_frames} frames = {self.images_per_model} images per model, "
                 f"about {self.train_s_per_model / 60:.1f} min per model and {self.total_s / 60:.1f} min in all"
                 + (f" ({self.explain_s / 60:.1f} min of it for the explain outputs)" if self.explain_s else "")]
        return "\n".join(lines + [f"plan: {n}" for n in self.notes])


def plan_demo(images_per_s: float, train_frames: int, elapsed_s: float, eval_frames: int, cpu: str,
              precision: str, epochs: int | None = None, max_images: int | None = None,
              max_minutes: float | None = None, explain_frames: int = 0, saliency_frames: int = 0,
              at_once: int = 1) -> DemoPlan:
    """Fit the demo's schedule to this machine (module docstring).

    Args:
        images_per_s: measured training throughput of one model (measured with its share of the threads when
            ``at_once`` models train at the same time, one process each).
        train_frames: images per epoch (the training split, whole batches).
        elapsed_s: what the demo has spent already (generating the scenes, measuring).
        eval_frames: test frames each model is evaluated on.
        epochs: a fixed number of epochs instead of a plan.
        max_images: at most this many images per model.
        max_minutes: the whole demo's cap (default: plan for BUDGET_MINUTES, but exceed it to reach the target).
        explain_frames: frames per model the explain outputs pass forward (features of every split);
            0: no explain outputs.
        saliency_frames: frames per model whose saliency they compute (a forward and a backward pass each).
        at_once: how many of the two models train at the same time.
    """
    if images_per_s <= 0 or train_frames <= 0:
        raise ValueError(f"need a positive throughput and training set, got {images_per_s} images/s, "
                         f"{train_frames} frames")
    budget_s = 60.0 * (max_minutes if max_minutes is not None else BUDGET_MINUTES)
    eval_s = eval_frames / (EVAL_SPEEDUP * images_per_s)
    explain_s = 0.0
    if explain_frames or saliency_frames:
        explain_s = EXPLAIN_FIXED_S + 2 * (explain_frames / (EVAL_SPEEDUP * images_per_s) + saliency_frames / images_per_s)
    fixed_s = elapsed_s + 2 * (SETUP_S_PER_MODEL + eval_s) + explain_s
    notes: list[str] = []

    at_once = max(1, min(2, at_once))
    serial = 2 / at_once  # models trained one after another, in training time

    def cost(n_epochs: int) -> float:
        return fixed_s + serial * n_epochs * train_frames / images_per_s

    needed = math.ceil(IMAGES_NEEDED / train_frames)
    if epochs is None:
        fit = int(max(0.0, (budget_s - fixed_s) / serial) * images_per_s // train_frames)
        epochs = min(fit, IMAGES_MOST // train_frames)
        if epochs < needed:
            if max_minutes is None:
                notes.append(f"this machine trains {images_per_s:.0f} images/s: the {needed * train_frames} images "
                             f"per model the target needs take about {cost(needed) / 60:.1f} min in all, more than "
                             f"{BUDGET_MINUTES:g}; running that plan (--max-minutes caps the demo, and then the "
                             f"target may be missed)")
                epochs = needed
            else:
                notes.append(f"--max-minutes {max_minutes:g} fits {max(epochs, 1) * train_frames} images per model, "
                             f"fewer than the {needed * train_frames} the target needs: it may be missed")
    if max_images is not None and epochs * train_frames > max_images:
        epochs = max_images // train_frames
        if epochs < needed:
            notes.append(f"--max-images {max_images} trains {max(epochs, 1) * train_frames} images per model, fewer "
                         f"than the {needed * train_frames} the target needs: it may be missed")
    epochs = max(1, epochs)
    images = epochs * train_frames
    return DemoPlan(cpu=cpu, precision=precision, images_per_s=images_per_s, train_frames=train_frames,
                    epochs=epochs, images_per_model=images, train_s_per_model=images / images_per_s,
                    total_s=cost(epochs), budget_s=budget_s, reaches_target=epochs >= needed, notes=notes,
                    explain_s=explain_s, at_once=at_once)
