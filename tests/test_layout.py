"""The layout's never-rules (docs/design.md §4), read from every module's imports, lazy ones included."""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

PACKAGE = Path(__file__).resolve().parent.parent / "fdrender"

# What each layer may import of fdrender (besides itself): lower layers only.
LOWER = {
    "errors": set(), "version": set(), "config": {"errors"},
    "scene": {"errors"},
    "backend": {"errors", "config"},
    "renderer": {"errors", "config", "scene", "backend"},
    "io": {"errors", "config", "version", "scene", "backend", "renderer"},
    "run": {"errors", "config", "version", "scene", "backend", "renderer", "io"},
    "verify": {"errors", "config", "version", "scene", "backend", "renderer", "io", "run"},
    "testing": {"errors", "config", "version", "scene", "backend", "renderer", "io", "run"},
    "cli": {"errors", "config", "version", "scene", "backend", "renderer", "io", "run", "verify", "testing"},
}
# Each third-party library is imported in one place (top-level package name -> where)
HOMES = {
    "click": "cli", "distributed": "run/cluster.py", "dask": "run/cluster.py", "pyfftw": "backend/fft.py",
    "numba": "renderer/kernels.py", "OpenImageIO": "io/image.py", "threadpoolctl": "backend/determinism.py",
    "finufft": "backend/nufft.py", "cmap": "renderer/colormap.py", "imageio_ffmpeg": "io/movie.py",
}


def module_name(path: Path) -> str:
    parts = list(path.relative_to(PACKAGE.parent).with_suffix("").parts)
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def imports(path: Path) -> list[tuple[int, str]]:
    """(line, module) of every import in the file, at any depth (lazy imports count)."""
    found = []
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found += [(node.lineno, alias.name) for alias in node.names]
        elif isinstance(node, ast.ImportFrom):
            assert node.level == 0, f"{path}:{node.lineno}: relative import (imports are absolute)"
            found += [(node.lineno, f"{node.module}.{alias.name}") for alias in node.names]
    return found


MODULES = {module_name(p): p for p in sorted(PACKAGE.rglob("*.py"))}


def resolve(name: str) -> str | None:
    """The fdrender module an imported name lives in (a module, or the module holding the imported name)."""
    while name and name not in MODULES:
        name = name.rpartition(".")[0]
    return name or None


def layer(module: str) -> str | None:
    parts = module.split(".")
    return parts[1] if len(parts) > 1 else None  # None: the package root (the public API)


def edges() -> dict[str, set[str]]:
    graph = {}
    for module, path in MODULES.items():
        graph[module] = {target for _, name in imports(path) if name.startswith("fdrender")
                         and (target := resolve(name)) not in (None, module)}
    return graph


def violations(graph: dict[str, set[str]]) -> list[str]:
    out = []
    for module, targets in graph.items():
        mine = layer(module)
        if mine is None:
            continue
        for target in targets:
            theirs = layer(target)
            if theirs == mine:
                continue
            if theirs is None:
                out.append(f"{module} imports the package root (the public API, the top layer)")
            elif theirs not in LOWER[mine]:
                out.append(f"{module} ({mine}) imports {target} ({theirs}), not a layer below")
    return out


def cycles(graph: dict[str, set[str]]) -> list[list[str]]:
    """The import cycles between modules (a package and its own modules excepted: __init__ re-exports)."""
    def parent_of(a: str, b: str) -> bool:
        return b.startswith(a + ".")

    found, state = [], {}

    def visit(node: str, stack: list[str]) -> None:
        state[node] = "open"
        for target in sorted(graph.get(node, ())):
            if parent_of(node, target) or parent_of(target, node):
                continue
            if state.get(target) == "open":
                found.append(stack[stack.index(target):] + [target] if target in stack else [node, target])
            elif target not in state:
                visit(target, [*stack, target])
        state[node] = "done"

    for module in sorted(graph):
        if module not in state:
            visit(module, [module])
    return found


def test_every_layer_imports_only_layers_below_it():
    """scene imports nothing of fdrender but errors; renderer never imports io, run, verify, testing or cli;
    nothing below the CLI imports cli, verify or testing; no module imports the package root."""
    assert violations(edges()) == []


def test_the_rules_catch_an_upward_import():
    """The check itself: a renderer module importing io, and scene importing the renderer, are reported."""
    graph = {"fdrender.renderer.pipeline": {"fdrender.io.cache"}, "fdrender.scene.parse": {"fdrender.renderer.view"},
             "fdrender.run.frames": {"fdrender.io.image"}}
    assert violations(graph) == [
        "fdrender.renderer.pipeline (renderer) imports fdrender.io.cache (io), not a layer below",
        "fdrender.scene.parse (scene) imports fdrender.renderer.view (renderer), not a layer below"]


def test_there_are_no_import_cycles():
    """Every import, lazy ones included, goes one way: a cycle would make the layers meaningless."""
    assert cycles(edges()) == []
    assert cycles({"fdrender.io.a": {"fdrender.io.b"}, "fdrender.io.b": {"fdrender.io.a"}}) != []


@pytest.mark.parametrize("library", sorted(HOMES))
def test_each_third_party_library_has_one_home(library):
    """click only in the CLI, dask only in the cluster runner, pyfftw in the FFT backend, numba in the kernels,
    OpenImageIO in image I/O: swapping one touches one place."""
    home = HOMES[library]
    for module, path in MODULES.items():
        relative = path.relative_to(PACKAGE).as_posix()
        inside = relative == home or relative.startswith(home + "/")
        for line, name in imports(path):
            if name.split(".")[0] == library:
                assert inside, f"fdrender/{relative}:{line} imports {library}, whose home is fdrender/{home}"
