"""The measured tables of docs/physical.md: python -m fpi_cl.crosscheck.study [--quick].

Case (issue 12): μa 0.005, μs 1, g 0.9 per mm, n = 1, ε = 0, pencil source at the origin
along +x; receivers (9, 0, 0), (10.5, 0, 0) and (5, 5, 0) mm, each a region of voxels
within 2 mm (analog.Region: a ball on the axis, a ring off it); S = 20, 24, 28 mm.

Part 1, the conversion: the continuous analog (RTE) against MCX-CL at two voxel sizes,
gates 1 mm of path length wide (the analog reads each photon at a path length uniform in
the gate, as the gate averages). Part 2, the discretisation: the discrete walk at M = 66,
130, 258 for each placement against the continuous analog, paired (coupled.py), and its
extrapolation in M. Writes JSON and the markdown tables to --out (a folder).
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import time

import numpy as np

from fpi_cl.crosscheck.analog import PLACEMENTS, Medium, Region, continuous_density, richardson
from fpi_cl.crosscheck.coupled import coupled_density

RECEIVERS = [(9.0, 0.0, 0.0), (10.5, 0.0, 0.0), (5.0, 5.0, 0.0)]
PATH_LENGTHS = [20.0, 24.0, 28.0]
SEGMENTS = [66, 130, 258]
RADIUS = 2.0
ORDER = {"joints": 1, "joints-scaled": 1, "midpoint": 2, "trapezoid": 2}


def _pct(x, e):
    return f"{100 * x:+.2f} ± {100 * e:.2f}"


def part_mcx(medium, voxels, photons_mcx, photons_analog, repeats, seed, log):
    from fpi_cl.crosscheck.mcx import run_mcx
    rows = []
    for h in voxels:
        regions = [Region(p, RADIUS, h) for p in RECEIVERS]
        m = run_mcx(medium, regions, PATH_LENGTHS[0], PATH_LENGTHS[-1], gate_width=1.0,
                    photons=photons_mcx, repeats=repeats, seed=seed, voxel=h,
                    half_width=PATH_LENGTHS[-1] + 1.0)
        a = continuous_density(medium, regions, m.path_lengths, photons=photons_analog,
                               seed=seed + 7, gate_width=1.0)
        log(f"voxel {h} mm: MCX {m.photons} photons in {m.seconds:.0f} s, analog "
            f"{a.photons} in {a.seconds:.0f} s")
        for gi, s in enumerate(m.path_lengths):
            if not np.any(np.isclose(s, PATH_LENGTHS)):
                continue
            for r, p in enumerate(RECEIVERS):
                rel = m.value[r, gi] / a.value[r, gi] - 1.0
                err = (m.value[r, gi] / a.value[r, gi]) * np.hypot(
                    m.stderr[r, gi] / m.value[r, gi], a.stderr[r, gi] / a.value[r, gi])
                rows.append({"voxel": h, "S": float(s), "receiver": list(p),
                             "mcx": float(m.value[r, gi]), "mcx_err": float(m.stderr[r, gi]),
                             "analog": float(a.value[r, gi]),
                             "analog_err": float(a.stderr[r, gi]),
                             "rel": float(rel), "rel_err": float(err),
                             "total": float(m.totals[gi]),
                             "expected_total": float(m.expected_totals[gi])})
        rows[-1]["seconds_mcx"] = m.seconds
        rows[-1]["seconds_analog"] = a.seconds
    return rows


def part_discrete(medium, photons, seed, log):
    walks = [(m, p) for p in PLACEMENTS for m in SEGMENTS]
    regions = [Region(p, RADIUS, 0.5) for p in RECEIVERS]
    c = coupled_density(medium, regions, PATH_LENGTHS, walks, photons=photons, seed=seed)
    log(f"discrete walks: {c.photons} photons x {len(walks)} walks x {len(PATH_LENGTHS)} "
        f"path lengths in {c.seconds:.0f} s")
    rows = []
    for r, p in enumerate(RECEIVERS):
        for i, s in enumerate(c.path_lengths):
            base = c.value[r, i, 0]
            row = {"receiver": list(p), "S": float(s), "continuous": float(base),
                   "continuous_err": float(c.stderr[r, i, 0]), "walks": {}}
            for placement in PLACEMENTS:
                rel, err = [], []
                for m in SEGMENTS:
                    k = 1 + walks.index((m, placement))
                    rel.append(float(c.diff[r, i, k] / base))
                    err.append(float(c.diff_stderr[r, i, k] / base))
                # the relative differences are linear in the walks' values: extrapolate them
                ext, ext_err = richardson(rel, err, SEGMENTS, ORDER[placement])
                row["walks"][placement] = {"rel": rel, "rel_err": err, "extrapolated": ext,
                                           "extrapolated_err": ext_err}
            rows.append(row)
    return rows, c.seconds


def tables(medium, mcx_rows, disc_rows):
    out = []
    if mcx_rows:
        out.append("| voxel (mm) | S (mm) | receiver (mm) | MCX n (1/mm³) | analog n (1/mm³) | "
                   "MCX/analog − 1 (%) | MCX Σ n dV / e^{−μa S} |")
        out.append("|---|---|---|---|---|---|---|")
        for w in mcx_rows:
            out.append(f"| {w['voxel']} | {w['S']:g} | {tuple(w['receiver'])} | "
                       f"{w['mcx']:.4e} ± {w['mcx_err']:.1e} | "
                       f"{w['analog']:.4e} ± {w['analog_err']:.1e} | "
                       f"{_pct(w['rel'], w['rel_err'])} | "
                       f"{w['total'] / w['expected_total']:.4f} |")
        out.append("")
    if disc_rows:
        head = " | ".join(f"M = {m}" for m in SEGMENTS)
        out.append(f"| receiver (mm) | S (mm) | placement | {head} | extrapolated |")
        out.append("|---|---|---|" + "---|" * (len(SEGMENTS) + 1))
        for row in disc_rows:
            for placement in PLACEMENTS:
                w = row["walks"][placement]
                cells = " | ".join(_pct(x, e) for x, e in zip(w["rel"], w["rel_err"]))
                out.append(f"| {tuple(row['receiver'])} | {row['S']:g} | {placement} | {cells} | "
                           f"{_pct(w['extrapolated'], w['extrapolated_err'])} |")
        out.append("")
    return "\n".join(out)


def main(argv=None):
    ap = argparse.ArgumentParser(prog="python -m fpi_cl.crosscheck.study", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", default="docs/results/physical")
    ap.add_argument("--quick", action="store_true", help="a minute's version (noisy)")
    ap.add_argument("--parts", default="mcx,discrete")
    ap.add_argument("--mcx-photons", type=int, default=4_000_000)
    ap.add_argument("--analog-photons", type=int, default=4_000_000)
    ap.add_argument("--discrete-photons", type=int, default=2_000_000)
    ap.add_argument("--voxels", default="1,0.5")
    ap.add_argument("--seed", type=int, default=1)
    args = ap.parse_args(argv)
    if args.quick:
        args.mcx_photons = args.analog_photons = args.discrete_photons = 100_000
    medium = Medium(0.005, 1.0, 0.9)
    os.makedirs(args.out, exist_ok=True)
    parts = set(args.parts.split(","))

    def log(msg):
        print(msg, file=sys.stderr, flush=True)

    start = time.perf_counter()
    result = {"medium": dict(vars(medium)),
              "receivers": RECEIVERS, "radius_mm": RADIUS, "path_lengths": PATH_LENGTHS,
              "segments": SEGMENTS, "argv": sys.argv[1:]}
    mcx_rows, disc_rows = [], []
    if "mcx" in parts:
        voxels = [float(v) for v in args.voxels.split(",")]
        mcx_rows = part_mcx(medium, voxels, args.mcx_photons, args.analog_photons, 8,
                            args.seed, log)
        result["mcx"] = mcx_rows
    if "discrete" in parts:
        disc_rows, _ = part_discrete(medium, args.discrete_photons, args.seed, log)
        result["discrete"] = disc_rows
    result["seconds"] = time.perf_counter() - start
    tag = "_".join(sorted(parts))
    with open(os.path.join(args.out, f"study_{tag}.json"), "w") as f:
        json.dump(result, f, indent=1)
    text = tables(medium, mcx_rows, disc_rows)
    with open(os.path.join(args.out, f"study_{tag}.md"), "w") as f:
        f.write(text)
    print(text)
    log(f"total {result['seconds']:.0f} s")


if __name__ == "__main__":
    main()
