"""Writing a validation study: CSV tables in the dissertation's layout, a JSON record of
every cell, and the Markdown report that sets the methods side by side (fpi_cl/validate.py
computes; this file only formats)."""
from __future__ import annotations

import csv
import io
import json
import math
from typing import Optional

from fpi_cl.io.output import jsonable, percent_text
from fpi_cl.studies.validation.study import (Z_LIMIT, Study, Table, agreement, normalised_ratio, ratio, ratio_range,
                       z_score)

MARK = "*"

METHOD_TEXT = {
    "quadrature": ("—", "—", "ground truth: deterministic quadrature (FPI-SW only)"),
    "angles-measure": ("angle-integration", "measure", "unbiased estimate of G_M"),
    "generation-measure": ("generation (bridge)", "measure", "unbiased estimate of G_M"),
    "angles-uniform": ("angle-integration", "uniform",
                       "**biased**: the dissertation's angle integration (mean W over closing samples)"),
    "generation-dissertation": ("generation (dissertation midpoint)", "uniform",
                                "**biased**: the method behind the dissertation's published tables"),
    "smc": ("smc (tempered SMC)", "measure",
            "unbiased estimate of G_M (a pilot run fixes the schedule; error from the spread of independent runs)"),
}
WEIGHT_TEXT = {"fpi-sw": "FPI-SW", "fpi-rt": "FPI-RT"}
DISSERTATION_TABLES = {
    (5, "fpi-sw"): {"quadrature": "5.2", "angles-uniform": "5.3", "generation-dissertation": "5.4"},
    (6, "fpi-sw"): {"quadrature": "5.5", "angles-uniform": "5.6", "generation-dissertation": "5.7"},
    (5, "fpi-rt"): {"angles-uniform": "5.8", "generation-dissertation": "5.9"},
    (6, "fpi-rt"): {"angles-uniform": "5.10", "generation-dissertation": "5.11"},
}


def file_stem(study: Study, table: Table, with_paths: bool = False) -> str:
    stem = f"{study.config.name}_{table.weight}_{table.method}"
    return stem + (f"_{count_label(table.paths)}" if with_paths and table.paths else "")


def count_label(n: int) -> str:
    """1000000 -> '1e6'; other counts as they are."""
    e = int(round(math.log10(n))) if n > 0 else 0
    return f"1e{e}" if 10 ** e == n else str(n)


def angle_head(a) -> str:
    return "G_M" if a is None else f"{a:g} deg"


def percent(rel: Optional[float]) -> str:
    return "" if rel is None or not math.isfinite(rel) else percent_text(rel)


def cell_text(c, quadrature: bool = False) -> str:
    if c is None:
        return "-"
    if not c.feasible:
        return "N/A"
    if c.log10 is None:
        return "0" + (MARK if c.warning else "")
    if quadrature:
        return c.value
    text = c.value
    if c.rel_err is not None and math.isfinite(c.rel_err):
        text += " ±" + percent(c.rel_err)
    return text + ("" if c.trusted else MARK)


# --- CSV and JSON -------------------------------------------------------------------------

def table_csv(study: Study, table: Table) -> str:
    """Rows S, two columns per angle: the value and its relative standard error (relative
    error for the quadrature); N/A where infeasible, '-' where not run."""
    err_name = "rel_error" if table.method == "quadrature" else "rel_stderr"
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    head = ["S"]
    for a in study.columns:
        head += [angle_head(a), f"{angle_head(a)} {err_name}"]
    w.writerow(head)
    for s in study.rows:
        row = [f"{s:g}"]
        for a in study.columns:
            c = table.cell((s, a))
            if c is None:
                row += ["-", ""]
            elif not c.feasible:
                row += ["N/A", "N/A"]
            else:
                row += [c.value, "" if c.rel_err is None else repr(float(c.rel_err))]
        w.writerow(row)
    return buf.getvalue()


def _cell_record(c, z=None, rho=None) -> dict:
    d = {"arclength": c.arclength, "receiver_angle_deg": c.angle, "feasible": c.feasible,
         "value": c.value, "log10": c.log10, "rel_err": c.rel_err, "ess": c.ess,
         "valid_fraction": c.valid_fraction, "paths": c.paths, "seconds": c.seconds}
    if c.warning:
        d["warning"] = c.warning
    if z is not None:
        d["z"] = z
    if rho is not None:
        d["ratio_to_reference"] = rho
    return d


def study_record(study: Study) -> dict:
    def tables(ts):
        out = []
        for t in ts:
            ref = study.reference(t.weight)
            cells = []
            for key in study.keys:
                c = t.cell(key)
                if c is None:
                    continue
                r = ref.cell(key) if ref is not None and ref is not t else None
                cells.append(_cell_record(c, z_score(c, r) if r is not None and t.method in
                                          ("angles-measure", "generation-measure") else None,
                                          ratio(c, r) if r is not None else None))
            out.append({"weight": t.weight, "method": t.method, "paths": t.paths,
                        "seconds": t.seconds, "complete": t.complete, "note": t.note,
                        "cells": cells})
        return out
    return {"name": study.config.name, "config": study.source, "device": study.device,
            "interrupted": study.interrupted, "seconds": study.seconds,
            "settings": study.config.model_dump(), "tables": tables(study.tables),
            "convergence": tables(study.convergence)}


def studies_json(studies, provenance=None) -> str:
    """validation.json; `provenance`: one record per study (fpi_cl/io/provenance.py), kept
    under each study's `provenance` key."""
    records = [study_record(s) for s in studies]
    for record, prov in zip(records, provenance or []):
        record["provenance"] = prov
    return json.dumps(jsonable(records), indent=1, allow_nan=False) + "\n"


# --- Markdown -----------------------------------------------------------------------------

def _md_table(head: list, rows: list, numeric: bool = True) -> list:
    align = "---:" if numeric else ":---"
    out = ["| " + " | ".join(head) + " |", "|" + "|".join(align for _ in head) + "|"]
    out += ["| " + " | ".join(str(x) for x in r) + " |" for r in rows]
    return out


def _angle_cols(study):
    return [("G_M" if a is None else f"{a:g}°") for a in study.columns]


def _where(c) -> str:
    return f"S = {c.arclength:g}" + (f", {c.angle:g}°" if c.angle is not None else "")


def _sig(x: float, digits: int = 3) -> str:
    return f"{x:.{digits}g}"


def _z_text(z: Optional[float]) -> str:
    if z is None:
        return "–"
    if not math.isfinite(z):
        return "∞"
    return f"{z:+.1f}" if abs(z) < 1e3 else f"{z:+.1e}"


def _valid_range(table: Table) -> str:
    fr = [c.valid_fraction for c in table.cells.values() if c.feasible and c.valid_fraction is not None]
    if not fr:
        return ""
    lo, hi = min(fr), max(fr)
    return f"{100 * lo:.3g}–{100 * hi:.3g} %" if hi - lo > 1e-12 else f"{100 * lo:.3g} %"


def _ess_note(table: Table) -> str:
    flagged = [c for c in table.cells.values() if c.feasible and c.log10 is not None and not c.trusted]
    return f"; {len(flagged)} cells flagged {MARK}" if flagged else ""


def _result_tables(study: Study, weight: str) -> list:
    lines = []
    m = study.config.segments
    for t in [t for t in study.tables if t.weight == weight]:
        solver, estimator, what = METHOD_TEXT[t.method]
        label = DISSERTATION_TABLES.get((m, weight), {}).get(t.method)
        ref = f" (the dissertation's Table {label})" if label else ""
        head = f"**{t.method}**{ref}: {what}"
        if t.method == "quadrature":
            head += f". {t.note}; relative error estimates up to " + _sig(
                max([c.rel_err for c in t.cells.values() if c.rel_err is not None] or [0.0]), 2)
        else:
            head += f". {t.paths:,} samples per cell, {t.seconds:.1f} s"
            vr = _valid_range(t)
            if vr:
                head += f"; valid fraction {vr}"
            head += _ess_note(t)
        if not t.complete:
            head += " (interrupted: '-' cells did not run)"
        lines += [head, ""]
        rows = [[f"{s:g}"] + [cell_text(t.cell((s, a)), t.method == "quadrature") for a in study.columns]
                for s in study.rows]
        lines += _md_table(["S"] + _angle_cols(study), rows) + [""]
    return lines


def _joined_rows(study: Study, items, cell_of, text) -> list:
    """Table rows, S down and angle across, each cell the texts of several items (methods
    or runs) joined by ' / ': text(item, key, cell_of(item, key)), or N/A where a cell is
    infeasible."""
    rows = []
    for s in study.rows:
        row = [f"{s:g}"]
        for a in study.columns:
            key = (s, a)
            parts = []
            for item in items:
                c = cell_of(item, key)
                if c is not None and not c.feasible:
                    parts = ["N/A"]
                    break
                parts.append(text(item, key, c))
            row.append(" / ".join(parts))
        rows.append(row)
    return rows


def _agreement_lines(study: Study, weight: str) -> list:
    lines = []
    methods = [m for m in ("angles-measure", "generation-measure") if study.table(weight, m)]
    agreements = [a for a in (agreement(study, weight, m) for m in methods) if a is not None]
    if not agreements:
        return lines
    ref = agreements[0].reference
    lines.append(f"Agreement with {ref} in standard errors, z = (estimate − {ref}) / "
                 f"sqrt(SE² + {'quadrature error²' if ref == 'quadrature' else 'its SE²'}), "
                 f"cells {' / '.join(a.method for a in agreements)}; ({MARK}: an error bar "
                 "flagged unreliable, ESS < 100):")
    lines.append("")
    def z_text(ag, key, t):
        z = ag.z.get(key)
        r = study.reference(weight).cell(key)
        flag = (t is not None and z is not None
                and not (t.trusted and (r.trusted or ref == "quadrature")))
        return _z_text(z) + (MARK if flag else "")

    rows = _joined_rows(study, agreements, lambda ag, key: study.table(weight, ag.method).cell(key),
                        z_text)
    lines += _md_table(["S"] + _angle_cols(study), rows) + [""]
    return lines


def _ratio_lines(study: Study, weight: str) -> list:
    lines = []
    ref = study.reference(weight)
    biased = [t for t in study.tables if t.weight == weight and t.method in ("angles-uniform",
                                                                            "generation-dissertation")]
    if ref is None or not biased:
        return lines
    lines.append(f"The biased estimators as ratios to {ref.method}: estimate / {ref.method}, "
                 "and in brackets (estimate × K_M) / " + ref.method + ", K_M the exact random-flight "
                 "normaliser that the dissertation could not compute (cells "
                 + " / ".join(t.method for t in biased) + "):")
    lines.append("")
    def ratio_text(t, key, c):
        r = ref.cell(key)
        rho = ratio(c, r)
        nr = normalised_ratio(study, c, r)
        return "–" if rho is None else f"{rho:.3g} ({nr:.3g})"

    rows = _joined_rows(study, biased, lambda t, key: t.cell(key), ratio_text)
    lines += _md_table(["S"] + _angle_cols(study), rows) + [""]
    return lines


def verdict(study: Study, weight: str) -> list:
    """Plain sentences: which methods agree with the reference, and which are not G_M."""
    out = []
    ref = study.reference(weight)
    for m in ("angles-measure", "generation-measure"):
        ag = agreement(study, weight, m)
        if ag is None:
            continue
        if ag.compared == 0:
            out.append(f"- **{m}**: no cell with a trusted error bar to compare with {ag.reference}.")
            continue
        _, z, c, r = ag.worst
        ok = ag.within == ag.compared
        text = (f"- **{m}** {'agrees' if ok else 'DISAGREES'} with {ag.reference}: within "
                f"{Z_LIMIT:g} SE in {ag.within} of {ag.compared} cells with trusted error bars; "
                f"worst {_where(c)}: {c.value} vs {r.value}, SE {percent(c.rel_err)}, z = {z:+.2f}")
        if ag.untrusted:
            text += f"; {ag.untrusted} more cells have error bars flagged unreliable (ESS < 100) and are not counted"
        out.append(text + ".")
    for m in ("angles-uniform", "generation-dissertation"):
        t = study.table(weight, m)
        if t is None or ref is None:
            continue
        rr = ratio_range(study, weight, m)
        if rr is None:
            out.append(f"- **{m}** (the dissertation's): no cell where both it and {ref.method} have "
                       "trusted error bars (ESS ≥ 100), so their ratio is not measured here; it is "
                       "not an estimate of G_M in any case (see the FPI-SW sections).")
            continue
        nr = ratio_range(study, weight, m, normalised=True)
        out.append(f"- **{m}** (the dissertation's) is **not G_M**: where both error bars are trusted "
                   f"it is {_sig(rr[0])}–{_sig(rr[1])} times {ref.method}; even multiplied by the exact normaliser K_M it is "
                   f"{_sig(nr[0])}–{_sig(nr[1])} times it, because its samples are not uniform "
                   "on path space (the measure estimator divides by their density instead).")
    return out


def _convergence_lines(study: Study, weight: str, method: str, figure_names: dict) -> list:
    runs = [t for t in study.convergence if t.weight == weight and t.method == method]
    if not runs:
        return []
    runs.sort(key=lambda t: t.paths)
    last = runs[-1]
    counts = ", ".join(f"{t.paths:,}" for t in runs)
    lines = [f"#### Convergence of {WEIGHT_TEXT[weight]} {method} over {counts} paths per cell", ""]
    lines.append("Path i is the same path at every count (Philox counters), so the runs are nested: "
                 "the change from count n to the largest count N has variance SE_n² − SE_N², and "
                 "d = (x_n − x_N)/sqrt(SE_n² − SE_N²) measures it in standard errors "
                 f"({MARK}: ESS < 100 at n, where the SE itself is unreliable).")
    lines.append("")
    head = ["S"] + [f"{a}" for a in _angle_cols(study)]
    for t in runs:
        lines.append(f"{t.paths:,} paths per cell ({t.seconds:.1f} s{'' if t.complete else ', interrupted'}):")
        lines.append("")
        rows = [[f"{s:g}"] + [cell_text(t.cell((s, a))) for a in study.columns] for s in study.rows]
        lines += _md_table(head, rows) + [""]
    if len(runs) > 1:
        lines.append(f"Change to the {last.paths:,}-path value, d (in standard errors of the change), "
                     "per path count:")
        lines.append("")
        def change_text(t, key, c):
            d = nested_change(c, last.cell(key))
            return _z_text(d) + ("" if c is None or c.trusted else MARK)

        rows = _joined_rows(study, runs[:-1], lambda t, key: t.cell(key), change_text)
        lines += _md_table(head, rows) + [""]
        ess = [(t.paths, min((c.ess for c in t.cells.values() if c.feasible and c.ess), default=0.0),
                max((c.ess for c in t.cells.values() if c.feasible and c.ess), default=0.0)) for t in runs]
        lines.append("Effective sample sizes (lowest–highest over the cells): "
                     + "; ".join(f"{n:,} paths: {lo:.3g}–{hi:.3g}" for n, lo, hi in ess) + ".")
        lines.append("")
    for name in figure_names.get((weight, method), []):
        lines += [f"![{WEIGHT_TEXT[weight]} {method} convergence]({name})", ""]
    return lines


def nested_change(c, last) -> Optional[float]:
    """(x_n - x_N) / sqrt(SE_n² - SE_N²) for nested runs (the first n of N paths)."""
    rho = ratio(c, last)
    if rho is None or c.rel_err is None or last.rel_err is None:
        return None
    var = (rho * c.rel_err) ** 2 - last.rel_err ** 2
    if var <= 0.0:
        var = (rho * c.rel_err) ** 2
    if var <= 0.0:
        return None
    return (rho - 1.0) / math.sqrt(var)


def _environment(study: Study) -> list:
    c = study.config
    m = c.medium
    vec = lambda v: "(" + ", ".join(f"{x:g}" for x in v) + ")"
    s = c.sweep
    angles = ", ".join(f"{a:g}" for a in (s.receiver_angle_deg or []))
    return [f"M = {c.segments} segments ({c.segments - 2} free steps); emitter at {vec(c.source.position)} "
            f"along {vec(c.source.direction)}; receiver at {vec(c.receiver.position)}, direction "
            f"{vec(c.receiver.direction)}" + (f" rotated about +z by {angles}°" if angles else "")
            + f"; S = {', '.join(f'{x:g}' for x in s.arclength)}; σ_a = {m.sigma_a:g}, σ_b = {m.sigma_b:g}, "
            f"μ = {m.mu:g}, ε = {m.epsilon:g} (the dissertation's Table 5.1 and figure 5.14). "
            f"Seed {c.seed}, {c.precision} path geometry. N/A: no path of that arclength joins the "
            f"ends (|q| ≥ N); {MARK}: the error bar is not reliable (ESS < 100 or another warning; "
            "see the JSON)."]


def study_markdown(study: Study, figure_names: dict, csv_names: dict) -> list:
    c = study.config
    title = c.title or f"M = {c.segments}"
    lines = [f"## {title} (`{study.source}`)", ""]
    if study.interrupted:
        lines += ["**Interrupted**: only the runs that finished are shown.", ""]
    lines += _environment(study) + [""]
    lines += _md_table(["method", "solver", "estimator", "what it is"],
                       [[f"`{m}`", *METHOD_TEXT[m]] for m in c.methods], numeric=False) + [""]
    for weight in c.weights:
        if not any(t.weight == weight for t in study.tables):
            continue
        lines += [f"### {WEIGHT_TEXT[weight]}, M = {c.segments}", ""]
        v = verdict(study, weight)
        if v:
            lines += ["**Which is right.** " + ("The quadrature is the truth (its relative error is "
                      "stated below)." if study.table(weight, "quadrature")
                      else "FPI-RT has no closed form or quadrature: the unbiased generation estimator "
                      "is the reference, and the unbiased angle integration an independent check of it."),
                      ""] + v + [""]
        for name in figure_names.get((weight, "compare"), []):
            lines += [f"![{WEIGHT_TEXT[weight]}, M = {c.segments}]({name})", ""]
        lines += _agreement_lines(study, weight)
        lines += _ratio_lines(study, weight)
        lines += ["Values per method (value ± relative standard error):", ""]
        lines += _result_tables(study, weight)
        names = [csv_names[(t.weight, t.method, t.paths)] for t in study.tables if t.weight == weight]
        lines += ["CSV: " + ", ".join(f"[{n}]({n})" for n in names), ""]
    if c.convergence:
        for weight in c.convergence_weights():
            for method in c.convergence.methods:
                lines += _convergence_lines(study, weight, method, figure_names)
        names = [csv_names[(t.weight, t.method, t.paths)] for t in study.convergence
                 if (t.weight, t.method, t.paths) in csv_names]
        if names:
            lines += ["CSV: " + ", ".join(f"[{n}]({n})" for n in names), ""]
    return lines


def report_markdown(studies, figure_names: dict, csv_names: dict, command: str, version: str,
                    when: str) -> str:
    """The whole report. figure_names[(name, weight, kind)] and csv_names[(name, weight,
    method, paths)] give the files' names relative to the report."""
    lines = ["# fpi-cl validation report", ""]
    devices = sorted({s.device for s in studies})
    lines += [f"Generated by `{command}` (fpi-cl {version}, {when}, on {', '.join(devices)}). "
              "Every number below is regenerated by that command; the CSV files hold the tables and "
              "`validation.json` every cell with its effective sample size, valid fraction and "
              "warnings.", ""]
    lines += ["G_M is the discrete path integral of docs/method.md §2, Δs^-3 ∫ W dμ_N^q. The `measure` "
              "estimators (angle integration and path generation) are unbiased for it; the "
              "`uniform` estimator — the dissertation's — averages W over its samples as if they "
              "were uniform on path space and without the normaliser, so it estimates something "
              "else. FPI-SW has exact answers for M ≤ 6 (the corrected closed form of eq. 5.7 for "
              "M = 4, the recursion eq. 5.8–5.9 for M = 5, 6, cross-checked at M = 5 by a direct "
              "3-D quadrature), so it decides which estimator is right.", ""]
    rows = summary_rows(studies)
    if rows:
        lines += ["Summary: the unbiased estimators against the reference (the FPI-SW quadrature; for "
                  "FPI-RT, which has none, the generation estimator), over the cells where the error "
                  f"bars are trusted (ESS ≥ 100); agreement means |z| ≤ {Z_LIMIT:g}.", ""]
        lines += _md_table(["study", "weight", "method", "reference", "cells within 4 SE", "worst cell",
                            "estimate", "reference value", "SE", "z"], rows, numeric=False) + [""]
    for s in studies:
        names = {k[1:]: v for k, v in figure_names.items() if k[0] == s.config.name}
        csvs = {k[1:]: v for k, v in csv_names.items() if k[0] == s.config.name}
        lines += study_markdown(s, names, csvs)
    return "\n".join(lines).rstrip() + "\n"


def summary_rows(studies) -> list:
    rows = []
    for study in studies:
        for weight in study.config.weights:
            for m in ("angles-measure", "generation-measure"):
                ag = agreement(study, weight, m)
                if ag is None:
                    continue
                if ag.worst is None:
                    rows.append([study.config.name, WEIGHT_TEXT[weight], m, ag.reference,
                                 f"0 of 0 ({ag.untrusted} flagged)", "–", "–", "–", "–", "–"])
                    continue
                _, z, c, r = ag.worst
                flagged = f" ({ag.untrusted} more flagged)" if ag.untrusted else ""
                rows.append([study.config.name, WEIGHT_TEXT[weight], m, ag.reference,
                             f"{ag.within} of {ag.compared}{flagged}", _where(c), c.value, r.value,
                             percent(c.rel_err), f"{z:+.2f}"])
    return rows


def summary_text(study: Study) -> list:
    """One line per unbiased method for the terminal."""
    out = []
    for row in summary_rows([study]):
        name, weight, m, ref, within, where, value, truth, se, z = row
        out.append(f"{name} {weight} {m} vs {ref}: within {Z_LIMIT:g} SE in {within} cells; "
                   f"worst {where}: {value} vs {truth}, SE {se}, z = {z}")
    return out
