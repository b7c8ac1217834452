"""gymnax, imported without the plotting libraries that only its renderers use.

``import gymnax`` imports every environment it has, and with them ``matplotlib.pyplot`` (bsuite,
misc) and ``seaborn`` (misc's Pong), which only their ``render`` methods call. gailjax never
renders a gymnax environment, and the two imports cost ~0.7 s of every process's start on a
2-core machine (``python -X importtime -c "import gymnax"``; issue 14).

While gymnax is imported, each of the two that is not imported yet stands in ``sys.modules`` as a
:class:`_Deferred` module, so gymnax's modules bind it; the stand-ins leave ``sys.modules`` as
soon as gymnax is in. A stand-in imports the real module the first time one of its attributes
is read (a gymnax ``render`` call) and forwards every read to it. Everyone else's
``import matplotlib.pyplot`` or ``import seaborn`` is the normal import, at its normal cost.
"""

from __future__ import annotations

import contextlib
import importlib
import sys
import types

RENDERER_MODULES = ("matplotlib.pyplot", "seaborn")


class _Deferred(types.ModuleType):
    """A module that imports ``name`` on its first attribute read and forwards reads to it."""

    def __getattr__(self, attr: str):
        if sys.modules.get(self.__name__) is self:  # read while gymnax is still importing
            del sys.modules[self.__name__]
        return getattr(importlib.import_module(self.__name__), attr)


@contextlib.contextmanager
def _deferred(names):
    stand_ins = {name: _Deferred(name) for name in names if name not in sys.modules}
    sys.modules.update(stand_ins)
    try:
        yield
    finally:
        for name, module in stand_ins.items():
            if sys.modules.get(name) is module:
                del sys.modules[name]


with _deferred(RENDERER_MODULES):
    gymnax = importlib.import_module("gymnax")
continuous_mountain_car = importlib.import_module(
    "gymnax.environments.classic_control.continuous_mountain_car"
)
