/*
 * Guided weighted median of a depth image (depth_refine.h). Most pixels lie on smooth surfaces,
 * where their neighbours' depths differ by less than flat_ratio: those keep their depth without a
 * median, and only the pixels near a depth edge pay for weights and a sort.
 */
#include "gatedepth/depth_refine.h"

#include <errno.h>
#include <pthread.h>
#include <string.h>

size_t gd_refine_params_size(void) { return sizeof(struct gd_refine_params); }

static int params_ok(const struct gd_refine_params *p, const uint32_t *weights)
{
	if (p->radius < 0 || p->step < 1 || p->radius % p->step != 0)
		return 0;
	if (p->radius / p->step > 8) /* more than 17 x 17 = GD_REFINE_MAX_TAPS neighbours */
		return 0;
	if (p->threads > GD_REFINE_MAX_THREADS)
		return 0;
	if (p->shift < 0 || p->shift > 62 || p->n_weights < 1 || weights[0] == 0)
		return 0;
	for (int32_t i = 0; i < p->n_weights; i++)
		if (weights[i] > GD_REFINE_WEIGHT_MAX)
			return 0;
	return p->flat_ratio >= 1.0f; /* false for NaN too */
}

static inline size_t clamp_index(ptrdiff_t i, size_t n)
{
	return i < 0 ? 0 : ((size_t)i >= n ? n - 1 : (size_t)i);
}

/*
 * The weighted median of the taps: the smallest depth whose taps at or below it weigh at least half
 * of the total. Depths are compared as their bits (positive floats order as their bits do).
 *
 * Up to COUNT_TAPS taps (the shipped windows have 25), the weight at or below every tap is counted
 * at once: n x n compares, four taps per vector, with no branch on the data (the taps' order is
 * random to a branch predictor). That makes the median about twice as fast as a select on those
 * windows. More taps: quickselect with three-way partitions that do not branch on the data either.
 */
#define COUNT_TAPS 32

static float depth_of(uint32_t bits)
{
	float d;
	memcpy(&d, &bits, sizeof d);
	return d;
}

/* Four taps per vector: GCC's and clang's vector extension, SSE2 on x86-64 and NEON on aarch64. */
typedef int32_t taps4_i __attribute__((vector_size(16)));
typedef uint32_t taps4_u __attribute__((vector_size(16)));
#define COUNT_VECS (COUNT_TAPS / 4)

/* bits[0..n) and wt[0..n), n <= COUNT_TAPS, padded with (INT32_MAX, 0) to COUNT_TAPS entries: a
 * fixed count of vectors, which the compiler keeps in registers. */
static float median_by_counting(const int32_t *bits, const uint32_t *wt, int n)
{
	taps4_i b[COUNT_VECS];
	taps4_u cum[COUNT_VECS], sum = {0, 0, 0, 0};
	int32_t got[COUNT_TAPS];

	memcpy(b, bits, sizeof b);
	for (int v = 0; v < COUNT_VECS; v++) {
		taps4_u w;
		memcpy(&w, wt + 4 * v, sizeof w);
		sum += w;
		cum[v] = (taps4_u){0, 0, 0, 0};
	}
	const uint32_t total = sum[0] + sum[1] + sum[2] + sum[3];
	for (int j = 0; j < n; j++) {
		const taps4_i bj = {bits[j], bits[j], bits[j], bits[j]};
		const taps4_u wj = {wt[j], wt[j], wt[j], wt[j]};
		for (int v = 0; v < COUNT_VECS; v++)
			cum[v] += (taps4_u)(b[v] >= bj) & wj; /* a comparison is a mask: all ones or 0 */
	}
	const taps4_u half = {total, total, total, total};
	const taps4_i far = {INT32_MAX, INT32_MAX, INT32_MAX, INT32_MAX};
	for (int v = 0; v < COUNT_VECS; v++) {
		const taps4_i reach = (taps4_i)(cum[v] + cum[v] >= half);
		const taps4_i pick = (b[v] & reach) | (far & ~reach);
		memcpy(got + 4 * v, &pick, sizeof pick);
	}
	int32_t best = INT32_MAX; /* a padding entry; the deepest tap reaches the total, so one wins */
	for (int i = 0; i < COUNT_TAPS; i++)
		best = got[i] < best ? got[i] : best;
	return depth_of((uint32_t)best);
}

/* key[i] = depth bits << 32 | weight; base is the weight of the keys already known to lie below
 * every key left, and stays below half of the total. */
static float median_by_select(uint64_t *key, int n, uint32_t total)
{
	uint64_t below[GD_REFINE_MAX_TAPS], above[GD_REFINE_MAX_TAPS];
	uint32_t base = 0;
	uint64_t pivot;

	for (;;) {
		pivot = key[n / 2];
		int nb = 0, na = 0;
		uint32_t wb = 0, we = 0;
		for (int i = 0; i < n; i++) {
			const uint64_t k = key[i];
			const uint32_t wt = (uint32_t)k;
			below[nb] = k;
			above[na] = k;
			nb += k < pivot;
			na += k > pivot;
			wb += k < pivot ? wt : 0u;
			we += k == pivot ? wt : 0u;
		}
		if (2u * (base + wb) >= total) { /* below is not empty: base alone is under half */
			memcpy(key, below, (size_t)nb * sizeof *key);
			n = nb;
		} else if (2u * (base + wb + we) >= total) {
			break;
		} else {
			base += wb + we;
			memcpy(key, above, (size_t)na * sizeof *key);
			n = na;
		}
	}
	return depth_of((uint32_t)(pivot >> 32));
}

static float weighted_median(int32_t *bits, uint32_t *wt, int n)
{
	if (n <= COUNT_TAPS) {
		for (int i = n; i < COUNT_TAPS; i++) {
			bits[i] = INT32_MAX;
			wt[i] = 0;
		}
		return median_by_counting(bits, wt, n);
	}
	uint64_t key[GD_REFINE_MAX_TAPS];
	uint32_t total = 0;
	for (int i = 0; i < n; i++) {
		key[i] = (uint64_t)(uint32_t)bits[i] << 32 | wt[i];
		total += wt[i];
	}
	return median_by_select(key, n, total);
}

/* One thread's share of the image: rows y0, y0 + stride, ... (interleaved: depth edges gather in
 * some parts of the image, and interleaved rows share them out evenly). */
struct share {
	const float *depth;
	const uint16_t *slices;
	size_t h, w;
	const struct gd_refine_params *p;
	const uint32_t *weights;
	float *out;
	size_t y0, stride;
};

/* Tap ky's row of pixel row y, and tap kx's column of pixel column x, border repeated. */
static inline size_t tap_row(const struct share *j, size_t y, int ky)
{
	return clamp_index((ptrdiff_t)y - j->p->radius + ky * j->p->step, j->h);
}

static inline size_t tap_col(const struct share *j, size_t x, int kx)
{
	return clamp_index((ptrdiff_t)x - j->p->radius + kx * j->p->step, j->w);
}

#define CHUNK 256 /* pixels of a row whose window extremes are found together */

/* flat[i] for pixels x0 .. x0 + n - 1 of a row whose taps' rows are rows[]: whether every tap is within
 * flat_ratio of every other (the pixel keeps its depth). Columns inside [r, w - r) are direct
 * offsets, taps outermost, so that the compiler vectorises over the pixels; the border clamps. */
static void flat_run(const struct share *j, const float *const *rows, int side, size_t x0, size_t n,
		     unsigned char *flat)
{
	const size_t r = (size_t)j->p->radius, step = (size_t)j->p->step;
	float lo[CHUNK], hi[CHUNK];
	for (size_t i = 0; i < n; i++)
		lo[i] = hi[i] = rows[0][x0 + i];
	if (x0 >= r && x0 + n + r <= j->w) {
		for (int ky = 0; ky < side; ky++) {
			for (int kx = 0; kx < side; kx++) {
				const float *t = rows[ky] + x0 + (size_t)kx * step - r;
				for (size_t i = 0; i < n; i++) {
					lo[i] = t[i] < lo[i] ? t[i] : lo[i];
					hi[i] = t[i] > hi[i] ? t[i] : hi[i];
				}
			}
		}
	} else {
		for (int ky = 0; ky < side; ky++) {
			for (int kx = 0; kx < side; kx++) {
				for (size_t i = 0; i < n; i++) {
					const float d = rows[ky][tap_col(j, x0 + i, kx)];
					lo[i] = d < lo[i] ? d : lo[i];
					hi[i] = d > hi[i] ? d : hi[i];
				}
			}
		}
	}
	for (size_t i = 0; i < n; i++)
		flat[i] = hi[i] <= lo[i] * j->p->flat_ratio;
}

/* The weighted median of pixel (y, x)'s taps. */
static float refine_pixel(const struct share *j, const size_t *rows, int side, size_t y, size_t x)
{
	const struct gd_refine_params *p = j->p;
	const size_t plane = j->h * j->w, at = y * j->w + x;
	const uint16_t *s0 = j->slices, *s1 = s0 + plane, *s2 = s1 + plane;
	const int64_t g0 = s0[at], g1 = s1[at], g2 = s2[at];
	const uint32_t *weights = j->weights;
	const uint64_t n_weights = (uint64_t)p->n_weights;
	const int shift = p->shift;
	int32_t bits[GD_REFINE_MAX_TAPS + COUNT_TAPS];
	uint32_t wts[GD_REFINE_MAX_TAPS + COUNT_TAPS];
	int n = 0;

	bits[0] = 0; /* side >= 1: the loops below fill it; static analysis cannot see that */
	wts[0] = 0;
	const int inside = x >= (size_t)p->radius && x + (size_t)p->radius < j->w;
	for (int ky = 0; ky < side; ky++) {
		const size_t left = rows[ky] + x - (size_t)p->radius; /* meaningful (and used) inside only */
		for (int kx = 0; kx < side; kx++) {
			const size_t q = inside ? left + (size_t)(kx * p->step) : rows[ky] + tap_col(j, x, kx);
			const int64_t e0 = s0[q] - g0, e1 = s1[q] - g1, e2 = s2[q] - g2;
			const uint64_t i = (uint64_t)(e0 * e0 + e1 * e1 + e2 * e2) >> shift;
			wts[n] = i < n_weights ? weights[i] : 0u;
			memcpy(&bits[n], j->depth + q, sizeof bits[n]);
			n++;
		}
	}
	return weighted_median(bits, wts, n);
}

/* The pixel runs of a row: the left border, the interior in chunks, the right border. */
static size_t run_end(const struct share *j, size_t x)
{
	const size_t r = (size_t)j->p->radius;
	if (x < r)
		return r < j->w ? r : j->w;
	const size_t interior_end = j->w > r ? j->w - r : j->w;
	if (x < interior_end)
		return x + CHUNK < interior_end ? x + CHUNK : interior_end;
	return x + CHUNK < j->w ? x + CHUNK : j->w;
}

static void *run_share(void *arg)
{
	const struct share *j = arg;
	const int side = 2 * (j->p->radius / j->p->step) + 1;
	const float *rows[17];
	size_t row_at[17];
	unsigned char flat[CHUNK];

	for (size_t y = j->y0; y < j->h; y += j->stride) {
		for (int k = 0; k < side; k++) {
			row_at[k] = tap_row(j, y, k) * j->w;
			rows[k] = j->depth + row_at[k];
		}
		for (size_t x0 = 0; x0 < j->w;) {
			const size_t x1 = run_end(j, x0);
			flat_run(j, rows, side, x0, x1 - x0, flat);
			for (size_t x = x0; x < x1; x++) {
				const size_t at = y * j->w + x;
				j->out[at] = flat[x - x0] ? j->depth[at] : refine_pixel(j, row_at, side, y, x);
			}
			x0 = x1;
		}
	}
	return NULL;
}

int gd_refine_depth(const float *depth, const uint16_t *slices, size_t h, size_t w,
		    const struct gd_refine_params *p, const uint32_t *weights, float *out)
{
	if (!depth || !slices || !p || !weights || !out || h == 0 || w == 0 || !params_ok(p, weights)) {
		errno = EINVAL;
		return -1;
	}
	/* shares 1.. on their own threads, share 0 here; a share whose thread cannot start runs here
	 * too, so the depth never depends on the threads */
	const int n = (int)(p->threads < 1 ? 1 : ((size_t)p->threads > h ? h : (size_t)p->threads));
	struct share shares[GD_REFINE_MAX_THREADS] = {{0}};
	pthread_t tid[GD_REFINE_MAX_THREADS];
	int started[GD_REFINE_MAX_THREADS] = {0};

	for (int i = 0; i < n; i++)
		shares[i] = (struct share){depth, slices, h, w, p, weights, out, (size_t)i, (size_t)n};
	for (int i = 1; i < n; i++)
		started[i] = pthread_create(&tid[i], NULL, run_share, &shares[i]) == 0;
	run_share(&shares[0]);
	for (int i = 1; i < n; i++) {
		if (started[i])
			pthread_join(tid[i], NULL);
		else
			run_share(&shares[i]);
	}
	return 0;
}
