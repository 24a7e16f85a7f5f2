"""The import paths of modules that moved, kept working: ``from gridnav.dataset import
GridFile`` (as dataset cards tell users to write) still finds ``gridnav.data.dataset``.

A moved name imports the module where it lives now and binds the old name to that same
module object, so ``gridnav.dataset is gridnav.data.dataset``: patching, pickling and
``isinstance`` see one module. A name that became several modules (``gridnav.configs``) is
a module of their public names. :data:`MOVED` is the table (old -> new); the package's own
code imports only the new paths (``tests/test_import_graph.py`` checks it).
"""

import importlib
import importlib.abc
import importlib.util
import sys
import types

#: old module -> the module (or modules) where its contents live now
MOVED = {
    "gridnav.schema": "gridnav.data.schema",
    "gridnav.dataset": "gridnav.data.dataset",
    "gridnav.hdf5": "gridnav.data.hdf5",
    "gridnav.grid": "gridnav.data.grid",
    "gridnav.validate": "gridnav.data.validate",
    "gridnav.checksums": "gridnav.data.checksums",
    "gridnav.card_model": "gridnav.data.card",
    "gridnav.card": "gridnav.data.annotate",
    "gridnav.summary": "gridnav.data.summary",
    "gridnav.preview": "gridnav.data.preview",
    "gridnav.transport": "gridnav.data.transport",
    "gridnav.cache": "gridnav.data.cache",
    "gridnav.remote": "gridnav.data.remote",
    "gridnav.zhu2017": "gridnav.data.formats.zhu2017",
    "gridnav.kulhanek": "gridnav.data.formats.kulhanek",
    "gridnav.scene": "gridnav.sim.scene",
    "gridnav.render": "gridnav.sim.render",
    "gridnav.render_scene": "gridnav.sim.render_scene",
    "gridnav.bundled": "gridnav.sim.bundled",
    "gridnav.motion": "gridnav.sim.motion",
    "gridnav.calibration": "gridnav.real.calibration",
    "gridnav.vector_env": "gridnav.env.vector_env",
    "gridnav.rewards": "gridnav.env.rewards",
    "gridnav.environments": "gridnav.env.environments",
    "gridnav.configs": ("gridnav.sim.config", "gridnav.real.config"),
}


class _Alias(importlib.abc.MetaPathFinder, importlib.abc.Loader):
    """Finds a moved module's old name and loads it as the module it moved to."""

    def __init__(self):
        self._specs = {}  # old name -> the moved module's own spec, between create and exec

    def find_spec(self, name, path=None, target=None):
        if name not in MOVED:
            return None
        return importlib.util.spec_from_loader(name, self)

    def create_module(self, spec):
        new = MOVED[spec.name]
        if isinstance(new, str):
            module = importlib.import_module(new)
            self._specs[spec.name] = module.__spec__  # the import system sets the alias's; put back below
            return module
        merged = types.ModuleType(spec.name, f"The names of {', '.join(new)} (moved).")
        for source in map(importlib.import_module, new):
            merged.__dict__.update({k: v for k, v in vars(source).items() if not k.startswith("_")})
        return merged

    def exec_module(self, module):
        """Nothing to run (the module it moved to ran when it was imported); a moved module
        keeps its own ``__spec__``, so it still reports, and reloads as, its new name."""
        own = self._specs.pop(module.__spec__.name, None)
        if own is not None:
            module.__spec__ = own


def install():
    """Put the alias finder on ``sys.meta_path`` once (``gridnav/__init__.py`` does)."""
    if not any(isinstance(finder, _Alias) for finder in sys.meta_path):
        sys.meta_path.append(_Alias())
