"""The ``run`` sub-command of ``fpt-cosim``."""

from __future__ import annotations

import re
import sys
from pathlib import Path


__all__ = ["register", "plant_overrides"]


#: Flags that set one scenario key each: (flag, key, argparse keywords); the
#: allowed values of a word-valued key come from the scenario.
_KEY_FLAGS = (
    ("--fmi", "plant.fmi_version", {"type": int, "help": "FMI version of the built-in FMU"}),
    ("--t-end", "timing.t_end", {"type": float, "metavar": "S", "help": "end time (s)"}),
    ("--solver", "horizon.solver", {}),
    ("--replan-every", "horizon.replan_every", {"type": int, "metavar": "R",
                                                "help": "steps per plan (1..G-2)"}),
    ("--start", "horizon.start", {"help": "start of each horizon"}),
    ("--loop", "master.loop", {"help": "the master loop: compiled (C, Co-Simulation FMUs), "
                               "python (any plant), auto (compiled where it can)"}),
    ("--format", "output.format", {"help": "result files: csv (the CSV files), mat "
                                   "(run.mat in their place) or both"}),
)


def register(subparsers) -> None:
    from fpt_controller import SOLVERS

    from ..scenario import choices_of, solver_settings

    p = subparsers.add_parser(
        "run", help="run a scenario (default: the paper's) and write its run folder",
        description="Run the adaptive receding-horizon controller against a plant FMU "
        "(default: the built-in van der Pol FMU, the paper's scenario) and write steps.csv, "
        "horizons.csv, run.json and Figs 2-7 to the output folder.")
    p.add_out("DIR", "run folder", default_text="output.dir, ./results", dest="output.dir")
    p.add_config()
    p.add_set()
    p.add_plant_options()
    p.add_argument("--ssp", metavar="SYSTEM.ssp",
                   help="take the plant FMU, role mapping and plant parameters from this SSP "
                   "archive (written by export-ssp; sets plant.ssp)")
    p.add_argument("--output-variables", metavar="NAMES",
                   help="FMU variables to record at every step into outputs.csv, e.g. "
                   "temp,current,pos[2] (sets output.variables)")
    p.add_argument("--model-plant", action="store_true",
                   help="use the in-process model instead of an FMU")
    p.add_argument("--isolate", action="store_true",
                   help="run the FMU in a child process, so a crashing FMU cannot take the "
                   "run down (sets plant.isolate)")
    solvers = "; ".join(f"{name}: {cls.summary}" for name, cls in SOLVERS.items())
    for flag, key, kwargs in _KEY_FLAGS:
        kwargs = dict(kwargs, dest=key)
        if choices_of(key):
            kwargs["choices"] = choices_of(key)
        if key == "horizon.solver":
            kwargs["help"] = f"horizon solver ({solvers})"
        p.add_argument(flag, **kwargs)
    for name in SOLVERS:  # the solvers' own flags, declared by their options
        for st in solver_settings(name):
            if st.cli:
                kind = st.base_type
                hint = f"; a negative value needs the = form, {st.cli}=-1" if kind is float else ""
                p.add_argument(st.cli, dest=st.key, type=kind, metavar=st.name.upper(),
                               help=f"{st.doc} (sets {st.key}{hint})")
    p.add_argument("--realtime", dest="master.realtime", type=float, nargs="?", const=1.0,
                   metavar="FACTOR", help="pace the steps against the wall clock, simulated time "
                   "running FACTOR times as fast (default 1: real time; sets master.realtime)")
    p.add_argument("--no-adaptive", action="store_true", help="switch the adaptive deformation off")
    p.add_argument("--eigenvalues", action="store_true", help="record eigenvalues of J^T J (Fig. 6)")
    p.add_no_plots()
    g = p.add_mutually_exclusive_group()
    g.add_argument("--progress", action="store_true", help="always show the progress bar")
    g.add_argument("--no-progress", action="store_true", help="never show the progress bar")
    p.add_quiet("print only errors (no summary, no progress bar)")
    p.add_force("write into an output folder that holds files other than a run's (they stay; "
                "an earlier run in it is replaced without --force)")
    p.set_defaults(func=cmd_run, signal_points=_run_points)


def _run_points() -> tuple[str, ...]:
    """The points of :data:`cosim.errors.SIGNAL_AT` in ``run``."""
    from ..results import RUN_POINTS

    return (*RUN_POINTS, FIGURES_POINT)


def split_names(text: str) -> list[str]:
    """``"a,b,pos[1,2]"`` as ``["a", "b", "pos[1,2]"]``: commas inside brackets
    belong to an element's index."""
    return [n.strip() for n in re.split(r",(?![^\[]*\])", text) if n.strip()]


def plant_overrides(args) -> list:
    """The scenario keys of the plant flags ``--plant``, ``--map`` and ``--param``."""
    from ..scenario import parse_map, parse_override

    ov: list = []
    if args.plant:
        ov.append(("plant.fmu", str(args.plant)))
    if args.map is not None:
        ov.append(("plant.map", parse_map(args.map)))
    for item in args.param:
        name, value = parse_override(item)
        ov.append((f"plant.parameters.{name}", value))
    return ov


def _overrides(args) -> list:
    ov: list = list(args.sets) + plant_overrides(args)
    if args.ssp:
        ov.append(("plant.ssp", str(args.ssp)))
    if args.output_variables is not None:
        ov.append(("output.variables", split_names(args.output_variables)))
    # flags whose destination is a scenario key ("section.name")
    ov += [(key, value) for key, value in vars(args).items() if "." in key and value is not None]
    if args.model_plant:
        ov.append(("plant.kind", "model"))
    if args.isolate:
        ov.append(("plant.isolate", True))
    if args.no_adaptive:
        ov.append(("tracker.adaptive", False))
    if args.eigenvalues:
        ov.append(("horizon.eigenvalues", True))
    if args.no_plots:
        ov.append(("output.plots", False))
    if args.progress:
        ov.append(("output.progress", "on"))
    if args.no_progress or args.quiet:
        ov.append(("output.progress", "off"))
    return ov


#: The point of :data:`cosim.errors.SIGNAL_AT` while the figures are drawn.
FIGURES_POINT = "run:figures"


def cmd_run(args) -> int:
    from ..master import run
    from ..scenario import load_scenario
    from ..summary import format_summary

    overrides = _overrides(args)
    scenario = _with_identified_plant(load_scenario(args.config, overrides), args, overrides)
    out = Path(scenario.output.dir)
    figures = None
    if scenario.output.plots:
        from ..plots import FigureProcess

        figures = FigureProcess.start()  # imports matplotlib while the run runs
    try:
        result = run(scenario, out_dir=out, force=args.force)
    except BaseException:
        if figures is not None:
            figures.close(kill=True)
        raise
    for note in result.warnings:
        print(f"fpt-cosim: warning: {note}", file=sys.stderr)
    if not args.quiet:
        print(format_summary(result))
    if result.ok and scenario.output.plots:
        return _figures(result, out, figures, args.quiet)
    if figures is not None:
        figures.close()
    if not result.ok:
        where = "" if result.out_dir is None and not (out / "run.json").is_file() else \
            f"; {'the partial run' if result.out_dir is not None else 'what could be written'} " \
            f"is in {out}"
        print(f"fpt-cosim: error: {result.message} (status {result.status}{where})",
              file=sys.stderr)
    return result.exit_code


def _with_identified_plant(scenario, args, overrides: list):
    """The scenario of a run whose controller has no model of its plant FMU
    (``plant.fmu`` driven by the paper's van der Pol set,
    :func:`cosim.master.unidentified_plant`): the scenario ``identify`` writes
    for that FMU (:func:`cosim.identify.identified`, cached), without its
    output folder, and the user's own settings on top (the entries of
    ``--config``, then ``--set`` and the flags); the one line saying so goes to
    stderr. Any other scenario as it is."""
    import math

    from ..errors import UserError
    from ..master import make_plant, paper_model_on_user_fmu, unidentified_plant

    p, lim = scenario.plant, scenario.limits
    if p.ssp or not paper_model_on_user_fmu(scenario):
        return scenario         # a model named, or an SSP's plant: no FMU made here
    try:
        plant = make_plant(scenario)
    except UserError:       # a plant the run cannot make: the run reports it
        return scenario
    try:
        plant.reset(scenario.timing.t0)
        info = dict(plant.fmu_info)
    except UserError:       # nor one that fails to initialise (FMUError): its run folder says so
        return scenario
    finally:
        plant.close()
    if not unidentified_plant(scenario, info):
        return scenario
    from ..identify import identified
    from ..scenario import PAPER_SCENARIO, apply_overrides, load_scenario

    given = math.isfinite(lim.u_min) and math.isfinite(lim.u_max)
    found = identified(p.fmu, p.map, parameters=p.parameters,
                       u_range=(lim.u_min, lim.u_max) if given else None, interface=p.interface,
                       dt=scenario.timing.dt, isolate=p.isolate)
    base = load_scenario(found.scenario, {"output.dir": PAPER_SCENARIO.output.dir})
    if not args.quiet:
        print(f"fpt-cosim: {_identified_line(found, Path(p.fmu).name)}", file=sys.stderr)
    return apply_overrides(base, _user_settings(args.config, overrides))


def _identified_line(found, name: str) -> str:
    """The one line saying where the run's model of the FMU ``name`` came from."""
    how = (f"using the model of {name} identified before" if found.cached else
           f"identified a model of {name} for this run in {found.wall_time:.1f} s")
    lo, hi = found.u_range
    note = f"; {found.note}" if found.note else ""
    return (f"{how} (force range [{lo:g}, {hi:g}]{note}): its scenario {found.scenario} is the "
            "base, your settings on top")


def _user_settings(config, overrides: list) -> list:
    """The settings the user gave: the entries of the scenario file ``config``
    (its relative paths made absolute against its folder) and ``overrides``, as
    ``(key, value)``; ``models.approx`` left out (the identified model replaces
    the paper's)."""
    from ..errors import read_toml
    from ..scenario import parse_override, resolve_paths

    items: list = []
    if config:
        data = read_toml(config, "scenario file")
        resolve_paths(data, Path(config).parent)
        items += [(f"{section}.{key}", value) for section, table in data.items()
                  if isinstance(table, dict) for key, value in table.items()]
    items += [parse_override(o) if isinstance(o, str) else tuple(o) for o in overrides]
    return [(k, v) for k, v in items if k != "models.approx" and not k.startswith("models.approx.")]


def _figures(result, out: Path, figures, quiet: bool) -> int:
    """Draw the figures of the run just written; a signal stops the drawing
    (its processes killed), the run folder staying complete."""
    import os

    from ..errors import checkpoint, how, interruptions
    from ..plots import FIGURES, plot_run

    ints = interruptions()
    try:
        with ints.entered("figures"):
            checkpoint(FIGURES_POINT)
            # drawn from the run in memory (no reading back of what was just written),
            # or, for a long run, from the folder (its columns memory-mapped there)
            jobs = min(2, os.cpu_count() or 1)
            data = _run_data(result, out)
            figs = figures.draw(data, out, jobs=jobs) if figures else plot_run(data, out,
                                                                               jobs=jobs)
    except KeyboardInterrupt as exc:
        with ints.stopping():
            if figures is not None:
                figures.close(kill=True)
            drawn = sum((out / name).is_file() for name in FIGURES)
        print(f"fpt-cosim: error: interrupted ({how(exc)}) while the figures were drawn: the "
              f"run folder {out} is complete (status {result.status}), {drawn} of "
              f"{len(FIGURES)} figures were drawn ('fpt-cosim plot {out}' draws them)",
              file=sys.stderr)
        return 128 + getattr(exc, "signum", 2)
    if not quiet:
        print(f"figures             {len(figs)} PNG files in {out}")
    return result.exit_code


def _run_data(result, out: Path):
    """The run folder ``out`` just written for ``result``, as :func:`cosim.results.load_run`
    would read it back (the fields the figures use): the result's own arrays, or
    for a long run the folder itself (read there, memory-mapped)."""
    from ..results import RunData, STEP_ROWS
    from ..scenario import scenario_to_dict
    from ..signals import plant_units

    if result.summary.get("n_steps", 0) > STEP_ROWS:
        return str(out)
    meta = {"scenario": scenario_to_dict(result.scenario), "status": result.status,
            "message": result.message, "summary": result.summary, "fmu": result.fmu,
            "units": plant_units(result.fmu.get("units"))}
    return RunData(out, result.steps, result.horizons, result.detail, meta)
