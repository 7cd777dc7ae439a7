"""Every scenario key can be set from the command line (--set KEY=VALUE), and
setting it changes the run: the resolved scenario in run.json carries the value
and the run's results show its effect. A key added to the scenario without a
row here fails test_every_key_has_a_case."""

import csv
import io
import json
from contextlib import redirect_stderr
from pathlib import Path

import pytest

from cosim.cli import main
from cosim.scenario import PAPER_SCENARIO, parse_override, scenario_to_dict

NEWTON = ("horizon.solver=newton",)
LONG_NEWTON = ("horizon.solver=newton", "horizon.G=200", "timing.t_end=0.3")
PROJECTED = ("horizon.solver=projected",)
#: An inertia xdd = -0.5 v + 500 u tracking a small sine, whose first plan the projected
#: solver's extrapolation shortens.
PROJECTED_INERTIA = (*PROJECTED, "plant.kind=model",
                     'models.approx={f = {v = -0.5}, g = {"1" = 500.0}}',
                     'models.plant={f = {v = -0.5}, g = {"1" = 500.0}}', "nominal.shape=sine",
                     "nominal.amplitude=0.0713", "nominal.period=2.0", "horizon.G=100",
                     "horizon.a_x=0.00143", "horizon.a_u=0.01")
NOMINAL_CSV = "time,x,pos\n0,0,0\n1,1,2\n"

#: key -> (value, other settings of both runs, what differs: "steps", "horizons",
#: "refused" (the run stops at setup, exit 2), "accepted" (only the run without it
#: is refused), or (section, name, type) of
#: run.json's entry that must carry the value set)
CASES = {
    "plant.fmu": ("<fmu>", (), ("fmu", "path", str)),
    "plant.ssp": ("<ssp>", (), "steps"),    # the SSP's plant has k = 150 N/m
    "plant.fmi_version": ("3", (), ("fmu", "fmi_version", float)),
    "plant.kind": ("model", (), "steps"),
    "plant.interface": ("me", (), "steps"),
    "plant.me_solver": ("rk4", ("plant.interface=me",), "steps"),
    "plant.me_rtol": ("1e-14", ("plant.interface=me", "plant.me_atol=1e-20"), "steps"),
    "plant.me_atol": ("1e-20", ("plant.interface=me", "plant.me_rtol=1e-14"), "steps"),
    "plant.me_substeps": ("3", ("plant.interface=me", "plant.me_solver=rk4"), "steps"),
    "plant.probe": ("false", ('plant.fmu="<firstorder>"', 'plant.map={u="V_in",x="q",v="q_dot"}',
                              'models.approx="exact"'), "accepted"),
    "plant.isolate": ("true", (), ("fmu", "isolated", bool)),
    "plant.map": ('{u="u",x="x",v="",a=""}', (), "steps"),
    "plant.parameters": ("{k=120.0}", (), "steps"),
    "plant.x0": ("0.1", (), "steps"),
    "plant.v0": ("0.5", (), "steps"),
    "models.plant": ("approx", (), "steps"),
    "models.approx": ("exact", (), "horizons"),
    "models.generator": ("exact", (), "horizons"),
    "nominal.force": ("200.0", (), "horizons"),
    "nominal.generator": ("fmu", (), "horizons"),
    "nominal.file": ('"<csv>"', (), "horizons"),
    "nominal.column": ("pos", ('nominal.file="<csv>"',), "horizons"),
    "nominal.shape": ("sine", (), "horizons"),
    "nominal.amplitude": ("0.3", ("nominal.shape=sine",), "horizons"),
    "nominal.offset": ("0.1", ("nominal.shape=sine",), "horizons"),
    "nominal.offset_from_plant": ("true", ("nominal.shape=sine", "plant.x0=0.1"), "horizons"),
    "nominal.period": ("0.02", ("nominal.shape=sine",), "horizons"),
    "nominal.start": ("0.01", ("nominal.shape=sine",), "horizons"),
    "nominal.smoothing": ("0.01", ("nominal.shape=sine",), "horizons"),
    "nominal.harmonics": ("3", ("nominal.shape=multisine",), "horizons"),
    "nominal.hold": ("true", ("nominal.shape=sine", "nominal.offset_from_plant=true",
                              "plant.x0=0.5", "limits.u_min=-40", "limits.u_max=40"), "horizons"),
    "nominal.join": ("0.005", ("nominal.shape=sine", "plant.x0=0.1"), "horizons"),
    "horizon.solver": ("newton", (), "horizons"),
    "horizon.G": ("12", (), "horizons"),
    "horizon.a_x": ("0.3", (), "horizons"),
    "horizon.alpha_x": ("4.0", (), "horizons"),
    "horizon.a_u": ("50.0", NEWTON, "horizons"),
    "horizon.alpha_u": ("4.0", NEWTON, "horizons"),
    "horizon.b_u": ("10.0", NEWTON, "horizons"),
    "horizon.terminal_weight": ("5.0", (), "horizons"),
    "horizon.replan_every": ("4", (), "horizons"),
    "horizon.start": ("measured", (), "horizons"),
    "horizon.warm_shift": ("2", (), "horizons"),
    "horizon.eigenvalues": ("true", (), "horizons"),
    "fpt.a_opt": ("-1e-5", (), "horizons"),
    "fpt.iterations": ("50", (), "horizons"),
    "fpt.tol": ("1e-6", (), "horizons"),
    "fpt.xi_star": ("0.8", (), "horizons"),
    "fpt.preconditioner": ("identity", (), "horizons"),
    "fpt.divergence_factor": ("1.5", ("fpt.a_opt=-1",), "horizons"),   # both runs diverge
    "newton.tol": ("1e-3", NEWTON, "horizons"),
    "newton.max_iter": ("1", NEWTON, "horizons"),
    "newton.armijo": ("0.45", NEWTON, "horizons"),
    "newton.min_step": ("0.9", NEWTON, "horizons"),
    "newton.polish": ("false", LONG_NEWTON, "horizons"),
    "newton.polish_residual_cap": ("0.0", LONG_NEWTON, "horizons"),
    "newton.roundoff_floor": ("false", LONG_NEWTON, "horizons"),
    "projected.tol": ("1e-3", PROJECTED, "horizons"),
    "projected.max_iter": ("1", PROJECTED, "horizons"),
    "projected.extrapolate": ("false", PROJECTED_INERTIA, "horizons"),
    "tracker.adaptive": ("false", (), "steps"),
    "tracker.lambda_": ("5.0", (), "steps"),
    "tracker.a_dc": ("-0.3", (), "steps"),
    "tracker.t_on": ("0.02", (), "steps"),
    "tracker.deformation": ("tanh", (), "steps"),
    "limits.u_min": ("5.0", (), "steps"),
    "limits.u_max": ("5.0", (), "steps"),
    "limits.du_max": ("1000.0", (), "steps"),
    "limits.strict": ("true", ("limits.u_max=5.0",), "refused"),
    "disturbance.noise_x": ("1e-3", (), "steps"),
    "disturbance.noise_v": ("1e-3", (), "steps"),
    "disturbance.seed": ("3", ("disturbance.noise_x=1e-3",), "steps"),
    "disturbance.force_step": ("50.0", (), "steps"),
    "disturbance.force_step_time": ("0.02", ("disturbance.force_step=50.0",), "steps"),
    "disturbance.force_sine": ("50.0", (), "steps"),
    "disturbance.force_sine_hz": ("20.0", ("disturbance.force_sine=50.0",), "steps"),
    "timing.t0": ("1.0", ("timing.t_end=1.05",), "steps"),
    "timing.t_end": ("0.04", (), "steps"),
    "timing.dt": ("0.002", (), "steps"),
    "master.loop": ("python", (), ("master", "loop", str)),   # the same steps either way
    "master.realtime": ("50.0", (), "steps"),                 # the lateness column is filled
}
#: Keys whose effect is on what a run writes, not on its numbers (tested below).
OUTPUT_KEYS = ("output.dir", "output.plots", "output.progress", "output.variables",
               "output.format")


def _fill(text: str, subst: dict) -> str:
    """``text`` with ``<name>`` replaced by the files the test made."""
    for name, value in subst.items():
        text = text.replace(f"<{name}>", value)
    return text


def _fingerprint(out: Path, name: str) -> list[list[str]]:
    with open(out / name, newline="") as f:
        rows = list(csv.reader(f))
    keep = [i for i, c in enumerate(rows[0]) if c not in ("controller_time", "solve_time")]
    return [[r[i] for i in keep] for r in rows]


@pytest.fixture(scope="module")
def runner(tmp_path_factory, build_fmu):
    root = tmp_path_factory.mktemp("keys")
    (root / "nominal.csv").write_text(NOMINAL_CSV)
    ssp = root / "plant.ssp"
    assert main(["export-ssp", "--out", str(ssp), "--param", "k=150",
                 "--controller", str(build_fmu("pd_controller", 2))]) == 0
    subst = {"fmu": str(build_fmu("vanderpol", 2)), "csv": str(root / "nominal.csv"),
             "firstorder": str(build_fmu("firstorder", 2)), "ssp": str(ssp)}
    count = [0]

    def run(sets, refused=False):
        count[0] += 1
        out = root / f"run{count[0]}"
        args = ["run", "--no-plots", "--quiet", "--out", str(out), "--set", "timing.t_end=0.05"]
        for s in sets:
            args += ["--set", _fill(s, subst)]
        with redirect_stderr(io.StringIO()):
            code = main(args)
        if refused is not None:     # None: any outcome but a refusal is checked by the caller
            expected = 2 if refused else 4 if "fpt.a_opt=-1" in sets else 0  # 4: diverged
            assert code == expected, sets
        return out
    run.subst = subst
    return run


def test_every_key_has_a_case():
    keys = {f"{section}.{name}" for section, values in scenario_to_dict(PAPER_SCENARIO).items()
            for name in values}
    assert keys == set(CASES) | set(OUTPUT_KEYS)


@pytest.mark.parametrize("key", sorted(CASES))
def test_a_key_set_from_the_cli_changes_the_run(key, runner):
    value, extra, effect = CASES[key]
    base = runner(extra, refused=effect == "accepted")
    out = runner((*extra, f"{key}={value}"),
                 refused=None if effect == "accepted" else effect == "refused")
    if effect == "refused":         # refused in the setup: nothing written
        assert not out.exists() and base.is_dir()
        return
    meta = json.loads((out / "run.json").read_text())
    section, name = key.split(".")
    expected = parse_override(f"{key}={_fill(value, runner.subst)}")[1]
    recorded = meta["scenario"][section][name]
    if isinstance(expected, dict):     # a table: its entries are set (a preset name kept)
        assert recorded.items() >= expected.items()
    else:
        assert recorded == expected
    if effect == "accepted":
        assert not base.exists()   # the refused run wrote nothing
        assert meta["status"] != "setup_error"
    elif isinstance(effect, tuple):
        section, name, kind = effect
        assert kind(meta[section][name]) == expected
    else:
        file = f"{effect}.csv"
        assert _fingerprint(out, file) != _fingerprint(base, file), f"{key} left {file} as it was"


def test_output_keys(runner, tmp_path):
    out = tmp_path / "elsewhere"
    runner((f'output.dir="{out}"',))  # --out (given by the runner) wins over output.dir
    assert not out.exists()
    code = main(["run", "--model-plant", "--set", "timing.t_end=0.02", "--set",
                 f'output.dir="{out}"', "--set", "output.plots=false", "--quiet"])
    assert code == 0 and (out / "steps.csv").is_file() and not list(out.glob("*.png"))
    main(["run", "--model-plant", "--set", "timing.t_end=0.02", "--set", f'output.dir="{out}"',
          "--quiet"])
    assert len(list(out.glob("fig*.png"))) == 6
    err = io.StringIO()
    with redirect_stderr(err):
        main(["run", "--model-plant", "--set", "timing.t_end=0.02", "--set", f'output.dir="{out}"',
              "--set", "output.plots=false", "--set", "output.progress=on"])
    assert "%" in err.getvalue()          # the progress bar was drawn


def test_output_variables_and_format_keys(runner):
    """Both keys leave steps.csv as it is and add their files (the variables'
    values: tests/cosim/test_output_variables.py)."""
    base = runner(())
    out = runner(('output.variables=["a", "k"]', "output.format=both"))
    assert _fingerprint(out, "steps.csv") == _fingerprint(base, "steps.csv")
    assert not (base / "outputs.csv").exists() and not (base / "run.mat").exists()
    assert (out / "run.mat").is_file()
    rows = _fingerprint(out, "outputs.csv")
    assert rows[0] == ["time", "a", "k"] and len(rows) == 51
    assert {r[2] for r in rows[1:]} == {"100"}  # k, a parameter: its start value
    assert [r[0] for r in rows] == [r[0] for r in _fingerprint(out, "steps.csv")]
    meta = json.loads((out / "run.json").read_text())
    assert meta["scenario"]["output"]["variables"] == ["a", "k"]
    assert meta["scenario"]["output"]["format"] == "both"
    assert meta["outputs"]["units"] == {"a": "m/s2", "k": "N/m"}
