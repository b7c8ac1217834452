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

import importlib

from gailjax._lazy import _Deferred as _Deferred
from gailjax._lazy import _deferred

RENDERER_MODULES = ("matplotlib.pyplot", "seaborn")


with _deferred(RENDERER_MODULES):
    gymnax = importlib.import_module("gymnax")
continuous_mountain_car = importlib.import_module(
    "gymnax.environments.classic_control.continuous_mountain_car"
)
