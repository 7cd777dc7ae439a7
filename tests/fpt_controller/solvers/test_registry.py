"""The solver registry and the interface a solver implements; the options' metadata."""

import ast
import dataclasses
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest

import fpt_controller
from fpt_controller import (
    OPTIONS, SOLVERS, FPTOptions, HorizonResult, HorizonSolver, NewtonOptions, register_solver,
    solve_horizon,
)
from fpt_controller.solvers import ProjectedOptions
from _toy_solver import ToyOptions, ToySolver


def test_builtin_solvers_and_their_options():
    assert list(SOLVERS) == ["fpt", "newton", "projected"]
    assert all(issubclass(cls, HorizonSolver) for cls in SOLVERS.values())
    assert dict(OPTIONS) == {"fpt": FPTOptions, "newton": NewtonOptions,
                             "projected": ProjectedOptions}
    assert SOLVERS["fpt"].title_options == ("a_opt",) and SOLVERS["newton"].title_options == ()
    assert SOLVERS["fpt"]().history_length == 101
    assert SOLVERS["newton"]({"max_iter": 7}).history_length == 8
    assert SOLVERS["projected"]({"max_iter": 7}).history_length == 8
    with pytest.raises(TypeError):
        OPTIONS["fpt"] = NewtonOptions      # a read-only view


def test_a_registered_solver_is_solved_and_listed(toy, problem):
    assert OPTIONS["toy"] is ToyOptions and "toy" in OPTIONS and len(OPTIONS) == 4
    x_nom = np.full(problem.G, 0.05)
    r = solve_horizon(problem, 0.0, 0.0, x_nom, solver="toy", options={"iterations": 4})
    assert isinstance(r, HorizonResult)
    assert (r.solver, r.status, r.iterations, r.backend) == ("toy", "max_iter", 4, "numpy")
    assert r.solve_time > 0.0          # set by HorizonSolver.solve
    assert len(r.grad_norm) == toy({"iterations": 4}).history_length
    assert r.grad_norm[-1] < r.grad_norm[0]
    # the base class checks the inputs before the subclass sees them
    with pytest.raises(ValueError, match="X0"):
        solve_horizon(problem, 0.0, 0.0, x_nom, X0=np.zeros(3), solver="toy")
    with pytest.raises(ValueError, match="backend"):
        toy().solve(problem, 0.0, 0.0, x_nom, backend="gpu")


def test_options_are_checked_naming_the_solver(toy):
    assert toy().options == ToyOptions()
    opts = ToyOptions(step=0.1)
    assert toy(opts).options is opts
    with pytest.raises(ValueError, match="'toy'.*bogus"):
        toy({"bogus": 1})
    with pytest.raises(ValueError, match="'toy'.*ToyOptions"):
        toy(FPTOptions())


def test_registration_is_refused_for_a_duplicate_or_incomplete_solver(toy):
    with pytest.raises(ValueError, match="'toy'.*registered"):
        register_solver(ToySolver)
    with pytest.raises(ValueError, match="'fpt'.*registered"):
        register_solver(type("Again", (ToySolver,), {"name": "fpt"}))

    @dataclass(frozen=True)
    class Undocumented:
        step: float = field(default=0.5, metadata={"doc": "documented"})
        size: int = 3

    with pytest.raises(ValueError, match="size"):
        register_solver(type("Bad", (ToySolver,), {"name": "bad", "Options": Undocumented}))
    with pytest.raises(ValueError, match="dataclass"):
        register_solver(type("Bad", (ToySolver,), {"name": "bad", "Options": dict}))
    with pytest.raises(ValueError, match="title_options"):
        register_solver(type("Bad", (ToySolver,), {"name": "bad", "title_options": ("nope",)}))
    with pytest.raises(ValueError, match="_solve_impl"):
        register_solver(type("Bad", (HorizonSolver,), {
            "name": "bad", "Options": ToyOptions, "summary": "s",
            "history_length": property(lambda self: 1)}))
    with pytest.raises(ValueError, match="HorizonSolver"):
        register_solver(object)
    assert "bad" not in SOLVERS and list(SOLVERS) == ["fpt", "newton", "projected", "toy"]


def test_register_solver_works_as_a_decorator():
    try:
        @register_solver
        class Decorated(ToySolver):
            name = "decorated"

        assert SOLVERS["decorated"] is Decorated
    finally:
        SOLVERS.pop("decorated", None)


@pytest.mark.parametrize("name", ["fpt", "newton", "projected"])
def test_every_option_is_documented(name):
    for fld in dataclasses.fields(OPTIONS[name]):
        doc = fld.metadata["doc"]
        assert isinstance(doc, str) and doc.endswith(".") and "\n" not in doc, fld.name


def test_option_metadata_for_the_scenario_layer():
    fpt = {f.name: f.metadata for f in dataclasses.fields(FPTOptions)}
    newton = {f.name: f.metadata for f in dataclasses.fields(NewtonOptions)}
    assert {n for n, m in fpt.items() if m.get("scenario") is False} == {"phi"}
    assert {n for n, m in newton.items() if m.get("scenario") is False} == {"regularization", "divergence_factor"}
    assert fpt["preconditioner"]["choices"] == ("jacobian_t", "identity")
    assert fpt["preconditioner"]["scenario_type"] is str
    assert {n: m["legacy"] for n, m in fpt.items() if "legacy" in m} == {
        "a_opt": "horizon.a_opt", "iterations": "horizon.iterations", "tol": "horizon.tol",
        "xi_star": "horizon.xi_star", "preconditioner": "horizon.preconditioner"}
    assert {n: m["legacy"] for n, m in newton.items() if "legacy" in m} == {"tol": "horizon.newton_tol"}
    assert {n: m["cli"] for n, m in fpt.items() if "cli" in m} == {
        "a_opt": "--a-opt", "iterations": "--iterations"}
    assert not any("cli" in m for m in newton.values())
    # the choices are what the options accept
    for choice in fpt["preconditioner"]["choices"]:
        FPTOptions(preconditioner=choice)


def test_the_layout_imports_nothing_of_the_package():
    """fpt_controller.layout, which the models, the solvers and the core read, sits below
    them all: the standard library and plant_fmu's layout reader only."""
    path = Path(fpt_controller.__file__).parent / "layout.py"
    imported = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            imported.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            assert node.level == 0, f"relative import from {node.module!r} in layout.py"
            imported.add(node.module)
    assert imported <= {"__future__", "pathlib", "plant_fmu.layout"}, imported
