// Path-generation solver (SPEC §2, §5): one path per draw index, no state between paths.
// Work-item i handles the chunk of FPI_CHUNK consecutive paths [i C, (i + 1) C),
// FPI_LANES at a time, and adds their log-weights in path order to a log-space record;
// the work-group merges its records along the canonical pairwise tree (reduce.clh).
//
// Build options: see real.clh, paths.clh, weights.clh; FPI_ESTIMATOR (0 measure,
// 1 uniform), FPI_CHUNK (a multiple of FPI_LANES).
#include "real.clh"
#include "philox.clh"
#include "frame.clh"
#include "lens.clh"
#include "paths.clh"
#include "weights.clh"
#include "reduce.clh"

#define ESTIMATOR_MEASURE 0
#define ESTIMATOR_UNIFORM 1

#define WEIGHT_PARAM_ARGS \
    __global const float *broad_table, const real t_scale, const int t_last, \
    const real c0, const real inv_2eps2, const real sw_alpha
#define WEIGHT_PARAMS_INIT {broad_table, t_scale, t_last, c0, inv_2eps2, sw_alpha}

inline vec3 v3_arg(real4 v) { return v3((realv)(v.x), (realv)(v.y), (realv)(v.z)); }

// Log of each lane's contribution for paths first_path + lane (without the host's
// constant factors); -inf where the sample is not a valid path.
inline realv sample_log_contribution(ulong first_path, uint key_lo, uint key_hi, uint stream,
                                     vec3 q, real root_slack, vec3 omega_s, vec3 omega_r,
                                     const WeightParams *wp, vec3 *y, vec3 *beta)
{
    DrawStream ds;
    draws_init(&ds, first_path, key_lo, key_hi, stream);
    maskv valid;
    realv log_factor = generate_path(&ds, q, root_slack, y, beta, &valid);
    realv lw = path_log_weight(wp, beta, omega_s, omega_r);
#if FPI_ESTIMATOR == ESTIMATOR_MEASURE
    lw += log_factor;
#endif
    return valid ? lw : (realv)(-INFINITY);
}

// q4 = (q, N - |q|): the free steps' span and its slack.
__kernel void generate(const ulong first_chunk, const ulong n_paths,
                       const uint key_lo, const uint key_hi, const uint stream,
                       const real4 q4, const real4 omega_s4, const real4 omega_r4,
                       WEIGHT_PARAM_ARGS,
                       __global double *group_records, __local double *scratch)
{
    WeightParams wp = WEIGHT_PARAMS_INIT;
    vec3 q = v3_arg(q4), omega_s = v3_arg(omega_s4), omega_r = v3_arg(omega_r4);
    vec3 y[FPI_N_FREE + 1], beta[FPI_N_FREE];
    Record rec = record_empty();
    ulong chunk_start = (first_chunk + get_global_id(0)) * FPI_CHUNK;
    for (int j = 0; j < FPI_CHUNK; j += FPI_LANES) {
        ulong first = chunk_start + (ulong)j;
        if (first < n_paths) {
            realv lw = sample_log_contribution(first, key_lo, key_hi, stream, q, q4.w,
                                               omega_s, omega_r, &wp, y, beta);
            real lanes[FPI_LANES];
            lanes_store(lw, lanes);
            for (int l = 0; l < FPI_LANES; ++l)
                if (first + (ulong)l < n_paths)
                    record_add(&rec, (double)lanes[l]);
        }
    }
    group_reduce_store(rec, scratch, group_records);
}

inline void store_lanes_global(realv v, __global real *out, ulong base, ulong stride)
{
    real lanes[FPI_LANES];
    lanes_store(v, lanes);
    for (int l = 0; l < FPI_LANES; ++l)
        out[base + (ulong)l * stride] = lanes[l];
}

// Diagnostic twin of `generate`: writes every path's points, log mass factor, log-weight
// and validity instead of reducing (tests compare them with the numpy reference).
// Work-item i writes paths first_path + i L + lane.
__kernel void dump_paths(const ulong first_path, const ulong n_paths,
                         const uint key_lo, const uint key_hi, const uint stream,
                         const real4 q4, const real4 omega_s4, const real4 omega_r4,
                         WEIGHT_PARAM_ARGS,
                         __global real *points, __global real *log_factors,
                         __global real *log_weights, __global int *valid_out)
{
    WeightParams wp = WEIGHT_PARAMS_INIT;
    ulong i0 = get_global_id(0) * FPI_LANES;
    if (i0 >= n_paths)
        return;
    vec3 y[FPI_N_FREE + 1], beta[FPI_N_FREE];
    DrawStream ds;
    draws_init(&ds, first_path + i0, key_lo, key_hi, stream);
    maskv valid;
    realv log_factor = generate_path(&ds, v3_arg(q4), q4.w, y, beta, &valid);
    const ulong row = 3 * (FPI_N_FREE + 1);
    for (int k = 0; k <= FPI_N_FREE; ++k) {
        store_lanes_global(y[k].x, points, i0 * row + 3 * k + 0, row);
        store_lanes_global(y[k].y, points, i0 * row + 3 * k + 1, row);
        store_lanes_global(y[k].z, points, i0 * row + 3 * k + 2, row);
    }
    store_lanes_global(log_factor, log_factors, i0, 1);
    store_lanes_global(path_log_weight(&wp, beta, v3_arg(omega_s4), v3_arg(omega_r4)),
                       log_weights, i0, 1);
    int flags[FPI_LANES];
    mask_store(valid, flags);
    for (int l = 0; l < FPI_LANES; ++l)
        valid_out[i0 + l] = flags[l] != 0;
}

// Per-joint log K(x) for given t = x² (the weight accuracy test).
__kernel void joint_weights(const ulong count, __global const real *t_in, WEIGHT_PARAM_ARGS,
                            __global real *out)
{
    WeightParams wp = WEIGHT_PARAMS_INIT;
    ulong i0 = get_global_id(0) * FPI_LANES;
    if (i0 >= count)
        return;
    real t[FPI_LANES];
    for (int l = 0; l < FPI_LANES; ++l)
        t[l] = t_in[i0 + l];
#if FPI_LANES == 1
    realv tv = t[0];
#else
    realv tv = FPI_CAT(vload, FPI_LANES)(0, t);
#endif
    store_lanes_global(joint_log_weight(&wp, tv), out, i0, 1);
}

// Raw Philox4x32-10 blocks, lanes as built (the known-answer test). counters: 4 words
// per lane with words 1..3 shared by the lanes of a work-item (the solver's layout).
__kernel void philox_blocks(__global const uint *words, const uint key_lo, const uint key_hi,
                            __global uint *out)
{
    size_t i = get_global_id(0);
    uintv lo = (uintv)(words[4 * i]) + LANE_IDS;
    PhiloxBlock b = philox_lanes(lo, words[4 * i + 1], words[4 * i + 2], words[4 * i + 3],
                                 key_lo, key_hi);
    for (int j = 0; j < 4; ++j) {
        uint lanes[FPI_LANES];
#if FPI_LANES == 1
        lanes[0] = b.w[j];
#else
        FPI_CAT(vstore, FPI_LANES)(b.w[j], 0, lanes);
#endif
        for (int l = 0; l < FPI_LANES; ++l)
            out[(i * FPI_LANES + l) * 4 + j] = lanes[l];
    }
}

// The first `count` uniforms of paths first_path + i L + lane.
__kernel void path_uniforms(const ulong first_path, const uint key_lo, const uint key_hi,
                            const uint stream, const uint count, __global real *out)
{
    ulong i0 = get_global_id(0) * FPI_LANES;
    DrawStream ds;
    draws_init(&ds, first_path + i0, key_lo, key_hi, stream);
    for (uint j = 0; j < count; ++j)
        store_lanes_global(draws_next(&ds), out, i0 * count + j, count);
}
