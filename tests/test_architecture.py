"""The import direction of the packages and of the layers inside cosim, read
from the source with ast (nothing is imported)."""

import ast
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("plant_fmu", "fpt_controller", "cosim")

#: The packages each package may import (one direction only).
ALLOWED_PACKAGES = {"plant_fmu": set(), "fpt_controller": set(),
                    "cosim": {"plant_fmu", "fpt_controller"}}

#: cosim's layers, bottom up: a module imports only from its own layer or below.
COSIM_LAYERS = (
    {"cosim.errors", "cosim.signals", "cosim.metrics"},
    {"cosim.scenario", "cosim.plants", "cosim.results", "cosim.export.ssp"},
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


def test_the_kernels_import_nothing_of_the_package():
    path = ROOT / "fpt_controller" / "solvers" / "_kernels.py"
    assert _imports("fpt_controller.solvers._kernels", False, path) == set()
