"""The files of a validation run, written into one folder, each atomically (a temporary
name, then a rename): validation.md (the report), validation.json (every cell),
csv/NAME_WEIGHT_METHOD[_PATHS].csv (the dissertation's table layout) and the PNG figures."""
from __future__ import annotations

import datetime
from pathlib import Path

from fpi_cl.errors import UserError
from fpi_cl.io.output import prepare_out_dir, write_atomic, write_atomic_bytes
from fpi_cl.studies.validation.report import file_stem, report_markdown, studies_json, table_csv

REPORT = "validation.md"
RECORD = "validation.json"
CSV_DIR = "csv"


def prepare_dir(path) -> Path:
    """Create the output folder and its csv/ if needed; fail before a long run if they
    cannot be written."""
    path = prepare_out_dir(path)
    prepare_out_dir(path / CSV_DIR)
    check_set_targets(path)
    return path


def check_set_targets(out: Path) -> None:
    """The report's last files: a folder in their place would cut the set short."""
    for fixed in (RECORD, REPORT):
        if (out / fixed).is_dir():
            raise UserError(f"{out / fixed}: is a directory; nothing was written")


def write_outputs(studies, out_dir, command: str, version: str, echo=None, provenance=None) -> list:
    """Write everything for `studies` into out_dir; returns the paths written.
    `provenance`: a record per study for validation.json."""
    from fpi_cl.studies.validation import plots as plots
    out = Path(out_dir)
    written, figures, csvs = [], {}, {}
    check_set_targets(out)

    def save_png(name, data, key):
        if data is None:
            return
        write_atomic_bytes(out / name, data)
        figures.setdefault(key, []).append(name)
        written.append(out / name)

    for study in studies:
        name = study.config.name
        for t in study.tables:
            rel = f"{CSV_DIR}/{file_stem(study, t)}.csv"
            write_atomic(out / rel, table_csv(study, t))
            csvs[(name, t.weight, t.method, t.paths)] = rel
            written.append(out / rel)
        for t in study.convergence:
            key = (name, t.weight, t.method, t.paths)
            if key in csvs:
                continue
            rel = f"{CSV_DIR}/{file_stem(study, t, with_paths=True)}.csv"
            write_atomic(out / rel, table_csv(study, t))
            csvs[key] = rel
            written.append(out / rel)
        for weight in study.config.weights:
            if not any(t.weight == weight for t in study.tables):
                continue
            save_png(f"{name}_{weight}.png", plots.methods_figure(study, weight), (name, weight, "compare"))
            save_png(f"{name}_{weight}_agreement.png", plots.agreement_figure(study, weight),
                     (name, weight, "compare"))
        if study.config.convergence:
            for weight in study.config.convergence_weights():
                for method in study.config.convergence.methods:
                    save_png(f"{name}_{weight}_{method}_convergence.png",
                             plots.convergence_figure(study, weight, method), (name, weight, method))
                    save_png(f"{name}_{weight}_{method}_paths.png",
                             plots.convergence_tables_figure(study, weight, method), (name, weight, method))
    when = datetime.datetime.now(datetime.timezone.utc).strftime("%Y-%m-%d %H:%M UTC")
    write_atomic(out / RECORD, studies_json(studies, provenance))
    write_atomic(out / REPORT, report_markdown(studies, figures, csvs, command, version, when))
    written += [out / RECORD, out / REPORT]
    if echo:
        echo(f"wrote {out / REPORT}, {out / RECORD}, {len(csvs)} CSV files and "
             f"{sum(len(v) for v in figures.values())} figures to {out}")
    return written
