// Diagnostic kernels of the render's medium (tests and the renderer's weight check,
// fpi_cl/render/renderer.py): joint weights and coefficients at given points. Built with
// the options of the render's render.cl.
#include "real.clh"
#include "weights.clh"
#include "media.clh"

// log K(λ, t) per input pair (the weight accuracy test); count a multiple of the lanes.
__kernel void media_joint_weights(__global const real *lambda, __global const real *t,
                                  WEIGHT_PARAM_ARGS, __global real *out)
{
    WeightParams wp = WEIGHT_PARAMS_INIT;
    ulong i0 = get_global_id(0) * FPI_LANES;
    store_lanes_global(joint_log_weight_at(&wp, LANES_LOAD(lambda + i0), LANES_LOAD(t + i0)), out, i0, 1);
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
