// Path-perturbation solver (docs/method.md §5, dissertation ch. 4): per-lane Markov chains of
// crankshaft moves (crankshaft.clh), seeded with generated paths (paths.clh).
//
// Chain c (c = first_chain + work-item * FPI_LANES + lane) keeps its free steps, its
// current log-weight and its log-space record in global memory, so a chain continues
// across launches; launches only decide how many moves run at a time, never which draws a
// move uses: move t of chain c takes uniforms 2t and 2t+1 of Philox counter (c, ·, ·,
// CHAIN_STREAM). Its seed is generated path c of the generation solver (stream 0), or
// path c + a·2^40 for the first attempt a that is a valid path.
//
// Build options: see real.clh, paths.clh, weights.clh, crankshaft.clh.
#include "real.clh"
#include "philox.clh"
#include "weights.clh"
#include "solver.clh"
#include "crankshaft.clh"
#include "records.clh"

#define SEED_STREAM 0u
#define CHAIN_STREAM 1u
#define ACCEPT_STREAM 2u     // Metropolis uniforms of tempered moves (beta > 0), one a move
#define BLOCK_STREAM 3u      // shared blocks: one block uniform a move per group of chains
#define BLOCK_GROUP 16u      // chains that share their blocks (a multiple of every lane count)

#if FPI_LANES == 1
#define LANE0(v) (v)
#else
#define LANE0(v) ((v).s0)
#endif
#define SEED_ATTEMPTS 32u

// The seeding sink: stores the generator's steps in the chain state of the lanes that
// are still looking for a valid seed.
typedef struct {
    __global real *state;
    int count;
    maskv store;
} SeedSink;

inline void path_sink_step(SeedSink *sink, vec3 step)
{
    vec3 old = state_load(sink->state, sink->count);
    state_store(sink->state, sink->count, v3_select(sink->store, step, old));
    sink->count += 1;
}

#define PATH_SINK SeedSink
#include "paths.clh"

inline __global real *chain_state(__global real *state, ulong item)
{
    return state + item * (ulong)(FPI_N_FREE * 3 * FPI_LANES);
}

inline void empty_records(__global double *records, ulong lane0, ulong stride)
{
    lane_record_store(records + lane0, stride, lane_record_empty());
}

// Seeds: the first valid generated path per lane; log-weight -inf (and seed_ok 0) for a
// lane that found none in SEED_ATTEMPTS tries. Records start empty.
__kernel void perturb_seed(const ulong first_chain, const ulong chains_pad,
                           const uint key_lo, const uint key_hi,
                           const real4 q4, const real4 omega_s4, const real4 omega_r4,
                           WEIGHT_PARAM_ARGS,
                           __global real *state, __global real *log_weight,
                           __global double *records, __global int *seed_ok)
{
    WeightParams wp = WEIGHT_PARAMS_INIT;
    ulong item = get_global_id(0), lane0 = item * FPI_LANES;
    if (lane0 >= chains_pad)
        return;
    __global real *st = chain_state(state, item);
    vec3 q = v3_arg(q4);
    maskv found = (maskv)(0);
    for (uint attempt = 0; attempt < SEED_ATTEMPTS && ANY(!found); ++attempt) {
        DrawStream ds;
        draws_init(&ds, first_chain + lane0 + ((ulong)attempt << 40), key_lo, key_hi, SEED_STREAM);
        SeedSink sink = {st, 0, !found};
        maskv valid;
        generate_path(&ds, q, q4.w, &sink, &valid);
        found = found | valid;
    }
    realv lw = chain_log_weight(st, v3_arg(omega_s4), v3_arg(omega_r4), &wp);
    LANES_STORE(found ? lw : (realv)(-INFINITY), log_weight + lane0);
    empty_records(records, lane0, chains_pad);
    int flags[FPI_LANES];
    mask_store(found, flags);
    for (int l = 0; l < FPI_LANES; ++l)
        seed_ok[lane0 + l] = flags[l] != 0;
}

// Log-weights of states the host wrote (custom seeds); records start empty.
__kernel void perturb_weigh(const ulong chains_pad, const real4 omega_s4, const real4 omega_r4,
                            WEIGHT_PARAM_ARGS,
                            __global real *state, __global real *log_weight,
                            __global double *records)
{
    WeightParams wp = WEIGHT_PARAMS_INIT;
    ulong item = get_global_id(0), lane0 = item * FPI_LANES;
    if (lane0 >= chains_pad)
        return;
    realv lw = chain_log_weight(chain_state(state, item), v3_arg(omega_s4), v3_arg(omega_r4), &wp);
    LANES_STORE(lw, log_weight + lane0);
    empty_records(records, lane0, chains_pad);
}

// Moves first_move .. first_move + moves - 1 of every chain. State t (after move t - 1) is recorded when
// burn_in < t <= record_end and (t - burn_in) % thinning == 0; re-projection after every
// reproject_every-th move (0: never), the log-weight recomputed from the geometry after
// every refresh_every-th. trace non-null: the recorded log-weights, (state, chain).
// beta > 0: Metropolis moves for W^beta μ, accept uniform t from stream ACCEPT_STREAM;
// turn_scale > 0 draws small angles (crankshaft.clh, move_angle). accepted non-null:
// each chain's number of kept moves in this launch. shared_blocks: the chains of each
// group of BLOCK_GROUP move the same block at a move (its uniform is chain
// c - c % BLOCK_GROUP's draw of BLOCK_STREAM), so a work-item's loops span one block, not
// the union of its lanes' blocks; which chains share does not depend on the lanes.
__kernel void perturb_run(const ulong first_chain, const ulong chains_pad,
                          const ulong first_move, const uint moves,
                          const ulong burn_in, const uint thinning, const ulong record_end,
                          const uint reproject_every, const uint refresh_every,
                          const real beta, const real turn_scale, const uint shared_blocks,
                          const uint key_lo, const uint key_hi,
                          const real4 q4, const real4 omega_s4, const real4 omega_r4,
                          WEIGHT_PARAM_ARGS,
                          __global real *state, __global real *log_weight,
                          __global double *records, __global float *trace,
                          __global float *accepted)
{
    WeightParams wp = WEIGHT_PARAMS_INIT;
    ulong item = get_global_id(0), lane0 = item * FPI_LANES;
    if (lane0 >= chains_pad)
        return;
    __global real *st = chain_state(state, item);
    vec3 q = v3_arg(q4), omega_s = v3_arg(omega_s4), omega_r = v3_arg(omega_r4);
    realv lw = LANES_LOAD(log_weight + lane0);
    LaneRecord rec = lane_record_load(records + lane0, chains_pad);
    DrawStream ds;
    draws_init(&ds, first_chain + lane0, key_lo, key_hi, CHAIN_STREAM);
    ds.group = (uint)(first_move / 2);    // two uniforms a move, four a Philox group
    if (first_move & 1) {                  // an odd start skips the group's first move
        draws_next(&ds);
        draws_next(&ds);
    }
    DrawStream acc;
    draws_init(&acc, first_chain + lane0, key_lo, key_hi, ACCEPT_STREAM);
    acc.group = (uint)(first_move / 4);
    for (uint skip = 0; beta > R(0.0) && skip < (uint)(first_move % 4); ++skip)
        draws_next(&acc);
    DrawStream blk;
    ulong group_base = (first_chain + lane0) - (first_chain + lane0) % BLOCK_GROUP;
    draws_init(&blk, group_base, key_lo, key_hi, BLOCK_STREAM);
    blk.group = (uint)(first_move / 4);
    for (uint skip = 0; shared_blocks && skip < (uint)(first_move % 4); ++skip)
        draws_next(&blk);
    ulong traced = 0;
    realv kept = (realv)(R(0.0));     // exact: launches are far below 2^24 moves
    for (uint m = 0; m < moves; ++m) {
        ulong t = first_move + m + 1;
        realv u_block = draws_next(&ds);
        realv u_angle = draws_next(&ds);
        if (shared_blocks)
            u_block = (realv)(LANE0(draws_next(&blk)));
        realv u_accept = beta > R(0.0) ? draws_next(&acc) : (realv)(R(1.0));
        maskv move_kept;
        lw += crankshaft_move(st, u_block, u_angle, omega_s, omega_r, &wp, beta, u_accept,
                              turn_scale, &move_kept);
        kept += move_kept ? (realv)(R(1.0)) : (realv)(R(0.0));
        if (reproject_every && t % reproject_every == 0)
            reproject(st, q);
        if (t % refresh_every == 0)
            lw = chain_log_weight(st, omega_s, omega_r, &wp);
        if (t > burn_in && t <= record_end && (t - burn_in) % thinning == 0) {
            lane_record_add(&rec, TO_DOUBLEV(lw));
            if (trace) {
                LANES_STORE(TO_FLOATV(lw), trace + traced * chains_pad + lane0);
                traced += 1;
            }
        }
    }
    LANES_STORE(lw, log_weight + lane0);
    lane_record_store(records + lane0, chains_pad, rec);
    if (accepted) {
#if FPI_LANES == 1
        accepted[lane0] = TO_FLOATV(kept);
#else
        FPI_CAT(vstore, FPI_LANES)(TO_FLOATV(kept), 0, accepted + lane0);
#endif
    }
}
