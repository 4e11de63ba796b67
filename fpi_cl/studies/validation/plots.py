"""Figures of a validation study (matplotlib, Agg backend, no global pyplot state):
log value against S with one line per receiver angle, as the dissertation's figures
5.15-5.28, the agreement in standard errors, and the convergence with path count."""
from __future__ import annotations

import io
import math

from fpi_cl.errors import UserError
from fpi_cl.studies.validation.study import Z_LIMIT, Study, agreement, ratio
from fpi_cl.studies.validation.report import WEIGHT_TEXT, count_label

DPI = 110


def _figure(width: float, height: float):
    try:
        from matplotlib.backends.backend_agg import FigureCanvasAgg
        from matplotlib.figure import Figure
    except ImportError:
        raise UserError("validate: plots need matplotlib (pip install matplotlib, or make setup)") from None
    fig = Figure(figsize=(width, height), dpi=DPI)
    FigureCanvasAgg(fig)
    return fig


def _png(fig) -> bytes:
    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=DPI, bbox_inches="tight")
    return buf.getvalue()


def _angle_label(a) -> str:
    return "G_M" if a is None else f"{a:g}°"


def _grid(n: int):
    cols = min(n, 3)
    return (n + cols - 1) // cols, cols


def _series(study: Study, table, angle):
    """(S, log10 value, lower and upper error bar in log10) over the feasible cells with a
    finite value; a relative error e maps to log10(1 + e) above and -log10(1 - e) below."""
    xs, ys, lo, hi = [], [], [], []
    for s in study.rows:
        c = table.cell((s, angle))
        if c is None or not c.feasible or c.log10 is None or not math.isfinite(c.log10):
            continue
        e = c.rel_err or 0.0
        xs.append(s)
        ys.append(c.log10)
        hi.append(math.log10(1.0 + e))
        lo.append(-math.log10(1.0 - e) if e < 0.9 else 1.0)
    return xs, ys, lo, hi


def _panel(ax, study: Study, table, title: str):
    for a in study.columns:
        xs, ys, lo, hi = _series(study, table, a)
        if xs:
            ax.errorbar(xs, ys, yerr=[lo, hi], marker="o", ms=3, capsize=2, lw=1.2,
                        label=_angle_label(a))
    ax.set_title(title, fontsize=9)
    ax.set_xlabel("arclength S")
    ax.set_ylabel("log10 value")
    ax.grid(alpha=0.3)


def methods_figure(study: Study, weight: str) -> bytes:
    """One panel per method: log10 of its value against S, one line per angle."""
    tables = [t for t in study.tables if t.weight == weight]
    rows, cols = _grid(len(tables))
    fig = _figure(4.2 * cols, 3.3 * rows)
    for i, t in enumerate(tables):
        ax = fig.add_subplot(rows, cols, i + 1)
        biased = " (biased)" if t.method in ("angles-uniform", "generation-dissertation") else ""
        _panel(ax, study, t, f"{t.method}{biased}")
        if i == 0 and ax.get_legend_handles_labels()[0]:    # an interrupted study may have no line
            ax.legend(fontsize=7, title="receiver angle", title_fontsize=7)
    fig.suptitle(f"{WEIGHT_TEXT[weight]}, M = {study.config.segments}", fontsize=11)
    fig.tight_layout()
    return _png(fig)


def agreement_figure(study: Study, weight: str):
    """z of the unbiased estimators against the reference, against S; None if nothing to show."""
    ags = [a for a in (agreement(study, weight, m) for m in ("angles-measure", "generation-measure"))
           if a is not None and a.z]
    if not ags:
        return None
    fig = _figure(4.6 * len(ags), 3.3)
    for i, ag in enumerate(ags):
        ax = fig.add_subplot(1, len(ags), i + 1)
        table = study.table(weight, ag.method)
        for a in study.columns:
            pts = [(s, ag.z[(s, a)], table.cell((s, a)).trusted) for s in study.rows
                   if (s, a) in ag.z and math.isfinite(ag.z[(s, a)])]
            if pts:
                line, = ax.plot([p[0] for p in pts], [p[1] for p in pts], lw=1, label=_angle_label(a))
                for s_, z_, ok in pts:   # open markers: error bar flagged unreliable
                    ax.plot([s_], [z_], marker="o", ms=4, color=line.get_color(),
                            mfc=line.get_color() if ok else "none")
        ax.axhspan(-Z_LIMIT, Z_LIMIT, color="tab:green", alpha=0.08)
        ax.axhline(0.0, color="k", lw=0.6)
        ax.set_title(f"{ag.method} vs {ag.reference}", fontsize=9)
        ax.set_xlabel("arclength S")
        ax.set_ylabel("z (standard errors)")
        ax.grid(alpha=0.3)
        if i == 0:
            ax.legend(fontsize=7, title="receiver angle", title_fontsize=7)
    fig.suptitle(f"{WEIGHT_TEXT[weight]}, M = {study.config.segments}: agreement (band: ±{Z_LIMIT:g} SE; "
                 "open: ESS < 100)",
                 fontsize=10)
    fig.tight_layout()
    return _png(fig)


def convergence_figure(study: Study, weight: str, method: str):
    """One panel per angle: log10(value / value at the largest count) ± its relative SE
    against the path count, one line per S (flat at 0 once converged)."""
    runs = sorted((t for t in study.convergence if t.weight == weight and t.method == method),
                  key=lambda t: t.paths)
    if len(runs) < 2:
        return None
    last = runs[-1]
    rows, cols = _grid(len(study.columns))
    fig = _figure(4.2 * cols, 3.3 * rows)
    for i, a in enumerate(study.columns):
        ax = fig.add_subplot(rows, cols, i + 1)
        for s in study.rows:
            xs, ys, lo, hi = [], [], [], []
            for t in runs:
                c = t.cell((s, a))
                rho = ratio(c, last.cell((s, a)))
                if rho is None or rho <= 0:
                    continue
                e = c.rel_err or 0.0
                xs.append(t.paths)
                ys.append(math.log10(rho))
                hi.append(math.log10(1.0 + e))
                lo.append(-math.log10(1.0 - e) if e < 0.9 else 1.0)
            if xs:
                ax.errorbar(xs, ys, yerr=[lo, hi], marker="o", ms=3, capsize=2, lw=1, label=f"S = {s:g}")
        ax.axhline(0.0, color="k", lw=0.6)
        ax.set_xscale("log")
        ax.set_title(f"receiver angle {_angle_label(a)}", fontsize=9)
        ax.set_xlabel("paths per cell")
        ax.set_ylabel(f"log10(value / value at {count_label(last.paths)})")
        ax.grid(alpha=0.3)
        if i == 0:
            ax.legend(fontsize=6, ncol=2)
    fig.suptitle(f"{WEIGHT_TEXT[weight]} {method}, M = {study.config.segments}: estimate ± SE "
                 "against path count", fontsize=10)
    fig.tight_layout()
    return _png(fig)


def convergence_tables_figure(study: Study, weight: str, method: str):
    """The dissertation's figures 5.25-5.28: one panel per path count, log10 value
    against S, one line per angle."""
    runs = sorted((t for t in study.convergence if t.weight == weight and t.method == method),
                  key=lambda t: t.paths)
    if not runs:
        return None
    rows, cols = _grid(len(runs))
    fig = _figure(4.2 * cols, 3.3 * rows)
    for i, t in enumerate(runs):
        ax = fig.add_subplot(rows, cols, i + 1)
        _panel(ax, study, t, f"{t.paths:,} paths per cell")
        if i == 0:
            ax.legend(fontsize=7, title="receiver angle", title_fontsize=7)
    fig.suptitle(f"{WEIGHT_TEXT[weight]} {method}, M = {study.config.segments}", fontsize=11)
    fig.tight_layout()
    return _png(fig)
