// Path-generation solver (SPEC §2, §5): one path per draw index, no state between paths.
// Each work-item streams over FPI_PATHS_PER_ITEM consecutive paths into a log-space
// record; the work-group merges its records along the canonical pairwise tree.
//
// Build options: see real.clh, paths.clh, weights.clh; FPI_ESTIMATOR (0 measure,
// 1 uniform), FPI_PATHS_PER_ITEM.
#include "real.clh"
#include "philox.clh"
#include "frame.clh"
#include "lens.clh"
#include "paths.clh"
#include "weights.clh"
#include "reduce.clh"

#define ESTIMATOR_MEASURE 0
#define ESTIMATOR_UNIFORM 1

// Log of one sample's contribution (without the host's constant factors), -inf when
// the sample is not a valid path.
inline real sample_log_contribution(ulong path, uint key_lo, uint key_hi, uint stream,
                                    real3 q, real3 omega_s, real3 omega_r,
                                    const WeightParams *wp, real3 *y, real3 *beta)
{
    DrawStream ds;
    draws_init(&ds, path, key_lo, key_hi, stream);
    int valid;
    real log_factor = generate_path(&ds, q, y, beta, &valid);
    real lw = path_log_weight(wp, beta, omega_s, omega_r);
#if FPI_ESTIMATOR == ESTIMATOR_MEASURE
    lw += log_factor;
#endif
    return valid ? lw : -INFINITY;
}

#define WEIGHT_PARAM_ARGS \
    __global const float *broad_table, const real t_scale, const int t_last, \
    const real c0, const real inv_2eps2, const real sw_alpha

#define WEIGHT_PARAMS_INIT {broad_table, t_scale, t_last, c0, inv_2eps2, sw_alpha}

__kernel void generate(const ulong first_chunk, const ulong n_paths,
                       const uint key_lo, const uint key_hi, const uint stream,
                       const real4 q4, const real4 omega_s4, const real4 omega_r4,
                       WEIGHT_PARAM_ARGS,
                       __global double *group_records, __local double *scratch)
{
    WeightParams wp = WEIGHT_PARAMS_INIT;
    real3 q = q4.xyz, omega_s = omega_s4.xyz, omega_r = omega_r4.xyz;
    real3 y[FPI_N_FREE + 1], beta[FPI_N_FREE];
    Record rec = record_empty();
    ulong first_path = (first_chunk + get_global_id(0)) * FPI_PATHS_PER_ITEM;
    for (int j = 0; j < FPI_PATHS_PER_ITEM; ++j) {
        ulong path = first_path + (ulong)j;
        if (path < n_paths) {
            real lw = sample_log_contribution(path, key_lo, key_hi, stream, q, omega_s,
                                              omega_r, &wp, y, beta);
            record_add(&rec, (double)lw);
        }
    }
    group_reduce_store(rec, scratch, group_records);
}

// Diagnostic twin of `generate`: writes each path's points, log mass factor, log-weight
// and validity instead of reducing (tests compare them with the numpy reference).
__kernel void dump_paths(const ulong first_path, const ulong n_paths,
                         const uint key_lo, const uint key_hi, const uint stream,
                         const real4 q4, const real4 omega_s4, const real4 omega_r4,
                         WEIGHT_PARAM_ARGS,
                         __global real *points, __global real *log_factors,
                         __global real *log_weights, __global int *valid_out)
{
    WeightParams wp = WEIGHT_PARAMS_INIT;
    ulong i = get_global_id(0);
    if (i >= n_paths)
        return;
    real3 y[FPI_N_FREE + 1], beta[FPI_N_FREE];
    DrawStream ds;
    draws_init(&ds, first_path + i, key_lo, key_hi, stream);
    int valid;
    real log_factor = generate_path(&ds, q4.xyz, y, beta, &valid);
    for (int k = 0; k <= FPI_N_FREE; ++k) {
        points[(i * (FPI_N_FREE + 1) + k) * 3 + 0] = y[k].x;
        points[(i * (FPI_N_FREE + 1) + k) * 3 + 1] = y[k].y;
        points[(i * (FPI_N_FREE + 1) + k) * 3 + 2] = y[k].z;
    }
    log_factors[i] = log_factor;
    log_weights[i] = path_log_weight(&wp, beta, omega_s4.xyz, omega_r4.xyz);
    valid_out[i] = valid;
}

// Raw Philox4x32-10 blocks for the known-answer test.
__kernel void philox_blocks(__global const uint *counters, __global const uint *keys,
                            __global uint *out)
{
    size_t i = get_global_id(0);
    philox4x32_ctr_t c = {{counters[4 * i], counters[4 * i + 1], counters[4 * i + 2], counters[4 * i + 3]}};
    philox4x32_key_t k = {{keys[2 * i], keys[2 * i + 1]}};
    philox4x32_ctr_t r = philox4x32_R(10, c, k);
    for (int j = 0; j < 4; ++j)
        out[4 * i + j] = r.v[j];
}

// The uniforms a path draws, for the test that the kernel and the reference agree.
__kernel void path_uniforms(const ulong first_path, const uint key_lo, const uint key_hi,
                            const uint stream, const uint count, __global real *out)
{
    size_t i = get_global_id(0);
    DrawStream ds;
    draws_init(&ds, first_path + i, key_lo, key_hi, stream);
    for (uint j = 0; j < count; ++j)
        out[i * count + j] = draws_next(&ds);
}
