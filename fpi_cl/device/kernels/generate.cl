// Path-generation solver (docs/method.md §2, §5): one path per draw index, no state between paths.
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
#include "weights.clh"
#include "sink.clh"
#include "paths.clh"
#include "reduce.clh"

#define ESTIMATOR_MEASURE 0
#define ESTIMATOR_UNIFORM 1

#define WEIGHT_PARAM_ARGS \
    __global const float *broad_table, const real t_scale, const int t_last, \
    const real c0, const real inv_2eps2, const real sw_alpha
#define WEIGHT_PARAMS_INIT {broad_table, t_scale, t_last, c0, inv_2eps2, sw_alpha}

inline vec3 v3_arg(real4 v) { return v3((realv)(v.x), (realv)(v.y), (realv)(v.z)); }

// One path per lane for paths first_path + lane: log mass factor, log-weight (all M-1
// joints) and validity; steps_out non-null stores the steps too.
inline realv weighed_path(ulong first_path, uint key_lo, uint key_hi, uint stream, vec3 q,
                          real root_slack, vec3 omega_s, vec3 omega_r, const WeightParams *wp,
                          __global real *steps_out, realv *log_weight, maskv *valid)
{
    DrawStream ds;
    draws_init(&ds, first_path, key_lo, key_hi, stream);
    StepSink sink = {wp, omega_s, (realv)(R(0.0)), 0, steps_out};
    realv log_factor = generate_path(&ds, q, root_slack, &sink, valid);
    vec3 turn = v3_sub(omega_r, sink.prev);                  // the last joint, into ω_R
    *log_weight = sink.log_weight + joint_log_weight(wp, v3_dot(turn, turn));
    return log_factor;
}

// Log of each lane's contribution (without the host's constant factors); -inf where the
// sample is not a valid path.
inline realv sample_log_contribution(ulong first_path, uint key_lo, uint key_hi, uint stream,
                                     vec3 q, real root_slack, vec3 omega_s, vec3 omega_r,
                                     const WeightParams *wp)
{
    realv lw;
    maskv valid;
    realv log_factor = weighed_path(first_path, key_lo, key_hi, stream, q, root_slack,
                                    omega_s, omega_r, wp, 0, &lw, &valid);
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
    Record rec = record_empty();
    ulong chunk_start = (first_chunk + get_global_id(0)) * FPI_CHUNK;
    for (int j = 0; j < FPI_CHUNK; j += FPI_LANES) {
        ulong first = chunk_start + (ulong)j;
        if (first < n_paths) {
            realv lw = sample_log_contribution(first, key_lo, key_hi, stream, q, q4.w,
                                               omega_s, omega_r, &wp);
            record_add_lanes(&rec, lw, first, n_paths);
        }
    }
    group_reduce_store(rec, scratch, group_records);
}

// Diagnostic twin of `generate`: writes every path's steps, log mass factor, log-weight
// and validity instead of reducing (tests compare them with the numpy reference).
// Work-item i writes paths first_path + i L + lane; steps are (path, step, xyz).
__kernel void dump_paths(const ulong first_path, const ulong n_paths,
                         const uint key_lo, const uint key_hi, const uint stream,
                         const real4 q4, const real4 omega_s4, const real4 omega_r4,
                         WEIGHT_PARAM_ARGS,
                         __global real *steps, __global real *log_factors,
                         __global real *log_weights, __global int *valid_out)
{
    WeightParams wp = WEIGHT_PARAMS_INIT;
    ulong i0 = get_global_id(0) * FPI_LANES;
    if (i0 >= n_paths)
        return;
    realv lw;
    maskv valid;
    realv log_factor = weighed_path(first_path + i0, key_lo, key_hi, stream, v3_arg(q4), q4.w,
                                    v3_arg(omega_s4), v3_arg(omega_r4), &wp,
                                    steps + i0 * FPI_N_FREE * 3, &lw, &valid);
    store_lanes_global(log_factor, log_factors, i0, 1);
    store_lanes_global(lw, log_weights, i0, 1);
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
    store_lanes_global(joint_log_weight(&wp, LANES_LOAD(t_in + i0)), out, i0, 1);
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
