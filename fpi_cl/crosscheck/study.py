"""The measured tables of docs/physical.md: python -m fpi_cl.crosscheck.study [--quick].

Case (issue 12): μa 0.005, μs 1, g 0.9 per mm, n = 1, ε = 0, pencil source at the origin
along +x; receivers (9, 0, 0), (10.5, 0, 0) and (5, 5, 0) mm, each a region of voxels
within 2 mm (analog.Region: a ball on the axis, a ring off it); S = 20, 24, 28 mm.

Part 1, the conversion: the continuous analog (RTE) against MCX-CL at two voxel sizes,
over the same voxels, gates 1 mm of path length wide (the analog reads each photon at a
path length uniform in the gate, as the gate averages), at S and at S − h/2 (MCX's
booking delay). Part 2, the discretisation: the discrete walk at M = 66, 130, 258 for each
placement against the continuous analog, paired (coupled.py), with n weighted by a
biweight of radius 2 mm about the receiver, and its extrapolation in M. Writes JSON and
the markdown tables to --out (a folder).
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


def _ratio(num, num_err, den, den_err):
    if not (num > 0 and den > 0):          # an empty region (a receiver out of reach)
        return float("nan"), float("nan")
    q = num / den
    return float(q - 1.0), float(q * np.hypot(num_err / num, den_err / den))


def part_mcx(medium, voxels, photons_mcx, photons_analog, repeats, seed, log):
    """MCX at each voxel size against the RTE read at the gate (S) and half a voxel
    earlier (S − h/2, where MCX books its steps), then MCX/RTE(S) − 1 extrapolated
    linearly in h → 0 from the two voxel sizes."""
    from fpi_cl.crosscheck.mcx import run_mcx
    rows = []
    timing = {}
    for h in voxels:
        regions = [Region(p, RADIUS, h) for p in RECEIVERS]
        m = run_mcx(medium, regions, PATH_LENGTHS[0], PATH_LENGTHS[-1], gate_width=1.0,
                    photons=photons_mcx, repeats=repeats, seed=seed, voxel=h,
                    half_width=PATH_LENGTHS[-1] + 1.0)
        keep = [gi for gi, s in enumerate(m.path_lengths) if np.any(np.isclose(s, PATH_LENGTHS))]
        read = np.concatenate([m.path_lengths[keep], m.path_lengths[keep] - 0.5 * h])
        a = continuous_density(medium, regions, read, photons=photons_analog,
                               seed=seed + 7, gate_width=1.0)
        timing[h] = {"mcx_photons": m.photons, "mcx_seconds": m.seconds,
                     "analog_photons": a.photons, "analog_seconds": a.seconds}
        log(f"voxel {h} mm: MCX {m.photons} photons in {m.seconds:.0f} s, analog "
            f"{a.photons} in {a.seconds:.0f} s; delay {np.round(m.extra['delay'], 3)} mm")
        for j, gi in enumerate(keep):
            for r, p in enumerate(RECEIVERS):
                mv, me = m.value[r, gi], m.stderr[r, gi]
                rel, err = _ratio(mv, me, a.value[r, j], a.stderr[r, j])
                k = j + len(keep)
                rel_s, err_s = _ratio(mv, me, a.value[r, k], a.stderr[r, k])
                rows.append({"voxel": h, "S": float(m.path_lengths[gi]), "receiver": list(p),
                             "mcx": float(mv), "mcx_err": float(me),
                             "analog": float(a.value[r, j]), "analog_err": float(a.stderr[r, j]),
                             "rel": rel, "rel_err": err, "rel_delayed": rel_s,
                             "rel_delayed_err": err_s, "total": float(m.totals[gi]),
                             "expected_total": float(m.expected_totals[gi]),
                             "delay": float(m.extra["delay"][gi])})
    extrapolated = []
    if len(voxels) == 2:
        h1, h2 = voxels
        for w1 in rows:
            if w1["voxel"] != h1:
                continue
            w2 = next(w for w in rows if w["voxel"] == h2 and w["S"] == w1["S"]
                      and w["receiver"] == w1["receiver"])
            # rel(h) = rel(0) + c h through both sizes
            c1, c2 = h2 / (h2 - h1), -h1 / (h2 - h1)
            extrapolated.append({"S": w1["S"], "receiver": w1["receiver"],
                                 "rel": c1 * w1["rel"] + c2 * w2["rel"],
                                 "rel_err": float(np.hypot(c1 * w1["rel_err"], c2 * w2["rel_err"]))})
    return rows, extrapolated, timing


def part_discrete(medium, photons, seed, log):
    walks = [(m, p) for p in PLACEMENTS for m in SEGMENTS]
    regions = [Region(p, RADIUS, 0.5) for p in RECEIVERS]
    c = coupled_density(medium, regions, PATH_LENGTHS, walks, photons=photons, seed=seed,
                        kernel="biweight")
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
                    with np.errstate(invalid="ignore", divide="ignore"):    # empty regions
                        rel.append(float(c.diff[r, i, k] / base))
                        err.append(float(c.diff_stderr[r, i, k] / base))
                # the relative differences are linear in the walks' values: extrapolate them
                with np.errstate(invalid="ignore"):
                    ext, ext_err = richardson(rel, err, SEGMENTS, ORDER[placement])
                row["walks"][placement] = {"rel": rel, "rel_err": err, "extrapolated": ext,
                                           "extrapolated_err": ext_err}
            rows.append(row)
    return rows, c.seconds


def tables(medium, mcx_rows, mcx_ext, disc_rows):
    out = []
    if mcx_rows:
        out.append("| voxel h (mm) | S (mm) | receiver (mm) | MCX n (1/mm³) | RTE n (1/mm³) | "
                   "MCX/RTE(S) − 1 (%) | MCX/RTE(S − h/2) − 1 (%) | MCX Σ n dV / e^{−μa S} | "
                   "MCX delay (mm) |")
        out.append("|---|---|---|---|---|---|---|---|---|")
        for w in mcx_rows:
            out.append(f"| {w['voxel']} | {w['S']:g} | {tuple(w['receiver'])} | "
                       f"{w['mcx']:.4e} ± {w['mcx_err']:.1e} | "
                       f"{w['analog']:.4e} ± {w['analog_err']:.1e} | "
                       f"{_pct(w['rel'], w['rel_err'])} | "
                       f"{_pct(w['rel_delayed'], w['rel_delayed_err'])} | "
                       f"{w['total'] / w['expected_total']:.4f} | {w['delay']:.3f} |")
        out.append("")
    if mcx_ext:
        out.append("| S (mm) | receiver (mm) | MCX/RTE(S) − 1 at h → 0 (%) |")
        out.append("|---|---|---|")
        for w in mcx_ext:
            out.append(f"| {w['S']:g} | {tuple(w['receiver'])} | {_pct(w['rel'], w['rel_err'])} |")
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
    ap.add_argument("--sigma-a", type=float, default=0.005, help="μa, 1/mm")
    ap.add_argument("--sigma-b", type=float, default=1.0, help="μs, 1/mm")
    ap.add_argument("--g", type=float, default=0.9, help="HG anisotropy")
    args = ap.parse_args(argv)
    if args.quick:
        args.mcx_photons = args.analog_photons = args.discrete_photons = 40_000
    medium = Medium(args.sigma_a, args.sigma_b, args.g)
    os.makedirs(args.out, exist_ok=True)
    parts = set(args.parts.split(","))

    def log(msg):
        print(msg, file=sys.stderr, flush=True)

    start = time.perf_counter()
    result = {"medium": dict(vars(medium)),
              "receivers": RECEIVERS, "radius_mm": RADIUS, "path_lengths": PATH_LENGTHS,
              "segments": SEGMENTS, "argv": sys.argv[1:]}
    mcx_rows, mcx_ext, disc_rows = [], [], []
    if "mcx" in parts:
        voxels = [float(v) for v in args.voxels.split(",")]
        mcx_rows, mcx_ext, timing = part_mcx(medium, voxels, args.mcx_photons,
                                             args.analog_photons, 8, args.seed, log)
        result.update({"mcx": mcx_rows, "mcx_extrapolated": mcx_ext, "mcx_timing": timing})
    if "discrete" in parts:
        disc_rows, seconds = part_discrete(medium, args.discrete_photons, args.seed, log)
        result.update({"discrete": disc_rows, "discrete_seconds": seconds,
                       "discrete_photons": args.discrete_photons})
    result["seconds"] = time.perf_counter() - start
    tag = "_".join(sorted(parts))
    with open(os.path.join(args.out, f"study_{tag}.json"), "w") as f:
        json.dump(result, f, indent=1)
    text = tables(medium, mcx_rows, mcx_ext, disc_rows)
    with open(os.path.join(args.out, f"study_{tag}.md"), "w") as f:
        f.write(text)
    print(text)
    log(f"total {result['seconds']:.0f} s")


if __name__ == "__main__":
    main()
