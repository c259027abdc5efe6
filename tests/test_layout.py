"""The package's layout: one-way layers (import-linter, ``.importlinter``), no import
cycles, no module taking another module's private names, modules and functions small
enough to read, and the old module paths still importable for one release (with a
DeprecationWarning)."""
from __future__ import annotations

import ast
import importlib
import os
import pathlib
import shutil
import subprocess
import sys
import warnings

import pytest

import rigidseg

PACKAGE = pathlib.Path(rigidseg.__file__).resolve().parent
CONFIG = pathlib.Path(__file__).resolve().parents[1] / ".importlinter"

#: old module path -> where it lives now (the shims of rigidseg/<old>.py)
MOVED = {
    "rigidseg.clustering": "rigidseg.dynamic.clustering", "rigidseg.window_merge": "rigidseg.dynamic.window_merge",
    "rigidseg.skinning": "rigidseg.datasets.skinning", "rigidseg.synthetic": "rigidseg.datasets.synthetic",
    "rigidseg.truth": "rigidseg.evaluation.truth", "rigidseg.tracked": "rigidseg.unconstrained.tracked",
    "rigidseg.view": "rigidseg.viz.view", "rigidseg.exports": "rigidseg.export.writers",
    "rigidseg.commands.segment": "rigidseg.cli.segment",
}


#: Longest module and function (lines, docstrings included): one purpose each.
MAX_MODULE_LINES = 400
MAX_FUNCTION_LINES = 80


def _modules():
    """name -> (path, is_package) of every Python module of the installed package."""
    out = {}
    for path in PACKAGE.rglob("*.py"):
        parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
        is_package = parts[-1] == "__init__"
        out[".".join(parts[:-1] if is_package else parts)] = (path, is_package)
    return out


def _is_module(name: str, modules) -> bool:
    """A Python module of the package, or a compiled one (``rigidseg._core``)."""
    if name in modules:
        return True
    parent, _, leaf = name.rpartition(".")
    return parent in modules and modules[parent][1] and any(PACKAGE.joinpath(*parent.split(".")[1:]).glob(leaf + ".*"))


def _imports(modules):
    """Every ``from rigidseg... import`` of the package: (module, imported module, name or None)."""
    for name, (path, is_package) in modules.items():
        for node in ast.walk(ast.parse(path.read_text("utf-8"))):
            if isinstance(node, ast.ImportFrom):
                if node.level:
                    base = name.split(".") if is_package else name.split(".")[:-1]
                    base = base[:len(base) - node.level + 1]
                    target = ".".join(base + ([node.module] if node.module else []))
                else:
                    target = node.module or ""
                if target.split(".")[0] != "rigidseg":
                    continue
                for alias in node.names:
                    full = f"{target}.{alias.name}"
                    yield (name, full, None) if _is_module(full, modules) else (name, target, alias.name)
            elif isinstance(node, ast.Import):
                for alias in node.names:
                    if alias.name.split(".")[0] == "rigidseg":
                        yield name, alias.name, None


def test_layers_hold():
    """``lint-imports`` keeps the layers of ``.importlinter`` (cli on top, io at the bottom)."""
    exe = shutil.which("lint-imports") or os.path.join(os.path.dirname(sys.executable), "lint-imports")
    if not os.path.exists(exe):
        pytest.skip("import-linter is not installed (it is in the 'test' extra)")
    if not CONFIG.is_file():
        pytest.skip(f"{CONFIG} is not here (tests run outside the source tree)")
    run = subprocess.run([exe, str(CONFIG), "--no-cache"], capture_output=True, text=True, cwd=CONFIG.parent)
    assert run.returncode == 0, run.stdout + run.stderr


def test_no_private_names_across_modules():
    """No module imports a ``_name`` of another rigidseg module (a shared helper has a public
    name where it lives); compiled modules (``_core``) are modules, not names."""
    modules = _modules()
    private = [f"{m}: from {t} import {n}" for m, t, n in _imports(modules)
               if n is not None and n.startswith("_") and not n.startswith("__")]
    assert not private, "\n".join(private)


def test_no_import_cycles():
    """The import graph of the package (every import, including those inside functions) has
    no cycle, and no module but the Blender add-on imports the package root."""
    modules = _modules()
    graph = {m: set() for m in modules}
    root_importers = set()
    for m, target, _ in _imports(modules):
        if target == "rigidseg" and m != "rigidseg":
            root_importers.add(m)
        if target in graph and target != m:
            graph[m].add(target)
    assert root_importers <= {"rigidseg.blender.addon"}, sorted(root_importers)
    # Tarjan's strongly connected components, iteratively
    index, low, stack, on_stack, cycles = {}, {}, [], set(), []
    for start in graph:
        if start in index:
            continue
        work = [(start, iter(sorted(graph[start])))]
        index[start] = low[start] = len(index)
        stack.append(start)
        on_stack.add(start)
        while work:
            node, edges = work[-1]
            nxt = next(edges, None)
            if nxt is not None:
                if nxt not in index:
                    index[nxt] = low[nxt] = len(index)
                    stack.append(nxt)
                    on_stack.add(nxt)
                    work.append((nxt, iter(sorted(graph[nxt]))))
                elif nxt in on_stack:
                    low[node] = min(low[node], index[nxt])
                continue
            work.pop()
            if work:
                low[work[-1][0]] = min(low[work[-1][0]], low[node])
            if low[node] == index[node]:
                component = []
                while True:
                    member = stack.pop()
                    on_stack.discard(member)
                    component.append(member)
                    if member == node:
                        break
                if len(component) > 1:
                    cycles.append(sorted(component))
    assert not cycles, cycles


def test_the_library_does_not_import_the_cli():
    modules = _modules()
    upward = [(m, t) for m, t, _ in _imports(modules)
              if t.startswith("rigidseg.cli") and not m.startswith(("rigidseg.cli", "rigidseg.commands"))]
    assert not upward, upward


@pytest.mark.parametrize("old, new", sorted(MOVED.items()))
def test_old_module_paths_warn_and_are_the_new_modules(old, new):
    sys.modules.pop(old, None)
    parent, _, leaf = old.rpartition(".")
    if parent in sys.modules and getattr(sys.modules[parent], leaf, None) is not None:
        delattr(sys.modules[parent], leaf)
    with pytest.warns(DeprecationWarning, match=f"{old} has moved to {new}"):
        module = importlib.import_module(old)
    assert module is importlib.import_module(new)


def test_old_flat_readers_and_usd_modules_reexport():
    for old, names in (("rigidseg.readers", ["read_gltf", "read_npz", "sequence_for_result", "CachedSequence"]),
                       ("rigidseg.usd", ["read_usd", "write_usd"])):
        sys.modules.pop(old, None)
        with pytest.warns(DeprecationWarning, match=f"{old} has moved"):
            module = importlib.import_module(old)
        for name in names:
            assert callable(getattr(module, name))


def test_public_names_where_users_import_them():
    from rigidseg.evaluation import frame_assignment_error, rigid_reconstruction_error  # noqa: F401
    from rigidseg.export import cluster_colors, write_gltf  # noqa: F401
    from rigidseg.io import load_sequence, sequence_for_result  # noqa: F401
    from rigidseg.unconstrained import carry_labels, segment_unconstrained  # noqa: F401

    assert rigidseg.segment and rigidseg.load_sequence and rigidseg.Params and rigidseg.Segmentation
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        cli = importlib.import_module("rigidseg.cli")  # the console script's module: no warning
    assert callable(cli.main)
    with pytest.warns(DeprecationWarning, match="rigidseg.pipeline.frame_motion has moved"):
        from rigidseg.pipeline import frame_motion  # noqa: F401


def test_modules_and_functions_stay_small():
    long_modules, long_functions = [], []
    for name, (path, _) in _modules().items():
        text = path.read_text("utf-8")
        if text.count("\n") > MAX_MODULE_LINES:
            long_modules.append((name, text.count("\n")))
        for node in ast.walk(ast.parse(text)):
            if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef)):
                length = node.end_lineno - node.lineno + 1
                if length > MAX_FUNCTION_LINES:
                    long_functions.append((f"{name}.{node.name}", length))
    assert not long_modules, f"modules over {MAX_MODULE_LINES} lines: {long_modules}"
    assert not long_functions, f"functions over {MAX_FUNCTION_LINES} lines: {long_functions}"
