"""``atloc demo``'s configuration: what the command's flags set (``atloc.cli.demo``), checked before anything runs.

Light on purpose (no torch): ``atloc demo --help`` builds its flags from it.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path
from typing import Literal, Optional

from atloc.demo.defaults import DEFAULT_OUT, MODELS
from atloc.demo.plan import BUDGET_MINUTES
from atloc.demo.recipe import RECIPE, train_config
from atloc.errors import AtLocError


@dataclass
class DemoConfig:
    out: Path = field(default=DEFAULT_OUT, metadata={"help": "folder of the two runs and the comparison"})
    data: Path = field(default=Path("data/embedded"), metadata={"help": "where the embedded scenes are generated"})
    seed: int = field(default=0, metadata={"help": "seed of the scenes and the training"})
    precision: Literal["auto", "bf16", "fp32"] = field(
        default="auto", metadata={"help": "auto: bf16 where this CPU/GPU runs it fast"})
    max_minutes: Optional[float] = field(default=None, metadata={
        "help": f"cap the whole demo (default: plan for {BUDGET_MINUTES:g} minutes, and take longer on a machine "
                f"too slow to reach the target in that time)"})
    max_images: Optional[int] = field(default=None, metadata={"help": "train each model on at most this many images"})
    epochs: Optional[int] = field(default=None, metadata={"help": "train this many epochs instead of planning"})
    lr: float = field(default=RECIPE.lr, metadata={"help": "peak learning rate (cosine decay)"})
    batch_size: int = field(default=RECIPE.batch_size, metadata={"help": "training batch"})
    crop_size: int = field(default=RECIPE.crop_size, metadata={"help": "training/test crop of the stored images"})
    resize: int = field(default=RECIPE.resize, metadata={"help": "short side of the stored images"})
    indoor: bool = field(default=True, metadata={"help": "also generate the indoor scene"})
    explain: Literal["auto", "on", "off"] = field(default="auto", metadata={
        "help": "build the explain outputs: auto: when the plan fits them in the budget"})
    progress: bool = field(default=True, metadata={"help": "progress bars"})

    def validate(self) -> "DemoConfig":
        """Raise AtLocError naming the first bad value, before anything is generated or trained."""
        for flag, value, ok in (("--max-minutes", self.max_minutes, self.max_minutes is None or self.max_minutes > 0),
                                ("--max-images", self.max_images, self.max_images is None or self.max_images >= 1),
                                ("--epochs", self.epochs, self.epochs is None or self.epochs >= 1)):
            if not ok:
                raise AtLocError(f"{flag} {value}: must be positive")
        for model in MODELS:  # the recipe's own checks, as atloc train would make them
            train_config(self, model, epochs=1).validate()
        return self
