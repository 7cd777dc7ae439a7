"""The FMI 3.0 test model ``typed3`` (tests/models/typed3/) as an FMU, and a
description-only FMU with clocks made from its model description.

``typed3`` is written directly against the FMI 3.0 API, for the types and shapes
plant_fmu's glue does not offer (arrays, Float32, Int8, UInt64, String), so it
is compiled here rather than by ``plant_fmu.build_model``: its
``modelDescription.xml`` and ``model.c`` are zipped with the binary compiled
from ``model.c`` by the compiler and FMI headers the build step uses.
"""

from __future__ import annotations

import subprocess
import zipfile
from pathlib import Path

import fmpy

from plant_fmu.build import CFLAGS, fmi_header_dir, find_compiler

MODEL_DIR = Path(__file__).resolve().parent / "models" / "typed3"


def build_typed3(out_dir: Path) -> Path:
    """Compile and zip ``typed3``; returns the path of ``typed3.fmu``."""
    out_dir.mkdir(parents=True, exist_ok=True)
    lib = out_dir / f"typed3{fmpy.sharedLibraryExtension}"
    cmd = [*find_compiler(), *CFLAGS, "-I", str(fmi_header_dir()), str(MODEL_DIR / "model.c"),
           "-o", str(lib), "-lm"]
    proc = subprocess.run(cmd, capture_output=True, text=True)
    if proc.returncode != 0:
        raise RuntimeError(f"compiling typed3 failed:\n{proc.stderr}")
    target = out_dir / "typed3.fmu"
    with zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED) as z:
        z.write(MODEL_DIR / "modelDescription.xml", "modelDescription.xml")
        z.write(MODEL_DIR / "model.c", "sources/model.c")
        z.write(lib, f"binaries/{fmpy.platform_tuple}/{lib.name}")
    return target


#: Clocks and clocked variables added to typed3's model description for the
#: description-only FMU: a periodic clock (interval 10 ms), a triggered input
#: clock, and a Float64 output and an Int32 input updated by them.
_CLOCKS = """
    <Clock name="tick" valueReference="30" causality="output" variability="discrete"
        intervalVariability="constant" intervalDecimal="0.01" description="every 10 ms"/>
    <Clock name="trigger" valueReference="31" causality="input" variability="discrete"
        intervalVariability="triggered" description="an external event"/>
    <Float64 name="sampled" valueReference="32" causality="output" variability="discrete"
        clocks="30" unit="m" description="x sampled at tick"/>
    <Int32 name="counter" valueReference="33" causality="input" variability="discrete"
        clocks="31" start="0" description="set at trigger"/>
  </ModelVariables>"""
_CLOCK_STRUCTURE = """    <Output valueReference="13"/>
    <Output valueReference="30"/>
    <Output valueReference="32"/>"""


def clocked_description() -> str:
    """typed3's modelDescription.xml with the clocks of ``_CLOCKS`` and event mode."""
    xml = (MODEL_DIR / "modelDescription.xml").read_text()
    xml = xml.replace("\n  </ModelVariables>", _CLOCKS, 1)
    xml = xml.replace('    <Output valueReference="13"/>', _CLOCK_STRUCTURE, 1)
    xml = xml.replace('    <InitialUnknown valueReference="13"/>',
                      '    <InitialUnknown valueReference="13"/>\n    <InitialUnknown valueReference="30"/>',
                      1)
    return xml.replace('canHandleVariableCommunicationStepSize="true"',
                       'canHandleVariableCommunicationStepSize="true" hasEventMode="true"', 1)


def build_clocked(out_dir: Path) -> Path:
    """``clocked3.fmu``: the model description of :func:`clocked_description`
    and the sources, without a binary."""
    out_dir.mkdir(parents=True, exist_ok=True)
    target = out_dir / "clocked3.fmu"
    with zipfile.ZipFile(target, "w", zipfile.ZIP_DEFLATED) as z:
        z.writestr("modelDescription.xml", clocked_description())
        z.write(MODEL_DIR / "model.c", "sources/model.c")
    return target
