// Rendering kernel (docs/method.md §6): a beam emitter, an image-plane receiver, heterogeneous media.
//
// Pixel p (row-major, row 0 at the top) estimates
//   irradiance: E(x_p) = ∫_{ω·n>0} L(x_p, ω) cos θ dω,   average: (1/2π) ∫_{ω·n>0} L dω,
//   L(x_p, ω) = ∫_{S_min(ω)}^{S_max(ω)} G_M(S, x_p, ω, x_S, ω_S) dS,
// with one path per (pixel, sample): ω from the cosine-weighted (irradiance) or uniform
// (average) hemisphere about n, S = S_min + u (S_max - S_min), S_max = factor · S_min, with
// u from p(u) on (0, 1] (uniform, or with FPI_ARCLENGTH_LOG a uniform/log-uniform
// mixture), then a path from the generator for that boundary condition. The contribution is
//   Δs^-3 ∏F · W · (S_max - S_min) / p(u) · (π for irradiance, 1 for average),
// each factor the inverse of a known density, so the mean is unbiased for the integral.
// S_min(ω) is the positive root of eq. 6.2: a S² + b S + c = 0 with
// a = |ω_S + ω|² - (M-2)², b = -2M (ω_S + ω)·(x_p - x_S), c = M² |x_p - x_S|²;
// for S > S_min, |q| < N (a < 0 for M >= 5, so exactly one root is positive).
//
// Random numbers: key = seed; counter = (sample index, 0, draw block, stream = pixel
// index). A path draws u_θ, u_φ, u_S, then the generator's uniforms.
// Work-item i covers samples [c C, (c + 1) C) of pixel i >> items_log2, c = its low
// bits (C = FPI_CHUNK); records merge along the canonical pairwise tree (reduce.clh).
//
// Weights (docs/method.md §3): each joint j at x_{j+1} gets K(λ(x_{j+1}), |T_{j+1} - T_j|²) with
// λ = σ_b Δs N_p from the local σ_b (media_weights.clh), and each segment i the
// attenuation e^{-σ_t Δs} with σ_t at its end point x_{i+1} (media.clh).
//
// Build options: see real.clh, paths.clh, media.clh, media_weights.clh; FPI_SEGMENTS (M),
// FPI_CHUNK, FPI_COSINE (1 irradiance, 0 average), FPI_ARCLENGTH_LOG, FPI_UNIT_WEIGHT
// (1: W ≡ 1, the random-flight check of the sampling, used by the tests).
#include "real.clh"
#include "philox.clh"
#include "frame.clh"
#include "lens.clh"
#include "media_weights.clh"
#include "media.clh"

#ifndef FPI_UNIT_WEIGHT
#define FPI_UNIT_WEIGHT 0
#endif

#define LOG_PI R(1.1447298858494002)

#ifndef FPI_ARCLENGTH_LOG
#define FPI_ARCLENGTH_LOG 0
#endif
#define ARC_DEFENSIVE R(0.1)
#define ARC_LOG_U_MIN R(-16.11809565095832)     // log(1e-7)

// The path sink: tracks the world position of the joint the next step leaves from
// (x_1 + Δs Σ steps) and weighs each joint and segment there as the steps arrive.
typedef struct {
    const MediaWeights *mw;
    const Media *md;
    vec3 pos;               // x_{j+1}: where joint j (the turn into the next step) sits
    vec3 prev;              // T_j: ω_S before the first step
    realv ds;               // Δs
    realv lambda_per_sigma; // Δs N_p: λ = σ_b Δs N_p
    realv log_weight;
} RenderSink;

// Joint at sink->pos (turn prev -> next) and the attenuation of the segment ending there.
inline void weigh_point(RenderSink *sink, vec3 next)
{
#if !FPI_UNIT_WEIGHT
    realv sa, sb;
    media_at(sink->md, sink->pos, &sa, &sb);
    vec3 turn = v3_sub(next, sink->prev);
    sink->log_weight += media_joint_log_weight(sink->mw, sb * sink->lambda_per_sigma,
                                               v3_dot(turn, turn))
                        - (sa + sb) * sink->ds;
#endif
}

inline void path_sink_step(RenderSink *sink, vec3 step)
{
    weigh_point(sink, step);
    sink->pos = v3_madd(sink->pos, sink->ds, step);
    sink->prev = step;
}

#define PATH_SINK RenderSink
#include "paths.clh"
#include "reduce.clh"

typedef struct {
    vec3 xs, ws;        // emitter position and direction
    vec3 n, e1, e2;     // receiver normal and a frame around it
    real span_factor;   // S_max / S_min - 1
    real phase_norm;    // N_p
} Scene;

inline vec3 v3_bcast(real4 v) { return v3((realv)(v.x), (realv)(v.y), (realv)(v.z)); }

inline Scene scene_make(real4 xs, real4 ws, real4 n, real span_factor, real phase_norm)
{
    Scene sc;
    sc.xs = v3_bcast(xs);
    sc.ws = v3_bcast(ws);
    sc.n = v3_bcast(n);
    frame_basis(sc.n, &sc.e1, &sc.e2);
    sc.span_factor = span_factor;
    sc.phase_norm = phase_norm;
    return sc;
}

// One sample per lane at receiver point xr: the log of its contribution (-inf where it
// contributes 0), with the arrival direction, S and S_min it drew.
inline realv render_sample(DrawStream *ds, vec3 xr, const Scene *sc, const MediaWeights *mw,
                           const Media *md, vec3 *omega_out, realv *s_out, realv *s_min_out)
{
    realv u_t = draws_next(ds), u_p = draws_next(ds), u_s = draws_next(ds);
#if FPI_COSINE
    realv sin_t = sqrt(u_t), cos_t = sqrt(fmax(R(1.0) - u_t, R(0.0)));   // pdf cos θ / π
    const real log_dir = LOG_PI;
#else
    realv cos_t = u_t, sin_t = sqrt(fmax(R(1.0) - u_t * u_t, R(0.0)));   // pdf 1 / 2π
    const real log_dir = R(0.0);      // (1/2π) / (1/2π)
#endif
    vec3 omega = v3_madd(v3_scale(sin_t, circle_dir(u_p, sc->e1, sc->e2)), cos_t, sc->n);

    const real m = (real)FPI_SEGMENTS, nf = (real)FPI_N_FREE;
    vec3 d = v3_sub(xr, sc->xs);
    vec3 w = v3_add(sc->ws, omega);
    realv a = v3_dot(w, w) - nf * nf;
    realv b = R(-2.0) * m * v3_dot(w, d);
    realv c = m * m * v3_dot(d, d);
    realv root = sqrt(fmax(b * b - R(4.0) * a * c, R(0.0)));
    realv qq = R(-0.5) * (b + copysign(root, b));      // the roots qq/a, c/qq: no cancellation
    maskv ok = (c > R(0.0)) & (qq != R(0.0));
    qq = ok ? qq : (realv)(R(1.0));
    realv r1 = qq / a, r2 = c / qq;
    realv s_min = fmax(r1, r2), s_neg = fmin(r1, r2);
    realv span = sc->span_factor * s_min;
    // S = S_min + u span with u from the arclength density p(u) on (0, 1].
#if FPI_ARCLENGTH_LOG
    // A defensive mixture: uniform with weight w, else log-uniform on [u_min, 1], where
    // G(S) peaks for near-straight paths (u ~ ε²); one uniform picks the branch and u.
    const real wf = ARC_DEFENSIVE, log_u_min = ARC_LOG_U_MIN;
    maskv flat = u_s <= wf;
    realv u_flat = u_s / wf;
    realv u_log = exp(log_u_min * (R(1.0) - (u_s - wf) / (R(1.0) - wf)));
    realv u = flat ? u_flat : u_log;
    realv log_pdf = log(wf + (u >= exp(log_u_min) ? (R(1.0) - wf) / (-log_u_min * u)
                                                    : (realv)(R(0.0))));
#else
    realv u = u_s;
    const real log_pdf = R(0.0);
#endif
    realv s = s_min + u * span;
    // N - |q| = -a (S - S_min)(S - S_neg) / (S² (N + |q|)) with S - S_min = u_S · span
    // exact: near S_min the path is nearly straight and |q| ≈ N to many digits.
    vec3 q = v3_sub(v3_scale(m / s, d), w);
    realv qlen = v3_length(q);
    realv slack = -a * (u * span) * (s - s_neg) / (s * s * (nf + qlen));
    ok = ok & (span > R(0.0)) & isfinite(slack) & isfinite(qlen);
    // Lanes that cannot contribute get a harmless path (their result is discarded).
    q = v3_select(ok, q, v3((realv)(R(0.5) * nf), (realv)(R(0.0)), (realv)(R(0.0))));
    slack = ok ? fmin(slack, nf) : (realv)(R(0.5) * nf);
    s = ok ? s : (realv)(m);
    realv dsl = s / m;

    RenderSink sink = {mw, md, v3_madd(sc->xs, dsl, sc->ws), sc->ws, dsl, dsl * sc->phase_norm,
                       (realv)(R(0.0))};
    maskv valid;
    realv log_factor = generate_path_lanes(ds, q, slack, &sink, &valid);
    weigh_point(&sink, omega);                   // the last joint, at x_{M-1}, into ω
#if !FPI_UNIT_WEIGHT
    realv sa, sb;
    media_at(md, xr, &sa, &sb);                  // the last segment ends at x_M = x_p
    sink.log_weight -= (sa + sb) * dsl;
#endif
    realv lc = sink.log_weight + log_factor - R(3.0) * log(dsl) + log(span) - log_pdf + log_dir;
    *omega_out = omega;
    *s_out = s;
    *s_min_out = s_min;
    return (valid & ok) ? lc : (realv)(-INFINITY);
}

#define SCENE_ARGS \
    const real4 emitter4, const real4 emitter_dir4, const real4 normal4, \
    const real span_factor, const real phase_norm
#define SCENE_INIT scene_make(emitter4, emitter_dir4, normal4, span_factor, phase_norm)

// Pixel centres: corner + (column + 1/2) col_step + (row + 1/2) row_step.
#define PLANE_ARGS const uint columns, const real4 corner4, const real4 col_step4, const real4 row_step4

inline vec3 pixel_centre(ulong pixel, uint columns, real4 corner, real4 col_step, real4 row_step)
{
    real col = (real)(pixel % columns) + R(0.5), row = (real)(pixel / columns) + R(0.5);
    return v3_bcast(corner + col * col_step + row * row_step);
}

__kernel void render(const ulong first_item, const ulong n_pixels, const uint items_log2,
                     const ulong spp, const uint key_lo, const uint key_hi,
                     PLANE_ARGS, SCENE_ARGS, MEDIA_ARGS, MEDIA_WEIGHT_ARGS,
                     __global double *group_records, __local double *scratch)
{
    MediaWeights mw = MEDIA_WEIGHTS_INIT;
    Media md = MEDIA_INIT;
    Scene sc = SCENE_INIT;
    Record rec = record_empty();
    ulong item = first_item + get_global_id(0);
    ulong pixel = item >> items_log2;
    ulong first_sample = (item & ((1UL << items_log2) - 1UL)) * FPI_CHUNK;
    if (pixel < n_pixels) {
        vec3 xr = pixel_centre(pixel, columns, corner4, col_step4, row_step4);
        for (int j = 0; j < FPI_CHUNK; j += FPI_LANES) {
            ulong first = first_sample + (ulong)j;
            if (first < spp) {
                DrawStream ds;
                draws_init(&ds, first, key_lo, key_hi, (uint)pixel);
                vec3 omega;
                realv s, s_min;
                realv lc = render_sample(&ds, xr, &sc, &mw, &md, &omega, &s, &s_min);
                record_add_lanes(&rec, lc, first, spp);
            }
        }
    }
    group_reduce_store(rec, scratch, group_records);
}

// Diagnostic twin of `render` for one pixel: every sample's arrival direction, S, S_min
// and log contribution (tests). Work-item i writes samples first + i L + lane; rows of
// 6: ω (3), S, S_min, log contribution.
__kernel void render_samples(const ulong first, const ulong pixel, const uint key_lo,
                             const uint key_hi, PLANE_ARGS, SCENE_ARGS, MEDIA_ARGS,
                             MEDIA_WEIGHT_ARGS, __global real *out)
{
    MediaWeights mw = MEDIA_WEIGHTS_INIT;
    Media md = MEDIA_INIT;
    Scene sc = SCENE_INIT;
    ulong i0 = get_global_id(0) * FPI_LANES;
    DrawStream ds;
    draws_init(&ds, first + i0, key_lo, key_hi, (uint)pixel);
    vec3 xr = pixel_centre(pixel, columns, corner4, col_step4, row_step4);
    vec3 omega;
    realv s, s_min;
    realv lc = render_sample(&ds, xr, &sc, &mw, &md, &omega, &s, &s_min);
    __global real *row = out + i0 * 6;
    store_lanes_global(omega.x, row, 0, 6);
    store_lanes_global(omega.y, row, 1, 6);
    store_lanes_global(omega.z, row, 2, 6);
    store_lanes_global(s, row, 3, 6);
    store_lanes_global(s_min, row, 4, 6);
    store_lanes_global(lc, row, 5, 6);
}

// log K(λ, t) per input pair (the weight accuracy test); count a multiple of the lanes.
__kernel void media_joint_weights(__global const real *lambda, __global const real *t,
                                  MEDIA_WEIGHT_ARGS, __global real *out)
{
    MediaWeights mw = MEDIA_WEIGHTS_INIT;
    ulong i0 = get_global_id(0) * FPI_LANES;
    store_lanes_global(media_joint_log_weight(&mw, LANES_LOAD(lambda + i0), LANES_LOAD(t + i0)), out, i0, 1);
}

// σ_a, σ_b at points (x, y, z rows); count a multiple of the lanes.
__kernel void media_sigma(__global const real *points, MEDIA_ARGS, __global real *out)
{
    Media md = MEDIA_INIT;
    ulong i0 = get_global_id(0) * FPI_LANES;
    real x[FPI_LANES], y[FPI_LANES], z[FPI_LANES];
    for (int l = 0; l < FPI_LANES; ++l) {
        x[l] = points[3 * (i0 + l)];
        y[l] = points[3 * (i0 + l) + 1];
        z[l] = points[3 * (i0 + l) + 2];
    }
#if FPI_LANES == 1
    vec3 p = v3(x[0], y[0], z[0]);
#else
    vec3 p = v3(FPI_CAT(vload, FPI_LANES)(0, x), FPI_CAT(vload, FPI_LANES)(0, y),
                FPI_CAT(vload, FPI_LANES)(0, z));
#endif
    realv sa, sb;
    media_at(&md, p, &sa, &sb);
    store_lanes_global(sa, out, 2 * i0, 2);
    store_lanes_global(sb, out, 2 * i0 + 1, 2);
}
