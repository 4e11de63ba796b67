"""The files of a validation run, written into one folder, each atomically (a temporary
name, then a rename): validation.md (the report), validation.json (every cell),
csv/NAME_WEIGHT_METHOD[_PATHS].csv (the dissertation's table layout) and the PNG figures."""
from __future__ import annotations

import datetime
import os
import tempfile
from pathlib import Path

from .errors import UserError
from .output import write_atomic
from .validation_report import file_stem, report_markdown, studies_json, table_csv

REPORT = "validation.md"
RECORD = "validation.json"
CSV_DIR = "csv"


def prepare_dir(path) -> Path:
    """Create the output folder if needed; fail before a long run if it cannot be written."""
    path = Path(path)
    if path.exists() and not path.is_dir():
        raise UserError(f"--out: {path} is not a directory")
    try:
        (path / CSV_DIR).mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise UserError(f"--out: {path}: cannot create ({err.strerror or err.__class__.__name__})") from None
    if not os.access(path, os.W_OK) or not os.access(path / CSV_DIR, os.W_OK):
        raise UserError(f"--out: {path} is not writable")
    return path


def write_bytes_atomic(path, data: bytes) -> None:
    path = Path(path)
    try:
        fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    except OSError as err:
        raise UserError(f"{path}: cannot write ({err.strerror or err.__class__.__name__})") from None
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)
        os.replace(tmp, path)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise


def write_outputs(studies, out_dir, command: str, version: str, echo=None) -> list:
    """Write everything for `studies` into out_dir; returns the paths written."""
    from . import validation_plots as plots
    out = Path(out_dir)
    written, figures, csvs = [], {}, {}

    def save_png(name, data, key):
        if data is None:
            return
        write_bytes_atomic(out / name, data)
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
    write_atomic(out / RECORD, studies_json(studies))
    write_atomic(out / REPORT, report_markdown(studies, figures, csvs, command, version, when))
    written += [out / RECORD, out / REPORT]
    if echo:
        echo(f"wrote {out / REPORT}, {out / RECORD}, {len(csvs)} CSV files and "
             f"{sum(len(v) for v in figures.values())} figures to {out}")
    return written
