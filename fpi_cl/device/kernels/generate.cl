// Path-generation solver (docs/method.md §2, §5): one path per draw index, no state between paths.
// The kernel itself (chunks of paths per work-item, the work-group's pairwise tree) is
// generate_kernel.clh's, shared with angles.cl.
// Its diagnostic kernels are in diagnostics/generate_probes.cl.
//
// Build options: see real.clh, paths.clh, weights.clh, solver.clh; FPI_CHUNK (a multiple
// of FPI_LANES).
#include "generation.clh"
#define SAMPLE_LOG_CONTRIBUTION sample_log_contribution
#include "generate_kernel.clh"
