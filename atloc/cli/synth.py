"""``atloc synth indoor|street``: generate the embedded default scenes.

Mirrors ``atloc.data.synth.indoor.main`` and ``atloc.data.synth.street.main``
one to one: ``STREET`` and ``INDOOR`` are their commands, with each module's
DEFAULT_WIDTH/HEIGHT/FRAMES as the flag defaults.
"""

from __future__ import annotations

import argparse
from functools import partial
from pathlib import Path
from types import ModuleType

from atloc.command import Command, positive_int
from atloc.data.synth import indoor, street


def add_flags(parser: argparse.ArgumentParser, module: ModuleType, name: str) -> None:
    """The flags of ``module.main`` (a scene generator) for the scene called ``name``."""
    width, height, frames = module.DEFAULT_WIDTH, module.DEFAULT_HEIGHT, module.DEFAULT_FRAMES
    parser.add_argument("--out", type=Path, required=True, help="dataset root; the scene goes to OUT/SCENE")
    parser.add_argument("--seed", type=int, default=0, help="random seed (same seed, same bytes; default 0)")
    parser.add_argument("--frames", type=positive_int, default=frames,
                        help=f"frames per training sequence; test/probe sequences get 4/5 and 2/5 (street), 2/5 and "
                             f"1/5 (indoor) (default {frames})")
    parser.add_argument("--width", type=positive_int, default=width, help=f"image width, even (default {width})")
    parser.add_argument("--height", type=positive_int, default=height, help=f"image height, even (default {height})")
    parser.add_argument("--scene", default=name, help=f"scene folder name (default {name})")
    parser.add_argument("--overwrite", action="store_true", help="replace an existing generated scene")
    parser.add_argument("--workers", type=positive_int, default=None, help="render processes (default: the usable cores)")
    parser.add_argument("--format", choices=module.FORMATS, default=module.FORMATS[0],
                        help=f"the dataset format to write (default {module.FORMATS[0]}; cambridge: Cambridge "
                             "Landmarks' dataset_train.txt / dataset_test.txt and seqN/frameNNNNN.png)")


STREET = Command(street.main, partial(add_flags, module=street, name="street"),
                 description="Generate a street loop in the Oxford RobotCar format (4 training traversals, "
                             "LOOP1/LOOP2, 2 probes).")
INDOOR = Command(indoor.main, partial(add_flags, module=indoor, name="indoor"),
                 description="Generate a furnished room in the 7-Scenes format (2 training and 2 test sequences, "
                             "2 probes).")
