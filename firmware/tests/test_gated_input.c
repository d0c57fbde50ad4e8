/*
 * The input transform (gated_input.h) in both forms on tables simple enough to work out by hand,
 * its two paths against each other, and its argument checks. Equality with onnxruntime's graph is the Python
 * side's test (tests/unit/test_fast_graph.py): the tables are read off the shipped models there.
 */
#include <errno.h>
#include <math.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdlib.h>
#include <cmocka.h>

#include "gatedepth/gated_input.h"

/* sum quantised in steps of 0.01, ratios in steps of 1/255, divisor = the quantised sum */
static void simple_tables(struct gd_input_tables *t)
{
	*t = (struct gd_input_tables){.form = GD_INPUT_QUANTISED_SUM};
	t->sum_scale = 0.01f;
	t->sum_zero = 0;
	t->ratio_scale = 1.0f / 255.0f;
	t->ratio_zero = 0;
	t->ratio_nan = 7;
	for (int q = 0; q < 256; q++) {
		t->divisor[q] = (float)q * 0.01f;
		t->ratio_out[q] = (uint8_t)q;
		t->level_out[q] = (uint8_t)(255 - q);
	}
}

/* float form: divisor sum + 0.5, ratios in steps of 1/255, level = floor(128 * sum) up to 255 */
static void float_tables(struct gd_input_tables *t)
{
	*t = (struct gd_input_tables){.form = GD_INPUT_FLOAT_SUM, .eps = 0.5f, .out_scale = 1.0f / 255.0f};
	t->level_from[0] = -INFINITY;
	for (int q = 1; q < 256; q++)
		t->level_from[q] = (float)q / 128.0f;
}

static const float dark[4] = {10.0f, 20.0f, 30.0f, 5.0f};

static void test_worked_pixels(void **state)
{
	(void)state;
	struct gd_input_tables t;
	simple_tables(&t);
	/* pixel 0: slice 0 saturated, the others at dark; pixel 1: all at dark (0 / 0);
	 * pixel 2: 511.5 DN above dark in slice 1 only, i.e. half of full scale */
	const uint16_t slices[3 * 3] = {10 + 1023, 10, 10, 20, 20, 20 + 511, 30, 30, 30};
	const uint8_t want[3][4] = {{255, 0, 0, 155}, {7, 7, 7, 255}, {0, 255, 0, 205}};
	/* float form: 1 / 1.5 is 170 / 255, level 128 * 1; 0 / 0.5; 511 / 1023 over itself + 0.5 is
	 * 127.4 / 255, level 128 * 0.4995 = 63.9 */
	const uint8_t want_float[3][4] = {{170, 0, 0, 128}, {0, 0, 0, 0}, {0, 127, 0, 63}};
	uint8_t *table = malloc(GD_INPUT_LOOKUP_BYTES);
	assert_non_null(table);
	for (int form = 0; form < 2; form++) {
		if (form)
			float_tables(&t);
		assert_int_equal(gd_gated_input_lookup_table(&t, table), 0);
		for (int path = 0; path < 2; path++) {
			uint8_t out[3 * 4];
			assert_int_equal(gd_gated_input(slices, NULL, 3, dark, &t, path ? table : NULL, out), 0);
			for (int i = 0; i < 3; i++)
				for (int k = 0; k < 4; k++)
					assert_int_equal(out[4 * i + k], form ? want_float[i][k] : want[i][k]);
		}
	}
	free(table);
}

static void test_table_path_equals_general_path(void **state)
{
	(void)state;
	enum { N = 5000 };
	struct gd_input_tables t, tf;
	simple_tables(&t);
	for (int q = 0; q < 256; q++) /* a divisor unlike the sum: ratios saturate and vanish too */
		t.divisor[q] = (float)q * 0.0071f + 0.003f;
	/* float form: thresholds in uneven steps, some repeated (levels no sum reaches), the last out
	 * of reach; a tiny eps, so that ratios use the whole byte */
	float_tables(&tf);
	tf.eps = 1e-4f;
	tf.out_scale = 1.0f / 250.0f;
	tf.out_zero = 3;
	for (int q = 1; q < 256; q++)
		tf.level_from[q] = q % 7 == 0 ? tf.level_from[q - 1] : tf.level_from[q - 1] + (float)(q % 5 + 1) * 0.004f;
	tf.level_from[255] = INFINITY;
	uint16_t *slices = malloc(3 * N * sizeof(uint16_t)), *ambient = malloc(N * sizeof(uint16_t));
	uint8_t *a = malloc(4 * N), *b = malloc(4 * N), *table = malloc(GD_INPUT_LOOKUP_BYTES);
	assert_true(slices && ambient && a && b && table);
	unsigned x = 12345u;
	for (int i = 0; i < 3 * N; i++) {
		x = x * 1103515245u + 12345u;
		slices[i] = (uint16_t)((x >> 8) % 1100u); /* below dark to beyond full scale */
	}
	for (int i = 0; i < N; i++)
		ambient[i] = (uint16_t)(i % 300);
	for (int form = 0; form < 2; form++) {
		const struct gd_input_tables *tt = form ? &tf : &t;
		int levels_seen = 0;

		assert_int_equal(gd_gated_input_lookup_table(tt, table), 0);
		for (int with_ambient = 0; with_ambient < 2; with_ambient++) {
			const uint16_t *amb = with_ambient ? ambient : NULL;
			assert_int_equal(gd_gated_input(slices, amb, N, dark, tt, NULL, a), 0);
			assert_int_equal(gd_gated_input(slices, amb, N, dark, tt, table, b), 0);
			assert_memory_equal(a, b, 4 * N);
			for (int i = 0; i < N; i++)
				levels_seen += a[4 * i + 3] > 100;
		}
		assert_true(levels_seen > 100); /* the search reached far up the thresholds */
	}
	free(slices);
	free(ambient);
	free(a);
	free(b);
	free(table);
}

static void test_bad_arguments_are_einval(void **state)
{
	(void)state;
	struct gd_input_tables t;
	simple_tables(&t);
	const uint16_t slices[3] = {1, 2, 3};
	uint8_t out[4], table[1] = {0};
	const float half[4] = {10.5f, 20.0f, 30.0f, 5.0f};

	errno = 0;
	assert_int_equal(gd_gated_input(NULL, NULL, 1, dark, &t, NULL, out), -1);
	assert_int_equal(errno, EINVAL);
	assert_int_equal(gd_gated_input(slices, NULL, 0, dark, &t, NULL, out), -1);
	assert_int_equal(gd_gated_input(slices, NULL, 1, dark, &t, NULL, NULL), -1);
	t.sum_scale = 0.0f;
	assert_int_equal(gd_gated_input(slices, NULL, 1, dark, &t, NULL, out), -1);
	simple_tables(&t);
	t.ratio_nan = 256;
	assert_int_equal(gd_gated_input(slices, NULL, 1, dark, &t, NULL, out), -1);
	simple_tables(&t);
	t.ratio_zero = -1;
	assert_int_equal(gd_gated_input(slices, NULL, 1, dark, &t, NULL, out), -1);
	assert_int_equal(gd_gated_input_lookup_table(&t, table), -1);
	simple_tables(&t);
	assert_int_equal(gd_gated_input_lookup_table(NULL, table), -1);
	t.form = 2;
	assert_int_equal(gd_gated_input(slices, NULL, 1, dark, &t, NULL, out), -1);
	float_tables(&t);
	assert_int_equal(gd_gated_input(slices, NULL, 1, dark, &t, NULL, out), 0);
	t.eps = 0.0f;
	assert_int_equal(gd_gated_input(slices, NULL, 1, dark, &t, NULL, out), -1);
	float_tables(&t);
	t.out_zero = 256;
	assert_int_equal(gd_gated_input(slices, NULL, 1, dark, &t, NULL, out), -1);
	float_tables(&t);
	t.level_from[0] = 0.0f; /* a sum below every threshold would have no level */
	assert_int_equal(gd_gated_input(slices, NULL, 1, dark, &t, NULL, out), -1);
	float_tables(&t);
	t.level_from[9] = 0.01f; /* below level_from[8] = 0.0625 */
	assert_int_equal(gd_gated_input_lookup_table(&t, table), -1);
	float_tables(&t);
	t.level_from[200] = NAN;
	assert_int_equal(gd_gated_input(slices, NULL, 1, dark, &t, NULL, out), -1);
	simple_tables(&t);
	errno = 0;
	assert_int_equal(gd_gated_input(slices, NULL, 1, half, &t, table, out), -1); /* table needs whole DN */
	assert_int_equal(errno, EINVAL);
	assert_int_equal(gd_gated_input(slices, NULL, 1, half, &t, NULL, out), 0);
	assert_int_equal(gd_gated_input_tables_size(), sizeof(struct gd_input_tables));
}

int main(void)
{
	const struct CMUnitTest tests[] = {
		cmocka_unit_test(test_worked_pixels),
		cmocka_unit_test(test_table_path_equals_general_path),
		cmocka_unit_test(test_bad_arguments_are_einval),
	};
	return cmocka_run_group_tests(tests, NULL, NULL);
}
