/*
 * The guided weighted median (depth_refine.h) on images small enough to work out by hand, its
 * threads against one thread, and its argument checks. Equality with the NumPy reference on real
 * frames is the Python side's test (tests/unit/test_depth_refine.py).
 */
#include <errno.h>
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdlib.h>
#include <string.h>
#include <cmocka.h>

#include "gatedepth/depth_refine.h"

#define W 12
#define H 3

/* only neighbours with exactly the pixel's slice values count */
static const uint32_t same_only[1] = {65536};

static struct gd_refine_params params(int32_t radius, int32_t step, float flat_ratio, int32_t threads)
{
	return (struct gd_refine_params){.radius = radius, .step = step, .shift = 0, .n_weights = 1,
					 .flat_ratio = flat_ratio, .threads = threads};
}

/* An object edge: the slices step from 100 to 500 DN between columns 5 and 6; the depth steps from
 * 10 to 20 m but crosses over two columns (13 and 17 m), as a network's output does. */
static void edge_image(float *depth, uint16_t *slices)
{
	for (int y = 0; y < H; y++) {
		for (int x = 0; x < W; x++) {
			depth[y * W + x] = x < 5 ? 10.0f : (x == 5 ? 13.0f : (x == 6 ? 17.0f : 20.0f));
			for (int c = 0; c < 3; c++)
				slices[c * H * W + y * W + x] = (uint16_t)(x <= 5 ? 100 + c : 500 + c);
		}
	}
}

static void test_edge_moves_onto_the_slices_edge(void **state)
{
	(void)state;
	float depth[H * W], out[H * W];
	uint16_t slices[3 * H * W];
	edge_image(depth, slices);
	const struct gd_refine_params p = params(2, 1, 1.05f, 1);
	assert_int_equal(gd_refine_depth(depth, slices, H, W, &p, same_only, out), 0);
	/* column 5: its own side in the window is columns 3..5 (10, 10, 13 m), median 10;
	 * column 6: columns 6..8 (17, 20, 20 m), median 20 */
	for (int y = 0; y < H; y++)
		for (int x = 0; x < W; x++)
			assert_true(out[y * W + x] == (x <= 5 ? 10.0f : 20.0f));
}

static void test_smooth_surfaces_keep_their_depth(void **state)
{
	(void)state;
	float depth[H * W], out[H * W];
	uint16_t slices[3 * H * W];
	edge_image(depth, slices);
	/* within a factor 1.05 everywhere: no pixel is refined, even across the slices' edge */
	for (int i = 0; i < H * W; i++)
		depth[i] = 10.0f + 0.04f * (float)(i % 7);
	const struct gd_refine_params p = params(2, 1, 1.05f, 1);
	assert_int_equal(gd_refine_depth(depth, slices, H, W, &p, same_only, out), 0);
	assert_memory_equal(out, depth, sizeof depth);
}

static void test_heavier_side_wins(void **state)
{
	(void)state;
	/* one row of three pixels, 3 x 3 window (its rows clamp to the one row: each column counts three
	 * times); depths 5, 9, 30 m; the right pixel's slices equal the middle one's, the left one's
	 * differ by 1 DN in one slice */
	const float depth[3] = {5.0f, 9.0f, 30.0f};
	uint16_t slices[9] = {10, 11, 11, 0, 0, 0, 0, 0, 0};
	const uint32_t weights[2] = {3, 1}; /* d2 = 0: 3, d2 = 1: 1 */
	struct gd_refine_params p = params(1, 1, 1.0f, 1);
	p.n_weights = 2;
	float out[3];
	assert_int_equal(gd_refine_depth(depth, slices, 1, 3, &p, weights, out), 0);
	/* middle pixel: 5 m weighs 3 x 1, 9 m 3 x 3, 30 m 3 x 3; half of 21 is first reached at 9 m */
	assert_true(out[1] == 9.0f);
	/* left pixel (columns left, left, middle): 5 m weighs 6 x 3 of 21: 5 m */
	assert_true(out[0] == 5.0f);
	/* right pixel (columns middle, right, right): 9 m weighs 3 x 3, 30 m 6 x 3: 30 m */
	assert_true(out[2] == 30.0f);
}

static void test_threads_give_the_same_depth(void **state)
{
	(void)state;
	enum { h = 37, w = 53 };
	float *depth = malloc(h * w * sizeof *depth), *one = malloc(h * w * sizeof *one),
	      *many = malloc(h * w * sizeof *many);
	uint16_t *slices = malloc(3 * h * w * sizeof *slices);
	assert_non_null(depth);
	assert_non_null(one);
	assert_non_null(many);
	assert_non_null(slices);
	uint32_t seed = 12345u;
	for (int i = 0; i < h * w; i++) {
		seed = seed * 1664525u + 1013904223u;
		depth[i] = 3.0f + (float)(seed >> 20) / 64.0f;
		for (int c = 0; c < 3; c++)
			slices[c * h * w + i] = (uint16_t)((seed >> (4 * c)) & 63);
	}
	uint32_t weights[64];
	for (int i = 0; i < 64; i++)
		weights[i] = (uint32_t)(65536 >> (i / 4));
	struct gd_refine_params p = params(4, 2, 1.1f, 1);
	p.n_weights = 64;
	p.shift = 3;
	assert_int_equal(gd_refine_depth(depth, slices, h, w, &p, weights, one), 0);
	assert_memory_not_equal(one, depth, h * w * sizeof *depth);
	for (int t = 2; t <= GD_REFINE_MAX_THREADS; t += 7) {
		p.threads = t;
		assert_int_equal(gd_refine_depth(depth, slices, h, w, &p, weights, many), 0);
		assert_memory_equal(one, many, h * w * sizeof *one);
	}
	p.threads = GD_REFINE_MAX_THREADS + 1;
	errno = 0;
	assert_int_equal(gd_refine_depth(depth, slices, h, w, &p, weights, many), -1);
	assert_int_equal(errno, EINVAL);
	free(depth);
	free(one);
	free(many);
	free(slices);
}

static void expect_einval(const float *depth, const uint16_t *slices, size_t h, size_t w,
			  const struct gd_refine_params *p, const uint32_t *weights, float *out)
{
	errno = 0;
	assert_int_equal(gd_refine_depth(depth, slices, h, w, p, weights, out), -1);
	assert_int_equal(errno, EINVAL);
}

static void test_bad_arguments_are_refused(void **state)
{
	(void)state;
	float depth[H * W], out[H * W];
	uint16_t slices[3 * H * W];
	edge_image(depth, slices);
	const struct gd_refine_params ok = params(2, 1, 1.05f, 1);
	expect_einval(NULL, slices, H, W, &ok, same_only, out);
	expect_einval(depth, NULL, H, W, &ok, same_only, out);
	expect_einval(depth, slices, H, W, NULL, same_only, out);
	expect_einval(depth, slices, H, W, &ok, NULL, out);
	expect_einval(depth, slices, H, W, &ok, same_only, NULL);
	expect_einval(depth, slices, 0, W, &ok, same_only, out);
	expect_einval(depth, slices, H, 0, &ok, same_only, out);

	struct gd_refine_params p = ok;
	p.step = 0; /* no step */
	expect_einval(depth, slices, H, W, &p, same_only, out);
	p = ok;
	p.step = 3; /* does not divide the radius */
	expect_einval(depth, slices, H, W, &p, same_only, out);
	p = ok;
	p.radius = 9; /* 19 x 19 neighbours */
	expect_einval(depth, slices, H, W, &p, same_only, out);
	p = ok;
	p.radius = -2;
	expect_einval(depth, slices, H, W, &p, same_only, out);
	p = ok;
	p.shift = 63;
	expect_einval(depth, slices, H, W, &p, same_only, out);
	p = ok;
	p.n_weights = 0;
	expect_einval(depth, slices, H, W, &p, same_only, out);
	p = ok;
	p.flat_ratio = 0.5f;
	expect_einval(depth, slices, H, W, &p, same_only, out);
	p.flat_ratio = NAN;
	expect_einval(depth, slices, H, W, &p, same_only, out);

	const uint32_t no_own_weight[2] = {0, 5};
	p = ok;
	p.n_weights = 2;
	expect_einval(depth, slices, H, W, &p, no_own_weight, out);
	const uint32_t too_heavy[2] = {65536, GD_REFINE_WEIGHT_MAX + 1};
	expect_einval(depth, slices, H, W, &p, too_heavy, out);
}

int main(void)
{
	const struct CMUnitTest tests[] = {
		cmocka_unit_test(test_edge_moves_onto_the_slices_edge),
		cmocka_unit_test(test_smooth_surfaces_keep_their_depth),
		cmocka_unit_test(test_heavier_side_wins),
		cmocka_unit_test(test_threads_give_the_same_depth),
		cmocka_unit_test(test_bad_arguments_are_refused),
	};
	return cmocka_run_group_tests(tests, NULL, NULL);
}
