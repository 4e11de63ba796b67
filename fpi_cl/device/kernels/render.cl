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
// A launch belongs to one pass: work-item i covers samples [c C, (c + 1) C) of pixel
// i >> items_log2, c = pass_first_item + its low bits (C = FPI_CHUNK); a pass is an
// aligned power-of-two block of every pixel's items, so its records are subtrees of the
// canonical pairwise tree (records.clh) and passes merge into the same bits as one run.
//
// Weights (docs/method.md §3): each joint j at x_{j+1} gets K(λ(x_{j+1}), |T_{j+1} - T_j|²) with
// λ = σ_b Δs N_p from the local σ_b (weights.clh), and each segment i the
// attenuation e^{-σ_t Δs} with σ_t at its end point x_{i+1} (media.clh).
//
// The sample is render.clh's; the diagnostic kernels are in diagnostics/render_probes.cl
// and diagnostics/media_probes.cl.
//
// Build options: see render.clh; FPI_CHUNK.
#include "render.clh"
#include "records.clh"

__kernel void render(const ulong first_item, const ulong n_pixels, const uint items_log2,
                     const ulong pass_first_item, const ulong spp, const uint key_lo, const uint key_hi,
                     PLANE_ARGS, SCENE_ARGS, MEDIA_ARGS, WEIGHT_PARAM_ARGS,
                     __global double *group_records, __local double *scratch)
{
    WeightParams wp = WEIGHT_PARAMS_INIT;
    Media md = MEDIA_INIT;
    Scene sc = SCENE_INIT;
    Record rec = record_empty();
    ulong item = first_item + get_global_id(0);
    ulong pixel = item >> items_log2;
    ulong first_sample = (pass_first_item + (item & ((1UL << items_log2) - 1UL))) * FPI_CHUNK;
    if (pixel < n_pixels) {
        vec3 xr = pixel_centre(pixel, columns, corner4, col_step4, row_step4);
        for (int j = 0; j < FPI_CHUNK; j += FPI_LANES) {
            ulong first = first_sample + (ulong)j;
            if (first < spp) {
                DrawStream ds;
                draws_init(&ds, first, key_lo, key_hi, (uint)pixel);
                vec3 omega;
                realv s, s_min;
                realv lc = render_sample(&ds, xr, &sc, &wp, &md, &omega, &s, &s_min);
                record_add_lanes(&rec, lc, first, spp);
            }
        }
    }
    group_reduce_store(rec, scratch, group_records);
}
