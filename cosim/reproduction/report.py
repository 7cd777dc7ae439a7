"""The reproduction report: ``report.md`` and a self-contained ``report.html``.

Everything in the report is read back from the folder ``reproduce`` wrote: the
run folders of the cases (through :mod:`cosim.reproduction.claims`), ``reproduce.json`` (which
folder is which case, the settings it used, whether it was a quick run, how long
each part took) and the small CSV tables it measured (``g_study.csv``,
``verification.csv``).  The report is built as a list of blocks rendered twice,
once as Markdown and once as HTML with the figures embedded as base64 data.
"""

from __future__ import annotations

import base64
import csv
import hashlib
import html
import json
import math
import re
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..metrics import UNITS, closed_loop_cost, comparison_metrics
from . import claims as _claims
from .driver import MANIFEST
from .exact import read_comparison
from .runs import RunView, open_run, paper_weights

__all__ = ["MANIFEST", "CLAIMS_FILE", "REPORT_MD", "REPORT_HTML", "FILES", "write_report", "fmt"]

#: The report, as Markdown and as self-contained HTML.
REPORT_MD = "report.md"
REPORT_HTML = "report.html"
#: The verdicts, as data: {"paper": [...], "wellposed": [...]}, one entry per claim
#: with its id, statement, criterion, measured values, checks and verdict.
CLAIMS_FILE = "claims.json"
#: Every file :func:`write_report` writes.
FILES = (REPORT_MD, REPORT_HTML, CLAIMS_FILE)


# ------------------------------------------------------------------------ blocks
@dataclass(frozen=True)
class Heading:
    text: str
    level: int = 2

    @property
    def anchor(self) -> str:
        """The id of the heading in the HTML (and its link target in both)."""
        return "".join(c if c.isalnum() else "-" for c in self.text.lower()).strip("-")


@dataclass(frozen=True)
class Contents:
    """Links to the level-2 headings of the report."""


@dataclass(frozen=True)
class Para:
    text: str


@dataclass(frozen=True)
class Bullets:
    items: Sequence[str]


@dataclass(frozen=True)
class Table:
    header: Sequence[str]
    rows: Sequence[Sequence[str]]


@dataclass(frozen=True)
class Image:
    path: Path          # relative to the report folder
    caption: str


@dataclass(frozen=True)
class Code:
    text: str


def fmt(v, digits: int = 4) -> str:
    """A number as the report prints it (4 significant digits)."""
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if math.isnan(v):
            return "n/a"
        if math.isinf(v):
            return "inf" if v > 0 else "-inf"
        if v == 0.0:
            return "0"
        if 1e-3 <= abs(v) < 1e5:
            return f"{v:.{digits}g}"
        return f"{v:.{digits - 1}e}"
    return str(v)


def _md(blocks: Iterable, title: str) -> str:
    blocks = list(blocks)
    out = [f"# {title}", ""]
    for b in blocks:
        if isinstance(b, Contents):
            out += [f"- [{h.text}](#{h.anchor})" for h in blocks
                    if isinstance(h, Heading) and h.level == 2] + [""]
        elif isinstance(b, Heading):
            out += ["#" * b.level + " " + b.text, ""]
        elif isinstance(b, Para):
            out += [b.text, ""]
        elif isinstance(b, Bullets):
            out += [f"- {item}" for item in b.items] + [""]
        elif isinstance(b, Table):
            out.append("| " + " | ".join(str(h).replace("|", "\\|") for h in b.header) + " |")
            out.append("|" + "---|" * len(b.header))
            for r in b.rows:
                out.append("| " + " | ".join(str(c).replace("|", "\\|") for c in r) + " |")
            out.append("")
        elif isinstance(b, Image):
            out += [f"![{b.caption}]({b.path.as_posix()})", "", f"*{b.caption}*", ""]
        elif isinstance(b, Code):
            out += ["```", b.text, "```", ""]
    return "\n".join(out)


_CSS = """body{font-family:sans-serif;max-width:1100px;margin:2em auto;line-height:1.4}
table{border-collapse:collapse;margin:1em 0;font-size:90%}
td,th{border:1px solid #bbb;padding:3px 6px;vertical-align:top}th{background:#eee}
img{max-width:100%}figure{margin:1em 0}figcaption{font-style:italic}
pre{background:#f6f6f6;padding:1em;overflow:auto;font-size:85%}
.holds{background:#d8f5d0}.partly{background:#fff2c0}.doesnothold{background:#f9d0d0}"""


def _inline(text: str) -> str:
    """Markdown-ish inline text to HTML: escape, then `code` and **bold**."""
    t = html.escape(text)
    parts = t.split("`")
    t = "".join(f"<code>{p}</code>" if i % 2 else p for i, p in enumerate(parts))
    parts = t.split("**")
    t = "".join(f"<b>{p}</b>" if i % 2 else p for i, p in enumerate(parts))
    return re.sub(r"\[([^\]]+)\]\((#[A-Za-z0-9_-]+)\)", r"<a href='\2'>\1</a>", t)


def _html(blocks: Iterable, title: str, root: Path) -> str:
    blocks = list(blocks)
    out = ["<!DOCTYPE html>", "<html lang='en'><head><meta charset='utf-8'>",
           "<link rel='icon' href='data:,'>",
           f"<title>{html.escape(title)}</title><style>{_CSS}</style></head><body>",
           f"<h1>{html.escape(title)}</h1>"]
    for b in blocks:
        if isinstance(b, Contents):
            out.append("<nav><ul>" + "".join(
                f"<li><a href='#{h.anchor}'>{_inline(h.text)}</a></li>" for h in blocks
                if isinstance(h, Heading) and h.level == 2) + "</ul></nav>")
        elif isinstance(b, Heading):
            out.append(f"<h{b.level} id='{b.anchor}'>{_inline(b.text)}</h{b.level}>")
        elif isinstance(b, Para):
            out.append(f"<p>{_inline(b.text)}</p>")
        elif isinstance(b, Bullets):
            out.append("<ul>" + "".join(f"<li>{_inline(i)}</li>" for i in b.items) + "</ul>")
        elif isinstance(b, Table):
            out.append("<table><tr>" + "".join(f"<th>{_inline(h)}</th>" for h in b.header)
                       + "</tr>")
            for r in b.rows:
                cells = []
                for c in r:
                    cls = {_claims.HOLDS: "holds", _claims.PARTLY: "partly",
                           _claims.DOES_NOT_HOLD: "doesnothold"}.get(str(c), "")
                    attr = f" class='{cls}'" if cls else ""
                    cells.append(f"<td{attr}>{_inline(str(c))}</td>")
                out.append("<tr>" + "".join(cells) + "</tr>")
            out.append("</table>")
        elif isinstance(b, Image):
            data = base64.b64encode((root / b.path).read_bytes()).decode("ascii")
            out.append(f"<figure><img src='data:image/png;base64,{data}' "
                       f"alt='{html.escape(b.caption)}'><figcaption>{_inline(b.caption)}"
                       "</figcaption></figure>")
        elif isinstance(b, Code):
            out.append(f"<pre>{html.escape(b.text)}</pre>")
    out.append("</body></html>")
    return "\n".join(out)


# ------------------------------------------------------------------------ sections
def _read_table(path: Path) -> list[dict[str, str]]:
    if not path.is_file():
        return []
    with open(path, newline="") as fh:
        return list(csv.DictReader(fh))


#: The rows of the metrics table: a key of cosim.metrics.METRICS (its unit from
#: there) and how the report names it.
_METRIC_ROWS = [
    ("n_steps", "steps"),
    ("n_horizons", "horizons"),
    ("horizons_diverged", "horizons diverged"),
    ("grad_norm_first_h1", "||grad Psi|| iteration 0, first horizon"),
    ("grad_norm_last_h1", "||grad Psi|| end, first horizon"),
    ("grad_norm_first_median", "||grad Psi|| iteration 0, median over horizons"),
    ("grad_norm_last_median", "||grad Psi|| end, median over horizons"),
    ("residual_max", "max dynamics residual of the plans |c_j|"),
    ("eig_min_min", "min eigenvalue of J^T J"),
    ("eig_max_max", "max eigenvalue of J^T J"),
    ("max_plan_err", "max |x_opt - x^N|"),
    ("rms_plan_err", "RMS |x_opt - x^N|"),
    ("max_track_err", "max |x - x_opt|"),
    ("rms_track_err", "RMS |x - x_opt|"),
    ("max_nominal_err", "max |x - x^N|"),
    ("rms_nominal_err", "RMS |x - x^N|"),
    ("peak_force", "peak applied force |u|"),
    ("peak_planned_u", "peak planned |u|"),
    ("peak_lambda", "peak |lambda|"),
    ("solve_time_median", "horizon solve time, median"),
    ("solve_time_max", "horizon solve time, max"),
    ("controller_time_median", "controller time per step, median"),
    ("wall_time", "run wall time"),
]


def _metrics_table(views: Mapping[str, RunView], metrics: Mapping[str, Mapping],
                   labels: Mapping[str, str]) -> Table:
    header = ["metric", "unit"] + [labels[k] for k in metrics]
    rows = [["run status", ""] + [views[k].status for k in metrics]]
    rows += [[name, UNITS[key]] + [fmt(m.get(key)) for m in metrics.values()]
             for key, name in _METRIC_ROWS]
    return Table(header, rows)


#: How the claim table names the values a verdict was computed from.
_VALUE_LABELS = {
    "max_plan_err": "max |x_opt - x^N| [m]", "rms_plan_err": "RMS |x_opt - x^N| [m]",
    "max_nominal_err": "max |x - x^N| [m]", "rms_nominal_err": "RMS |x - x^N| [m]",
    "max_track_err": "max |x - x_opt| [m]", "rms_track_err": "RMS |x - x_opt| [m]",
    "grad_norm_first_h1": "||grad Psi||_0, 1st horizon",
    "grad_norm_last_h1": "||grad Psi||_end, 1st horizon",
    "grad_norm_first_median": "||grad Psi||_0, median",
    "grad_norm_last_median": "||grad Psi||_end, median",
    "grad_first_max": "||grad Psi||_0, largest", "grad_ratio_median": "median end/start",
    "grad_reduction_median": "median start/end", "horizons_diverged": "diverged horizons",
    "share_over_A_x": "share of steps >= A_x", "A_x": "A_x [m]",
    "rms_xdd_des": "RMS xdd_des", "rms_xdd_minus_des": "RMS(xdd - xdd_des)",
    "rms_r_minus_des": "RMS(r - xdd_des)", "max_track_err_after_on": "max |x - x_opt| after t_on [m]",
    "rms_track_err_second_half": "RMS |x - x_opt|, 2nd half [m]", "t_last": "last step [s]",
    "run_status": "run failed (1 = yes)", "rms_track_err_adaptive_on": "RMS |x - x_opt| with adaptivity [m]",
    "eig_min_min": "min eig(J^T J)", "eig_min_median": "median min eig", "eig_max_max": "max eig(J^T J)",
    "eig_rel_median": "median eig_min/eig_max", "stagnation_progress": "iterations*|A_opt|/2*eig_min",
    "roughness_lambda_plan": "roughness of planned lambda", "roughness_u_plan": "roughness of planned u",
    "peak_lambda": "peak |lambda|", "peak_planned_u": "peak planned |u| [N]",
    "roughness_force": "roughness of applied force", "peak_force": "peak applied force [N]",
    "rms_force": "RMS applied force [N]", "A_u": "A_u [N]",
    "peak_required_force": "peak force the nominal needs [N]",
    "rms_required_force": "RMS force the nominal needs [N]",
    "overload_ratio": "peak |u| / max(A_u, peak force needed)",
    "rms_force_ratio": "RMS |u| / max(A_u, RMS force needed), context",
    "residual_max": "max |c_j| of the plans [m]", "optimality_gap": "cost gap to the exact optimum",
    "optimality_gap_propagated": "cost gap of the propagated controls",
    "plan_distance_median": "median max |x_plan - x_exact| [m]",
    "plan_distance_max": "max |x_plan - x_exact| [m]",
    "residual_exact_max": "max |c_j| of the exact plans [m]",
    "grad_plan_median": "median ||grad Psi|| of the plans",
    "grad_exact_median": "median ||grad Psi|| of the exact plans",
    "horizons_compared": "horizons compared", "grad_contrast": "ratio -1e-5 / -1e-2",
}


def _value_label(key: str) -> str:
    base, sep, case = key.partition(" [")
    return _VALUE_LABELS.get(base, base) + (f" [{case}" if sep else "")


def _as_wellposed(text: str) -> str:
    """Case keys in a verdict's text named as the well-posed runs judged under them."""
    return (text.replace(f"[{_claims.CASE_FAST}]", "[well-posed]")
            .replace(f"{_claims.CASE_FAST}: ", "well-posed: ")
            .replace(f"[{_claims.CASE_OFF}]", "[well-posed, adaptivity off]"))


def _verdict_rows(verdicts: Sequence[_claims.Verdict]) -> list[list[str]]:
    by_id = {c.id: c for c in _claims.CLAIMS}
    rows = []
    for v in verdicts:
        c = by_id[v.claim_id]
        measured = "; ".join(f"{_value_label(k)} = {fmt(val)}" for k, val in v.values.items())
        if v.note:
            measured += f" ({v.note})"
        checks = "; ".join(f"{k}: {'yes' if ok else 'no'}" for k, ok in v.checks.items())
        rows.append([f"{c.id} ({c.figures})", c.statement, c.criterion_text(), measured, checks,
                     v.verdict])
    return rows


#: What each of a run's figures shows (the caption after the case's label).
_CAPTIONS = {
    "fig2_trajectories": "nominal x^N, optimised x_opt and realised x positions over time "
                         "(top), and the errors x_opt - x^N and x - x_opt (bottom)",
    "fig3_grad_norm": "||grad Psi|| at the start and the end of every horizon, and its "
                      "history over the iterations of the first and of a median horizon",
    "fig4_realised_vs_optimised": "realised against optimised position and their difference "
                                  "(the picture of the paper's Fig. 4)",
    "fig5_accelerations": "desired, realised and deformed second derivatives (xdd_des, xdd, r)",
    "fig6_eigenvalues": "smallest and largest eigenvalue of J^T J per horizon, over its "
                        "iterations",
    "fig7_multipliers_controls": "planned Lagrange multipliers and controls of the executed "
                                 "plan steps, and the force applied to the plant",
}


def _figures(run_dir: Path, root: Path, label: str, draw: bool) -> list:
    """The run's Figs 2-7 (PNG from cosim.plots) in run_dir/figures, drawn anew
    when ``draw`` (else the ones drawn before, if any), each with a caption that
    says what it shows. A run that recorded no eigenvalues has no Fig. 6: the
    report says so instead of showing an empty panel."""
    from .. import plots

    figdir = run_dir / "figures"
    if draw or not figdir.is_dir():
        paths = list(plots.plot_run(run_dir, figdir))
    else:
        paths = [figdir / name for name in plots.FIGURES if (figdir / name).is_file()]
    view = open_run(run_dir)
    has_eig = bool(view.setting("horizon.eigenvalues"))
    out = []
    for p in paths:
        p = Path(p)
        if p.suffix.lower() != ".png":
            continue
        if p.stem == "fig6_eigenvalues" and not has_eig:
            out.append(Para(f"*{label}*: Fig. 6 (eigenvalues of J^T J) is not shown: this case "
                            "ran without `horizon.eigenvalues`, which costs an eigen-decomposition "
                            "per iteration; the A_opt = -1e-2 case records them."))
            continue
        out.append(Image(p.resolve().relative_to(root.resolve()),
                         f"{label}: {_CAPTIONS.get(p.stem, p.stem)}."))
    return out


def _fmu_rows(view: RunView) -> list[list[str]]:
    """Provenance of the plant FMU: path, FMI version, interface, GUID, sha256."""
    fmu = view.meta.get("fmu", {}) or {}
    path = fmu.get("path") or ""
    digest = "-"
    if path and Path(path).is_file():
        digest = hashlib.sha256(Path(path).read_bytes()).hexdigest()
    return [["plant FMU", f"`{path}`" if path else "-"],
            ["FMI version, interface", f"{fmu.get('fmi_version', '-')}, "
                                       f"{fmu.get('interface', '-')}"],
            ["model name", str(fmu.get("model_name", "-"))],
            ["GUID / instantiation token", str(fmu.get("guid", "-"))],
            ["sha256 of the FMU file", digest]]


def _scenario_rows(view: RunView) -> list[list[str]]:
    keys = ["plant.fmu", "plant.fmi_version", "models.plant", "models.approx",
            "models.generator", "nominal.force", "timing.dt", "timing.t_end", "horizon.solver",
            "horizon.G", "horizon.replan_every", "horizon.start", "fpt.a_opt",
            "fpt.iterations", "horizon.a_x", "horizon.alpha_x", "horizon.a_u",
            "horizon.alpha_u", "horizon.b_u", "tracker.adaptive", "tracker.lambda_",
            "tracker.a_dc", "tracker.t_on"]
    values = {k: view.setting(k) for k in keys}
    if not values["plant.fmu"]:
        path = (view.meta.get("fmu", {}) or {}).get("path")
        values["plant.fmu"] = f"built-in: {path}" if path else "built-in"
    return [[k, json.dumps(v) if isinstance(v, (dict, list)) else fmt(v)]
            for k, v in values.items()]


def _verdict_data(verdicts: Sequence[_claims.Verdict]) -> list[dict]:
    by_id = {c.id: c for c in _claims.CLAIMS}
    return [{"id": v.claim_id, "figures": by_id[v.claim_id].figures,
             "statement": by_id[v.claim_id].statement,
             "criterion": by_id[v.claim_id].criterion_text(),
             "values": {k: (val if isinstance(val, (int, float)) and math.isfinite(val)
                            else str(val)) for k, val in v.values.items()},
             "checks": dict(v.checks), "verdict": v.verdict, "note": v.note}
            for v in verdicts]


def write_report(out_dir: str | Path, draw_figures: bool = True) -> tuple[Path, Path]:
    """Write ``report.md``, ``report.html`` and ``claims.json`` into ``out_dir``
    from what is there (``draw_figures=False`` reuses the figures a previous call
    drew)."""
    root = Path(out_dir)
    man = json.loads((root / MANIFEST).read_text())
    cases: dict[str, dict] = man["cases"]            # key -> {"dir", "label", ...}
    views = {k: open_run(root / c["dir"]) for k, c in cases.items()}
    labels = {k: c["label"] for k, c in cases.items()}
    metrics = {k: v.metrics for k, v in views.items()}
    verdicts, wp_verdicts = _judge(root, man, views)
    first = views.get(_claims.CASE_FAST) or next(iter(views.values()))

    blocks: list = []
    if man.get("quick"):
        blocks.append(Para("**QUICK RUN**: every case was shortened (" + man.get("quick_note", "")
                           + "); the numbers below are not the full reproduction."))
    blocks.append(Para(
        "Reproduction of H. Khan, J.K. Tar, I.J. Rudas, Gy. Eigner, \"Adaptive Model Predictive "
        "Control Based on Fixed Point Iteration\" against the van der Pol plant FMU. Every "
        "number is computed from the run folders beside this report; every verdict is computed "
        "by `cosim.reproduction.claims` from those numbers against the stated criterion "
        f"(also as data in `{CLAIMS_FILE}`)."))
    blocks += [Heading("Conclusion")] + _conclusion(root, man, views, metrics, verdicts, wp_verdicts)
    blocks.append(Contents())
    blocks += _claims_sections(verdicts, wp_verdicts)
    blocks += _exact_section(root, man, views, draw_figures)
    blocks += _cost_section(root, man, views, metrics, labels)
    blocks += _timing_section(views, metrics, labels)
    blocks += _scenario_sections(root, cases, first)
    blocks += [Heading("Metrics per case"), _metrics_table(views, metrics, labels)]
    blocks += _figure_sections(root, cases, draw_figures)
    blocks += _wellposed_section(root, man, views, metrics)
    blocks += _tradeoff_section(root, man)
    blocks += _robustness_section(root, man, draw_figures)
    blocks += _sensitivity_section(root, man)
    blocks += _provenance_section(man, first)

    title = "fpt-cosim reproduction report" + (" (quick run)" if man.get("quick") else "")
    md, htm = root / REPORT_MD, root / REPORT_HTML
    md.write_text(_md(blocks, title))
    htm.write_text(_html(blocks, title, root))
    return md, htm


def _judge(root: Path, man: Mapping, views: Mapping[str, RunView]):
    """The verdicts on the paper's runs and on the well-posed variant, also
    written as claims.json."""
    verdicts = _claims.judge_all({k: views[k] for k in views
                                  if k in (_claims.CASE_SLOW, _claims.CASE_FAST,
                                           _claims.CASE_OFF)})
    wp_runs = _claims.wellposed_runs(views)
    wp_verdicts = _claims.judge_all(wp_runs, claims=[
        c for c in _claims.CLAIMS if c.id in _claims.WELLPOSED_CLAIMS]) if wp_runs else []
    (root / CLAIMS_FILE).write_text(json.dumps(
        {"quick": bool(man.get("quick")), "paper": _verdict_data(verdicts),
         "wellposed": _verdict_data(wp_verdicts)}, indent=2))
    return verdicts, wp_verdicts


def _claims_sections(verdicts, wp_verdicts) -> list:
    blocks = [Heading("The paper's claims"),
              Para("Each verdict is computed by `cosim.reproduction.claims` against the "
                   "criterion shown, whose thresholds are those of `claims.THRESHOLDS`; the "
                   "headline claims come first. A claim whose run did not complete (status "
                   "other than ok) is at most `partly`, except the claim about adaptivity "
                   "off, whose point is that tracking fails."),
              Table(["claim", "paper's statement", "criterion", "measured", "checks", "verdict"],
                    _verdict_rows(verdicts))]
    if wp_verdicts:
        paper_v = {v.claim_id: v.verdict for v in verdicts}
        blocks += [Heading("The claims judged on the well-posed variant"),
                   Para("The same criteria on the well-posed variant (exact plans re-planned "
                        "from the measured state, below), its run without adaptivity in place "
                        "of Fig. 4's: adaptivity and overloads judged where the plans obey the "
                        "dynamics, beside the verdict on the paper's run."),
                   Table(["claim", "criterion", "measured (well-posed)", "checks (well-posed)",
                          "verdict, paper's run", "verdict, well-posed"],
                         [[r[0], r[2], _as_wellposed(r[3]), _as_wellposed(r[4]),
                           paper_v.get(v.claim_id, "-"), r[5]]
                          for r, v in zip(_verdict_rows(wp_verdicts), wp_verdicts)])]
    return blocks


def _scenario_sections(root: Path, cases: Mapping[str, Mapping], first: RunView) -> list:
    blocks = [Heading("Scenario"),
              Para("Settings of the A_opt = -1e-2 case (the other cases differ only as listed "
                   "under *Cases*)."),
              Table(["setting", "value"], _scenario_rows(first)),
              Heading("Cases"),
              Table(["case", "folder", "differs from the paper's scenario by"],
                    [[c["label"], c["dir"], ", ".join(f"{k}={v}" for k, v in
                                                      c.get("overrides", {}).items()) or "-"]
                     for c in cases.values()])]
    probe = _read_table(root / "grad_probe.csv")
    if probe:
        blocks += [Heading("Probe: one horizon started off the nominal", 3),
                   Para("Fig. 3's \"from 15 to 0.13\" is a statement about the iteration "
                        "within horizons. In the closed loop the warm start leaves each "
                        "horizon close to its predecessor's solution, so there is little to "
                        "reduce. This probe cold-starts a single horizon (at t = 0.4 s) with "
                        "x_1, x_2 an offset below the nominal and runs the same 100 "
                        "iterations: how far ||grad Psi|| falls from a given start, whether "
                        "the iteration diverges, and how far the result is from obeying the "
                        "dynamics (max |c_j|)."),
                   Table(list(probe[0].keys()), [[_num(r[k]) for k in r] for r in probe])]
    return blocks


def _figure_sections(root: Path, cases: Mapping[str, Mapping], draw: bool) -> list:
    blocks = [Heading("Figures of each case"),
              Para("Figs. 2-7 of the paper's three cases and of the well-posed variant; the "
                   "other runs' folders hold the same data (`fpt-cosim plot FOLDER` draws "
                   "them).")]
    for c in cases.values():
        if c.get("role") not in ("paper", "wellposed"):
            continue
        blocks.append(Heading(f"Figures: {c['label']}", 3))
        blocks += _figures(root / c["dir"], root, c["label"], draw)
    return blocks


def _provenance_section(man: Mapping, first: RunView) -> list:
    versions = first.meta.get("versions", {}) or {}
    names = {k: c["label"] for k, c in man["cases"].items()}
    names.update({s["name"]: f"stage: {s['label']}" for s in man.get("stages", [])})
    names["total_runs"] = "total, up to the report"
    return [Heading("Provenance and run times"),
            Table(["item", "value"], _fmu_rows(first)),
            Table(["package", "version"], [[k, str(v)] for k, v in versions.items()]),
            Table(["stage or run", "wall time [s]"],
                  [[names.get(k, k), fmt(v)] for k, v in man.get("times", {}).items()]),
            Para("Run wall times are measured in the worker process that ran them "
                 f"({man.get('jobs', 1)} in parallel); the total is the `reproduce` call on "
                 f"{man.get('machine', 'this machine')} up to this report (the report's "
                 f"own time and the grand total are in `{MANIFEST}`).")]


def _wellposed_section(root: Path, man: Mapping, views, metrics) -> list:
    key = man.get("wellposed")
    if not key or key not in views:
        return []
    wp = man["cases"][key]
    m = metrics[key]
    v = views[key]
    out = [Heading("Well-posed variant"),
           Para("The same cost terms and presets, solved exactly: the Newton horizon solver "
                f"(`horizon.solver = {v.setting('horizon.solver')}`), a long horizon of "
                f"G = {fmt(v.setting('horizon.G'))} grid points re-planned every "
                f"{fmt(v.setting('horizon.replan_every'))} steps from the plant's measured state "
                f"(`horizon.start = {v.setting('horizon.start')}`)."),
           Table(["question", "measured"], [
               ["does the plan obey the dynamics? max |c_j| over all plans",
                fmt(m["residual_max"]) + " m"],
               ["how close is the plan to the nominal? max / RMS |x_opt - x^N|",
                f"{fmt(m['max_plan_err'])} / {fmt(m['rms_plan_err'])} m"],
               ["how close is the plant to the nominal? max / RMS |x - x^N|",
                f"{fmt(m['max_nominal_err'])} / {fmt(m['rms_nominal_err'])} m"],
               ["how close is the plant to the plan? max / RMS |x - x_opt|",
                f"{fmt(m['max_track_err'])} / {fmt(m['rms_track_err'])} m"],
               ["largest force applied", fmt(m["peak_force"]) + " N"],
               ["largest planned force", fmt(m["peak_planned_u"]) + " N"],
               ["||grad Psi|| end, median over horizons", fmt(m["grad_norm_last_median"])],
               ["horizon solve time, median / max",
                f"{fmt(m['solve_time_median'])} / {fmt(m['solve_time_max'])} s"],
               ["horizon statuses", _status_counts(m)],
               ["largest final ||grad Psi|| of any horizon", fmt(m["grad_last_max"])],
           ])]
    paper = metrics.get(_claims.CASE_FAST)
    if paper is not None:
        a_u = v.setting("horizon.a_u")
        out.append(Para(
            f"For comparison, the paper's controller (A_opt = -1e-2) keeps the plant at RMS "
            f"|x - x^N| = {fmt(paper['rms_nominal_err'])} m but applies up to "
            f"{fmt(paper['peak_force'])} N ({fmt(paper['peak_force'] / a_u)} A_u) while its "
            f"plans violate the dynamics by up to {fmt(paper['residual_max'])} m per step "
            f"(an acceleration error of {fmt(paper['residual_max'] / float(v.setting('timing.dt')) ** 2)} "
            f"m/s^2); the well-posed plans obey the dynamics and need at most "
            f"{fmt(m['peak_force'])} N ({fmt(m['peak_force'] / a_u)} A_u), at RMS "
            f"|x - x^N| = {fmt(m['rms_nominal_err'])} m: with A_u = {fmt(a_u)} N the cost "
            "weights, not the solver, bound how close a feasible plan can follow the nominal "
            "(see the trade-off study)."))
    if m["horizons_converged"] != m["n_horizons"]:
        out.append(Para("A horizon status other than `converged` means that Newton stopped "
                        "without reaching its tolerance (`singular`: no Newton or regularised "
                        "step reduced ||grad Psi|| further); the largest final ||grad Psi|| "
                        "above and the independent NLP check below show how far from optimal "
                        "those plans are."))
    g_rows = _read_table(root / "g_study.csv")
    if g_rows:
        out += [Heading("Choice of G", 3),
                Para(wp.get("g_reason", "")),
                Table(list(g_rows[0].keys()), [[_num(r[k]) for k in r] for r in g_rows])]
    ver = _read_table(root / "verification.csv")
    if ver:
        out += [Heading("Check against an independent NLP solver", 3),
                Para("Sampled horizons of the well-posed run, re-solved from their recorded "
                     "initial conditions by an independent NLP solver (`cosim.reproduction.nlp_check`: "
                     "the cost minimised subject to the dynamics equalities, scipy's "
                     "trust-constr, its own formulas for the model and its derivatives) and "
                     "compared with the recorded Newton plan (dx, du: largest differences of "
                     "positions and controls; cost_rel_diff > 0 would mean Newton's plan "
                     "costs more)."),
                Table(list(ver[0].keys()), [[_num(r[k]) for k in r] for r in ver])]
    return out


def _status_counts(m: Mapping) -> str:
    """The horizons per status word, from the metrics' counts."""
    counts = {k.removeprefix("horizons_"): n for k, n in m.items() if k.startswith("horizons_")}
    return ", ".join(f"{k} {n}" for k, n in sorted(counts.items()) if n) or "-"


def _num(s: str) -> str:
    try:
        return fmt(float(s))
    except (TypeError, ValueError):
        return str(s)


def _tradeoff_section(root: Path, man: Mapping) -> list:
    study = man.get("tradeoff") or []
    if not study:
        return []
    rows, series = [], {}
    for entry in study:
        view = open_run(root / entry["dir"])
        m = view.metrics
        a_u, a_x = view.setting("horizon.a_u"), view.setting("horizon.a_x")
        rows.append([fmt(a_u), fmt(a_x), fmt(m["rms_nominal_err"]), fmt(m["max_nominal_err"]),
                     fmt(m["rms_plan_err"]), fmt(m["peak_force"]), fmt(m["peak_planned_u"]),
                     fmt(m["residual_max"]), view.status, entry["dir"]])
        series.setdefault(f"A_x = {fmt(a_x)} m", []).append(
            (m["peak_force"], m["rms_nominal_err"], f"A_u={fmt(a_u)}"))
    ref_key = man.get("tradeoff_reference")
    reference = []
    if ref_key and ref_key in man.get("cases", {}):
        ref = man["cases"][ref_key]
        view = open_run(root / ref["dir"])
        m = view.metrics
        rows.append([fmt(view.setting("horizon.a_u")), fmt(view.setting("horizon.a_x")),
                     fmt(m["rms_nominal_err"]), fmt(m["max_nominal_err"]), fmt(m["rms_plan_err"]),
                     fmt(m["peak_force"]), fmt(m["peak_planned_u"]), fmt(m["residual_max"]),
                     view.status + f" ({ref['label']}, for reference)", ref["dir"]])
        reference.append((m["peak_force"], m["rms_nominal_err"],
                          f"the paper's operating point ({ref['label']})"))
    from ..plots import plot_tradeoff

    plot_tradeoff(series, root / "tradeoff.png", "peak applied force |u| [N]",
                  "RMS |x - x^N| [m]", "Well-posed variant: tracking error against peak force",
                  reference=reference, logx=True, logy=True)
    return [Heading("Trade-off study"),
            Para("The well-posed variant over a grid of the control-force tolerance A_u and the "
                 "tracking tolerance A_x (all else as above): how close the plant follows the "
                 "nominal against the largest force it needs. This is the paper's \"evade "
                 "dynamical overloads\" motivation in numbers."),
            Table(["A_u [N]", "A_x [m]", "RMS |x - x^N| [m]", "max |x - x^N| [m]",
                   "RMS |x_opt - x^N| [m]", "peak force [N]", "peak planned u [N]",
                   "max |c_j| [m]", "status", "folder"], rows),
            Image(Path("tradeoff.png"), "Tracking error against peak force: the well-posed "
                  "variant, one line per A_x through the A_u values, and the paper's operating "
                  "point (star); both axes logarithmic")]


_SENS_CLAIMS = ("fig3_tracking", "fig3_grad", "adaptive_on", "fluctuations")


def _sensitivity_section(root: Path, man: Mapping) -> list:
    entries = man.get("sensitivity") or []
    if not entries:
        return []
    rows = []
    for e in entries:
        view = open_run(root / e["dir"])
        m = view.metrics
        verdicts = {v.claim_id: v.verdict for v in _claims.judge_all({_claims.CASE_FAST: view})}
        rows.append([e["label"], ", ".join(f"{k}={v}" for k, v in e["overrides"].items()) or "-",
                     view.status, fmt(m["rms_nominal_err"]), fmt(m["max_plan_err"]),
                     fmt(m["residual_max"]), fmt(m["peak_force"]),
                     fmt(m["grad_norm_first_median"]) + " -> " + fmt(m["grad_norm_last_median"])]
                    + [verdicts[c] for c in _SENS_CLAIMS])
    return [Heading("Sensitivity to the reading choices"),
            Para("The A_opt = -1e-2 case with one setting changed at a time (two reading "
                 "choices docs/method.md fixes, and the paper's residual h = J^T grad Psi replaced "
                 "by grad Psi); the claims that read only this case are judged again on each "
                 "variant (adaptive_on then from this case alone)."),
            Table(["variant", "overrides", "status", "RMS |x - x^N| [m]",
                   "max |x_opt - x^N| [m]", "max |c_j| [m]", "peak force [N]",
                   "||grad Psi|| median start -> end"] + list(_SENS_CLAIMS), rows)]


# ------------------------------------------------------------------ new sections
def _v(verdicts: Sequence[_claims.Verdict], claim_id: str) -> _claims.Verdict | None:
    return next((v for v in verdicts if v.claim_id == claim_id), None)


def _pct(x: float) -> str:
    return fmt(100.0 * x, 3) + " %"


def _conclusion(root: Path, man: Mapping, views, metrics, verdicts, wp_verdicts) -> list:
    """Five to ten sentences a reader can quote, each built from measured values."""
    lines = []
    fast = metrics.get(_claims.CASE_FAST)
    if fast is None:
        return [Para("The A_opt = -1e-2 case is missing: no conclusion.")]
    view = views[_claims.CASE_FAST]
    a_u, a_x = float(view.setting("horizon.a_u")), float(view.setting("horizon.a_x"))
    dt = float(view.setting("timing.dt"))
    tr = _v(verdicts, "fig3_tracking")
    lines.append(f"On its own scenario (A_opt = -1e-2) the paper's controller keeps the plant "
                 f"within max |x - x^N| = {fmt(fast['max_nominal_err'])} m (RMS "
                 f"{fmt(fast['rms_nominal_err'])} m) of the nominal, against A_x = {fmt(a_x)} m: "
                 f"fig3_tracking: **{tr.verdict if tr else 'not judged'}**.")
    rn = _v(verdicts, "fpt_replaces_nlp")
    if rn is not None:
        gap = rn.values.get("optimality_gap", math.nan)
        lines.append(f"Its plans violate the model's dynamics by up to "
                     f"{fmt(fast['residual_max'])} m per step (an acceleration error of "
                     f"{fmt(fast['residual_max'] / dt ** 2)} m/s^2), and their cost is "
                     f"{_pct(gap) if math.isfinite(gap) else 'n/a'} away from the exact optimum "
                     "of the same horizons (fpt_replaces_nlp: "
                     f"**{rn.verdict}**).")
    ov = _v(verdicts, "evades_overloads")
    if ov is not None:
        lines.append(_overload_sentence(ov, a_u))
    off = _v(verdicts, "adaptive_off")
    if off is not None and _claims.CASE_OFF in metrics:
        lines.append(f"Without adaptivity the realised trajectory departs from the optimised one "
                     f"(max |x - x_opt| = {fmt(off.values['max_track_err'])} m, run status "
                     f"{views[_claims.CASE_OFF].status}; adaptive_off: **{off.verdict}**).")
    gc = _v(verdicts, "fig2_grad_contrast")
    if gc is not None and gc.verdict != _claims.NOT_JUDGED:
        lines.append("A_opt = -1e-5 leaves the median final ||grad Psi|| at "
                     f"{fmt(gc.values['grad_norm_last_median [aopt_1e-5]'])}, "
                     f"{fmt(gc.values['grad_contrast'])} times the "
                     f"{fmt(gc.values['grad_norm_last_median [aopt_1e-2]'])} of A_opt = -1e-2 "
                     f"(fig2_grad_contrast: **{gc.verdict}**); the paper's \"from about 15 to about "
                     f"0.13\" within a horizon: **{_v(verdicts, 'fig3_grad').verdict}**.")
    stable = (man.get("a_opt_search") or {}).get("stable")
    if stable is not None:
        tried = man["a_opt_search"]["values"]
        last = stable == max(tried, key=abs)
        lines.append(f"The largest A_opt whose closed loop still completes, found by running "
                     f"{', '.join(fmt(a) for a in tried)}, is {fmt(stable)}"
                     + (" (the largest tried)." if last else "."))
    wp = metrics.get(_claims.CASE_WELLPOSED)
    if wp is not None:
        wv = views[_claims.CASE_WELLPOSED]
        wp_on = _v(wp_verdicts, "adaptive_on")
        wp_ov = _v(wp_verdicts, "evades_overloads")
        lines.append(f"The well-posed variant's plans (Newton, G = "
                     f"{fmt(wv.setting('horizon.G'))}, re-planned from the measured state) obey "
                     "the dynamics to "
                     f"{fmt(wp['residual_max'])} m, apply at most {fmt(wp['peak_force'])} N "
                     f"({fmt(wp['peak_force'] / a_u)} A_u; evades_overloads: "
                     f"**{wp_ov.verdict if wp_ov else 'not judged'}**) and follow the nominal to "
                     f"RMS {fmt(wp['rms_nominal_err'])} m (adaptive_on there: **"
                     f"{wp_on.verdict if wp_on else 'not judged'}**).")
        best = _best_tradeoff(root, man)
        if best is not None:
            lines.append(f"Its tracking is bounded by the cost weights, not by the solver: with "
                         f"A_u = {fmt(best[0])} N and A_x = {fmt(best[1])} m it follows the "
                         f"nominal to RMS {fmt(best[2])} m with a peak force of {fmt(best[3])} N "
                         "(trade-off study).")
    w = paper_weights()
    if wp is not None:
        lines.append("Closed-loop cost with the paper's weights (the horizon cost summed along "
                     f"the realised trajectory): {fmt(closed_loop_cost(view.steps, w))} for the "
                     "paper's controller, "
                     f"{fmt(closed_loop_cost(views[_claims.CASE_WELLPOSED].steps, w))} for the "
                     "well-posed variant.")
    return [Bullets(lines)]


def _overload_sentence(ov: _claims.Verdict, a_u: float) -> str:
    """The conclusion on evades_overloads: the peak against what the nominal
    needs (what decides), the RMS as context."""
    k = _claims.THRESHOLDS.overload_factor
    return (f"The adaptive tracker makes the plant follow these plans with forces up to "
            f"{fmt(ov.values['peak_force'])} N ({fmt(ov.values['peak_force'] / a_u)} A_u), "
            f"{fmt(ov.values['overload_ratio'])} times the larger of A_u and the "
            f"{fmt(ov.values['peak_required_force'])} N the nominal needs at most, where the "
            f"criterion allows {fmt(k)} times: an overload is a peak event, so the peak decides "
            f"(evades_overloads: **{ov.verdict}**). As context, the RMS force is "
            f"{fmt(ov.values['rms_force'])} N against the {fmt(ov.values['rms_required_force'])} "
            "N RMS the nominal needs.")


def _best_tradeoff(root: Path, man: Mapping) -> tuple[float, float, float, float] | None:
    """(A_u, A_x, RMS |x - x^N|, peak force) of the trade-off run closest to the
    nominal among those that completed."""
    best = None
    for entry in man.get("tradeoff") or []:
        view = open_run(root / entry["dir"])
        m = view.metrics
        if view.status == "ok" and (best is None or m["rms_nominal_err"] < best[2]):
            best = (float(entry["a_u"]), float(entry["a_x"]), m["rms_nominal_err"],
                    m["peak_force"])
    return best


#: The cases the comparison with the exact solver is shown for, in order.
_EXACT_CASES = (_claims.CASE_SLOW, _claims.CASE_FAST, "aopt_stable", _claims.CASE_WELLPOSED)


def _exact_section(root: Path, man: Mapping, views, draw: bool) -> list:
    series, rows = {}, []
    for key in _EXACT_CASES:
        if key not in views:
            continue
        cmp = read_comparison(views[key].path)
        if cmp is None or not cmp["horizon"].size:
            continue
        label = man["cases"][key]["label"]
        series[label] = cmp
        c = comparison_metrics(cmp)
        rows.append([label, str(c["horizons_compared"]),
                     f"{fmt(c['grad_plan_median'])} / {fmt(c['grad_exact_median'])}",
                     f"{fmt(c['residual_plan_max'])} / {fmt(c['residual_exact_max'])}",
                     fmt(c["optimality_gap"]), fmt(c["optimality_gap_propagated"]),
                     f"{fmt(c['plan_distance_median'])} / {fmt(c['plan_distance_max'])}",
                     _nlp_cell(c)])
    if not series:
        return []
    out = [Heading("Plans against the exact solution of the same horizons"),
           Para("Every k-th horizon of each run is solved again exactly -- the same x_1, x_2, "
                "nominal window, weights and model, by Newton from a cold start "
                "(`cosim.reproduction.exact`) and, on some of them, by the independent NLP "
                "solver (`cosim.reproduction.nlp_check`, scipy). The cost gap is sum |cost_plan "
                "- cost_exact| / sum cost_exact; the propagated gap is the cost of the "
                "trajectory the plan's controls give when the model is run with them (a "
                "feasible plan) over the exact optimum, minus 1."),
           Table(["case", "horizons compared", "median ||grad Psi||, plan / exact",
                  "max |c_j| [m], plan / exact", "cost gap", "propagated gap",
                  "max |x_plan - x_exact| [m], median / max",
                  "NLP: cost vs Newton, max |x_plan - x_nlp| [m]"], rows)]
    out += [Para("Per horizon, a few evenly spaced compared horizons of each case (all of them "
                 "are in the run folder's `exact_comparison.csv`; Psi of the exact solution is "
                 "its cost, since its dynamics residuals vanish):"),
            Table(["case", "horizon", "t_start [s]", "Psi plan / exact",
                   "||grad Psi|| plan / exact", "max |c_j| [m] plan / exact",
                   "max |x_plan - x_exact| [m]"],
                  [[label, str(int(cmp["horizon"][i])), fmt(float(cmp["t_start"][i])),
                    f"{fmt(float(cmp['psi_plan'][i]))} / {fmt(float(cmp['psi_exact'][i]))}",
                    f"{fmt(float(cmp['grad_plan'][i]))} / {fmt(float(cmp['grad_exact'][i]))}",
                    f"{fmt(float(cmp['residual_plan'][i]))} / "
                    f"{fmt(float(cmp['residual_exact'][i]))}",
                    fmt(float(cmp["plan_distance"][i]))]
                   for label, cmp in series.items() for i in _spread(cmp["horizon"].size)])]
    search = _read_table(root / "aopt_search.csv")
    if search:
        out += [Para("The largest stable A_opt was searched by measurement: the paper's case "
                     "was run with each A_opt below (all else as the paper's), in increasing "
                     "|A_opt|; the largest before the first run that did not complete or had a "
                     "diverged horizon is compared above as \"largest stable found\"."),
                Table(list(search[0].keys()), [[_num(r[k]) for k in r] for r in search])]
    if draw or not (root / "exact_comparison.png").is_file():
        from ..plots import plot_exact_comparison

        plot_exact_comparison(series, root / "exact_comparison.png")
    out.append(Image(Path("exact_comparison.png"),
                     "Per compared horizon: |Psi|, ||grad Psi||, max |c_j| of the recorded plan "
                     "(solid) and of the exact solution of the same horizon (dotted), and the "
                     "largest distance between the two plans; zeros drawn at 1e-18"))
    return out


#: Rows per case of the per-horizon comparison table.
_PER_HORIZON_ROWS = 6


def _spread(n: int) -> list[int]:
    """Up to :data:`_PER_HORIZON_ROWS` evenly spaced indices of ``n``."""
    if n <= _PER_HORIZON_ROWS:
        return list(range(n))
    return sorted(set(np.linspace(0, n - 1, _PER_HORIZON_ROWS).round().astype(int).tolist()))


def _nlp_cell(c: Mapping) -> str:
    """The NLP column of the comparison table, from :func:`cosim.metrics.comparison_metrics`."""
    if not c["nlp_horizons"]:
        return "not solved"
    return (f"{c['nlp_horizons']} horizons: max rel. cost difference NLP - Newton "
            f"{fmt(c['nlp_cost_rel_diff_max'])}, max |x_plan - x_nlp| "
            f"{fmt(c['nlp_plan_distance_max'])}")


def _cost_section(root: Path, man: Mapping, views, metrics, labels) -> list:
    w = paper_weights()
    rows = []
    keys = [k for k in views if man["cases"][k].get("role") != "tradeoff"]
    for k in keys:
        v, m = views[k], metrics[k]
        rows.append([labels[k], v.status, fmt(closed_loop_cost(v.steps, w)),
                     fmt(m["rms_nominal_err"]), fmt(m["peak_force"]), fmt(m["rms_force"])])
    for entry in man.get("tradeoff") or []:
        v = open_run(root / entry["dir"])
        m = v.metrics
        rows.append([f"trade-off A_u = {fmt(float(entry['a_u']))} N, A_x = "
                     f"{fmt(float(entry['a_x']))} m", v.status,
                     fmt(closed_loop_cost(v.steps, w)), fmt(m["rms_nominal_err"]),
                     fmt(m["peak_force"]), fmt(m["rms_force"])])
    return [Heading("Closed-loop cost"),
            Para("The closed-loop cost is the horizon cost of eq. (10a) summed along the "
                 "realised trajectory, sum_k |(x^N_k - x_k)/A_x|^alpha_x + B_u |u_k/A_u|^alpha_u "
                 f"over the steps of the run, always with the paper's weights (A_x = "
                 f"{fmt(w['a_x'])} m, alpha_x = {fmt(w['alpha_x'])}, A_u = {fmt(w['a_u'])} N, "
                 f"alpha_u = {fmt(w['alpha_u'])}, B_u = {fmt(w['b_u'])}), so that runs with other "
                 "weights are measured on the same scale (`cosim.metrics.closed_loop_cost`). A run that "
                 "did not complete counts the steps it made."),
            Table(["run", "status", "closed-loop cost", "RMS |x - x^N| [m]", "peak |u| [N]",
                   "RMS |u| [N]"], rows)]


def _timing_section(views, metrics, labels) -> list:
    rows = []
    for k, v in views.items():
        m = metrics[k]
        dt = float(v.setting("timing.dt"))
        n = max(int(m["n_steps"]), 1)
        rows.append([labels[k], fmt(dt * 1e3), fmt(m["controller_time_median"] * 1e3),
                     fmt(m["controller_time_p99"] * 1e3), fmt(m["controller_time_max"] * 1e3),
                     f"{int(m['deadline_misses'])} ({_pct(m['deadline_misses'] / n)})",
                     fmt(m["solve_time_median"] * 1e3), fmt(m["solve_time_max"] * 1e3),
                     fmt(m["real_time_factor"])])
    return [Heading("Controller timing and deadline misses"),
            Para("Controller time is the wall time per step of the re-plan (on re-planning "
                 "steps) and the tracker, measured by the master; a deadline miss is a step "
                 "whose controller time exceeded dt. The run itself does not wait for the "
                 "clock, so a miss does not change the result: it says the controller would not "
                 "keep up in real time on this machine (timings of runs done in parallel "
                 "share its 2 cores)."),
            Table(["run", "dt [ms]", "controller time median [ms]", "p99 [ms]", "max [ms]",
                   "deadline misses", "solve time median [ms]", "solve time max [ms]",
                   "real-time factor"], rows)]


def _robustness_section(root: Path, man: Mapping, draw: bool) -> list:
    rob = man.get("robustness")
    if not rob or not (root / rob["table"]).is_file():
        return []
    table = [{**r, "adaptive": r["adaptive"] == "True",
              **{k: float(r[k]) for k in ("rms_track_err", "rms_nominal_err", "peak_force")}}
             for r in _read_table(root / rob["table"])]
    if not table:
        return []
    if draw or not (root / "robustness.png").is_file():
        from ..plots import plot_robustness

        plot_robustness(table, root / "robustness.png")
    return [Heading("Robustness"),
            Para("The well-posed variant with adaptivity on and off under one perturbation at "
                 "a time: each parameter of the controller's model scaled, white noise on the "
                 "measured position (m) and velocity (m/s) fed to the controller, a force "
                 "disturbance added to the plant's input and unseen by the controller, and "
                 "force limits (`[disturbance]`, `[limits]`; the peak force is the "
                 "controller's, without the disturbance). The runs went through the sweep "
                 f"machinery (`cosim.sweep`, sweep folders under `{rob['dir']}/`), so they also "
                 "run on a Dask cluster (`fpt-cosim reproduce --scheduler`)."),
            Table(["case", "adaptivity", "status", "RMS |x - x_opt| [m]", "RMS |x - x^N| [m]",
                   "peak |u| [N]"],
                  [[r["case"], "on" if r["adaptive"] else "off", r["status"],
                    fmt(r["rms_track_err"]), fmt(r["rms_nominal_err"]), fmt(r["peak_force"])]
                   for r in table]),
            Image(Path("robustness.png"), "RMS tracking error |x - x_opt| (top) and peak force "
                  "(bottom) per robustness case, adaptivity on (blue) and off (orange); hatched "
                  "bars: the run did not complete")]
