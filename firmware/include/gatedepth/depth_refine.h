/*
 * Depth edges moved onto the slices' edges: each pixel's depth becomes the weighted median of the
 * depths around it, each neighbour weighted by how alike its three raw slice values are to the
 * pixel's own. A network's depth crosses an object's outline over several pixels, in values that
 * belong to neither side; the slices show the outline sharply (the object's ambient light and
 * laser return differ from the background's), so a median that counts mainly the neighbours that
 * look like the pixel picks a depth from the pixel's own side.
 *
 * The weights are integers from a table the caller fills (gatedepth.depth_refine builds it from the
 * Gaussian width in DN), so the C and the NumPy implementation compute the same depth bit for bit.
 *
 * Built as a shared library (libgdrefine.so) for the Python runtime, which loads it with ctypes.
 */
#ifndef GATEDEPTH_DEPTH_REFINE_H
#define GATEDEPTH_DEPTH_REFINE_H

#include <stddef.h>
#include <stdint.h>

#define GD_REFINE_MAX_TAPS 289     /* neighbours per pixel: (2 * radius / step + 1)^2 at most 17 x 17 */
#define GD_REFINE_WEIGHT_MAX 65536u /* a neighbour's weight: a window's sum fits 32 bits */
#define GD_REFINE_MAX_THREADS 16    /* more threads than this are refused */

struct gd_refine_params {
	int32_t radius;    /* neighbours at dy, dx = -radius, -radius + step, ..., radius (the pixel too) */
	int32_t step;      /* divides radius */
	int32_t shift;     /* a neighbour weighs weights[d2 >> shift], d2 = sum over slices of DN difference^2 */
	int32_t n_weights; /* entries in weights; d2 >> shift beyond the table weighs 0 */
	float flat_ratio;  /* where max / min of the neighbours' depths is at most this, the depth is kept */
	int32_t threads;   /* rows are shared out over this many threads (< 1: one); the depth is the same */
};

/*
 * depth: h x w float32 metres, finite and positive; slices: 3 planes of h x w uint16 raw DN, one
 * after the other; weights: n_weights uint32 up to GD_REFINE_WEIGHT_MAX, weights[0] > 0 (the
 * pixel's own weight, so every median has one). Neighbours beyond the border repeat the border
 * pixel. The weighted median is the smallest neighbour depth whose cumulative weight, in order of
 * depth, reaches half of the total. out: h x w float32, not overlapping depth. No memory is
 * allocated besides the threads. 0, or -1 with errno = EINVAL for a NULL pointer, an empty image,
 * radius < 0, step < 1 or not dividing radius, more than GD_REFINE_MAX_TAPS neighbours, more than
 * GD_REFINE_MAX_THREADS threads, shift outside 0..62, no weights, weights[0] == 0 or a weight
 * above GD_REFINE_WEIGHT_MAX, flat_ratio < 1 or NaN.
 */
int gd_refine_depth(const float *depth, const uint16_t *slices, size_t h, size_t w,
		    const struct gd_refine_params *p, const uint32_t *weights, float *out);

/* sizeof(struct gd_refine_params), for the ctypes mirror to check its layout against. */
size_t gd_refine_params_size(void);

#endif
