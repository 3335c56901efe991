"""Training: the loop and torchrun support. ``from atloc.train.loop import train``.

The run's schema (``TrainConfig``, the checkpoint format) lives in
``atloc.runs``, below both training and evaluation.
"""
