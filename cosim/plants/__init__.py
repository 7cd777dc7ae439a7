"""Plants the master can drive: the :class:`Plant` protocol, :class:`FMUPlant`
(any FMI 2.0 / 3.0 FMU through FMPy) and :class:`ModelPlant` (in-process).

Roles
-----
The master knows a plant by four roles: ``u`` (the input force, N), ``x``
(position, m), ``v`` (velocity, m/s) and ``a`` (acceleration, m/s^2). An FMU's
variables are mapped to roles by name (``{"u": "F", "x": "pos"}``); roles not
mapped fall back to a variable of the role's own name when the FMU has one.
``u`` and ``x`` are required, ``v`` and ``a`` optional. A role can name one
element of an FMI 3 array, numbered from 1 along each dimension (``pos[2]``,
``pos[1,3]``); a whole array is refused. x, v and a read Float64 or Float32
variables (FMI 2: Real); u sets a Float64, Float32 or integer variable (FMI 2:
Real or Integer), an integer one with the force rounded to the nearest integer
(halves to even) and clipped to the type's range and the variable's min/max.
Roles v and a that are not read are estimated:

* no velocity: v is the backward difference of the positions,
  ``v_{k+1} = (x_{k+1} - x_k) / dt`` (starting from ``v0``);
* no acceleration: a is the change of velocity over the last step,
  ``a_k = (v_{k+1} - v_k) / dt`` -- the mean acceleration the input ``u_k``
  produced (with estimated velocities, the second difference of positions).

Timing of the outputs
---------------------
After ``set_input(u_k)`` and ``step(t_k, dt)``, :meth:`Plant.outputs` returns
``(x_{k+1}, v_{k+1}, a_k)``: position and velocity at the new time, and the
acceleration realised in response to ``u_k``. With an acceleration output the
FMU's value is read right after ``u_k`` is set, at ``(x_k, v_k, u_k)`` -- the
plant's instantaneous response -- so this needs an FMU whose acceleration output
depends directly on its input (feed-through), as the van der Pol FMU's does.

Modules: :mod:`.base` (the protocol, :class:`FMUError`), :mod:`.model`
(:class:`ModelPlant`), :mod:`.description` (model descriptions, role
bindings, start values), :mod:`.fmu` (:class:`FMUPlant`), :mod:`.me_integrator`
(the Model Exchange integrator), :mod:`.isolated` (an FMU in a child process)
and :mod:`.probe` (the experiment that refuses undrivable plants).
"""

from .base import ClosingPlant, FMUError, Plant
from .description import (ROLES, RoleBinding, VariableInfo, describe_fmu, resolve_roles,
                          role_candidates, suggest_map)
from .fmu import FMUPlant
from .model import ModelPlant

__all__ = ["Plant", "FMUPlant", "ModelPlant", "FMUError", "ClosingPlant", "VariableInfo",
           "RoleBinding", "describe_fmu", "role_candidates", "resolve_roles", "suggest_map", "ROLES"]
