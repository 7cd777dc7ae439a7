"""Second-order plant models ``xdd = f(x, xd, u)`` with the partials the optimiser needs.

A model used by :mod:`fpt_controller.problem` (and so the solvers) or
:mod:`fpt_controller.tracker` provides (scalars or numpy arrays, broadcast elementwise):

* ``f(x, xd, u)``: the acceleration;
* first partials ``f_x, f_xd, f_u``;
* second partials ``f_xx, f_xxd, f_xu, f_xdxd, f_xdu, f_uu``;
* ``inverse(x, xd, xdd)``: the force ``u`` with ``f(x, xd, u) = xdd``.

Optionally ``derivatives(x, xd, u)`` returns all ten values at once (faster);
:func:`model_derivatives` uses it when present.

:class:`VanDerPol` is eq. (9) of the paper; :data:`PRESETS` holds Table 1, read
from its one copy, ``plant_fmu/models/vanderpol/table1.toml`` (found through
the package's location, without importing :mod:`plant_fmu`).

:class:`AffineModel` is the model family the compiled core runs: plants
affine in the force, ``xdd = f(x, v) + g(x, v) u`` (``v = xd``), with ``f``
and ``g`` linear combinations of the terms :data:`TERMS` (monomials
``x^i v^j`` with ``i + j <= 3``, ``sin(x)``, ``cos(x)`` and a smooth Coulomb
term ``tanh(v/eps)``).  Eq. (9) is a member (:meth:`VanDerPol.as_affine`).
Members are read from and written to TOML (:meth:`AffineModel.from_toml`,
:meth:`AffineModel.to_toml`).  Any other model, for instance a user's own
class loaded by :func:`load_model`, runs on the numpy reference path.
"""

from __future__ import annotations

import importlib
import importlib.util
import json
import math
import os
import tomllib
from dataclasses import dataclass, fields
from functools import cached_property
from pathlib import Path
from types import MappingProxyType
from typing import Mapping, Protocol, runtime_checkable

import numpy as np

from .layout import TERMS as _LAYOUT_TERMS

__all__ = [
    "SecondOrderModel", "MODEL_METHODS", "VanDerPol", "VANDERPOL_PARAMETERS", "PRESETS", "preset",
    "AffineModel", "TERMS", "term_matrix", "load_model", "model_derivatives", "rk4",
]

#: The methods of :class:`SecondOrderModel`, which every model must provide.
MODEL_METHODS: tuple[str, ...] = ("f", "f_x", "f_xd", "f_u", "f_xx", "f_xxd", "f_xu",
                                  "f_xdxd", "f_xdu", "f_uu", "inverse")


@runtime_checkable
class SecondOrderModel(Protocol):
    """What the optimiser and the tracker need from a model ``xdd = f(x, xd, u)``."""

    def f(self, x, xd, u): ...
    def f_x(self, x, xd, u): ...
    def f_xd(self, x, xd, u): ...
    def f_u(self, x, xd, u): ...
    def f_xx(self, x, xd, u): ...
    def f_xxd(self, x, xd, u): ...
    def f_xu(self, x, xd, u): ...
    def f_xdxd(self, x, xd, u): ...
    def f_xdu(self, x, xd, u): ...
    def f_uu(self, x, xd, u): ...
    def inverse(self, x, xd, xdd): ...


def model_derivatives(model, x, xd, u):
    """``(f, f_x, f_xd, f_u, f_xx, f_xxd, f_xu, f_xdxd, f_xdu, f_uu)`` as float arrays.

    Uses ``model.derivatives`` when the model provides it, else the ten methods.
    Every entry is broadcast to the common shape of the inputs.
    """
    x, xd, u = np.broadcast_arrays(
        np.asarray(x, dtype=float), np.asarray(xd, dtype=float), np.asarray(u, dtype=float)
    )
    get = getattr(model, "derivatives", None)
    if get is not None:
        values = get(x, xd, u)
    else:
        values = (
            model.f(x, xd, u), model.f_x(x, xd, u), model.f_xd(x, xd, u), model.f_u(x, xd, u),
            model.f_xx(x, xd, u), model.f_xxd(x, xd, u), model.f_xu(x, xd, u),
            model.f_xdxd(x, xd, u), model.f_xdu(x, xd, u), model.f_uu(x, xd, u),
        )
    return tuple(np.broadcast_to(np.asarray(v, dtype=float), x.shape) for v in values)


@dataclass(frozen=True)
class VanDerPol:
    """The forced van der Pol oscillator of eq. (9).

    ``m xdd = -k x - b (x^2 - d) xd - c x^3 + e u``

    Attributes
    ----------
    m : float
        Mass (kg), nonzero.
    k : float
        Linear spring constant (N/m).
    b : float
        Nonlinear damping coefficient (N s/m^3).
    d : float
        Damping threshold (m^2): excitation while ``x^2 < d``.
    c : float
        Cubic spring constant (N/m^3).
    e : float
        Input gain (dimensionless), nonzero.
    """

    m: float
    k: float
    b: float
    d: float
    c: float
    e: float

    def __post_init__(self) -> None:
        for fld in fields(self):
            value = getattr(self, fld.name)
            if not isinstance(value, (int, float)) or not math.isfinite(value):
                raise ValueError(f"VanDerPol parameter {fld.name} must be a finite number, got {value!r}")
            object.__setattr__(self, fld.name, float(value))
        if self.m == 0.0:
            raise ValueError("VanDerPol parameter m must be nonzero")
        if self.e == 0.0:
            raise ValueError("VanDerPol parameter e must be nonzero (the input must act)")

    @property
    def params(self) -> tuple[float, float, float, float, float, float]:
        """The parameters in the order of :data:`VANDERPOL_PARAMETERS`, as plain
        floats (for the compiled core; spelt out, as this is on every solve)."""
        return (self.m, self.k, self.b, self.d, self.c, self.e)

    def f(self, x, xd, u):
        """Acceleration ``xdd`` (m/s^2)."""
        return (-self.k * x - self.b * (x * x - self.d) * xd - self.c * x * x * x + self.e * u) / self.m

    def f_x(self, x, xd, u):
        return (-self.k - 2.0 * self.b * x * xd - 3.0 * self.c * x * x) / self.m

    def f_xd(self, x, xd, u):
        return -self.b * (x * x - self.d) / self.m + 0.0 * xd

    def f_u(self, x, xd, u):
        return self.e / self.m + 0.0 * u

    def f_xx(self, x, xd, u):
        return (-2.0 * self.b * xd - 6.0 * self.c * x) / self.m

    def f_xxd(self, x, xd, u):
        return -2.0 * self.b * x / self.m + 0.0 * xd

    def f_xu(self, x, xd, u):
        return 0.0 * x

    def f_xdxd(self, x, xd, u):
        return 0.0 * xd

    def f_xdu(self, x, xd, u):
        return 0.0 * u

    def f_uu(self, x, xd, u):
        return 0.0 * u

    def derivatives(self, x, xd, u):
        """All ten values of :func:`model_derivatives` in one pass."""
        m = self.m
        zero = np.zeros(np.shape(x))
        f = (-self.k * x - self.b * (x * x - self.d) * xd - self.c * x * x * x + self.e * u) / m
        return (
            f,
            (-self.k - 2.0 * self.b * x * xd - 3.0 * self.c * x * x) / m,
            -self.b * (x * x - self.d) / m,
            np.full(np.shape(x), self.e / m),
            (-2.0 * self.b * xd - 6.0 * self.c * x) / m,
            -2.0 * self.b * x / m,
            zero, zero, zero, zero,
        )

    def inverse(self, x, xd, xdd):
        """Force ``u`` (N) that produces ``xdd`` at state ``(x, xd)``."""
        return (self.m * xdd + self.k * x + self.b * (x * x - self.d) * xd + self.c * x * x * x) / self.e

    def as_affine(self) -> AffineModel:
        """Eq. (9) as a member of the family :class:`AffineModel` (computed once per model).

        ``f = -k/m x + b d/m v - b/m x^2 v - c/m x^3`` and ``g = e/m``: the same
        function, with round-off of its own (the damping ``b (x^2 - d) v`` is
        expanded).  ``g`` is constant, so no operating range is declared.
        """
        return self._affine

    @cached_property
    def _affine(self) -> AffineModel:
        m = self.m
        return AffineModel(
            {"x": -self.k / m, "v": self.b * self.d / m, "x^2*v": -self.b / m, "x^3": -self.c / m},
            {"1": self.e / m}, name="vanderpol")


#: The parameter names of eq. (9), in the order of :attr:`VanDerPol.params`.
VANDERPOL_PARAMETERS: tuple[str, ...] = tuple(fld.name for fld in fields(VanDerPol))


# ----------------------------------------------------------------- the model family
#: The terms ``f`` and ``g`` of an :class:`AffineModel` are built from, in
#: their one spelling and the order the sums are evaluated in: the monomials
#: ``x^i v^j`` with ``i + j <= 3``, ``sin(x)``, ``cos(x)`` and the smooth
#: Coulomb term ``tanh(v/eps)`` (``x`` in m, ``v = xd`` in m/s). Read from the
#: compiled core's layout table (``csrc/layout.toml``), which its C is generated from.
TERMS: tuple[str, ...] = _LAYOUT_TERMS

#: The keys of an :class:`AffineModel` table (TOML ``[model]``, :meth:`AffineModel.to_dict`).
_MODEL_KEYS = ("name", "eps", "x_range", "v_range", "units", "f", "g")
#: Grid points per axis on which ``g`` is checked not to vanish.
_G_GRID = 257


def _depends(term: str) -> tuple[bool, bool]:
    """Whether the term named ``term`` (one of TERMS) depends on ``(x, v)``."""
    return "x" in term, "v" in term


def _finite(name: str, value) -> float:
    """``value`` as a float; ``ValueError`` naming ``name`` unless a finite real number."""
    if isinstance(value, bool) or not isinstance(value, (int, float, np.floating, np.integer)):
        raise ValueError(f"{name} must be a real number, got {value!r}")
    value = float(value)
    if not math.isfinite(value):
        raise ValueError(f"{name} must be finite, got {value!r}")
    return value


def _coefficients(which: str, mapping) -> Mapping[str, float]:
    """``mapping`` (term -> coefficient) checked, as a read-only dict in the order of TERMS."""
    if not isinstance(mapping, Mapping):
        raise ValueError(f"{which} must be a mapping of terms to coefficients, got {mapping!r}")
    unknown = [t for t in mapping if t not in TERMS]
    if unknown:
        raise ValueError(f"unknown term {unknown[0]!r} in {which}; the known terms are "
                         f"{', '.join(TERMS)}")
    return MappingProxyType({t: _finite(f"the coefficient of {t!r} in {which}", mapping[t])
                             for t in TERMS if t in mapping})


def _interval(what: str, value) -> tuple[float, float] | None:
    if value is None:
        return None
    try:
        lo, hi = value
    except (TypeError, ValueError):
        raise ValueError(f"{what} must be a pair (lo, hi), got {value!r}") from None
    lo, hi = _finite(f"{what}[0]", lo), _finite(f"{what}[1]", hi)
    if not lo < hi:
        raise ValueError(f"{what} must have lo < hi, got {value!r}")
    return lo, hi


def _combination(c: tuple, eps: float, x, v, order: int) -> tuple:
    """``sum_k c[k] TERMS[k](x, v)`` and its partials, for the 13 coefficients ``c``.

    ``order`` 0 gives ``(value,)``, 1 adds ``d/dx, d/dv``, 2 adds
    ``d2/dx2, d2/dxdv, d2/dv2``.  Plain floats in, plain floats out (math);
    otherwise numpy arrays of the broadcast shape.  Powers are products
    (``x^3 = (x x) x``), every term is evaluated, and the sums are the short
    trees of the compiled core (``family_sum`` in ``csrc/family.h``), so both
    give the same values up to the libraries' ``sin``, ``cos``, ``tanh``.
    """
    if isinstance(x, float) and isinstance(v, float):
        sin, cos, tanh = math.sin, math.cos, math.tanh
    else:
        x, v = np.broadcast_arrays(np.asarray(x, dtype=float), np.asarray(v, dtype=float))
        sin, cos, tanh = np.sin, np.cos, np.tanh
    sn = cs = t = d1 = d2 = 0.0
    if c[10] != 0.0 or c[11] != 0.0:
        sn, cs = sin(x), cos(x)
    if c[12] != 0.0:
        t = tanh(v / eps)
        d1 = (1.0 - t * t) / eps
        d2 = -2.0 * t * d1 / eps
    x2, xv, v2 = x * x, x * v, v * v
    val = ((((c[0] + c[1] * x) + (c[2] * v + c[3] * x2))
            + ((c[4] * xv + c[5] * v2) + (c[6] * (x2 * x) + c[7] * (x2 * v)))
            + (c[8] * (x * v2) + c[9] * (v2 * v)))
           + ((c[10] * sn + c[11] * cs) + c[12] * t))
    if order == 0:
        return (val,)
    dx = ((((c[1] + 2.0 * c[3] * x) + (c[4] * v + 3.0 * c[6] * x2))
           + (2.0 * c[7] * xv + c[8] * v2)) + (c[10] * cs - c[11] * sn))
    dv = ((((c[2] + c[4] * x) + (2.0 * c[5] * v + c[7] * x2))
           + (2.0 * c[8] * xv + 3.0 * c[9] * v2)) + c[12] * d1)
    if order == 1:
        return val, dx, dv
    dxx = ((2.0 * c[3] + 6.0 * c[6] * x) + 2.0 * c[7] * v) - (c[10] * sn + c[11] * cs)
    dxv = (c[4] + 2.0 * c[7] * x) + 2.0 * c[8] * v
    dvv = ((2.0 * c[5] + 2.0 * c[8] * x) + 6.0 * c[9] * v) + c[12] * d2
    return val, dx, dv, dxx, dxv, dvv


def term_matrix(names, x, v, eps: float = 0.01) -> np.ndarray:
    """The terms ``names`` (each one of :data:`TERMS`) evaluated at the samples
    ``(x, v)``: an array of shape ``(len(x), len(names))``, column ``j`` holding
    ``term_j(x, v)``.  Built on :func:`_combination` with unit coefficients, so
    the terms have the one definition the models and the core use.
    """
    x, v = np.broadcast_arrays(np.asarray(x, dtype=float).ravel(), np.asarray(v, dtype=float).ravel())
    eps = _finite("eps", eps)
    if eps <= 0.0:
        raise ValueError(f"eps must be > 0 (m/s), got {eps!r}")
    cols = []
    for name in names:
        if name not in TERMS:
            raise ValueError(f"unknown term {name!r}; the known terms are {', '.join(TERMS)}")
        c = tuple(1.0 if t == name else 0.0 for t in TERMS)
        cols.append(np.broadcast_to(_combination(c, eps, x, v, 0)[0], x.shape))
    return np.column_stack(cols) if cols else np.zeros((x.size, 0))


@dataclass(frozen=True, repr=False)
class AffineModel:
    """A plant affine in the force: ``xdd = f(x, v) + g(x, v) u`` (``v = xd``).

    ``f`` and ``g`` are linear combinations of the terms :data:`TERMS`,
    ``f(x, v) = sum_k f[k] term_k(x, v)``, the same for ``g``.  The partials
    of :class:`SecondOrderModel` follow: ``f_u = g``, ``f_xu = g_x``,
    ``f_xdu = g_v`` and ``f_uu = 0``.  The inverse dynamics are
    ``u = (xdd - f(x, v))/g(x, v)``, so ``g`` must keep one sign; it is
    checked on construction over the declared operating range.  Eq. (9) is
    the member ``f = {x, v, x^2*v, x^3}``, ``g = {1}``
    (:meth:`VanDerPol.as_affine`).  The compiled core runs both solvers on
    every member (docs/method.md, "The horizon problem").

    Attributes
    ----------
    f_terms : mapping of str to float
        Coefficients of the drift ``f`` (m/s^2 per unit of the term), by term
        name (one of :data:`TERMS`; absent terms are zero).  Stored read-only,
        in the order of :data:`TERMS`.  (Not ``f``: that is the protocol's
        method ``f(x, xd, u)``.)
    g_terms : mapping of str to float
        Coefficients of the input gain ``g`` (m/s^2 per N per unit of the term).
    x_range, v_range : (float, float) or None
        The declared operating range of ``x`` (m) and ``v`` (m/s), ``lo < hi``.
        ``g`` is checked not to vanish on a dense grid of it (257 points per
        axis, plus 0 when inside), so the range of each variable ``g`` depends
        on must be declared; otherwise it is informational.
    eps : float
        Velocity scale (m/s) of the smooth Coulomb term ``tanh(v/eps)``, > 0
        (default 0.01); one per model, unused without that term.
    name : str
        A label.
    units : mapping of str to str or None
        Optional labels of the units of ``"x"``, ``"v"`` and ``"u"``
        (informational; the solvers assume SI: m, m/s, N).

    Raises
    ------
    ValueError
        On an unknown term (naming it and the known ones), a coefficient that
        is not a finite number, ``eps <= 0``, a bad range, or a ``g`` that
        vanishes or changes sign in the operating range (saying where) or that
        depends on a variable whose range is not declared.
    """

    f_terms: Mapping[str, float]
    g_terms: Mapping[str, float]
    x_range: tuple[float, float] | None = None
    v_range: tuple[float, float] | None = None
    eps: float = 0.01
    name: str = "affine"
    units: Mapping[str, str] | None = None

    def __post_init__(self) -> None:
        set_ = object.__setattr__
        set_(self, "f_terms", _coefficients("f", self.f_terms))
        set_(self, "g_terms", _coefficients("g", self.g_terms))
        set_(self, "x_range", _interval("x_range", self.x_range))
        set_(self, "v_range", _interval("v_range", self.v_range))
        set_(self, "eps", _finite("eps", self.eps))
        if self.eps <= 0.0:
            raise ValueError(f"eps must be > 0 (m/s), got {self.eps!r}")
        if not isinstance(self.name, str):
            raise ValueError(f"name must be a str, got {self.name!r}")
        if self.units is not None:
            if not isinstance(self.units, Mapping) or not set(self.units) <= {"x", "v", "u"} \
                    or not all(isinstance(u, str) for u in self.units.values()):
                raise ValueError(f"units must map some of 'x', 'v', 'u' to str, got {self.units!r}")
            set_(self, "units", MappingProxyType({k: self.units[k] for k in ("x", "v", "u")
                                                  if k in self.units}))
        set_(self, "_fc", tuple(self.f_terms.get(t, 0.0) for t in TERMS))
        set_(self, "_gc", tuple(self.g_terms.get(t, 0.0) for t in TERMS))
        self._check_g()

    def _check_g(self) -> None:
        """``ValueError`` unless ``g`` keeps one sign over the operating range."""
        varying = [t for t, c in self.g_terms.items() if t != "1" and c != 0.0]
        if not varying:
            if not self.g_terms.get("1", 0.0):
                raise ValueError("g is identically zero: the force does not act and the inverse "
                                 "dynamics u = (xdd - f)/g are undefined")
            return
        axes = []
        for k, (var, span) in enumerate((("x", self.x_range), ("v", self.v_range))):
            if not any(_depends(t)[k] for t in varying):
                axes.append(np.zeros(1) if span is None else np.array([0.5 * (span[0] + span[1])]))
                continue
            if span is None:
                raise ValueError(f"g depends on {var}: declare {var}_range, the operating range "
                                 "over which g is checked not to vanish")
            grid = np.linspace(span[0], span[1], _G_GRID)
            axes.append(np.union1d(grid, [0.0]) if span[0] < 0.0 < span[1] else grid)
        xg, vg = np.meshgrid(*axes, indexing="ij")
        with np.errstate(all="ignore"):
            gv = _combination(self._gc, self.eps, xg, vg, 0)[0]
        k = np.unravel_index(np.argmin(np.abs(gv)), gv.shape)
        if not (np.all(gv > 0.0) or np.all(gv < 0.0)):
            raise ValueError(
                f"g vanishes or changes sign in the declared operating range (g from "
                f"{np.nanmin(gv):.6g} to {np.nanmax(gv):.6g}; |g| is smallest, {gv[k]:.3g}, at "
                f"x = {xg[k]:.6g}, v = {vg[k]:.6g}): the inverse dynamics u = (xdd - f)/g "
                "are undefined there")

    # -------------------------------------------------------------- identity
    def __hash__(self) -> int:
        return hash((tuple(self.f_terms.items()), tuple(self.g_terms.items()), self.x_range, self.v_range,
                     self.eps, self.name, None if self.units is None else tuple(self.units.items())))

    def __repr__(self) -> str:
        parts = [f"f_terms={dict(self.f_terms)!r}", f"g_terms={dict(self.g_terms)!r}"]
        parts += [f"{k}={getattr(self, k)!r}" for k in ("x_range", "v_range", "eps", "name")]
        if self.units is not None:
            parts.append(f"units={dict(self.units)!r}")
        return f"AffineModel({', '.join(parts)})"

    def __reduce__(self):
        return (AffineModel.from_dict, (self.to_dict(),))

    # ------------------------------------------------------------ dict, TOML
    def to_dict(self) -> dict:
        """The model as plain data (the ``[model]`` table of :meth:`to_toml`)."""
        out: dict = {"name": self.name, "eps": self.eps}
        for key in ("x_range", "v_range"):
            if getattr(self, key) is not None:
                out[key] = list(getattr(self, key))
        if self.units is not None:
            out["units"] = dict(self.units)
        out["f"] = dict(self.f_terms)
        out["g"] = dict(self.g_terms)
        return out

    @classmethod
    def from_dict(cls, data: Mapping) -> AffineModel:
        """The model of :meth:`to_dict`'s data; ``ValueError`` on unknown keys or bad values."""
        if not isinstance(data, Mapping):
            raise ValueError(f"a model must be a table, got {data!r}")
        unknown = sorted(set(data) - set(_MODEL_KEYS))
        if unknown:
            raise ValueError(f"unknown model key {unknown[0]!r}; the keys are {', '.join(_MODEL_KEYS)}")
        if "g" not in data:
            raise ValueError("the model needs a table g (the input gain, xdd = f + g u)")
        kwargs = {k: data[k] for k in _MODEL_KEYS if k in data and k not in ("f", "g")}
        return cls(data.get("f", {}), data["g"], **kwargs)

    def to_toml(self) -> str:
        """The model as a TOML document (see :meth:`from_toml`); floats written with repr,
        so ``AffineModel.from_toml(model.to_toml()) == model``."""
        d = self.to_dict()
        lines = ["# xdd = f(x, v) + g(x, v) u; f and g are sums of coefficient * term",
                 "[model]", f"name = {json.dumps(d['name'])}", f"eps = {d['eps']!r}"]
        lines += [f"{k} = [{d[k][0]!r}, {d[k][1]!r}]" for k in ("x_range", "v_range") if k in d]
        tables = [("units", {k: json.dumps(u) for k, u in d["units"].items()})] if "units" in d else []
        tables += [(k, {t: repr(c) for t, c in d[k].items()}) for k in ("f", "g")]
        for key, table in tables:
            lines += ["", f"[model.{key}]"] + [f"{json.dumps(t)} = {c}" for t, c in table.items()]
        return "\n".join(lines) + "\n"

    @classmethod
    def from_toml(cls, source) -> AffineModel:
        """A model from a TOML file or text.

        ``source`` is a path (``os.PathLike``, or a ``str`` with neither a newline
        nor ``=``) or the TOML text itself.  The document has one table
        ``[model]``: ``name``, ``eps``, ``x_range = [lo, hi]``,
        ``v_range = [lo, hi]`` and ``[model.units]`` (all optional), ``[model.f]``
        (optional) and ``[model.g]``, each mapping term names (:data:`TERMS`,
        quoted where TOML needs it, e.g. ``"x^2*v"``) to coefficients.  Errors
        are ``ValueError`` naming the file (or ``<text>``) and the key or term.
        """
        if isinstance(source, os.PathLike) or (isinstance(source, str) and "\n" not in source
                                                 and "=" not in source):
            where = str(source)
            try:
                text = Path(source).read_text(encoding="utf-8")
            except OSError as exc:
                raise ValueError(f"{where}: cannot read the model file: {exc.strerror or exc}") from None
        elif isinstance(source, str):
            where, text = "<text>", source
        else:
            raise ValueError(f"from_toml needs a path or TOML text, got {source!r}")
        try:
            doc = tomllib.loads(text)
        except tomllib.TOMLDecodeError as exc:
            raise ValueError(f"{where}: invalid TOML: {exc}") from None
        extra = sorted(set(doc) - {"model"})
        if "model" not in doc or extra:
            raise ValueError(f"{where}: the file must hold one table [model]"
                             + (f" (found {', '.join(map(repr, extra))})" if extra else ""))
        try:
            return cls.from_dict(doc["model"])
        except ValueError as exc:
            raise ValueError(f"{where}: [model]: {exc}") from None

    # ------------------------------------------------------------- the model
    def _fg(self, x, xd, order):
        return (_combination(self._fc, self.eps, x, xd, order),
                _combination(self._gc, self.eps, x, xd, order))

    def f(self, x, xd, u):
        """Acceleration ``f(x, v) + g(x, v) u`` (m/s^2)."""
        (F,), (G,) = self._fg(x, xd, 0)
        return F + G * u

    def f_x(self, x, xd, u):
        (_, F, _), (_, G, _) = self._fg(x, xd, 1)
        return F + G * u

    def f_xd(self, x, xd, u):
        (_, _, F), (_, _, G) = self._fg(x, xd, 1)
        return F + G * u

    def f_u(self, x, xd, u):
        """``g(x, v)``."""
        return _combination(self._gc, self.eps, x, xd, 0)[0] + 0.0 * u

    def f_xx(self, x, xd, u):
        F, G = self._fg(x, xd, 2)
        return F[3] + G[3] * u

    def f_xxd(self, x, xd, u):
        F, G = self._fg(x, xd, 2)
        return F[4] + G[4] * u

    def f_xdxd(self, x, xd, u):
        F, G = self._fg(x, xd, 2)
        return F[5] + G[5] * u

    def f_xu(self, x, xd, u):
        """``g_x(x, v)``."""
        return _combination(self._gc, self.eps, x, xd, 1)[1] + 0.0 * u

    def f_xdu(self, x, xd, u):
        """``g_v(x, v)``."""
        return _combination(self._gc, self.eps, x, xd, 1)[2] + 0.0 * u

    def f_uu(self, x, xd, u):
        return 0.0 * (x + xd + u)

    def derivatives(self, x, xd, u):
        """All ten values of :func:`model_derivatives` in one pass."""
        F, G = self._fg(x, xd, 2)
        zero = 0.0 * (F[0] + u)
        return (F[0] + G[0] * u, F[1] + G[1] * u, F[2] + G[2] * u, G[0] + zero,
                F[3] + G[3] * u, F[4] + G[4] * u, G[1] + zero, F[5] + G[5] * u, G[2] + zero, zero)

    def inverse(self, x, xd, xdd):
        """Force ``u = (xdd - f(x, v))/g(x, v)`` (N) that produces ``xdd`` at ``(x, xd)``."""
        (F,), (G,) = self._fg(x, xd, 0)
        return (xdd - F) / G


def load_model(spec: str, kwargs: Mapping | None = None):
    """A model of one's own, from ``"module:Class"``: import ``module``, get ``Class``
    (a dotted path inside the module is allowed) and instantiate it, with no
    arguments or with the keywords ``kwargs``.

    The attribute may also be a factory function (called the same way) or a
    ready model object (``kwargs`` must then be None).  The result is checked
    against :class:`SecondOrderModel`.  Such a model runs on the numpy
    reference path of the solvers (only :class:`VanDerPol` and
    :class:`AffineModel` run in the compiled core).

    Raises
    ------
    ValueError
        If ``spec`` is malformed, the module cannot be imported, the attribute
        is missing, the call fails, or the model lacks a method (all named).
    """
    if not isinstance(spec, str) or spec.count(":") != 1 or not all(spec.split(":")):
        raise ValueError(f"a model entry point must be 'module:Class', got {spec!r}")
    module_name, attr = spec.split(":")
    try:
        obj = importlib.import_module(module_name)
    except ImportError as exc:
        raise ValueError(f"model {spec!r}: cannot import {module_name!r}: {exc}") from None
    for part in attr.split("."):
        try:
            obj = getattr(obj, part)
        except AttributeError:
            raise ValueError(f"model {spec!r}: {module_name!r} has no attribute {attr!r}") from None
    if isinstance(obj, type) or (callable(obj) and not callable(getattr(obj, "f", None))):
        try:
            obj = obj(**dict(kwargs or {}))
        except TypeError as exc:
            raise ValueError(f"model {spec!r}: cannot instantiate it with {dict(kwargs or {})!r}: "
                             f"{exc}") from None
    elif kwargs:
        raise ValueError(f"model {spec!r} is an object, not a class: it takes no keywords")
    missing = [n for n in MODEL_METHODS if not callable(getattr(obj, n, None))]
    if missing:
        raise ValueError(f"model {spec!r} is not a SecondOrderModel: it lacks {', '.join(missing)}")
    return obj


#: Where Table 1 lives, relative to the ``plant_fmu`` package folder.
_TABLE1 = ("models", "vanderpol", "table1.toml")


def _table1_path() -> Path:
    """``plant_fmu/models/vanderpol/table1.toml``, located without importing plant_fmu."""
    spec = importlib.util.find_spec("plant_fmu")
    for folder in (spec.submodule_search_locations or []) if spec is not None else []:
        path = Path(folder).joinpath(*_TABLE1)
        if path.is_file():
            return path
    where = ", ".join(spec.submodule_search_locations or []) if spec is not None else "nowhere"
    raise FileNotFoundError(
        f"fpt_controller reads Table 1 (the van der Pol presets) from "
        f"plant_fmu/{'/'.join(_TABLE1)}, which is missing (plant_fmu found: {where}); "
        "reinstall fpt-cosim"
    )


def _read_presets(path: Path) -> dict[str, VanDerPol]:
    """The parameter sets of ``path`` as models; ``ValueError`` naming the file if malformed."""
    with open(path, "rb") as f:
        data = tomllib.load(f)
    presets = {}
    for name, values in data.items():
        if not isinstance(values, dict) or sorted(values) != sorted(VANDERPOL_PARAMETERS):
            raise ValueError(f"{path}: [{name}] must give exactly {', '.join(VANDERPOL_PARAMETERS)}")
        try:
            presets[name] = VanDerPol(**values)
        except ValueError as exc:
            raise ValueError(f"{path}: [{name}]: {exc}") from None
    return presets


#: Table 1 of the paper: "exact" (the plant), "approx" (the controller's
#: model), "generator" (the nominal trajectory's system).
PRESETS: dict[str, VanDerPol] = _read_presets(_table1_path())


def preset(name: str) -> VanDerPol:
    """The Table 1 parameter set ``name`` ("exact", "approx" or "generator")."""
    try:
        return PRESETS[name]
    except (KeyError, TypeError):
        raise ValueError(
            f"unknown van der Pol preset {name!r}; choose one of {', '.join(sorted(PRESETS))}"
        ) from None


def rk4(f, x: float, v: float, u: float, h: float, n: int) -> tuple[float, float]:
    """Advance ``xdd = f(x, xd, u)`` with ``u`` held over ``n`` classical
    4th-order Runge-Kutta steps of size ``h`` (s); returns ``(x, v)``.

    The same scheme as the plant FMU's internal sub-steps, written so that an
    in-process plant and the nominal trajectory generator share it.
    """
    for _ in range(n):
        a1 = f(x, v, u)
        x2, v2 = x + 0.5 * h * v, v + 0.5 * h * a1
        a2 = f(x2, v2, u)
        x3, v3 = x + 0.5 * h * v2, v + 0.5 * h * a2
        a3 = f(x3, v3, u)
        x4, v4 = x + h * v3, v + h * a3
        a4 = f(x4, v4, u)
        x += h / 6.0 * (v + 2.0 * v2 + 2.0 * v3 + v4)
        v += h / 6.0 * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
    return x, v
