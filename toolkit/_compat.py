"""Old module paths, kept importable for one release after the stage packages moved them.

``import toolkit.gainset`` (say) still works: a finder on ``sys.meta_path`` answers each old
name with the module at its new place (the very same module object, so monkeypatching and
``isinstance`` keep working) and emits a :class:`DeprecationWarning` naming the new path.

Examples
--------
>>> import warnings
>>> with warnings.catch_warnings(record=True):
...     warnings.simplefilter("always")
...     import toolkit.gainset as old
>>> import toolkit.certify.gainset as new
>>> old is new
True
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import sys
import warnings
from types import ModuleType
from typing import cast

__all__ = ["MOVED_MODULES", "install"]

#: Old module path -> new module path (the 0.2 layout).
MOVED_MODULES: dict[str, str] = {
    "toolkit.spec": "toolkit.certify.spec",
    "toolkit.gainset": "toolkit.certify.gainset",
    "toolkit.schedule": "toolkit.certify.schedule",
    "toolkit.switching": "toolkit.certify.switching",
    "toolkit.responses": "toolkit.views.responses",
    "toolkit.plots": "toolkit.views.plots",
    "toolkit.report": "toolkit.views.report",
    "toolkit.validation": "toolkit.sim.validation",
    "toolkit.rl.tune": "toolkit.rl.baselines",
    "toolkit.rl.envs": "toolkit.rl.env_factory",
    "toolkit.rl.plots": "toolkit.rl.result_plots",
}


class _MovedModuleFinder(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Finds an old module path and loads it as the module at its new path."""

    def __init__(self) -> None:
        self._real_specs: dict[str, importlib.machinery.ModuleSpec | None] = {}

    def find_spec(self, fullname: str, path: object = None, target: object = None):
        if fullname not in MOVED_MODULES:
            return None
        return importlib.machinery.ModuleSpec(fullname, self)

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> ModuleType:
        new = MOVED_MODULES[spec.name]
        warnings.warn(
            f"{spec.name} moved to {new}; the old path goes in the next release",
            DeprecationWarning,
            stacklevel=2,
        )
        module = importlib.import_module(new)
        self._real_specs[spec.name] = module.__spec__
        return module

    def exec_module(self, module: ModuleType) -> None:
        """Nothing to run: the module is the new one, already executed. The import machinery
        has just stamped the old name's spec on it; give it back its own."""
        module.__spec__ = self._real_specs[
            cast(importlib.machinery.ModuleSpec, module.__spec__).name
        ]


def install() -> None:
    """Put the finder on ``sys.meta_path`` once (``toolkit/__init__`` calls it)."""
    if not any(isinstance(f, _MovedModuleFinder) for f in sys.meta_path):
        sys.meta_path.append(_MovedModuleFinder())
