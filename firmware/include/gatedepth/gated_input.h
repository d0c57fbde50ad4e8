/*
 * The generator's fixed input transform on raw frames, in one pass: dark (and ambient) subtraction,
 * /1023, then per pixel the three slice ratios and the log total level, quantised to the 8-bit
 * tensor the network's first convolution reads (GatedInput in models/gatedepth_train).
 *
 * The INT8 graph computes the same in onnxruntime steps at full resolution, in one of two forms:
 * - GD_INPUT_FLOAT_SUM: the transform in float32, quantised once into the first convolution's
 *   tensor. This code does the same float32 operations in the same order (the ratios' divisions
 *   included). Only the log level is not recomputed: it is the largest q with level_from[q] <= sum,
 *   thresholds the runtime finds on the graph's own nodes (gatedepth.gated_input).
 * - GD_INPUT_QUANTISED_SUM: the sum and the ratios quantised to 8 bit on the way. Every later step is
 *   a function of the quantised sum alone (the log level, the ratios' divisor) or of one quantised
 *   ratio alone (the requantisation into the concatenation), read off the model as 256-entry tables.
 * Both round half to even. The runtime uses this code only where its output equals the graph's bit
 * for bit, checked at load.
 *
 * Built as a shared library (libgdinput.so) for the Python runtime, which loads it with ctypes.
 */
#ifndef GATEDEPTH_GATED_INPUT_H
#define GATEDEPTH_GATED_INPUT_H

#include <stddef.h>
#include <stdint.h>

#define GD_INPUT_FULL_SCALE_DN 1023.0f /* 10-bit full scale: the network's input is z / 1023 */
#define GD_INPUT_CLIP_LOW -0.1f        /* the normalised input's range (model card: preprocessing) */
#define GD_INPUT_CLIP_HIGH 1.0f

enum gd_input_form {
	GD_INPUT_QUANTISED_SUM = 0,
	GD_INPUT_FLOAT_SUM = 1,
};

struct gd_input_tables {
	int32_t form; /* enum gd_input_form: which of the two groups below is used */
	/* GD_INPUT_QUANTISED_SUM */
	float sum_scale;  /* quantised sum = round(sum / sum_scale) + sum_zero, saturated to 0..255 */
	int32_t sum_zero;
	float ratio_scale; /* quantised ratio = round(slice / divisor / ratio_scale) + ratio_zero */
	int32_t ratio_zero;
	int32_t ratio_nan;         /* the quantised ratio where slice / divisor is 0 / 0 */
	float divisor[256];        /* by quantised sum: what each slice is divided by */
	uint8_t ratio_out[256];    /* quantised ratio -> channels 0..2 of the output */
	uint8_t level_out[256];    /* quantised sum -> channel 3 (the log total level) */
	/* GD_INPUT_FLOAT_SUM */
	float eps;       /* channels 0..2: round(slice / (sum + eps) / out_scale) + out_zero, saturated */
	float out_scale;
	int32_t out_zero;
	float level_from[256]; /* channel 3: the largest q with level_from[q] <= sum; nondecreasing, [0] -inf */
};

#define GD_INPUT_LEVELS 1024 /* normalised slice values with integer dark levels: 0..1023 DN */

/* sizeof(struct gd_input_tables), for the ctypes mirror to check its layout against. */
size_t gd_gated_input_tables_size(void);

/*
 * Where every dark level is a whole number, a slice pixel's normalised value is one of
 * GD_INPUT_LEVELS (its DN above dark, 0..1023), and table lookups replace arithmetic. Fills table
 * (GD_INPUT_LOOKUP_BYTES) with them, using the same operations as the general path:
 * GD_INPUT_QUANTISED_SUM: table[q * GD_INPUT_LEVELS + d], the output byte of a slice d DN above dark
 * where the quantised sum is q; GD_INPUT_FLOAT_SUM: table[t], the level byte of the sum t / 1023
 * (t = 0 .. 3 * 1023), where the pixel's own sum starts the search. 0, or -1 with errno = EINVAL
 * for bad tables (below).
 */
#define GD_INPUT_LOOKUP_BYTES (256 * GD_INPUT_LEVELS)
int gd_gated_input_lookup_table(const struct gd_input_tables *t, uint8_t *table);

/*
 * slices: 3 planes of `pixels` uint16 values each, one after the other; ambient: one plane, or NULL
 * when the frame set has no ambient exposure; dark: the dark level of slices 0..2 and of the
 * ambient exposure. lookup: gd_gated_input_lookup_table's, or NULL for the general path (any
 * dark levels). out: 4 bytes per pixel, pixel after pixel (NHWC: the layout onnxruntime's int8
 * convolutions read, so the graph needs no transpose in front of them). 0, or -1 with errno = EINVAL for a NULL
 * pointer, no pixels, an unknown form, a scale or eps that is not positive, a zero point or NaN
 * code outside 0..255, level thresholds that decrease or do not start at -inf, or a lookup table
 * with dark levels that are not whole numbers.
 */
int gd_gated_input(const uint16_t *slices, const uint16_t *ambient, size_t pixels, const float dark[4],
		   const struct gd_input_tables *t, const uint8_t *lookup, uint8_t *out);

#endif
