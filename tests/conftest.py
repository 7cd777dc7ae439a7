"""Shared fixtures: the plant and test-model FMUs (built once per session), the
paper's scenario for the controller (nominal, horizon problem, chained horizons),
members of the controller's model family, and the master's FMU helpers."""

from __future__ import annotations

import math
import threading
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest

import plant_fmu
from _toy_solver import ToySolver
from fpt_controller import (
    SOLVERS, AffineModel, FPTOptions, HorizonProblem, NewtonOptions, NominalTrajectory,
    initial_guess, preset, register_solver, solve_horizon, warm_start,
)

MODELS_DIR = Path(__file__).resolve().parent / "models"
#: The test models under tests/models/ (see tests/models/README.md).
TEST_MODELS = ("duffing", "msd_noacc", "faulty", "msd", "pendulum", "firstorder", "feedthrough",
               "msd_int", "bouncing_ball", "accumulator", "pd_controller", "stiff_spring", "swing",
               "rotor", "moving_mass")
FMI_VERSIONS = (2, 3)


class _SessionFMUs(Mapping):
    """(model name, FMI version) -> value, made on first access and kept for the
    session: a session compiles (or extracts) only the FMUs its tests use."""

    def __init__(self, make) -> None:
        self._make = make
        self._values: dict[tuple[str, int], object] = {}
        self._lock = threading.Lock()

    def __getitem__(self, key):
        if key not in self._values:
            name, version = key
            if name not in ("vanderpol", *TEST_MODELS) or version not in FMI_VERSIONS:
                raise KeyError(key)
            with self._lock:
                if key not in self._values:
                    self._values[key] = self._make(name, version)
        return self._values[key]

    def __iter__(self):
        return ((name, v) for v in FMI_VERSIONS for name in ("vanderpol", *TEST_MODELS))

    def __len__(self) -> int:
        return len(FMI_VERSIONS) * (1 + len(TEST_MODELS))


@pytest.fixture(scope="session")
def fmu_build_dir(tmp_path_factory) -> Path:
    return tmp_path_factory.mktemp("fmus")


@pytest.fixture(scope="session")
def fmu_paths(fmu_build_dir) -> Mapping[tuple[str, int], Path]:
    """(model name, FMI version) -> compiled .fmu, for the plant and the test models
    (each compiled once per session, when a test first asks for it)."""

    def make(name: str, version: int) -> Path:
        if name == "vanderpol":
            return plant_fmu.build(version, fmu_build_dir)
        return plant_fmu.build_model(MODELS_DIR / name, version, fmu_build_dir)

    return _SessionFMUs(make)


@pytest.fixture(scope="session")
def unzipped(fmu_paths):
    """(model name, FMI version) -> extracted FMU with its model description."""
    from _fmu_driver import Unzipped

    return _SessionFMUs(lambda name, version: Unzipped(fmu_paths[name, version]))


@pytest.fixture(scope="session")
def typed3_fmu(fmu_build_dir) -> Path:
    """The FMI 3.0 test model tests/models/typed3 (arrays, Float32, integer
    inputs, a structural parameter), compiled for this session."""
    from _typed_fmu import build_typed3

    return build_typed3(fmu_build_dir / "typed3")


@pytest.fixture(scope="session")
def clocked3_fmu(fmu_build_dir) -> Path:
    """typed3's model description with clocks, as an FMU without a binary."""
    from _typed_fmu import build_clocked

    return build_clocked(fmu_build_dir / "clocked3")


# --- the master's tests (cosim) ----------------------------------------------------------

@pytest.fixture(scope="session")
def build_fmu(fmu_paths):
    """``build_fmu(name, fmi_version)``: the compiled FMU of the van der Pol plant
    ("vanderpol") or of a test model under tests/models/ (real FMUs, no stand-ins)."""

    def build(name: str = "vanderpol", fmi_version: int = 2) -> Path:
        return Path(fmu_paths[name, fmi_version])

    return build


@pytest.fixture(scope="session", params=[2, 3], ids=["fmi2", "fmi3"])
def fmi_version(request):
    return request.param


@pytest.fixture(scope="session")
def vdp_fmu(build_fmu, fmi_version):
    return build_fmu("vanderpol", fmi_version)


# --- the controller's tests (fpt_controller) ---------------------------------------------

DT = 1e-3


@dataclass
class Horizon:
    """One horizon of a chained run: its inputs, start and the solution found."""

    x1: float
    x2: float
    x_nom: np.ndarray
    X0: np.ndarray
    result: object


def chain(problem, nominal, solver, options, n_horizons, replan=8):
    """Chained horizons as the master runs them (docs/method.md, reading choices 2-3)."""
    x1 = x2 = 0.0
    prev = None
    out = []
    for k in range(n_horizons):
        x_nom = nominal.window(k * replan, problem.G)
        X0 = initial_guess(problem, x1, x2) if prev is None else warm_start(problem, prev, x1, x2, 0)
        r = solve_horizon(problem, x1, x2, x_nom, X0=X0, solver=solver, options=options)
        out.append(Horizon(x1, x2, x_nom, X0, r))
        x1, x2 = float(r.x[replan]), float(r.x[replan + 1])
        prev = r
    return out


@pytest.fixture(scope="session")
def repro(tmp_path_factory) -> Path:
    """One quick reproduction into a temporary folder, through the CLI, against the
    plant FMU the master builds (or finds in its cache) as in real use (shared by
    the report tests of tests/cosim/reproduction/)."""
    from cosim.cli import main

    out = tmp_path_factory.mktemp("repro") / "out"
    assert main(["reproduce", "--quick", "--out", str(out), "--jobs", "2"]) == 0
    return out


@pytest.fixture(scope="session")
def nominal():
    return NominalTrajectory.from_model(preset("generator"), 300.0, DT, 3.0)


@pytest.fixture(scope="session")
def problem():
    return HorizonProblem(preset("approx"))


@pytest.fixture(scope="session")
def fpt_chain(problem, nominal):
    """60 chained horizons (0.48 s) of the paper's fpt with A_opt = -1e-2."""
    return chain(problem, nominal, "fpt", FPTOptions(a_opt=-1e-2), 60)


@pytest.fixture(scope="session")
def newton_chain(problem, nominal):
    """60 chained horizons with exact (Newton) solutions of each horizon."""
    return chain(problem, nominal, "newton", NewtonOptions(), 60)


def family_members() -> dict[str, AffineModel]:
    """Members of the model family ``xdd = f(x, v) + g(x, v) u`` that between them use
    every term, a constant g and a g depending on x and on v (every second partial)."""
    return {
        "vanderpol": preset("approx").as_affine(),
        "msd": AffineModel({"x": -40.0, "v": -0.8}, {"1": 0.5}, name="msd"),
        "duffing": AffineModel({"x": -100.0, "v": -0.4, "x^3": -5.0}, {"1": 2.0},
                               x_range=(-2.0, 2.0), v_range=(-20.0, 20.0), name="duffing"),
        "pendulum": AffineModel({"sin(x)": -9.81, "v": -0.2}, {"1": 1.0}, name="pendulum"),
        "gain_x": AffineModel({"x": -50.0, "v": -0.5, "x^2": 3.0, "cos(x)": 0.7},
                              {"1": 0.8, "x": 0.1, "x^2": 0.3}, x_range=(-3.0, 3.0), name="gain-x"),
        "coulomb": AffineModel({"x": -30.0, "x*v": 0.1, "v^2": -0.01, "tanh(v/eps)": -2.0},
                               {"1": 1.2}, eps=0.05, name="coulomb"),
        "coupled": AffineModel(
            {"1": 0.5, "x": -80.0, "v": -1.0, "x^2": 1.0, "x*v^2": -0.02, "v^3": -0.001},
            {"1": 1.0, "v": 0.02, "x*v": 0.01, "v^2": 0.001, "sin(x)": 0.1, "tanh(v/eps)": 0.1},
            x_range=(-2.0, 2.0), v_range=(-10.0, 10.0), name="coupled"),
        "eight_terms": AffineModel(
            {"x": -65.0, "v": 0.975, "x^3": -0.4, "x^2*v": -0.75, "sin(x)": 0.5, "tanh(v/eps)": -0.2},
            {"1": 0.75, "x^2": 0.05}, x_range=(-5.0, 5.0), v_range=(-100.0, 100.0), name="eight-term"),
    }


class RK4Plant:
    """In-process plant ``xdd = f(x, xd, u)``, RK4 with u held over the step."""

    def __init__(self, model, x0=0.0, v0=0.0):
        self.f = model.f
        self.x, self.v = x0, v0

    def acceleration(self, u):
        return self.f(self.x, self.v, u)

    def step(self, u, dt):
        f, x, v = self.f, self.x, self.v
        a1 = f(x, v, u)
        a2 = f(x + 0.5 * dt * v, v + 0.5 * dt * a1, u)
        a3 = f(x + 0.5 * dt * (v + 0.5 * dt * a1), v + 0.5 * dt * a2, u)
        a4 = f(x + dt * (v + 0.5 * dt * a2), v + dt * a3, u)
        self.x = x + dt * (v + dt * (a1 + a2 + a3) / 6.0)
        self.v = v + dt * (a1 + 2.0 * a2 + 2.0 * a3 + a4) / 6.0
        return math.isfinite(self.x) and abs(self.x) < 1e3


@pytest.fixture
def toy():
    """ToySolver registered for one test, removed again afterwards."""
    register_solver(ToySolver)
    try:
        yield ToySolver
    finally:
        del SOLVERS["toy"]
