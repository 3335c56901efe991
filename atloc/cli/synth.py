"""``atloc synth indoor|street``: generate the embedded default scenes.

Mirrors ``atloc.data.synth.indoor.main`` and ``atloc.data.synth.street.main``
one to one. The generator modules are imported only when the command runs,
so ``atloc --help`` stays fast.
"""

from __future__ import annotations

import argparse
import importlib
from pathlib import Path

from atloc.command import positive_int

#: scene kind -> (module, what it writes); each module's DEFAULT_WIDTH/HEIGHT/FRAMES are the flag defaults
_SCENES = {
    "street": ("atloc.data.synth.street",
               "a street loop in the Oxford RobotCar format (4 training traversals, LOOP1/LOOP2, 2 probes)"),
    "indoor": ("atloc.data.synth.indoor",
               "a furnished room in the 7-Scenes format (2 training and 2 test sequences, 2 probes)"),
}


def _run(args: argparse.Namespace) -> int:
    module = importlib.import_module(_SCENES[args.synth_scene][0])
    module.main(out=args.out, seed=args.seed, frames=args.frames, width=args.width, height=args.height,
                scene=args.scene or args.synth_scene, overwrite=args.overwrite, workers=args.workers,
                format=args.format)
    return 0


def register(subparsers: argparse._SubParsersAction) -> None:
    parser = subparsers.add_parser(
        "synth", help="generate the embedded default scenes (indoor, street)",
        description="Render a scene with known pinhole geometry and poses and write it in a real dataset format "
                    "(its own, or --format cambridge).")
    scenes = parser.add_subparsers(dest="synth_scene", metavar="SCENE", required=True)
    for name, (module_name, what) in _SCENES.items():
        module = importlib.import_module(module_name)
        width, height, frames = module.DEFAULT_WIDTH, module.DEFAULT_HEIGHT, module.DEFAULT_FRAMES
        p = scenes.add_parser(name, help=what, description=f"Generate {what}.")
        p.add_argument("--out", type=Path, required=True, help="dataset root; the scene goes to OUT/SCENE")
        p.add_argument("--seed", type=int, default=0, help="random seed (same seed, same bytes; default 0)")
        p.add_argument("--frames", type=positive_int, default=frames,
                       help=f"frames per training sequence; test/probe sequences get 4/5 and 2/5 (street), 2/5 and 1/5 (indoor) (default {frames})")
        p.add_argument("--width", type=positive_int, default=width, help=f"image width, even (default {width})")
        p.add_argument("--height", type=positive_int, default=height, help=f"image height, even (default {height})")
        p.add_argument("--scene", default=None, help=f"scene folder name (default {name})")
        p.add_argument("--overwrite", action="store_true", help="replace an existing generated scene")
        p.add_argument("--workers", type=positive_int, default=None, help="render processes (default: the usable cores)")
        p.add_argument("--format", choices=module.FORMATS, default=module.FORMATS[0],
                       help=f"the dataset format to write (default {module.FORMATS[0]}; cambridge: Cambridge "
                            "Landmarks' dataset_train.txt / dataset_test.txt and seqN/frameNNNNN.png)")
        p.set_defaults(func=_run)
