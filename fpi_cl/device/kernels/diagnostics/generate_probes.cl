// Diagnostic kernels of the generation solver (tests and benchmarks; fpi_cl/solvers/
// probes.py): whole paths before reduction, per-joint weights, raw Philox blocks and the
// uniforms a path draws. Built with the options of the solver's generate.cl, so they see
// its plan, precision, lanes and weights.
#include "generation.clh"

// The twin of `generate`: writes every path's steps, log mass factor, log-weight and
// validity instead of reducing (tests compare them with the numpy reference).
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
