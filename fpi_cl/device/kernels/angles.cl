// Angle-integration solver (docs/method.md §5, dissertation §5.3-5.4): the first N - 2 free steps
// uniform on the whole sphere, in path order; the last two close the span on its circle
// when the remaining span is at most 2 (else the sample is not a path). It shares the
// Philox draws, the joint weights, the path sink and the log-space reduction with
// generate.cl, and its `generate` kernel has the same signature, so the host's batching,
// reproducibility and reporting are GenerationSolver's (fpi_cl/solvers/angles.py).
//
// Per sample, under estimator measure: Δs^-3 (host) · (4π)^{N-2} · 2π/|r| · W, and 0
// when it cannot close (averaged over all samples: unbiased for G_M); under uniform: W,
// averaged over the samples that close (the dissertation's estimator).
// Draws per sample: 2 per sphere step (cos θ, then φ), 1 for the circle.
//
// Build options: as generate.cl (the generator's plan defines are unused here).
#include "real.clh"
#include "philox.clh"
#include "weights.clh"
#include "sink.clh"
#include "proposals.clh"
#include "solver.clh"

#define LOG_4PI R(2.5310242469692907)

// Log of each lane's contribution (without the host's constant factors); -inf where the
// sample cannot close.
inline realv angle_log_contribution(ulong first_path, uint key_lo, uint key_hi, uint stream,
                                    vec3 q, real root_slack, vec3 omega_s, vec3 omega_r,
                                    const WeightParams *wp)
{
    DrawStream ds;
    draws_init(&ds, first_path, key_lo, key_hi, stream);
    StepSink sink = {wp, omega_s, (realv)(R(0.0)), 0, 0};
    vec3 rest = q;
    for (int i = 0; i < FPI_N_FREE - 2; ++i) {
        realv u0 = draws_next(&ds), u1 = draws_next(&ds);
        vec3 b = sphere_sample(u0, u1);
        path_sink_step(&sink, b);
        rest = v3_sub(rest, b);
    }
    realv d = v3_length(rest);
    maskv closes = d <= R(2.0);
    vec3 b1, b2;
    circle_sample(rest, d, R(2.0) - d, draws_next(&ds), &b1, &b2);
    realv log_circle = -circle_log_pdf(d);
    path_sink_step(&sink, b1);
    path_sink_step(&sink, b2);
    vec3 turn = v3_sub(omega_r, sink.prev);                  // the last joint, into ω_R
    realv lw = sink.log_weight + joint_log_weight(wp, v3_dot(turn, turn));
#if FPI_ESTIMATOR == ESTIMATOR_MEASURE
    lw += (real)(FPI_N_FREE - 2) * LOG_4PI + log_circle;
#endif
    return closes ? lw : (realv)(-INFINITY);
}

// The kernel: generate_kernel.clh's, with this program's contribution (q4 = (q, N - |q|)
// as for generate.cl; the slack is unused here).
#define SAMPLE_LOG_CONTRIBUTION angle_log_contribution
#include "generate_kernel.clh"
