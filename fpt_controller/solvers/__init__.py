"""The horizon solvers and their registry.

Each solver is a :class:`~fpt_controller.solvers.base.HorizonSolver` subclass
in a module of its own, registered here by :func:`register_solver`:

``"fpt"`` (:mod:`.fpt`)
    The paper's iteration, eq. (8a), on ``h = P grad Psi`` with ``P = J^T``
    by default (the "modified problem" ``J^T grad Psi = 0``).
``"newton"`` (:mod:`.newton`)
    Damped Newton on the KKT system ``grad Psi = 0``, banded, O(G) per
    iteration.
``"projected"`` (:mod:`.projected`)
    Projected Newton on the controls with the dynamics eliminated, in a trust
    region measured in units of ``A_x`` and ``A_u``; keeps the control bounds.

A new solver is one new module with its subclass, imported and registered
below with one ``register_solver(...)`` line (code outside the package may
instead put ``@register_solver`` on its class).

The solvers here run on the compiled core (:mod:`fpt_controller.core`, C) for
the model family :class:`~fpt_controller.models.AffineModel` (which includes
:class:`~fpt_controller.models.VanDerPol`, eq. 9), with ``backend="auto"``
when it applies; any other model runs the numpy reference implementation,
which ``backend="numpy"`` forces (``backend="c"`` insists on the core).
"""

from __future__ import annotations

import dataclasses
from typing import Iterator, Mapping

from .base import STATUSES, HorizonResult, HorizonSolver, check_backend
from .fpt import FPTOptions, FPTSolver
from .newton import NewtonOptions, NewtonSolver
from .projected import ProjectedOptions, ProjectedSolver

__all__ = [
    "SOLVERS", "OPTIONS", "STATUSES", "register_solver", "solve_horizon",
    "HorizonSolver", "HorizonResult", "FPTOptions", "FPTSolver", "NewtonOptions", "NewtonSolver",
    "ProjectedOptions", "ProjectedSolver",
]

#: Solvers by name: :class:`HorizonSolver` subclasses, ``SOLVERS[name](options).solve(...)``.
SOLVERS: dict[str, type[HorizonSolver]] = {}


class _OptionsView(Mapping):
    """Read-only view ``name -> SOLVERS[name].Options``."""

    def __getitem__(self, name: str) -> type:
        return SOLVERS[name].Options

    def __iter__(self) -> Iterator[str]:
        return iter(SOLVERS)

    def __len__(self) -> int:
        return len(SOLVERS)

    def __repr__(self) -> str:
        return "{" + ", ".join(f"{k!r}: {v.__name__}" for k, v in self.items()) + "}"


#: The options class of each solver (a read-only view of :data:`SOLVERS`).
OPTIONS: Mapping[str, type] = _OptionsView()


def register_solver(cls: type[HorizonSolver]) -> type[HorizonSolver]:
    """Add ``cls`` to :data:`SOLVERS` under ``cls.name`` and return it (usable as a decorator).

    Raises ``ValueError`` unless ``cls`` is a :class:`HorizonSolver` subclass
    with a non-empty str ``name`` not registered yet, a one-line str
    ``summary``, ``_solve_impl`` and ``history_length`` of its own, an
    ``Options`` dataclass every field of which has a ``metadata["doc"]``
    string, and ``title_options`` naming fields of ``Options``.
    """
    if not (isinstance(cls, type) and issubclass(cls, HorizonSolver)) or cls is HorizonSolver:
        raise ValueError(f"a solver must be a HorizonSolver subclass, got {cls!r}")
    name = getattr(cls, "name", None)
    if not isinstance(name, str) or not name:
        raise ValueError(f"{cls.__name__}.name must be a non-empty str, got {name!r}")
    if name in SOLVERS:
        raise ValueError(f"a solver named {name!r} is registered already ({SOLVERS[name].__name__})")
    summary = getattr(cls, "summary", None)
    if not isinstance(summary, str) or not summary or "\n" in summary:
        raise ValueError(f"solver {name!r}: summary must be a one-line str, got {summary!r}")
    for method in ("_solve_impl", "history_length"):
        if getattr(cls, method) is getattr(HorizonSolver, method):
            raise ValueError(f"solver {name!r} must define {method}")
    options = getattr(cls, "Options", None)
    if not (isinstance(options, type) and dataclasses.is_dataclass(options)):
        raise ValueError(f"solver {name!r}: Options must be a dataclass, got {options!r}")
    fields = dataclasses.fields(options)
    undocumented = [f.name for f in fields
                    if not isinstance(f.metadata.get("doc"), str) or not f.metadata["doc"]]
    if undocumented:
        raise ValueError(f"solver {name!r}: option fields without metadata['doc']: "
                         f"{', '.join(undocumented)}")
    unknown = set(cls.title_options) - {f.name for f in fields}
    if unknown:
        raise ValueError(f"solver {name!r}: title_options {sorted(unknown)} are not options")
    SOLVERS[name] = cls
    return cls


register_solver(FPTSolver)
register_solver(NewtonSolver)
register_solver(ProjectedSolver)


def solve_horizon(problem, x1: float, x2: float, x_nom, X0=None, solver: str = "fpt",
                  options=None, eigenvalues: bool = False, backend: str = "auto") -> HorizonResult:
    """Solve eq. (10a) on one horizon: ``SOLVERS[solver](options).solve(...)``.

    ``solver`` is a key of :data:`SOLVERS` ("fpt", "newton", "projected", and any
    registered since); ``options`` its options (an instance of its options
    class, a mapping of keywords for it, or None for the defaults).  The other
    arguments are those of :meth:`HorizonSolver.solve`.
    """
    try:
        cls = SOLVERS[solver]
    except (KeyError, TypeError):
        raise ValueError(f"unknown solver {solver!r}; choose one of {', '.join(sorted(SOLVERS))}") from None
    check_backend(backend)
    return cls(options).solve(problem, x1, x2, x_nom, X0, eigenvalues, backend)
