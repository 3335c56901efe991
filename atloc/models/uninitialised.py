"""Building a model whose weights are loaded right after: without drawing its random initial weights.

``torch.nn`` layers initialise themselves in their constructors through
``torch.nn.init`` (a ResNet34 draws about 21 M numbers, twice: the layer's own
``reset_parameters`` and the ResNet's He init), which is wasted work when a
checkpoint overwrites every parameter next. Inside ``without_weight_init()``
the ``torch.nn.init`` functions leave their tensor as ``torch.empty`` made it,
on the calling thread only: another thread building a model meanwhile gets
its usual init. Code that bound an init function by name at its own import
(``from torch.nn.init import ...``) still initialises, but for the torch modules
in ``BOUND_BY_NAME`` (``nn.MultiheadAttention``'s, which MS-Transformer's
transformers hold), whose bound names are wrapped too; the layers of this
project's models call the rest through the module, so building one draws
nothing of torch's random stream (tested for every model).

The parameters hold arbitrary bytes until loaded: only for a model whose
``load_state_dict`` (strict) follows.
"""

from __future__ import annotations

import functools
import importlib
import threading
from collections.abc import Iterator
from contextlib import contextmanager

from torch import nn

#: The ``torch.nn.init`` functions that fill a tensor in place.
INIT_FUNCTIONS = tuple(name for name in dir(nn.init)
                       if name.endswith("_") and not name.startswith("_") and callable(getattr(nn.init, name)))

#: torch modules that bind ``torch.nn.init`` functions by name (``from torch.nn.init import xavier_uniform_``).
BOUND_BY_NAME = ("torch.nn.modules.activation",)

_skipping = threading.local()
_lock = threading.Lock()
_users = 0
_originals: dict[tuple[object, str], object] = {}


def _init_bindings() -> list[tuple[object, str]]:
    """(module, name) of every binding of an init function: ``nn.init``'s own and those in ``BOUND_BY_NAME``."""
    functions = {id(getattr(nn.init, name)) for name in INIT_FUNCTIONS}
    out = [(nn.init, name) for name in INIT_FUNCTIONS]
    for module_name in BOUND_BY_NAME:
        module = importlib.import_module(module_name)
        out += [(module, name) for name, value in vars(module).items() if id(value) in functions]
    return out


def _skippable(original):
    @functools.wraps(original)
    def init(tensor, *args, **kwargs):
        if getattr(_skipping, "depth", 0):
            return tensor
        return original(tensor, *args, **kwargs)
    return init


@contextmanager
def without_weight_init() -> Iterator[None]:
    """Within: ``torch.nn.init``'s fill functions return their tensor untouched on this thread.

    The functions are wrapped while any thread is inside and restored after the last one leaves.
    """
    global _users
    with _lock:
        if _users == 0:
            for module, name in _init_bindings():
                _originals[(module, name)] = getattr(module, name)
                setattr(module, name, _skippable(_originals[(module, name)]))
        _users += 1
    _skipping.depth = getattr(_skipping, "depth", 0) + 1
    try:
        yield
    finally:
        _skipping.depth -= 1
        with _lock:
            _users -= 1
            if _users == 0:
                for (module, name), original in _originals.items():
                    setattr(module, name, original)
                _originals.clear()
