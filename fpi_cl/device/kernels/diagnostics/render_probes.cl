// Diagnostic kernels of the renderer (tests; fpi_cl/render/renderer.py): every sample of
// a pixel before reduction. Built with the options of the render's render.cl.
#include "render.clh"

// The twin of `render` for one pixel: every sample's arrival direction, S, S_min
// and log contribution (tests). Work-item i writes samples first + i L + lane; rows of
// 6: ω (3), S, S_min, log contribution.
__kernel void render_samples(const ulong first, const ulong pixel, const uint key_lo,
                             const uint key_hi, PLANE_ARGS, SCENE_ARGS, MEDIA_ARGS,
                             WEIGHT_PARAM_ARGS, __global real *out)
{
    WeightParams wp = WEIGHT_PARAMS_INIT;
    Media md = MEDIA_INIT;
    Scene sc = SCENE_INIT;
    ulong i0 = get_global_id(0) * FPI_LANES;
    DrawStream ds;
    draws_init(&ds, first + i0, key_lo, key_hi, (uint)pixel);
    vec3 xr = pixel_centre(pixel, columns, corner4, col_step4, row_step4);
    vec3 omega;
    realv s, s_min;
    realv lc = render_sample(&ds, xr, &sc, &wp, &md, &omega, &s, &s_min);
    __global real *row = out + i0 * 6;
    store_lanes_global(omega.x, row, 0, 6);
    store_lanes_global(omega.y, row, 1, 6);
    store_lanes_global(omega.z, row, 2, 6);
    store_lanes_global(s, row, 3, 6);
    store_lanes_global(s_min, row, 4, 6);
    store_lanes_global(lc, row, 5, 6);
}
