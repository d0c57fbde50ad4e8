/*
 * The generator's input transform on raw frames (gated_input.h). The float operations and their
 * order are the runtime's normalisation followed by the graph's: (s - dark) - (a - dark_a), / 1023,
 * clip, max(., 0), (c0 + c1) + c2, and division for every quantisation, so the result can equal
 * onnxruntime's bit for bit. With whole-number dark levels (the camera's) a pixel's normalised value
 * is one of 1024, and the ratios come from a table instead of two divisions each.
 */
#include "gatedepth/gated_input.h"

#include <errno.h>
#include <math.h>

#define BLOCK 256

/* Round half to even (the default rounding mode) of |v| < 2^22: adding 1.5 * 2^23 leaves no fraction bits. */
static inline float round_even(float v)
{
	const float magic = 12582912.0f;

	return (v + magic) - magic;
}

/* onnxruntime's QuantizeLinear to uint8 for a value that is not NaN: divide, saturate, round, shift. */
static inline int32_t quantise(float v, float scale, int32_t zero)
{
	float q = v / scale;
	const float lo = (float)-zero, hi = (float)(255 - zero);

	q = q < lo ? lo : q;
	q = q > hi ? hi : q;
	return (int32_t)round_even(q) + zero;
}

/* The network's input after its first Clip, from the value above dark (and ambient) in DN. */
static inline float level_of(float x)
{
	x = x / GD_INPUT_FULL_SCALE_DN;
	x = x < GD_INPUT_CLIP_LOW ? GD_INPUT_CLIP_LOW : x;
	x = x > GD_INPUT_CLIP_HIGH ? GD_INPUT_CLIP_HIGH : x;
	return x > 0.0f ? x : 0.0f;
}

/* Output byte of one slice: its level divided by the divisor of the quantised sum, requantised. */
static inline uint8_t ratio_byte(const struct gd_input_tables *t, float c, int32_t qsum)
{
	const float r = c / t->divisor[qsum];

	return t->ratio_out[r != r ? t->ratio_nan : quantise(r, t->ratio_scale, t->ratio_zero)];
}

/* Pixels in the block starting at base (1..BLOCK while base < pixels). */
static inline size_t block_at(size_t base, size_t pixels) { return pixels - base > BLOCK ? BLOCK : pixels - base; }

size_t gd_gated_input_tables_size(void) { return sizeof(struct gd_input_tables); }

/* Scales positive, zero points and the NaN code bytes: every table index stays in 0..255. */
static int tables_ok(const struct gd_input_tables *t)
{
	return t != NULL && t->sum_scale > 0.0f && t->ratio_scale > 0.0f && t->sum_zero >= 0 && t->sum_zero <= 255 &&
	       t->ratio_zero >= 0 && t->ratio_zero <= 255 && t->ratio_nan >= 0 && t->ratio_nan <= 255;
}

int gd_gated_input_ratio_table(const struct gd_input_tables *t, uint8_t *table)
{
	if (!tables_ok(t) || table == NULL) {
		errno = EINVAL;
		return -1;
	}
	for (int32_t q = 0; q < 256; q++)
		for (int32_t d = 0; d < GD_INPUT_LEVELS; d++)
			table[q * GD_INPUT_LEVELS + d] = ratio_byte(t, level_of((float)d), q);
	return 0;
}

static void general(const uint16_t *slices, const uint16_t *ambient, size_t pixels, const float dark[4],
		    const struct gd_input_tables *t, uint8_t *out)
{
	float c[3][BLOCK];

	for (size_t base = 0, n; base < pixels; base += n) {
		n = block_at(base, pixels);

		for (int k = 0; k < 3; k++) {
			const uint16_t *s = slices + (size_t)k * pixels + base;

			/* without an exposure nothing is subtracted: x - 0.0f == x, bit for bit */
			for (size_t i = 0; i < n; i++)
				c[k][i] = level_of(((float)s[i] - dark[k]) -
						   (ambient != NULL ? (float)ambient[base + i] - dark[3] : 0.0f));
		}
		for (size_t i = 0; i < n; i++) {
			const int32_t q = quantise((c[0][i] + c[1][i]) + c[2][i], t->sum_scale, t->sum_zero);

			uint8_t *o = out + 4 * (base + i);

			for (int k = 0; k < 3; k++)
				o[k] = ratio_byte(t, c[k][i], q);
			o[3] = t->level_out[q];
		}
	}
}

/*
 * Two passes per block: the arithmetic (values above dark, their sum, its quantisation) in plain
 * loops a compiler can vectorise, then the table lookups. level_of(d) is d / 1023 for d in 0..1023.
 */
static void whole_dark(const uint16_t *slices, const uint16_t *ambient, size_t pixels, const float dark[4],
		       const struct gd_input_tables *t, const uint8_t *ratio_table, uint8_t *out)
{
	int32_t d[3][BLOCK], q[BLOCK], a[BLOCK];
	int32_t dk[4];

	for (int k = 0; k < 4; k++)
		dk[k] = (int32_t)dark[k];
	for (size_t base = 0, n; base < pixels; base += n) {
		n = block_at(base, pixels);

		for (size_t i = 0; i < n; i++)
			a[i] = ambient != NULL ? (int32_t)ambient[base + i] - dk[3] : 0;
		for (int k = 0; k < 3; k++) {
			const uint16_t *s = slices + (size_t)k * pixels + base;

			for (size_t i = 0; i < n; i++) {
				const int32_t v = (int32_t)s[i] - dk[k] - a[i];

				d[k][i] = v < 0 ? 0 : v > GD_INPUT_LEVELS - 1 ? GD_INPUT_LEVELS - 1 : v;
			}
		}
		for (size_t i = 0; i < n; i++) {
			const float sum = ((float)d[0][i] / GD_INPUT_FULL_SCALE_DN + (float)d[1][i] / GD_INPUT_FULL_SCALE_DN) +
					  (float)d[2][i] / GD_INPUT_FULL_SCALE_DN;

			q[i] = quantise(sum, t->sum_scale, t->sum_zero);
		}
		for (size_t i = 0; i < n; i++) {
			const uint8_t *row = ratio_table + (size_t)q[i] * GD_INPUT_LEVELS;
			uint8_t *o = out + 4 * (base + i);

			o[0] = row[d[0][i]];
			o[1] = row[d[1][i]];
			o[2] = row[d[2][i]];
			o[3] = t->level_out[q[i]];
		}
	}
}

int gd_gated_input(const uint16_t *slices, const uint16_t *ambient, size_t pixels, const float dark[4],
		   const struct gd_input_tables *t, const uint8_t *ratio_table, uint8_t *out)
{
	if (slices == NULL || dark == NULL || out == NULL || pixels == 0 || !tables_ok(t)) {
		errno = EINVAL;
		return -1;
	}
	if (ratio_table == NULL) {
		general(slices, ambient, pixels, dark, t, out);
		return 0;
	}
	for (int k = 0; k < 4; k++) {
		if (!(fabsf(dark[k]) < 65536.0f) || dark[k] != (float)(int32_t)dark[k]) {
			errno = EINVAL;
			return -1;
		}
	}
	whole_dark(slices, ambient, pixels, dark, t, ratio_table, out);
	return 0;
}
