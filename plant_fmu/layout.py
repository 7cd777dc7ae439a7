"""Layout tables: what C code and Python share, written once.

A layout table (a TOML file next to the C sources that use it) declares the
constants, the named lists (codes numbered from 0) and the structs that
cross the language boundary. :func:`load_layout` reads it into a
:class:`Layout`, which gives both sides from the one table:

* :meth:`Layout.header`: the C header (``#define`` constants, an ``enum``
  per list, a ``typedef struct`` per struct, and a table of the structs'
  sizes), generated into the build by :func:`plant_fmu.build.build_library`;
* :attr:`Layout.constants`, :meth:`Layout.names`, :meth:`Layout.struct`: the
  same constants, the list entries and ``ctypes.Structure`` classes with the
  same fields, for Python. A library built with the header is checked against
  the classes by :meth:`Layout.check_sizes` when it is loaded.

The format::

    prefix = "FPTC"                      # of every C name the header defines
    prelude = "typedef ..."              # optional C copied before the structs

    [constants]
    BANDWIDTH = { value = 5, doc = "..." }

    [lists.status]                       # FPTC_STATUS_CONVERGED = 0, ..., FPTC_N_STATUS
    doc = "..."
    entries = [{ id = "CONVERGED", name = "converged", doc = "..." }, ...]

    [structs.FptcProblem]                # in dependency order: a struct may use those above it
    doc = "..."
    fields = [{ name = "dt", type = "double", doc = "..." },
              { name = "f", type = "double", count = "N_TERMS", doc = "..." },
              { name = "model", type = "FptcFamily", doc = "..." },
              { name = "tick", type = "pointer", c = "FptcTickFn", doc = "..." }]

Field types: ``double``, ``int32``, ``int64``, ``uint32``, ``pointer`` (``c`` gives its C
type; Python sees an address, ``c_void_p``) or a struct declared before.
``count`` makes an array: a number, a constant's name or ``N_<list>``.
"""

from __future__ import annotations

import ctypes
import tomllib
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

__all__ = ["Layout", "LayoutError", "load_layout"]

_SCALARS = {"double": ("double", ctypes.c_double), "int32": ("int32_t", ctypes.c_int32),
            "int64": ("int64_t", ctypes.c_int64), "uint32": ("uint32_t", ctypes.c_uint32)}


class LayoutError(ValueError):
    """A layout table that cannot be read or is inconsistent."""


@dataclass(frozen=True)
class Field:
    name: str
    type: str
    count: int | None
    count_text: str | None
    c: str
    doc: str


@dataclass(frozen=True)
class Entry:
    id: str
    name: str
    doc: str
    extra: dict


class Layout:
    """One layout table (see the module docstring)."""

    def __init__(self, path: Path, data: dict) -> None:
        self.path = path
        self.prefix = str(data.get("prefix", ""))
        if not self.prefix.isidentifier():
            raise LayoutError(f"{path}: prefix must be a C identifier, got {self.prefix!r}")
        self.prelude = str(data.get("prelude", ""))
        self.constants: dict[str, int | float] = {}
        self._docs: dict[str, str] = {}
        for name, spec in data.get("constants", {}).items():
            value = spec.get("value") if isinstance(spec, dict) else spec
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise LayoutError(f"{path}: constant {name} needs a numeric value")
            self.constants[name] = value
            self._docs[name] = spec.get("doc", "") if isinstance(spec, dict) else ""
        self.lists: dict[str, tuple[Entry, ...]] = {}
        self._list_docs: dict[str, str] = {}
        for name, spec in data.get("lists", {}).items():
            entries = tuple(Entry(str(e["id"]), str(e.get("name", e["id"].lower())),
                                  str(e.get("doc", "")),
                                  {k: v for k, v in e.items() if k not in ("id", "name", "doc")})
                            for e in spec.get("entries", ()))
            if not entries:
                raise LayoutError(f"{path}: list {name} has no entries")
            self.lists[name] = entries
            self._list_docs[name] = str(spec.get("doc", ""))
            self.constants[f"N_{name.upper()}"] = len(entries)
        self._structs: dict[str, tuple[str, tuple[Field, ...]]] = {}
        for name, spec in data.get("structs", {}).items():
            self._structs[name] = (str(spec.get("doc", "")),
                                   tuple(self._field(name, f) for f in spec.get("fields", ())))
            if not self._structs[name][1]:
                raise LayoutError(f"{path}: struct {name} has no fields")

    def _field(self, struct: str, spec: dict) -> Field:
        name, kind = str(spec.get("name", "")), str(spec.get("type", ""))
        if not name.isidentifier():
            raise LayoutError(f"{self.path}: a field of {struct} has no valid name ({name!r})")
        if kind not in _SCALARS and kind != "pointer" and kind not in self._structs:
            raise LayoutError(f"{self.path}: {struct}.{name} has the unknown type {kind!r} (a "
                              "struct must be declared before the structs using it)")
        count = spec.get("count")
        count_text = None
        if count is not None:
            count_text = str(count)
            if isinstance(count, str):
                if count not in self.constants:
                    raise LayoutError(f"{self.path}: {struct}.{name} counts {count!r}, no constant")
                count = self.constants[count]
            if isinstance(count, bool) or not isinstance(count, int) or count < 1:
                raise LayoutError(f"{self.path}: {struct}.{name} needs a whole count >= 1")
        c = str(spec.get("c", "void *")) if kind == "pointer" else \
            (_SCALARS[kind][0] if kind in _SCALARS else kind)
        return Field(name, kind, count, count_text, c, str(spec.get("doc", "")))

    # ------------------------------------------------------------------ Python's side

    def names(self, list_name: str) -> tuple[str, ...]:
        """The entries' names of a list, in code order (code = position)."""
        return tuple(e.name for e in self.lists[list_name])

    def entries(self, list_name: str) -> tuple[Entry, ...]:
        return self.lists[list_name]

    def code(self, list_name: str, name: str) -> int:
        """The code of the entry named ``name`` (or with that id) in a list."""
        for i, e in enumerate(self.lists[list_name]):
            if name in (e.name, e.id):
                return i
        raise KeyError(f"{name!r} is not in list {list_name!r}")

    @cached_property
    def _classes(self) -> dict[str, type]:
        classes: dict[str, type] = {}
        for name, (doc, fields) in self._structs.items():
            members = []
            for f in fields:
                if f.type in _SCALARS:
                    t = _SCALARS[f.type][1]
                elif f.type == "pointer":
                    t = ctypes.c_void_p
                else:
                    t = classes[f.type]
                members.append((f.name, t * f.count if f.count else t))
            classes[name] = type(name, (ctypes.Structure,),
                                 {"_fields_": members, "__doc__": doc,
                                  "__module__": __name__})
        return classes

    def struct(self, name: str) -> type:
        """The ``ctypes.Structure`` class of a struct."""
        return self._classes[name]

    @property
    def struct_names(self) -> tuple[str, ...]:
        return tuple(self._structs)

    def fields(self, name: str) -> tuple[Field, ...]:
        return self._structs[name][1]

    def check_sizes(self, lib: Any) -> None:
        """Compare the sizes a library built with :meth:`header` reports (its
        ``<prefix>_layout_sizes``) with the ctypes classes'; LayoutError on a difference."""
        fn = getattr(lib, f"{self.prefix.lower()}_layout_size")
        fn.restype = ctypes.c_int64
        fn.argtypes = [ctypes.c_int32]
        for i, name in enumerate(self._structs):
            c_size, py_size = fn(i), ctypes.sizeof(self.struct(name))
            if c_size != py_size:
                raise LayoutError(f"{self.path.name}: struct {name} is {c_size} bytes in C and "
                                  f"{py_size} in Python")

    # ------------------------------------------------------------------ C's side

    def initializer(self, value: ctypes.Structure) -> str:
        """A C99 initializer of the struct ``value`` (an instance of :meth:`struct`), its
        numbers exact (hexadecimal floats): the same struct compiled in."""
        name = type(value).__name__
        if name not in self._structs or type(value) is not self.struct(name):
            raise LayoutError(f"{value!r} is not a struct of {self.path.name}")
        parts = []
        for f in self.fields(name):
            if f.type == "pointer":
                continue
            v = getattr(value, f.name)
            if f.count:
                text = "{" + ", ".join(self._c_value(f.type, x) for x in v) + "}"
            else:
                text = self._c_value(f.type, v)
            parts.append(f".{f.name} = {text}")
        return "{" + ", ".join(parts) + "}"

    def _c_value(self, kind: str, v) -> str:
        if kind in self._structs:
            return self.initializer(v)
        if kind == "double":
            v = float(v)
            if v != v:
                return "NAN"
            if v in (float("inf"), float("-inf")):
                return "INFINITY" if v > 0 else "-INFINITY"
            return v.hex()
        return str(int(v))

    def header(self) -> str:
        """The C header generated from the table."""
        p = self.prefix
        guard = f"{p}_LAYOUT_H"
        out = [f"/* Generated from {self.path.name} by plant_fmu.layout: do not edit. */",
               f"#ifndef {guard}", f"#define {guard}", "", "#include <stdint.h>", ""]
        for name, value in self.constants.items():
            if name.startswith("N_") and name[2:].lower() in self.lists:
                continue
            doc = self._docs.get(name)
            out.append(f"#define {p}_{name} {value!r}" + (f"  /* {doc} */" if doc else ""))
        for name, entries in self.lists.items():
            doc = self._list_docs[name]
            out += ["", f"/* {doc} */" if doc else f"/* {name} */", "enum {"]
            for i, e in enumerate(entries):
                out.append(f"    {p}_{name.upper()}_{e.id} = {i},"
                           + (f"  /* {e.name}: {e.doc} */" if e.doc else f"  /* {e.name} */"))
            out += [f"    {p}_N_{name.upper()} = {len(entries)}", "};"]
        if self.prelude:
            out += ["", self.prelude.strip()]
        for name, (doc, fields) in self._structs.items():
            out += ["", f"/* {doc} */" if doc else "", "typedef struct {"]
            for f in fields:
                count = ""
                if f.count:
                    text = f.count_text
                    count = f"[{p}_{text}]" if text in self.constants else f"[{f.count}]"
                decl = f"{f.c}{'' if f.c.endswith('*') else ' '}{f.name}{count};"
                out.append(f"    {decl}" + (f"  /* {f.doc} */" if f.doc else ""))
            out.append(f"}} {name};")
        out += ["", "/* sizeof of each struct above, in order (checked against Python's). */",
                f"int64_t {p.lower()}_layout_size(int32_t which);", "",
                f"#ifdef {p}_LAYOUT_SIZES",
                f"int64_t {p.lower()}_layout_size(int32_t which)", "{",
                "    switch (which) {"]
        for i, name in enumerate(self._structs):
            out.append(f"    case {i}: return (int64_t)sizeof({name});")
        out += ["    default: return -1;", "    }", "}", "#endif", "", f"#endif /* {guard} */", ""]
        return "\n".join(out)

    @property
    def header_name(self) -> str:
        """The header's file name: ``<prefix>_layout.h`` in lower case."""
        return f"{self.prefix.lower()}_layout.h"


def load_layout(path: str | Path) -> Layout:
    """Read a layout table; LayoutError naming the problem."""
    path = Path(path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, tomllib.TOMLDecodeError) as exc:
        raise LayoutError(f"cannot read the layout table {path}: {exc}") from None
    try:
        return Layout(path, data)
    except (KeyError, TypeError, AttributeError) as exc:
        raise LayoutError(f"{path}: malformed table ({exc!r})") from None
