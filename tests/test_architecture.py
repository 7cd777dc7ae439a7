"""The import direction of the packages and of the layers inside cosim, read
from the source with ast (nothing is imported)."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("plant_fmu", "fpt_controller", "cosim")

#: The packages each package may import (one direction only).
ALLOWED_PACKAGES = {"plant_fmu": set(), "fpt_controller": {"plant_fmu"},
                    "cosim": {"plant_fmu", "fpt_controller"}}

#: cosim's layers, bottom up: a module imports only from its own layer or below.
COSIM_LAYERS = (
    {"cosim.errors", "cosim.signals", "cosim.metrics"},
    {"cosim.scenario", "cosim.core", "cosim.plants", "cosim.results", "cosim.export.ssp"},
    {"cosim.master", "cosim.compiled_loop", "cosim.plots", "cosim.summary"},
    {"cosim.sweep", "cosim.reproduction", "cosim.docs", "cosim.identify", "cosim.export"},
    {"cosim.cli", "cosim.__main__"},
)


def _modules():
    for pkg in PACKAGES:
        for path in sorted((ROOT / pkg).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            is_package = parts[-1] == "__init__"
            if is_package:
                parts = parts[:-1]
            yield ".".join(parts), is_package, path


def _imports(name: str, is_package: bool, path: Path) -> set[str]:
    """The project modules ``path`` imports (absolute names)."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.ImportFrom) and node.level:
            base = name.split(".") if is_package else name.split(".")[:-1]
            base = base[:len(base) - node.level + 1]
            if node.module:
                out.add(".".join(base + [node.module]))
            else:
                out.update(".".join(base + [a.name]) for a in node.names)
        elif isinstance(node, ast.ImportFrom):
            out.add(node.module)
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
    return {m for m in out if m.split(".")[0] in PACKAGES}


MODULES = list(_modules())


@pytest.mark.parametrize("name, is_package, path", MODULES, ids=[m[0] for m in MODULES])
def test_packages_import_in_one_direction(name, is_package, path):
    own = name.split(".")[0]
    foreign = {m.split(".")[0] for m in _imports(name, is_package, path)} - {own}
    assert foreign <= ALLOWED_PACKAGES[own], f"{name} imports {foreign - ALLOWED_PACKAGES[own]}"


def _layer(module: str) -> int:
    for i, layer in enumerate(COSIM_LAYERS):
        if any(module == m or module.startswith(m + ".") for m in layer):
            return i
    raise AssertionError(f"{module} is in no layer of COSIM_LAYERS")


@pytest.mark.parametrize("name, is_package, path", [m for m in MODULES if m[0].startswith("cosim.")],
                         ids=[m[0] for m in MODULES if m[0].startswith("cosim.")])
def test_cosim_layers_import_downwards(name, is_package, path):
    own = _layer(name)
    for m in _imports(name, is_package, path):
        if m.startswith("cosim.") and not m.startswith(name.split(".")[0] + "." + name.split(".")[1]):
            assert _layer(m) <= own, f"{name} (layer {own}) imports {m} (layer {_layer(m)})"


@pytest.mark.parametrize("name, is_package, path",
                         [m for m in MODULES if m[0].startswith("fpt_controller")],
                         ids=[m[0] for m in MODULES if m[0].startswith("fpt_controller")])
def test_the_controller_takes_only_the_c_build_step_of_plant_fmu(name, is_package, path):
    """fpt_controller knows nothing of FMUs: of plant_fmu it uses the build step and the
    layout tables, which build its compiled core."""
    used = {m for m in _imports(name, is_package, path) if m.split(".")[0] == "plant_fmu"}
    assert used <= {"plant_fmu.build", "plant_fmu.layout"}, used


# ------------------------------------------------------------------ import cycles
KNOWN = {name for name, _, _ in MODULES}


def _imported_modules(name: str, is_package: bool, source: str) -> set[str]:
    """The project modules (of KNOWN) the module ``name`` imports, at module level
    or inside a function: ``from P import x`` imports the module ``P.x`` where
    that is one, else ``P``; an import of a name inside a module is one of it."""
    out = set()
    for node in ast.walk(ast.parse(source)):
        if isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".") if is_package else name.split(".")[:-1]
                base = base[:len(base) - node.level + 1]
                module = ".".join(base + ([node.module] if node.module else []))
            else:
                module = node.module
            subs = {f"{module}.{a.name}" for a in node.names} & KNOWN
            out |= subs
            if len(subs) < len(node.names):
                out.add(module)
        elif isinstance(node, ast.Import):
            out.update(a.name for a in node.names)
    resolved = set()
    for m in out:
        while m and m not in KNOWN:
            m = m.rpartition(".")[0]
        if m and m != name:
            resolved.add(m)
    return resolved


def _cycle(graph: dict[str, set[str]]) -> list[str] | None:
    """One cycle of ``graph`` (module -> modules it imports) as a path that ends
    where it starts, or None."""
    state: dict[str, int] = {}          # 1: on the current path, 2: finished
    path: list[str] = []

    def visit(node: str) -> list[str] | None:
        state[node] = 1
        path.append(node)
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                return path[path.index(nxt):] + [nxt]
            if nxt not in state:
                found = visit(nxt)
                if found:
                    return found
        state[node] = 2
        path.pop()
        return None

    for node in sorted(graph):
        if node not in state:
            found = visit(node)
            if found:
                return found
    return None


#: Every subpackage (a package inside one of PACKAGES).
SUBPACKAGES = [name for name, is_package, _ in MODULES if is_package and "." in name]


@pytest.mark.parametrize("package", SUBPACKAGES)
def test_no_import_cycle_inside_a_subpackage(package):
    inside = {name: (is_package, path) for name, is_package, path in MODULES
              if name == package or name.startswith(package + ".")}
    graph = {name: _imported_modules(name, is_package, path.read_text()) & set(inside)
             for name, (is_package, path) in inside.items()}
    cycle = _cycle(graph)
    assert cycle is None, f"import cycle in {package}: {' -> '.join(cycle)}"


def test_the_cycle_check_sees_imports_inside_functions_and_finds_cycles():
    source = "import numpy\n\ndef f():\n    from .exact import compare_exact\n"
    assert _imported_modules("cosim.reproduction.claims", False, source) == {
        "cosim.reproduction.exact"}
    assert _imported_modules("cosim.reproduction.cases", False, "from . import claims, X\n") == {
        "cosim.reproduction.claims", "cosim.reproduction"}
    assert _cycle({"a": {"b"}, "b": {"c"}, "c": {"a"}, "d": {"a"}}) == ["a", "b", "c", "a"]
    assert _cycle({"a": {"b", "c"}, "b": {"c"}, "c": set()}) is None
