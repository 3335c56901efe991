"""AtLoc: attention-guided camera pose regression (Wang et al., AAAI 2020).

The training stack: geometry, models, losses, datasets, training and evaluation.
The bottom layer (docs/design.md §1): only the ``atloc`` command's dispatcher,
``atloc/cli``, imports ``explain``, ``views`` and ``app``, and lazily, inside
the subcommands that need them; no other module of the package imports them.
"""

__version__ = "0.1.0"
