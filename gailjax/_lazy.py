"""Modules imported only when first used: stand-ins while a dependency is imported.

While a dependency is imported inside :func:`_deferred`, each of the named modules that is not
imported yet stands in ``sys.modules`` as a :class:`_Deferred` module, so the dependency's
modules bind it; the stand-ins leave ``sys.modules`` as soon as the dependency is in. A stand-in
imports the real module the first time one of its attributes is read and forwards every read to
it. Everyone else's import of the named modules is the normal import, at its normal cost.

:mod:`gailjax._gymnax` imports gymnax so, without its renderers' plotting libraries, and the
command line (:mod:`gailjax.commands.extract`) scikit-learn without pandas, which
scikit-learn imports for its optional DataFrame support and gailjax never hands it.
"""

from __future__ import annotations

import contextlib
import importlib
import sys
import types


class _Deferred(types.ModuleType):
    """A module that imports ``name`` on its first attribute read and forwards reads to it."""

    def __getattr__(self, attr: str):
        if sys.modules.get(self.__name__) is self:  # read while the dependency is still importing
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
