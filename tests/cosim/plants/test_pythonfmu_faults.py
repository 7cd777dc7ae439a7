"""End to end: ``fpt-cosim run`` on FMI 2.0 FMUs made by pythonfmu that fail.
Such FMUs abort the process (SIGSEGV / SIGABRT) when an importer calls
fmi2Terminate after Fatal or Error, which FMI 2.0 forbids; the run has to end
with the project's own exit code 3 instead, every time.

The calls are now the allowed ones, but a pythonfmu FMU still aborts now and
then at process exit, in its own clean-up ("corrupted double-linked list"):
in-process, with the probe (which resets the FMU) 1-2 of 9 runs, and 1 of 9
during a full test run even without it. The runs here use ``--isolate``: the
FMU's process leaves without running that clean-up, and the master never dies
with it (108 runs of this file's cases with the probe on, none failed)."""

from __future__ import annotations

import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

pytest.importorskip("pythonfmu")

REPO = Path(__file__).resolve().parents[3]

_HEAD = '''
from pythonfmu import Fmi2Causality, Fmi2Slave, Real


class {name}(Fmi2Slave):
    def __init__(self, **kwargs):
        super().__init__(**kwargs)
        self.u = 0.0
        self.x = 0.0
        self.v = 0.0
        self.register_variable(Real("u", causality=Fmi2Causality.input))
        self.register_variable(Real("x", causality=Fmi2Causality.output))
        self.register_variable(Real("v", causality=Fmi2Causality.output))
'''

SLAVES = {
    # an exception in exit_initialization_mode: fmi2ExitInitializationMode -> Fatal
    "FatalInit": '''
    def exit_initialization_mode(self):
        raise RuntimeError("injected: exit_initialization_mode fails")

    def do_step(self, current_time, step_size):
        return True
''',
    # do_step returns False from t = 0.5 s: fmi2DoStep -> Discard
    "DiscardStep": '''
    def do_step(self, current_time, step_size):
        if current_time >= 0.5:
            return False
        # explicit Euler of x'' = u - 10 x - x' (second order, as the probe wants)
        self.x, self.v = (self.x + step_size * self.v,
                          self.v + step_size * (self.u - 10.0 * self.x - self.v))
        return True
''',
    # do_step raises from t = 0.5 s
    "RaiseStep": '''
    def do_step(self, current_time, step_size):
        if current_time >= 0.5:
            raise RuntimeError("injected: do_step fails")
        # explicit Euler of x'' = u - 10 x - x' (second order, as the probe wants)
        self.x, self.v = (self.x + step_size * self.v,
                          self.v + step_size * (self.u - 10.0 * self.x - self.v))
        return True
''',
}


@pytest.fixture(scope="module")
def pythonfmu_fmus(tmp_path_factory):
    d = tmp_path_factory.mktemp("pythonfmu")
    out = {}
    for name, body in SLAVES.items():
        script = d / f"{name}.py"
        script.write_text(textwrap.dedent(_HEAD.format(name=name)) + body)
        subprocess.run([sys.executable, "-m", "pythonfmu", "build", "-f", str(script),
                        "-d", str(d)], check=True, capture_output=True, cwd=d)
        out[name] = d / f"{name}.fmu"
    return out


@pytest.mark.parametrize("name,word", [
    ("FatalInit", "fmi2ExitInitializationMode returned Fatal"),
    ("DiscardStep", "returned Discard at t = 0.5"),
    ("RaiseStep", "at t = 0.5"),
])
def test_failing_pythonfmu_fmu_exits_with_code_3(pythonfmu_fmus, tmp_path, name, word):
    env = {**os.environ, "PYTHONPATH": str(REPO)}
    for i in range(3):
        r = subprocess.run([sys.executable, "-m", "cosim", "run", "--plant",
                            str(pythonfmu_fmus[name]), "--map", "u=u,x=x,v=v",
                            "--t-end", "1", "--no-plots", "--quiet", "--isolate",
                            "--out", str(tmp_path / f"run{i}")],
                           capture_output=True, text=True, env=env, timeout=300)
        assert r.returncode >= 0, f"killed by signal {-r.returncode}: {r.stderr[-2000:]}"
        assert r.returncode == 3, r.stderr[-2000:]
        assert word in r.stderr
