"""The demo's training recipe: the paper's model, trained from random init in a few thousand images.

``atloc train`` keeps the paper's defaults for real datasets; the demo has
minutes on two CPU cores and no ImageNet weights, so it sets its own
(``docs/demo.md`` has the runs behind each value).
"""

from __future__ import annotations

from dataclasses import dataclass

from atloc.runs.config import TrainConfig


@dataclass(frozen=True)
class Recipe:
    """The values and, briefly, why (docs/demo.md: the runs behind them)."""

    lr: float = 5e-4  # peak of the schedule; 3.5e-4 and 7e-4 were both worse
    batch_size: int = 16  # twice the steps of 32 for the same images; 8 was unstable
    resize: int = 64  # short side of the stored images (85x64 from the 160x120 renders)
    crop_size: int = 64
    random_crop: bool = False  # a shifted crop looks like a turned camera the label does not have
    dropout: float = 0.0  # the paper's 0.5 (and 0.2) slowed fitting more than it helped at this budget
    warmup_epochs: float = 1.0
    weight_decay: float = 0.0  # with Adam it acts as L2; at this lr it shrank the weights faster than they trained
    beta: float = 0.0  # both loss weights start at 0 (the paper's gamma -3 weights rotation 20x); both learned
    gamma: float = 0.0
    # AtLoc's attention branch starts at zero (the block passes the encoder feature on): 0.34 at 5,760 images over
    # 3 seeds against the paper init's 0.42 (docs/demo.md); atloc-basic has no attention to start
    attention_init: str = "identity"
    jitter: tuple[float, float, float, float] = (0.4, 0.4, 0.3, 0.1)  # brightness, contrast, saturation, hue


RECIPE = Recipe()


def train_config(cfg, model: str, epochs: int, precision: str | None = None) -> TrainConfig:
    """The TrainConfig of one demo model (``cfg``: the DemoConfig), with the recipe and ``epochs``.

    Images are loaded in the training process (``workers 0``: a loader worker
    competes with the model for the two cores) and no frames are held out for
    validation (the demo evaluates ``last.pt`` on LOOP1/LOOP2).
    """
    t = TrainConfig(out=cfg.out / model, model=model, pretrained="off", seed=cfg.seed, val_every=epochs,
                    progress=cfg.progress, dropout=RECIPE.dropout, beta=RECIPE.beta, gamma=RECIPE.gamma,
                    precision=precision or cfg.precision,
                    attention_init=RECIPE.attention_init if model == "atloc" else "paper")
    t.data.dataset, t.data.root, t.data.scene = "robotcar", cfg.data, "street"
    t.data.resize, t.data.crop_size, t.data.workers, t.data.jitter = cfg.resize, cfg.crop_size, 0, True
    t.data.jitter_brightness, t.data.jitter_contrast, t.data.jitter_saturation, t.data.jitter_hue = RECIPE.jitter
    t.data.random_crop, t.data.val_fraction = RECIPE.random_crop, 0.0
    t.optim.epochs, t.optim.batch_size, t.optim.lr = epochs, cfg.batch_size, cfg.lr
    t.optim.schedule, t.optim.warmup_epochs = "cosine", min(RECIPE.warmup_epochs, float(epochs))
    t.optim.weight_decay = RECIPE.weight_decay
    return t
