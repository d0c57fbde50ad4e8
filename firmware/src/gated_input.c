/*
 * The generator's input transform on raw frames (gated_input.h). The float operations and their
 * order are the runtime's normalisation followed by the graph's: (s - dark) - (a - dark_a), / 1023,
 * clip, max(., 0), (c0 + c1) + c2, and division for every quantisation, so the result can equal
 * onnxruntime's bit for bit. With whole-number dark levels (the camera's) a pixel's normalised value
 * is one of 1024: in the quantised-sum form the ratios come from a table instead of two divisions
 * each, in the float form the level's threshold search starts at the table's guess.
 */
#include "gatedepth/gated_input.h"

#include <errno.h>
#include <math.h>

#define LOOKUP_TOTALS (3 * (GD_INPUT_LEVELS - 1) + 1) /* sums of three slices 0..1023 DN above dark */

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

static int quantised_sum_ok(const struct gd_input_tables *t)
{
	return t->sum_scale > 0.0f && t->ratio_scale > 0.0f && t->sum_zero >= 0 && t->sum_zero <= 255 &&
	       t->ratio_zero >= 0 && t->ratio_zero <= 255 && t->ratio_nan >= 0 && t->ratio_nan <= 255;
}

/* The level search relies on level_from[0] = -inf (every sum has a level) and on no threshold being
 * below the one before it (NaN fails the comparison too). */
static int float_sum_ok(const struct gd_input_tables *t)
{
	if (!(t->out_scale > 0.0f) || !(t->eps > 0.0f) || !isfinite(t->eps) || t->out_zero < 0 || t->out_zero > 255 ||
	    !(isinf(t->level_from[0]) && t->level_from[0] < 0.0f))
		return 0;
	for (int q = 1; q < 256; q++)
		if (!(t->level_from[q] >= t->level_from[q - 1]))
			return 0;
	return 1;
}

/* Scales positive, zero points and the NaN code bytes: every table index stays in 0..255. */
static int tables_ok(const struct gd_input_tables *t)
{
	if (t == NULL)
		return 0;
	return t->form == GD_INPUT_QUANTISED_SUM ? quantised_sum_ok(t) : t->form == GD_INPUT_FLOAT_SUM && float_sum_ok(t);
}

/* The largest q with level_from[q] <= sum, by bisection (level_from[0] is -inf). */
static inline uint8_t level_search(const struct gd_input_tables *t, float sum)
{
	int32_t q = 0;

	for (int32_t step = 128; step > 0; step >>= 1)
		if (t->level_from[q + step] <= sum)
			q += step;
	return (uint8_t)q;
}

/* The same from a guess that is at most a few steps off. */
static inline uint8_t level_from_guess(const struct gd_input_tables *t, float sum, int32_t q)
{
	while (q < 255 && t->level_from[q + 1] <= sum)
		q++;
	while (t->level_from[q] > sum)
		q--;
	return (uint8_t)q;
}

int gd_gated_input_lookup_table(const struct gd_input_tables *t, uint8_t *table)
{
	if (!tables_ok(t) || table == NULL) {
		errno = EINVAL;
		return -1;
	}
	if (t->form == GD_INPUT_FLOAT_SUM) {
		for (int32_t total = 0; total < LOOKUP_TOTALS; total++)
			table[total] = level_search(t, (float)total / GD_INPUT_FULL_SCALE_DN);
		return 0;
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
		for (size_t i = 0; i < n && t->form == GD_INPUT_FLOAT_SUM; i++) {
			const float sum = (c[0][i] + c[1][i]) + c[2][i], divisor = sum + t->eps;
			uint8_t *o = out + 4 * (base + i);

			for (int k = 0; k < 3; k++)
				o[k] = (uint8_t)quantise(c[k][i] / divisor, t->out_scale, t->out_zero);
			o[3] = level_search(t, sum);
		}
		for (size_t i = 0; i < n && t->form == GD_INPUT_QUANTISED_SUM; i++) {
			const int32_t q = quantise((c[0][i] + c[1][i]) + c[2][i], t->sum_scale, t->sum_zero);

			uint8_t *o = out + 4 * (base + i);

			for (int k = 0; k < 3; k++)
				o[k] = ratio_byte(t, c[k][i], q);
			o[3] = t->level_out[q];
		}
	}
}

/* One block's DN above dark (and ambient), clipped to 0..1023: level_of(d) is d / 1023 there. */
static void above_dark(const uint16_t *slices, const uint16_t *ambient, size_t pixels, size_t base, size_t n,
		       const int32_t dk[4], int32_t d[3][BLOCK])
{
	int32_t a[BLOCK];

	for (size_t i = 0; i < n; i++)
		a[i] = ambient != NULL ? (int32_t)ambient[base + i] - dk[3] : 0;
	for (int k = 0; k < 3; k++) {
		const uint16_t *s = slices + (size_t)k * pixels + base;

		for (size_t i = 0; i < n; i++) {
			const int32_t v = (int32_t)s[i] - dk[k] - a[i];

			d[k][i] = v < 0 ? 0 : v > GD_INPUT_LEVELS - 1 ? GD_INPUT_LEVELS - 1 : v;
		}
	}
}

/*
 * Quantised-sum form, two passes per block: the arithmetic (the sum and its quantisation) in plain
 * loops a compiler can vectorise, then the table lookups.
 */
static void whole_dark_quantised(const int32_t d[3][BLOCK], size_t n, const struct gd_input_tables *t,
				 const uint8_t *lookup, uint8_t *out)
{
	int32_t q[BLOCK];

	for (size_t i = 0; i < n; i++) {
		const float sum = ((float)d[0][i] / GD_INPUT_FULL_SCALE_DN + (float)d[1][i] / GD_INPUT_FULL_SCALE_DN) +
				  (float)d[2][i] / GD_INPUT_FULL_SCALE_DN;

		q[i] = quantise(sum, t->sum_scale, t->sum_zero);
	}
	for (size_t i = 0; i < n; i++) {
		const uint8_t *row = lookup + (size_t)q[i] * GD_INPUT_LEVELS;
		uint8_t *o = out + 4 * i;

		o[0] = row[d[0][i]];
		o[1] = row[d[1][i]];
		o[2] = row[d[2][i]];
		o[3] = t->level_out[q[i]];
	}
}

/*
 * Float form, two passes per block: the arithmetic (values, sums, the divisions, the ratios'
 * quantisation) in plain loops a compiler can vectorise, then the level, whose threshold search
 * starts at the table's guess for the pixel's total DN.
 */
static void whole_dark_float(const int32_t d[3][BLOCK], size_t n, const struct gd_input_tables *t,
			     const uint8_t *lookup, uint8_t *out)
{
	float sum[BLOCK];
	int32_t r[3][BLOCK];

	for (size_t i = 0; i < n; i++) {
		const float c0 = (float)d[0][i] / GD_INPUT_FULL_SCALE_DN, c1 = (float)d[1][i] / GD_INPUT_FULL_SCALE_DN,
			    c2 = (float)d[2][i] / GD_INPUT_FULL_SCALE_DN;
		const float s = (c0 + c1) + c2, divisor = s + t->eps;

		sum[i] = s;
		r[0][i] = quantise(c0 / divisor, t->out_scale, t->out_zero);
		r[1][i] = quantise(c1 / divisor, t->out_scale, t->out_zero);
		r[2][i] = quantise(c2 / divisor, t->out_scale, t->out_zero);
	}
	for (size_t i = 0; i < n; i++) {
		uint8_t *o = out + 4 * i;

		o[0] = (uint8_t)r[0][i];
		o[1] = (uint8_t)r[1][i];
		o[2] = (uint8_t)r[2][i];
		o[3] = level_from_guess(t, sum[i], lookup[d[0][i] + d[1][i] + d[2][i]]);
	}
}

static void whole_dark(const uint16_t *slices, const uint16_t *ambient, size_t pixels, const float dark[4],
		       const struct gd_input_tables *t, const uint8_t *lookup, uint8_t *out)
{
	int32_t d[3][BLOCK];
	int32_t dk[4];

	for (int k = 0; k < 4; k++)
		dk[k] = (int32_t)dark[k];
	for (size_t base = 0, n; base < pixels; base += n) {
		n = block_at(base, pixels);
		above_dark(slices, ambient, pixels, base, n, dk, d);
		if (t->form == GD_INPUT_FLOAT_SUM)
			whole_dark_float((const int32_t(*)[BLOCK])d, n, t, lookup, out + 4 * base);
		else
			whole_dark_quantised((const int32_t(*)[BLOCK])d, n, t, lookup, out + 4 * base);
	}
}

int gd_gated_input(const uint16_t *slices, const uint16_t *ambient, size_t pixels, const float dark[4],
		   const struct gd_input_tables *t, const uint8_t *lookup, uint8_t *out)
{
	if (slices == NULL || dark == NULL || out == NULL || pixels == 0 || !tables_ok(t)) {
		errno = EINVAL;
		return -1;
	}
	if (lookup == NULL) {
		general(slices, ambient, pixels, dark, t, out);
		return 0;
	}
	for (int k = 0; k < 4; k++) {
		if (!(fabsf(dark[k]) < 65536.0f) || dark[k] != (float)(int32_t)dark[k]) {
			errno = EINVAL;
			return -1;
		}
	}
	whole_dark(slices, ambient, pixels, dark, t, lookup, out);
	return 0;
}
