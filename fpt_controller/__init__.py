"""Fixed-point-transformation horizon optimiser and adaptive tracker: the numpy
reference and the compiled core (C).

Modules
-------
fixed_point
    The eq. (8a) deformation shared by optimiser and tracker.
models
    Second-order models with partials and inverse dynamics; van der Pol presets (Table 1);
    the model family ``xdd = f(x, v) + g(x, v) u`` (``AffineModel`` over ``TERMS``, in and
    out of TOML) and ``load_model("module:Class")`` for a model class of one's own.
trajectory
    The nominal trajectory.
problem
    The eq. (10a) horizon problem; initial guess and warm start.
solvers
    The solver registry (``SOLVERS``, ``register_solver``, ``solve_horizon``);
    ``solvers.base`` (the ``HorizonSolver`` interface, ``HorizonResult``),
    ``solvers.fpt`` and ``solvers.newton`` (the two solvers, each with its numpy
    reference and its call into the core).
tracker
    The fixed-point adaptive tracker of section 4.
core
    The compiled core: the C library of ``csrc/`` (both solvers, one controller step,
    the generator's integration), its layout table and the ctypes structs.

Nothing here imports ``fmpy`` or ``cosim``; of ``plant_fmu`` only its C build step and
layout tables (``plant_fmu.build``, ``plant_fmu.layout``), which build the core on its
first use.
"""

from .tracker import DEFORMATIONS, AdaptiveTracker
from .fixed_point import PAPER_PHI, XI_STAR, LinearPhi, fpt_step
from .models import (
    PRESETS,
    TERMS,
    VANDERPOL_PARAMETERS,
    AffineModel,
    SecondOrderModel,
    VanDerPol,
    load_model,
    model_derivatives,
    preset,
)
from .problem import HorizonProblem, initial_guess, warm_start
from .solvers import (
    OPTIONS,
    SOLVERS,
    STATUSES,
    FPTOptions,
    HorizonResult,
    HorizonSolver,
    NewtonOptions,
    register_solver,
    solve_horizon,
)
from .trajectory import SHAPES, NominalTrajectory, generator_trajectory, required_force, shape_trajectory

__all__ = [
    "AdaptiveTracker", "DEFORMATIONS",
    "SecondOrderModel", "VanDerPol", "VANDERPOL_PARAMETERS", "PRESETS", "preset", "model_derivatives",
    "AffineModel", "TERMS", "load_model",
    "LinearPhi", "PAPER_PHI", "XI_STAR", "fpt_step",
    "HorizonProblem", "HorizonResult", "FPTOptions", "NewtonOptions", "SOLVERS", "OPTIONS",
    "STATUSES", "solve_horizon", "initial_guess", "warm_start",
    "HorizonSolver", "register_solver",
    "NominalTrajectory", "generator_trajectory", "required_force", "shape_trajectory", "SHAPES",
]
