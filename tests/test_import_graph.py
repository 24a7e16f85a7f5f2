"""The packages' import graph has no cycle, and the public import paths of moved code still work."""

import importlib
import json
import sys
from pathlib import Path

import pytest

from gridnav.moved import MOVED

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))

import import_graph  # noqa: E402  (tools/import_graph.py)

#: every public name of every module of the flat layout (tools/public_names.py 7405cc3 d9bdc09: before
#: and after the import cycles were broken)
OLD = json.loads((ROOT / "tests" / "snapshots" / "public_names.json").read_text())["modules"]


def test_no_module_imports_itself_through_others():
    edges = import_graph.graph(ROOT)
    assert {"gridnav.data.dataset", "gridnav.data.validate", "merlin.trainer", "merlin.sync"} <= set(edges)
    assert "gridnav.data.hdf5" in edges["gridnav.data.validate"] and "merlin.learner" in edges["merlin.sync"]
    assert import_graph.cycles(edges) == []


def test_the_packages_import_moved_code_by_its_new_path():
    edges = import_graph.graph(ROOT)
    assert not set(MOVED) & set(edges), "a moved module's old path is left in the tree"
    old_paths = {module: sorted(set(targets) & set(MOVED)) for module, targets in edges.items()}
    assert {module: old for module, old in old_paths.items() if old} == {}


def test_the_cycle_finder_finds_cycles_through_imports_inside_functions(tmp_path):
    package = tmp_path / "gridnav"
    package.mkdir()
    (package / "__init__.py").write_text("")
    (package / "a.py").write_text("from .b import x\n")
    (package / "b.py").write_text("def f():\n    from gridnav import c\n")
    (package / "c.py").write_text("import gridnav.a\n")
    (tmp_path / "merlin").mkdir()
    assert import_graph.cycles(import_graph.graph(tmp_path)) == [["gridnav.a", "gridnav.b", "gridnav.c"]]


@pytest.mark.parametrize("module", sorted(OLD))
def test_every_public_name_of_the_old_layout_still_imports_from_its_old_path(module):
    loaded = importlib.import_module(module)
    missing = [name for name in OLD[module] if not hasattr(loaded, name)]
    assert missing == []


def test_an_old_path_is_the_same_module_object_as_the_new_one():
    import gridnav.data.dataset
    import gridnav.dataset
    from gridnav.dataset import GridFile  # as the dataset cards gridnav writes tell users

    assert gridnav.dataset is gridnav.data.dataset and GridFile is gridnav.data.dataset.GridFile
    assert gridnav.dataset.__name__ == gridnav.dataset.__spec__.name == "gridnav.data.dataset"
    configs = importlib.import_module("gridnav.configs")  # split in two: both halves' names
    assert configs.RenderConfig.__module__ == "gridnav.sim.config"
    assert configs.ImportConfig.__module__ == "gridnav.real.config"
    from gridnav.env import GridVectorEnv, resolve_device  # found on first use (torch), as before
    from gridnav.real import decode, import_real  # the former module gridnav/real.py

    assert GridVectorEnv.__module__ == resolve_device.__module__ == "gridnav.env.vector_env"
    assert decode.__module__ == import_real.__module__ == "gridnav.real.importer"


def test_a_name_that_never_existed_is_still_an_import_error():
    with pytest.raises(ModuleNotFoundError):
        importlib.import_module("gridnav.no_such_module")
    with pytest.raises(ImportError):
        exec("from gridnav.real import no_such_name")


def test_the_report_helpers_import_without_torch():
    import subprocess

    code = ("import sys; import merlin.report, merlin.config\n"
            "print(','.join(m for m in ('torch', 'mujoco') if m in sys.modules))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert out.stdout.strip() == ""
