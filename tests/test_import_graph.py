"""The packages' import graph has no cycle, and the public import paths of moved code still work."""

import importlib
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tools"))

import import_graph  # noqa: E402  (tools/import_graph.py)


def test_no_module_imports_itself_through_others():
    edges = import_graph.graph(ROOT)
    assert {"gridnav.dataset", "gridnav.validate", "merlin.trainer", "merlin.sync"} <= set(edges)
    assert "gridnav.hdf5" in edges["gridnav.validate"] and "merlin.learner" in edges["merlin.sync"]
    assert import_graph.cycles(edges) == []


def test_the_cycle_finder_finds_cycles_through_imports_inside_functions(tmp_path):
    package = tmp_path / "gridnav"
    package.mkdir()
    (package / "__init__.py").write_text("")
    (package / "a.py").write_text("from .b import x\n")
    (package / "b.py").write_text("def f():\n    from gridnav import c\n")
    (package / "c.py").write_text("import gridnav.a\n")
    (tmp_path / "merlin").mkdir()
    assert import_graph.cycles(import_graph.graph(tmp_path)) == [["gridnav.a", "gridnav.b", "gridnav.c"]]


def test_the_public_paths_of_moved_code_still_work():
    moved = {
        "gridnav.card": ("Card", "CARD_FIELDS", "CARD_VERSION", "card_problems", "read_card", "spdx_problem",
                         "bibtex_problem", "annotate", "write_card"),
        "gridnav.validate": ("READ_ERRORS", "open_problems", "storage_problems", "unreadable", "read_rows"),
        "gridnav.dataset": ("read_rows", "GridFile", "load_grid"),
        "gridnav.remote": ("CACHE_ENV", "HTTPFile", "RemoteError", "fetch", "local_copy", "open_hdf5", "is_url",
                           "source_name", "cache_folder"),
        "gridnav.env": ("Environment", "load_environments", "optimal_actions", "GridNavEnv", "GridVectorEnv",
                        "resolve_device"),
        "merlin.trainer": ("n_step_returns", "a3c_loss", "learning_rate", "train"),
        "merlin.ablation": ("mean_ci", "mean_ci_text", "run_ablation"),
    }
    for module, names in moved.items():
        loaded = importlib.import_module(module)
        for name in names:
            assert hasattr(loaded, name), f"{module}.{name}"
    from gridnav.card_model import Card
    from gridnav.environments import load_environments
    from merlin.learner import n_step_returns

    assert importlib.import_module("gridnav.card").Card is Card
    assert importlib.import_module("gridnav.env").load_environments is load_environments
    assert importlib.import_module("merlin.trainer").n_step_returns is n_step_returns
