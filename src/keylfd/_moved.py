"""Module names of the flat layout of keylfd 0.1, kept importable for user code and saved scripts.

keylfd 0.1 had its core as flat modules (``keylfd.demo``, ``keylfd.action``, ``keylfd.monitor``,
...).  They now live in packages that show the pipeline (``data``, ``hmm``, ``execution``,
``monitoring``).  ``import keylfd.demo`` still works: a finder on ``sys.meta_path`` answers the
old name with the new module itself (the same object, so ``isinstance`` and module state agree).
``keylfd.early`` was split; its old name is a module whose attributes come from both parts.
"""

from __future__ import annotations

import importlib
import importlib.abc
import importlib.machinery
import importlib.util
import sys
import types

#: Old module name -> the module that now holds it.
MOVED: dict[str, str] = {
    "keylfd.demo": "keylfd.data.demonstration",
    "keylfd.synthetic": "keylfd.data.synthetic",
    "keylfd.bic": "keylfd.hmm.selection",
    "keylfd.poses": "keylfd.execution.poses",
    "keylfd.trajectory": "keylfd.execution.trajectory",
    "keylfd.limits": "keylfd.execution.limits",
    "keylfd.action": "keylfd.execution.action",
    "keylfd.planners": "keylfd.execution.planning",
    "keylfd.monitor": "keylfd.monitoring.monitor",
    "keylfd.precondition": "keylfd.monitoring.precondition",
}
#: Old module names whose contents now live in several modules (searched in order).
SPLIT: dict[str, tuple[str, ...]] = {
    "keylfd.early": ("keylfd.monitoring.progress", "keylfd.execution.planning"),
}


class _Finder(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    def find_spec(self, fullname: str, path: object = None,
                  target: object = None) -> importlib.machinery.ModuleSpec | None:
        if fullname in MOVED or fullname in SPLIT:
            return importlib.util.spec_from_loader(fullname, self)
        return None

    def create_module(self, spec: importlib.machinery.ModuleSpec) -> types.ModuleType:
        if spec.name in MOVED:
            return importlib.import_module(MOVED[spec.name])
        parts = [importlib.import_module(name) for name in SPLIT[spec.name]]
        module = types.ModuleType(spec.name, f"Old name of {', '.join(SPLIT[spec.name])}.")
        for part in reversed(parts):  # the first part wins a name both define
            public = getattr(part, "__all__", [n for n in vars(part) if not n.startswith("_")])
            module.__dict__.update({n: getattr(part, n) for n in public})
        return module

    def exec_module(self, module: types.ModuleType) -> None:
        """Nothing to run: :meth:`create_module` returned a module that is already complete."""


def install() -> None:
    """Put the finder on ``sys.meta_path`` once (``import keylfd`` does it)."""
    if not any(isinstance(f, _Finder) for f in sys.meta_path):
        sys.meta_path.append(_Finder())
