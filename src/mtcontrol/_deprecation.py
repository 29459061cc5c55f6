"""Old names kept working for one release, with a ``DeprecationWarning``."""

from __future__ import annotations

import importlib
import sys
import types
import warnings

__all__ = ["forward", "install_module_alias"]


def forward(old: str, new: str, package: str = "mtcontrol"):
    """The object that the dotted name ``new`` (relative to ``package``) names, with a
    warning that ``old`` is deprecated."""
    module, _, attr = new.rpartition(".")
    warnings.warn(f"{old} is deprecated and will be removed in the next release; use "
                  f"{package}.{new}", DeprecationWarning, stacklevel=3)
    return getattr(importlib.import_module(f"{package}.{module}"), attr)


class _AliasModule(types.ModuleType):
    """A module object whose attributes forward to their new homes with a warning."""

    def __init__(self, name: str, moved: dict):
        super().__init__(name, f"Deprecated alias of the modules that now hold {sorted(moved)}.")
        self._moved = moved

    def __getattr__(self, attr):
        moved = object.__getattribute__(self, "_moved")
        if attr in moved:
            return forward(f"{self.__name__}.{attr}", moved[attr])
        raise AttributeError(f"module {self.__name__!r} has no attribute {attr!r}")

    def __dir__(self):
        return sorted(object.__getattribute__(self, "_moved"))


def install_module_alias(name: str, moved: dict) -> None:
    """Register ``name`` (a former module, now shadowed by a function of the same name)
    in ``sys.modules``, so that ``from name import X`` keeps working for the names in
    ``moved`` (``{old attribute: "module.new_attribute"}``)."""
    sys.modules[name] = _AliasModule(name, moved)
