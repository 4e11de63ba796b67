// The forward solver (docs/method.md §5.8) for `weight: physical`: walks drawn forward
// from the normalised joint kernel (the discrete photon walk itself, so its K factors
// cancel), closed on the receiver by the last two direction changes, which are solved
// for on their circle instead of drawn. Mirror and oracle: fpi_cl/reference/forward.py
// (the derivation, the same names, the same Philox uniforms).
//
// Build options: real.clh's, FPI_SEGMENTS (M), FPI_CHUNK, weights.clh's (the full K of
// the closing joints when ε > 0), and
//   FPI_PHYS_CLOSURE    0: directions change only where a joint scatters (ε = 0), the
//                          closing pair is the last two scatterings, weighed by p_HG(g^k);
//                       1: every joint turns (vMF(1/ε²) when k = 0), the closing pair is
//                          the last two tangents, weighed by the full K;
//   FPI_PHYS_INTEGRATE  1: the receiver direction is integrated (n(x_R, S));
//                       0: it is ω_R, and the last change's output is pinned to it;
//   FPI_PHYS_TRAPEZOID  1 (`placement: trapezoid`, ε = 0): half-strength joints (mean
//                          σ_b Δs/2) at the source and, with ω_R fixed, at the receiver:
//                          the trapezoidal rule for the Poisson process of scatterings,
//                          second order in Δs where the joints alone are first order.
//   FPI_PHYS_GUIDE      1 (`forward: {guide: diffusion}`): the scatterings before the
//                          closing pair draw their direction from a mixture of HG(g^k)
//                          (share `defensive`) and a vMF tilted toward the receiver by the
//                          diffusion approximation's pull, and weigh p_HG / q (below);
//                       2 (`guide: bridge`, ε = 0, direction integrated): the same mixture,
//                          tilted by the Gaussian bridge of the walk's own remaining runs
//                          (bridge_log_contribution).
//   FPI_PHYS_VOXEL      1 (`receiver.voxel`, direction integrated): n averaged over the
//                          axis-aligned cube of side `receiver_side` (in Δs) about the
//                          receiver; each path ends at its own uniform point of it (three
//                          uniforms of stream + 2), so the mean is the cube's average.
// Draws (in joint order): stream `stream`, one uniform per joint (its count k, read twice: once to count
// the changes, once on the walk); stream + 1, two per joint (cos θ, azimuth; three with
// FPI_PHYS_GUIDE: then the mixture's choice), then ψ.
#ifndef FPI_PHYS_VOXEL
#define FPI_PHYS_VOXEL 0
#endif
#ifndef FPI_PHYS_TRAPEZOID
#define FPI_PHYS_TRAPEZOID 0
#endif
#ifndef FPI_PHYS_GUIDE
#define FPI_PHYS_GUIDE 0
#endif
#define GUIDE_DIFFUSION 1
#define GUIDE_BRIDGE 2

#include "real.clh"
#include "frame.clh"
#include "philox.clh"
#include "vmf.clh"
#include "physical.clh"
#include "weights.clh"
#include "records.clh"

#define LOG_TWO_PI_F R(1.8378770664093453)

typedef struct {
    real mean;       // σ_b Δs
    real g;
    real kappa;      // 1/ε² (unused for FPI_PHYS_CLOSURE 0)
    real guide_pull; // FPI_PHYS_GUIDE: the tilt's κ per unit |D|/s (host: guide_pull)
    real guide_defensive;   // the HG(g^k) share of the mixture
} PhysicalParams;

#if FPI_PHYS_GUIDE
// A scattering's direction toward the receiver (docs/method.md §5.8, the diffusion guide).
// In the diffusion approximation the walk still to go from x, with s segments left, ends
// at the receiver with a density ∝ exp(−|D|²/(4 𝒟 s)), D = target − x; weighing the next
// direction T' by it at the mean free run ℓ ahead is the tilt exp(κ_t T'·D̂), κ_t =
// guide_pull |D|/s. HG(g^k) is stood in for by the vMF of its mean cosine (Banerjee et
// al.'s κ ≈ ḡ(3 − ḡ²)/(1 − ḡ²)), so the tilted law is vMF(κ_g d + κ_t D̂), a density the
// kernel evaluates exactly; the HG share keeps p_HG/q ≤ 1/defensive.
inline vec3 guide_draw(vec3 d, realv gk, vec3 to_target, realv dist, realv pull,
                       const PhysicalParams *pp, realv u_c, realv u_phi, realv u_m,
                       realv *log_ratio);

// The diffusion guide's tilt: κ_t = guide_pull |D| / s.
inline vec3 guide_turn(vec3 d, realv gk, vec3 to_target, realv left, const PhysicalParams *pp,
                       realv u_c, realv u_phi, realv u_m, realv *log_ratio)
{
    realv dist = v3_length(to_target);
    return guide_draw(d, gk, to_target, dist, pp->guide_pull * dist / fmax(left, R(1.0)), pp,
                      u_c, u_phi, u_m, log_ratio);
}

// The mixture a HG(gk) about d + (1 − a) vMF(κ_g d + pull D̂), a = guide_defensive; returns
// the draw and log p_HG/q at it.
inline vec3 guide_draw(vec3 d, realv gk, vec3 to_target, realv dist, realv pull,
                       const PhysicalParams *pp, realv u_c, realv u_phi, realv u_m,
                       realv *log_ratio)
{
    realv kg = gk * (R(3.0) - gk * gk) / (R(1.0) - gk * gk);
    vec3 v = v3_madd(v3_scale(kg, d), pull / fmax(dist, (realv)(REAL_TINY)), to_target);
    realv kv = v3_length(v);
    vec3 mean = v3_select(kv > R(1e-12), v3_scale(R(1.0) / fmax(kv, (realv)(REAL_TINY)), v), d);
    maskv take_hg = u_m < pp->guide_defensive;
    vec3 x = v3_select(take_hg, hg_sample(d, gk, u_c, u_phi), vmf_sample(mean, kv, u_c, u_phi));
    vec3 e = v3_sub(x, d);
    realv log_hg = hg_log_pdf(v3_dot(e, e), gk);
    realv q = pp->guide_defensive * exp(log_hg)
            + (R(1.0) - pp->guide_defensive) * vmf_pdf(x, mean, kv, vmf_norm(kv));
    *log_ratio = log_hg - log(q);
    return x;
}
#endif

inline vec3 forward_turn(vec3 d, realv k, const PhysicalParams *pp, realv u_c, realv u_phi)
{
    vec3 hg = hg_sample(d, pow((realv)(pp->g), fmax(k, R(1.0))), u_c, u_phi);
#if FPI_PHYS_CLOSURE
    vec3 narrow = vmf_sample(d, (realv)(pp->kappa), u_c, u_phi);
#else
    vec3 narrow = d;
#endif
    return v3_select(k > R(0.0), hg, narrow);
}

inline realv log_closing_factor(vec3 x, vec3 y, realv k, const PhysicalParams *pp,
                                const WeightParams *wp)
{
    vec3 e = v3_sub(y, x);
    realv t = v3_dot(e, e);
#if FPI_PHYS_CLOSURE
    return joint_log_weight(wp, t);
#else
    return hg_log_pdf(t, pow((realv)(pp->g), fmax(k, R(1.0))));
#endif
}

// The walk's state between joints (pass 2).
typedef struct {
    vec3 d;            // the current direction
    vec3 before_a;     // the direction into the closing pair's first joint
    realv seen;        // direction changes so far
    realv k_a, k_b, k_p;
    realv log_guide;   // Σ log p_HG/q of the guided scatterings (FPI_PHYS_GUIDE)
} WalkState;

// Whether a joint with k scatterings changes the direction (ε > 0: every joint turns).
inline maskv is_change(realv k)
{
#if FPI_PHYS_CLOSURE
    return MASK_ALL;
#else
    return k > R(0.0);
#endif
}

// A walk leaving the source along omega_s, before any change.
inline WalkState walk_start(vec3 omega_s)
{
    WalkState w;
    w.d = omega_s;
    w.before_a = omega_s;
    w.seen = w.k_a = w.k_b = w.k_p = w.log_guide = (realv)(R(0.0));
    return w;
}

// Count a joint's direction change, and note the closing joints' counts and the direction
// into the pair.
inline void note_change(WalkState *w, maskv change, realv k, realv a_index, realv b_index)
{
    realv seen_new = w->seen + (change ? (realv)(R(1.0)) : (realv)(R(0.0)));
    maskv at_a = change && seen_new == a_index;
    w->before_a = v3_select(at_a, w->d, w->before_a);
    w->k_a = at_a ? k : w->k_a;
    w->k_b = (change && seen_new == b_index) ? k : w->k_b;
    w->k_p = (change && seen_new == b_index + R(1.0)) ? k : w->k_p;
    w->seen = seen_new;
}

// One joint of pass 2 (Poisson mean `mean`): replay its count, draw its direction if it is
// a change before the closing pair, note the closing joints' counts. `to_target` is
// target − x at the joint and `left` the segments after it (for FPI_PHYS_GUIDE).
inline void walk_joint(WalkState *w, real mean, DrawStream *counts, DrawStream *dirs,
                       realv a_index, realv b_index, const PhysicalParams *pp,
                       vec3 to_target, realv left)
{
    realv k = poisson_sample(mean, draws_next(counts));
    realv u_c = draws_next(dirs), u_phi = draws_next(dirs);
    maskv change = is_change(k);
    realv seen_new = w->seen + (change ? (realv)(R(1.0)) : (realv)(R(0.0)));
    maskv forward = change && seen_new < a_index;
#if FPI_PHYS_GUIDE == GUIDE_DIFFUSION
    realv u_m = draws_next(dirs), log_ratio;
    vec3 guided = guide_turn(w->d, pow((realv)(pp->g), fmax(k, R(1.0))), to_target, left, pp,
                             u_c, u_phi, u_m, &log_ratio);
    maskv steer = forward && k > R(0.0);
    w->log_guide += steer ? log_ratio : (realv)(R(0.0));
    w->d = v3_select(steer, guided,
                     v3_select(forward, forward_turn(w->d, k, pp, u_c, u_phi), w->d));
#else
    w->d = v3_select(forward, forward_turn(w->d, k, pp, u_c, u_phi), w->d);
#endif
    note_change(w, change, k, a_index, b_index);
}

// The closing pair on its circle: log(2π/(n_a n_b |r|)) plus both closing factors, for the
// span r the pair must carry; *feasible and the second direction *b_out for the caller.
inline realv closing_log_weight(vec3 r, realv n_a, realv n_b, realv a_index, vec3 before_a,
                                realv k_a, realv k_b, realv u_psi, const PhysicalParams *pp,
                                const WeightParams *wp, maskv *feasible, vec3 *b_out)
{
    realv len = v3_length(r);
    realv na = fmax(n_a, R(1.0)), nb = fmax(n_b, R(1.0)), lsafe = fmax(len, (realv)(REAL_TINY));
    realv cos_a = (len * len + na * na - nb * nb) / (R(2.0) * na * lsafe);
    *feasible = a_index >= R(1.0) && n_a > R(0.0) && n_b > R(0.0) && fabs(cos_a) < R(1.0)
                && len > R(0.0);
    cos_a = clamp(cos_a, R(-1.0), R(1.0));
    vec3 axis = axis_of(r, len), e1, e2;
    frame_basis(axis, &e1, &e2);
    vec3 a = v3_madd(v3_scale(cos_a, axis), sqrt(R(1.0) - cos_a * cos_a), circle_dir(u_psi, e1, e2));
    vec3 b = v3_sub(r, v3_scale(na, a));
    b = v3_scale(R(1.0) / fmax(v3_length(b), (realv)(REAL_TINY)), b);
    *b_out = b;
    return LOG_TWO_PI_F - log(na * nb * lsafe)
           + log_closing_factor(before_a, a, k_a, pp, wp) + log_closing_factor(a, b, k_b, pp, wp);
}

inline realv count_change(real mean, DrawStream *counts)
{
    return is_change(poisson_sample(mean, draws_next(counts))) ? (realv)(R(1.0)) : (realv)(R(0.0));
}

// log of each lane's contribution without the host's Δs^{-3} e^{-σ_a S}; -inf for 0.
// Joints in draw order: the source's (FPI_PHYS_TRAPEZOID, mean/2), the M − 1 interior
// ones (mean), the receiver's (FPI_PHYS_TRAPEZOID with ω_R fixed, mean/2).
inline realv forward_log_contribution(ulong first, uint key_lo, uint key_hi, uint stream,
                                      vec3 target, vec3 omega_s, vec3 omega_r,
                                      const PhysicalParams *pp, const WeightParams *wp)
{
    DrawStream counts, dirs;
    real end_mean = R(0.5) * pp->mean;      // the half-strength end joints (trapezoid)
    // pass 1: how many direction changes each path has
    draws_init(&counts, first, key_lo, key_hi, stream);
    realv changes = (realv)(R(0.0));
#if FPI_PHYS_TRAPEZOID
    changes += count_change(end_mean, &counts);
#endif
    for (int j = 0; j < FPI_SEGMENTS - 1; ++j)
        changes += count_change(pp->mean, &counts);
#if FPI_PHYS_TRAPEZOID && !FPI_PHYS_INTEGRATE
    changes += count_change(end_mean, &counts);
#endif
#if FPI_PHYS_INTEGRATE
    realv a_index = changes - R(1.0);
#else
    realv a_index = changes - R(2.0);
#endif
    realv b_index = a_index + R(1.0);
    // pass 2: the walk, replaying the counts
    draws_init(&counts, first, key_lo, key_hi, stream);
    draws_init(&dirs, first, key_lo, key_hi, stream + 1u);
    WalkState w = walk_start(omega_s);
    vec3 known = v3_zero();
    realv n_a = (realv)(R(0.0)), n_b = n_a, n_p = n_a;
#if FPI_PHYS_TRAPEZOID
    walk_joint(&w, end_mean, &counts, &dirs, a_index, b_index, pp, target,
               (realv)((real)(FPI_SEGMENTS)));
#endif
    for (int i = 0; i < FPI_SEGMENTS; ++i) {
        maskv known_run = w.seen < a_index;
        known = v3_add(known, v3_select(known_run, w.d, v3_zero()));
        n_a += w.seen == a_index ? (realv)(R(1.0)) : (realv)(R(0.0));
        n_b += w.seen == b_index ? (realv)(R(1.0)) : (realv)(R(0.0));
        n_p += w.seen > b_index ? (realv)(R(1.0)) : (realv)(R(0.0));
        // before the closing pair `known` is the joint's position
        if (i < FPI_SEGMENTS - 1)
            walk_joint(&w, pp->mean, &counts, &dirs, a_index, b_index, pp, v3_sub(target, known),
                       (realv)((real)(FPI_SEGMENTS - 1 - i)));
    }
#if FPI_PHYS_TRAPEZOID && !FPI_PHYS_INTEGRATE
    walk_joint(&w, end_mean, &counts, &dirs, a_index, b_index, pp, v3_sub(target, known),
               (realv)(R(0.0)));
#endif
    vec3 before_a = w.before_a;
    realv k_a = w.k_a, k_b = w.k_b, k_p = w.k_p;
    realv u_psi = draws_next(&dirs);
    vec3 r = v3_sub(target, known);
#if !FPI_PHYS_INTEGRATE
    r = v3_sub(r, v3_scale(n_p, omega_r));
#endif
    maskv feasible;
    vec3 b;
    realv lw = closing_log_weight(r, n_a, n_b, a_index, before_a, k_a, k_b, u_psi, pp, wp,
                                  &feasible, &b);
#if !FPI_PHYS_INTEGRATE
    lw += log_closing_factor(b, omega_r, k_p, pp, wp);
#endif
#if FPI_PHYS_GUIDE == GUIDE_DIFFUSION
    lw += w.log_guide;
#endif
    return feasible ? lw : (realv)(-INFINITY);
}

#if FPI_PHYS_GUIDE == GUIDE_BRIDGE
// The bridge guide (ε = 0, direction integrated; docs/method.md §5.8). The scatterings'
// counts are drawn first (pass 1), so every run's length n_c is known before the walk; what
// is left to go after run c, Σ_{c'>c} n_{c'} T_{c'}, has covariance V_c I, V_c = Σ_{c'>c}
// n_{c'}²/3 (isotropic runs), and its Gaussian approximation tilts run c's direction by
// κ_t = n_c |D| / V_c toward the span D still to go. A run's direction is drawn when the
// run ends (at the next change, where n_c is known), with that joint's uniforms (three:
// cos θ, azimuth, the mixture's choice); Q = Σ n_c² over all changes comes from pass 1.
// The source's run keeps ω_S; the closing pair is the last two changes, as without a guide.
inline realv bridge_log_contribution(ulong first, uint key_lo, uint key_hi, uint stream,
                                     vec3 target, vec3 omega_s, const PhysicalParams *pp,
                                     const WeightParams *wp)
{
    DrawStream counts, dirs;
    draws_init(&counts, first, key_lo, key_hi, stream);
    realv changes = (realv)(R(0.0)), q_total = changes, last = changes;
    for (int j = 1; j < FPI_SEGMENTS; ++j) {
        maskv change = is_change(poisson_sample(pp->mean, draws_next(&counts)));
        realv run = (realv)((real)j) - last;
        q_total += (change && changes > R(0.0)) ? run * run : (realv)(R(0.0));
        last = change ? (realv)((real)j) : last;
        changes += change ? (realv)(R(1.0)) : (realv)(R(0.0));
    }
    realv end_run = (realv)((real)(FPI_SEGMENTS)) - last;
    q_total += changes > R(0.0) ? end_run * end_run : (realv)(R(0.0));
    realv a_index = changes - R(1.0), b_index = changes;
    draws_init(&counts, first, key_lo, key_hi, stream);
    draws_init(&dirs, first, key_lo, key_hi, stream + 1u);
    WalkState w = walk_start(omega_s);
    vec3 known = v3_zero();
    realv prev = w.seen, prev_k = w.seen, done_sq = w.seen, n_a = w.seen;
    for (int j = 1; j < FPI_SEGMENTS; ++j) {
        realv k = poisson_sample(pp->mean, draws_next(&counts));
        realv u_c = draws_next(&dirs), u_phi = draws_next(&dirs), u_m = draws_next(&dirs);
        maskv change = is_change(k);
        realv run = (realv)((real)j) - prev;
        // the run ending here is change number `seen`'s (0: the source's)
        maskv ends_source = change && w.seen == R(0.0);
        maskv ends_forward = change && w.seen >= R(1.0) && w.seen < a_index;
        vec3 to_go = v3_sub(target, known);
        realv dist = v3_length(to_go);
        realv later = fmax(q_total - done_sq - run * run, R(1e-9)) * R(0.3333333333333333);
        realv log_ratio;
        vec3 t = guide_draw(w.d, pow((realv)(pp->g), fmax(prev_k, R(1.0))), to_go, dist,
                            run * dist / later, pp, u_c, u_phi, u_m, &log_ratio);
        w.log_guide += ends_forward ? log_ratio : (realv)(R(0.0));
        w.d = v3_select(ends_forward, t, w.d);
        known = v3_add(known, v3_select(ends_source || ends_forward, v3_scale(run, w.d), v3_zero()));
        done_sq += ends_forward ? run * run : (realv)(R(0.0));
        n_a = (change && w.seen == a_index) ? run : n_a;
        note_change(&w, change, k, a_index, b_index);
        prev = change ? (realv)((real)j) : prev;
        prev_k = change ? k : prev_k;
    }
    realv n_b = (realv)((real)(FPI_SEGMENTS)) - prev;       // the last change is the pair's second
    realv u_psi = draws_next(&dirs);
    maskv feasible;
    vec3 b;
    realv lw = closing_log_weight(v3_sub(target, known), n_a, n_b, a_index, w.before_a, w.k_a,
                                  w.k_b, u_psi, pp, wp, &feasible, &b);
    return feasible ? lw + w.log_guide : (realv)(-INFINITY);
}
#endif

// Work-item i handles the chunk of FPI_CHUNK consecutive paths [i C, (i + 1) C), as the
// generation kernel does (generate_kernel.clh), so records merge the same way.
// target4 = (x_R − x_S)/Δs.
__kernel void forward(const ulong first_chunk, const ulong n_paths,
                      const uint key_lo, const uint key_hi, const uint stream,
                      const real4 target4, const real4 omega_s4, const real4 omega_r4,
                      const real phys_mean, const real phys_g, const real phys_kappa,
                      const real guide_pull, const real guide_defensive,
                      const real receiver_side,
                      WEIGHT_PARAM_ARGS,
                      __global double *group_records, __local double *scratch)
{
    WeightParams wp = WEIGHT_PARAMS_INIT;
    PhysicalParams pp = {phys_mean, phys_g, phys_kappa, guide_pull, guide_defensive};
    vec3 target = v3_arg(target4), omega_s = v3_arg(omega_s4), omega_r = v3_arg(omega_r4);
    Record rec = record_empty();
    ulong chunk_start = (first_chunk + get_global_id(0)) * FPI_CHUNK;
    for (int j = 0; j < FPI_CHUNK; j += FPI_LANES) {
        ulong first = chunk_start + (ulong)j;
        if (first < n_paths) {
            vec3 end = target;
#if FPI_PHYS_VOXEL
            DrawStream spot;
            draws_init(&spot, first, key_lo, key_hi, stream + 2u);
            realv ux = draws_next(&spot), uy = draws_next(&spot), uz = draws_next(&spot);
            end = v3_madd(target, (realv)(receiver_side),
                          v3(ux - R(0.5), uy - R(0.5), uz - R(0.5)));
#endif
#if FPI_PHYS_GUIDE == GUIDE_BRIDGE
            realv lw = bridge_log_contribution(first, key_lo, key_hi, stream, end, omega_s,
                                               &pp, &wp);
#else
            realv lw = forward_log_contribution(first, key_lo, key_hi, stream, end,
                                                omega_s, omega_r, &pp, &wp);
#endif
            record_add_lanes(&rec, lw, first, n_paths);
        }
    }
    group_reduce_store(rec, scratch, group_records);
}
