"""The public names each module of gridnav and merlin defines at a git revision, as JSON.

    python tools/public_names.py REV [REV ...] > tests/snapshots/public_names.json

With several revisions, each module's names at all of them (a module that any of them has).

A name is public when it does not start with ``_``: the module's functions, classes,
assigned constants, and the names it re-exports on purpose (an import marked ``noqa: F401``).
``tests/test_import_graph.py`` checks that every such name of the 0.1 layout still imports from its old path.
"""

import ast
import json
import subprocess
import sys


def public_names(source: str) -> list[str]:
    lines = source.splitlines()
    reexports = {node.lineno for node in ast.walk(ast.parse(source)) if isinstance(node, ast.ImportFrom)
                 and "F401" in " ".join(lines[node.lineno - 1:node.end_lineno])}
    names = set()
    for node in ast.parse(source).body:
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.ClassDef)):
            names.add(node.name)
        elif isinstance(node, (ast.Assign, ast.AnnAssign)):
            for target in node.targets if isinstance(node, ast.Assign) else [node.target]:
                names.update(n.id for n in ast.walk(target) if isinstance(n, ast.Name))
        elif isinstance(node, ast.ImportFrom) and node.lineno in reexports:
            names.update(alias.asname or alias.name for alias in node.names)
    return sorted(n for n in names if not n.startswith("_"))


def main(revisions: list[str]):
    out = {}
    for rev in revisions:
        files = subprocess.run(["git", "ls-tree", "-r", "--name-only", rev, "gridnav/", "merlin/"], check=True,
                               capture_output=True, text=True).stdout.split()
        for path in files:
            if not path.endswith(".py") or path.count("/") != 1 or path.endswith("__main__.py"):
                continue
            source = subprocess.run(["git", "show", f"{rev}:{path}"], check=True, capture_output=True,
                                    text=True).stdout
            module = path.removesuffix(".py").replace("/", ".").removesuffix(".__init__")
            out[module] = sorted(set(out.get(module, [])) | set(public_names(source)))
    json.dump({"revisions": revisions, "modules": out}, sys.stdout, indent=1, sort_keys=True)
    print()


if __name__ == "__main__":
    main(sys.argv[1:])
