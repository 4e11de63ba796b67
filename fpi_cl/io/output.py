"""Formatting solve results (docs/method.md §4, §7): JSON, CSV, the dissertation's tables, and
atomic file writes."""
from __future__ import annotations

import csv
import io
import json
import math
import os
import signal
import tempfile
from contextlib import contextmanager
from pathlib import Path
from typing import Callable, Iterable, Optional

from fpi_cl.errors import UserError
from fpi_cl.model.records import ESS_TRUSTED

# Order of the JSON/CSV keys (docs/method.md §7); extras follow in order of first appearance.
KEYS = ("arclength", "receiver_angle_deg", "value", "log10", "rel_stderr", "ess", "paths",
        "valid_fraction", "feasible", "seconds", "warning", "paths_per_second")

PROVENANCE = "provenance"           # the key of each result's provenance (JSON)
CSV_PROVENANCE = "# provenance: "   # the CSV comment line that holds it

MARK = "*"
TABLE_WIDTH = 120           # tables wider than this are split into blocks of columns

WEIGHT_LABELS = {"fpi-rt": "FPI-RT", "fpi-sw": "FPI-SW", "unit": "unit weight (W = 1)",
                 "physical": "physical kernel (normalised)"}
ESTIMATOR_LABELS = {"measure": "measure estimator (unbiased)",
                    "uniform": "uniform estimator (biased: the dissertation's estimator)"}


def jsonable(x):
    """x with numpy scalars made native and NaN/±Inf made None: JSON has no NaN."""
    if isinstance(x, dict):
        return {str(k): jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [jsonable(v) for v in x]
    if hasattr(x, "item") and not isinstance(x, (str, bytes)):   # numpy scalar or 0-d array
        try:
            x = x.item()
        except (TypeError, ValueError):
            return x
    if isinstance(x, float) and not math.isfinite(x):
        return None
    return x


def _swept(results) -> bool:
    return any(r.receiver_angle_deg is not None for r in results)


def result_dicts(results, swept_angle: Optional[bool] = None) -> list[dict]:
    if swept_angle is None:
        swept_angle = _swept(results)
    return [jsonable(r.to_dict(swept_angle)) for r in results]


def format_json(results, swept_angle: Optional[bool] = None,
                provenance: Optional[dict] = None) -> str:
    """The results as a JSON list of objects (docs/method.md §7). With `provenance`
    (fpi_cl/io/provenance.py), each object ends with it under the key `provenance`, on one
    line: the list and its other keys stay as they were for the scripts that read them."""
    # allow_nan=False: a NaN that slipped past jsonable is a bug, not output.
    dicts = result_dicts(results, swept_angle)
    if provenance is None or not dicts:
        return json.dumps(dicts, indent=2, allow_nan=False) + "\n"
    prov = json.dumps(jsonable(provenance), allow_nan=False)
    items = []
    for d in dicts:
        body = json.dumps({k: v for k, v in d.items() if k != PROVENANCE}, indent=2, allow_nan=False)
        # body ends in "\n}": the provenance goes in as the last key, on a line of its own
        body = body[:-2] + f',\n  "{PROVENANCE}": {prov}\n}}'
        items.append("\n".join("  " + line for line in body.splitlines()))
    return "[\n" + ",\n".join(items) + "\n]\n"


def format_rows_json(rows: Iterable[dict]) -> str:
    return json.dumps(jsonable(list(rows)), indent=2, allow_nan=False) + "\n"


def _columns(dicts: list[dict], always=("warning",)) -> list[str]:
    present = {k for d in dicts for k in d} | set(always)
    cols = [k for k in KEYS if k in present]
    for d in dicts:
        cols.extend(k for k in d if k not in cols)
    return cols


def _csv_cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"      # as in the JSON
    if isinstance(v, float):
        return repr(v)
    if isinstance(v, (dict, list)):
        return json.dumps(v)
    return str(v)


def format_csv(results, swept_angle: Optional[bool] = None,
               provenance: Optional[dict] = None) -> str:
    """One row per condition, the JSON keys as columns. `warning` is always a column
    (empty when there is none) so that files from different runs share a header. With
    `provenance`, the file starts with two comment lines: a summary, and
    `# provenance: {JSON}` (read_csv_provenance); readers skip them with comment="#"
    (pandas) or by dropping the lines that start with "#"."""
    dicts = result_dicts(results, swept_angle)
    cols = _columns(dicts)
    buf = io.StringIO()
    if provenance is not None:
        from fpi_cl.io.provenance import summary_line
        record = jsonable(provenance)
        buf.write("# " + " ".join(summary_line(record).split()) + "\n")
        buf.write(f"{CSV_PROVENANCE}{json.dumps(record, allow_nan=False)}\n")
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(cols)
    for d in dicts:
        w.writerow([_csv_cell(d.get(k)) for k in cols])
    return buf.getvalue()


def read_csv_provenance(text: str) -> Optional[dict]:
    """The provenance record in the comment lines of a CSV that format_csv wrote."""
    for line in text.splitlines():
        if not line.startswith("#"):
            break
        if line.startswith(CSV_PROVENANCE):
            return json.loads(line[len(CSV_PROVENANCE):])
    return None


# --- tables ---------------------------------------------------------------------------

def _num(x) -> str:
    return f"{x:g}"


def _vec(v) -> str:
    return "(" + ", ".join(_num(c) for c in v) + ")"


def percent_text(rel: float) -> str:
    """A relative error as a percentage with about two significant digits."""
    p = 100.0 * rel
    if p >= 9.95:
        return f"{p:.0f}%"
    if p >= 0.995:
        return f"{p:.1f}%"
    if p >= 0.0995:
        return f"{p:.2f}%"
    return f"{p:.1g}%"


def unreliable(r) -> bool:
    return bool(r.warning) or (r.feasible and r.ess < ESS_TRUSTED)


def cell(r) -> str:
    """'2.0513e+124 ±3.1%', 'N/A' when infeasible, MARK when the error bar is suspect."""
    if r is None:
        return "-"
    if not r.feasible:
        return "N/A"
    text = r.value
    if r.rel_stderr is not None and math.isfinite(r.rel_stderr):
        text += " ±" + percent_text(r.rel_stderr)
    return text + (MARK if unreliable(r) else "")


def _title(config, device: Optional[str]) -> list[str]:
    c, m = config, config.medium
    head = [WEIGHT_LABELS.get(c.weight, c.weight), f"{c.solver} solver",
            ESTIMATOR_LABELS.get(c.estimator, c.estimator)]
    if c.solver == "generation":
        head.append(f"{c.midpoint} midpoint")
    head += [f"M = {c.segments}", f"{c.paths:,} paths", f"seed {c.seed}", c.precision]
    lines = [", ".join(head)]
    receiver = "integrate" if getattr(c.receiver, "integrate", False) else _vec(c.receiver.direction)
    if c.weight == "physical":
        unit = c.length_unit
        medium = (f"medium: mu_a {_num(m.sigma_a)}/{unit}, mu_s {_num(m.sigma_b)}/{unit}, "
                  f"g {_num(m.g)} (mu_s' {_num(m.sigma_b * (1 - m.g))}/{unit}), "
                  f"epsilon {_num(m.epsilon)}")
        if m.refractive_index is not None:
            medium += f", n {_num(m.refractive_index)}"
    else:
        medium = (f"medium: sigma_a {_num(m.sigma_a)}, sigma_b {_num(m.sigma_b)}, mu {_num(m.mu)}, "
                  f"epsilon {_num(m.epsilon)}")
    lines.append(f"{medium}; source {_vec(c.source.position)} -> "
                 f"{_vec(c.source.direction)}, receiver {_vec(c.receiver.position)} -> {receiver}")
    if device:
        lines.append(f"device: {device}")
    return lines


def _grid(results, config):
    """Row keys (arclength) and column keys (angle or None) in the config's order, so an
    interrupted run still shows the whole grid with its unfinished cells."""
    rows, cols = [], []
    if config is not None:
        from fpi_cl.model.geometry import boundary_conditions
        keys = [(bc.arclength, bc.receiver_angle_deg) for bc in boundary_conditions(config)]
    else:
        keys = []
    keys += [(r.arclength, r.receiver_angle_deg) for r in results]
    for s, a in keys:
        if s not in rows:
            rows.append(s)
        if a not in cols:
            cols.append(a)
    return rows, cols


def _render_block(rows, cols, cells, angle_header: bool, row_head: str = "S", value_head: str = "G_M",
                  row_text=None) -> list[str]:
    row_text = row_text or {s: _num(s) for s in rows}
    heads = [(_num(a) + " deg") if a is not None else value_head for a in cols]
    row_w = max([len(row_head)] + [len(row_text[s]) for s in rows])
    widths = [max([len(h)] + [len(cells[s, a]) for s in rows]) for h, a in zip(heads, cols)]
    out = []
    if angle_header:
        out.append(" " * row_w + " | receiver angle")
    out.append(" | ".join([row_head.rjust(row_w)] + [h.rjust(w) for h, w in zip(heads, widths)]))
    out.append("-+-".join(["-" * row_w] + ["-" * w for w in widths]))
    for s in rows:
        out.append(" | ".join([row_text[s].rjust(row_w)]
                              + [cells[s, a].rjust(w) for a, w in zip(cols, widths)]))
    return out


def _physical_labels(results, config, rows):
    """weight: physical's table labels: path length with its unit, the time of flight
    where a refractive index is given, and n(x_R, S) when the direction is integrated."""
    if config is None or config.weight != "physical":
        return {}
    unit = config.length_unit
    if config.medium.refractive_index is not None:
        from fpi_cl.solvers.forward import time_of_flight_ns
        text = {s: f"{_num(s)} ({time_of_flight_ns(config, s):.4g} ns)" for s in rows}
        head = f"S {unit} (t)"
    else:
        text, head = {s: _num(s) for s in rows}, f"S {unit}"
    value = "n(x_R, S)" if config.receiver.integrate else "G_M"
    return {"row_head": head, "value_head": value, "row_text": text}


def format_table(results, config=None, device: Optional[str] = None) -> str:
    """The dissertation's layout: rows arclength, columns receiver angle (one column when
    the angle is not swept), cells 'value ±relative standard error'."""
    lines = _title(config, device) if config is not None else []
    rows, cols = _grid(results, config)
    by_key = {(r.arclength, r.receiver_angle_deg): r for r in results}
    cells = {(s, a): cell(by_key.get((s, a))) for s in rows for a in cols}
    swept = any(a is not None for a in cols)
    if lines:
        lines.append("")
    # Split wide sweeps into blocks of columns so each fits a terminal.
    row_w = max([1] + [len(_num(s)) for s in rows])
    blocks, block, width = [], [], row_w
    for a in cols:
        w = max(len(_num(a) + " deg") if a is not None else 3,
                max((len(cells[s, a]) for s in rows), default=0)) + 3
        if block and width + w > TABLE_WIDTH:
            blocks.append(block)
            block, width = [], row_w
        block.append(a)
        width += w
    if block:
        blocks.append(block)
    labels = _physical_labels(results, config, rows)
    for i, b in enumerate(blocks):
        if i:
            lines.append("")
        lines += _render_block(rows, b, cells, swept, **labels)

    if labels and config.receiver.integrate:
        notes = [f"value: n(x_R, S), photons per {config.length_unit}^3 at path length S per "
                 f"{config.length_unit} of path (a unit pencil impulse; the angle integral of G_M), "
                 "with its relative standard error; S: path length"
                 + ("; t: time of flight n S / c" if config.medium.refractive_index else "")]
    elif labels:
        notes = [f"value: G_M, per {config.length_unit}^3 per steradian per {config.length_unit} "
                 "of path (a unit pencil impulse), with its relative standard error; S: path length"
                 + ("; t: time of flight n S / c" if config.medium.refractive_index else "")
                 + ("; angle: receiver direction rotated about +z" if swept else "")]
    else:
        notes = ["value: G_M with its relative standard error; S: arclength"
                 + ("; angle: receiver direction rotated about +z" if swept else "")]
    if any(not r.feasible for r in results):
        notes.append("N/A: infeasible (no path of this arclength joins source and receiver); value 0")
    if any(unreliable(r) for r in results):
        notes.append(f"{MARK} effective sample size < {ESS_TRUSTED} or another warning: the error "
                     "bar is not reliable (--format json gives each warning)")
    if any(c == "-" for c in cells.values()):
        notes.append("-: not run (interrupted)")
    done = [r for r in results if r.feasible]
    if done:
        secs = sum(r.seconds for r in results)
        paths = sum(r.paths for r in done)
        low = min(done, key=lambda r: r.ess)
        where = f"S = {_num(low.arclength)}" + (
            f", {_num(low.receiver_angle_deg)} deg" if low.receiver_angle_deg is not None else "")
        rate = f", {paths / secs:.3g} paths/s" if secs > 0 else ""
        count = f"{len(results)} condition{'s' * (len(results) != 1)}"
        ess = (f"ESS {low.ess:.3g}" if len(done) == 1 else f"lowest ESS {low.ess:.3g} ({where})")
        notes.append(f"{count} in {secs:.3g} s{rate}; {ess}")
    lines.append("")
    lines += notes
    return "\n".join(lines) + "\n"


def format_rows_table(rows: list[dict]) -> str:
    """A plain aligned table of dicts (bench rows): keys as columns."""
    rows = [jsonable(r) for r in rows]
    if not rows:
        return "(no rows)\n"
    cols = []
    for r in rows:
        cols.extend(k for k in r if k not in cols)

    def fmt(v):
        if v is None:
            return "-"
        if isinstance(v, bool):
            return "yes" if v else "no"
        if isinstance(v, float):
            return f"{v:.4g}"
        return str(v)

    text = [[fmt(r.get(k)) for k in cols] for r in rows]
    widths = [max(len(k), *(len(t[i]) for t in text)) for i, k in enumerate(cols)]
    out = ["  ".join(k.rjust(w) for k, w in zip(cols, widths)),
           "  ".join("-" * w for w in widths)]
    out += ["  ".join(t.rjust(w) for t, w in zip(row, widths)) for row in text]
    return "\n".join(out) + "\n"


# --- files ----------------------------------------------------------------------------

MAX_NAME_BYTES = 200      # a file name, with room for the temporary name beside it (255)


def check_name(path: Path, key: str = "--out") -> None:
    """Names a file system cannot hold, refused before any work (one line, not OSError)."""
    text = str(path)
    if "\0" in text or any(ord(c) < 32 for c in text):
        raise UserError(f"{key}: the path holds control characters (NUL, newline, ...)")
    if any(len(part.encode("utf-8")) > MAX_NAME_BYTES for part in path.parts):
        raise UserError(f"{key}: a name in the path is longer than {MAX_NAME_BYTES} bytes")


def check_writable(path, inputs=(), key: str = "--out") -> Path:
    """Fail before a long run, not after it, if `path` cannot be written or is one of the
    run's `inputs` (a config written over by its own results). A link is written through."""
    path = Path(path)
    check_name(path, key)
    for source in inputs:
        if Path(source).exists() and path.exists() and os.path.samefile(source, path):
            raise UserError(f"{key}: {path} is the input file {source}; choose another name")
    path = _through_link(path)
    parent = path.parent if str(path.parent) else Path(".")
    if path.is_dir():
        raise UserError(f"{key}: {path} is a directory")
    if not parent.is_dir():
        raise UserError(f"{key}: {path}: directory {parent} does not exist")
    if not os.access(parent, os.W_OK):
        raise UserError(f"{key}: {path}: directory {parent} is not writable")
    return path


def write_atomic(path, text: str) -> None:
    """Write text to a temporary file beside `path`, then rename over it: readers never
    see a half-written file, and an error or Ctrl-C leaves any old file as it was."""
    def write_text(tmp: str) -> None:
        with open(tmp, "w", encoding="utf-8", newline="") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
    write_atomic_with(path, write_text)


def write_atomic_bytes(path, data: bytes) -> None:
    """write_atomic for bytes (PNG figures)."""
    def write_data(tmp: str) -> None:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
    write_atomic_with(path, write_data)


def prepare_out_dir(path) -> Path:
    """The --out folder, created if needed; fails (one line) before a long run when it is
    not a folder or cannot be written."""
    path = Path(path)
    check_name(path)
    if path.exists() and not path.is_dir():
        raise UserError(f"--out: {path} is not a directory")
    try:
        path.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise UserError(f"--out: cannot create {path} ({err.strerror or err.__class__.__name__})") from None
    if not os.access(path, os.W_OK):
        raise UserError(f"--out: {path} is not writable")
    return path


def _through_link(path: Path) -> Path:
    """A symbolic link's target (written in place of the link, which stays a link)."""
    return Path(os.path.realpath(path)) if path.is_symlink() else path


def write_atomic_with(path, write: Callable[[str], None], suffix: str = ".tmp") -> None:
    """`write(tmp)` writes the file at a temporary name beside `path`, which is then
    renamed over it (the mode an ordinary open() would give); any error removes it. A
    link at `path` is written through: its target gets the new file, the link stays."""
    path = _through_link(Path(path))
    parent = path.parent if str(path.parent) else Path(".")
    try:
        fd, tmp = tempfile.mkstemp(dir=parent, prefix=f".{path.name}.", suffix=suffix)
    except OSError as err:
        raise UserError(f"{path}: cannot write ({err.strerror or err.__class__.__name__})") from None
    os.close(fd)
    try:
        write(tmp)
        # mkstemp makes the file 0600; give it the mode an ordinary open() would have.
        try:
            mode = path.stat().st_mode & 0o7777
        except FileNotFoundError:
            umask = os.umask(0)
            os.umask(umask)
            mode = 0o666 & ~umask
        os.chmod(tmp, mode)
        os.replace(tmp, path)
    except BaseException as err:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        if isinstance(err, OSError):
            raise UserError(f"{path}: cannot write ({err.strerror or err.__class__.__name__})") from None
        raise


@contextmanager
def interrupts_deferred():
    """Ctrl-C inside the block waits for its end: writing results (or the partial results
    of a first Ctrl-C) must not be cut short by a second one. Yields a list that holds
    True when an interrupt came meanwhile; the previous handler is back afterwards."""
    caught = []
    try:
        previous = signal.signal(signal.SIGINT, lambda signum, frame: caught.append(True))
    except ValueError:          # not the main thread: signals cannot be handled here
        yield caught
        return
    try:
        yield caught
    finally:
        signal.signal(signal.SIGINT, previous)
