// Path-generation solver (docs/method.md §2, §5): one path per draw index, no state between paths.
// Work-item i handles the chunk of FPI_CHUNK consecutive paths [i C, (i + 1) C),
// FPI_LANES at a time, and adds their log-weights in path order to a log-space record;
// the work-group merges its records along the canonical pairwise tree (records.clh).
// Its diagnostic kernels are in diagnostics/generate_probes.cl.
//
// Build options: see real.clh, paths.clh, weights.clh, solver.clh; FPI_CHUNK (a multiple
// of FPI_LANES).
#include "generation.clh"
#include "records.clh"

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
