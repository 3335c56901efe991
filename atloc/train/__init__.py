"""Training: typed configuration, the loop, run checkpoints, torchrun support.

``from atloc.train.loop import train``; this package's init imports nothing
heavy so ``atloc.runs`` can use the config and checkpoint modules.
"""
