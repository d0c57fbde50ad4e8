/*
 * The rings' seqlock reader against a writer thread that races it: every copy the reader accepts
 * must be whole. Runs natively, under ASan/UBSan, and as aarch64 under qemu-user (ldar/stlr/dmb
 * paths of seqlock.c). A control reader that skips the second lock check shows the race is real:
 * it does accept torn copies in the same harness.
 */
#define _GNU_SOURCE
#include <errno.h>
#include <pthread.h>
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include <cmocka.h>

#include "gatedepth/frame_ring_writer.h"
#include "gatedepth/internal/frame_ring_writer.h"
#include "gatedepth/monotime.h"
#include "gatedepth/seqlock.h"

/* A small ring of two 64 KiB slots: the writer laps the reader often. Word 0 of a slot is its lock. */
#define SLOTS 2u
#define SLOT_WORDS 8192u

struct small_ring {
	uint64_t last;
	uint64_t slot[SLOTS][SLOT_WORDS];
	int stop;
};

static uint64_t *lock_of(struct small_ring *r, uint64_t n) { return &r->slot[(n - 1) % SLOTS][0]; }

/* Item n: every data word is n * 0x9E3779B97F4A7C15 + word index, so any mix of two items shows. */
static uint64_t word(uint64_t n, size_t i) { return n * 0x9E3779B97F4A7C15ull + i; }

static void *small_writer(void *arg)
{
	struct small_ring *r = arg;

	for (uint64_t n = 1; !__atomic_load_n(&r->stop, __ATOMIC_RELAXED); n++) {
		uint64_t *lock = lock_of(r, n);

		gd_seqlock_write_begin(lock, n);
		for (size_t i = 1; i < SLOT_WORDS; i++)
			__atomic_store_n(&lock[i], word(n, i), __ATOMIC_RELAXED);
		gd_seqlock_write_end(lock, n, &r->last);
	}
	return NULL;
}

static int whole(const uint64_t *copy, uint64_t n)
{
	for (size_t i = 1; i < SLOT_WORDS; i++)
		if (copy[i] != word(n, i))
			return 0;
	return copy[0] == 2 * n;
}

/* The control: the seqlock read without its second lock check (what a reader that trusts the first
 * load gets). Relaxed word loads, so the harness itself has no undefined behaviour. */
static int copy_unchecked(const uint64_t *lock, uint64_t n, uint64_t *dst)
{
	if (__atomic_load_n(lock, __ATOMIC_ACQUIRE) != 2 * n)
		return -1;
	for (size_t i = 0; i < SLOT_WORDS; i++)
		dst[i] = __atomic_load_n(&lock[i], __ATOMIC_RELAXED);
	return 0;
}

struct tally {
	unsigned long accepted, torn, moved, bad;
};

/* Races the reader against the writer for ``seconds``, and on past that (up to RACE_MAX_S) until
 * ``want_accepted`` whole copies were read: under qemu-user on a loaded host the reader can get
 * few turns in the first seconds. */
#define RACE_MAX_S 30.0
static struct tally race(int checked, double seconds, unsigned long stop_after_bad, unsigned long want_accepted)
{
	static struct small_ring ring; /* 128 KiB: not on the stack */
	static uint64_t copy[SLOT_WORDS];
	struct tally t = {0, 0, 0, 0};
	pthread_t th;
	uint64_t start = gd_monotime_ns();
	uint64_t end = start + (uint64_t)(seconds * 1e9), end_max = start + (uint64_t)(RACE_MAX_S * 1e9);

	memset(&ring, 0, sizeof(ring));
	assert_int_equal(pthread_create(&th, NULL, small_writer, &ring), 0);
	for (;;) {
		uint64_t now = gd_monotime_ns(), n;
		int rc;

		if (t.bad >= stop_after_bad || now >= end_max || (now >= end && t.accepted >= want_accepted))
			break;
		n = gd_seqlock_load(&ring.last);
		if (n == 0)
			continue;
		rc = checked ? gd_seqlock_read(lock_of(&ring, n), n, copy, lock_of(&ring, n), sizeof(copy))
			     : copy_unchecked(lock_of(&ring, n), n, copy);
		if (rc != 0) {
			if (errno == ESTALE)
				t.torn++;
			else
				t.moved++;
			continue;
		}
		t.accepted++;
		t.bad += !whole(copy, n);
	}
	__atomic_store_n(&ring.stop, 1, __ATOMIC_RELAXED);
	pthread_join(th, NULL);
	return t;
}

static void test_states_and_arguments(void **state)
{
	static uint64_t slot[16] __attribute__((aligned(8)));
	static uint64_t dst[16] __attribute__((aligned(8)));
	uint64_t last = 0;

	(void)state;
	memset(slot, 0, sizeof(slot));
	assert_int_equal(gd_seqlock_read(slot, 1, dst, slot, sizeof(slot)), -1); /* never written */
	assert_int_equal(errno, EAGAIN);
	gd_seqlock_write_begin(slot, 3);
	assert_int_equal(slot[0], 5); /* odd while written */
	assert_int_equal(gd_seqlock_read(slot, 3, dst, slot, sizeof(slot)), -1);
	assert_int_equal(errno, EAGAIN);
	slot[5] = 77;
	gd_seqlock_write_end(slot, 3, &last);
	assert_int_equal(slot[0], 6);
	assert_int_equal(last, 3);
	assert_int_equal(gd_seqlock_load(&last), 3);
	assert_int_equal(gd_seqlock_read(slot, 3, dst, slot, sizeof(slot)), 0);
	assert_int_equal(dst[5], 77);
	assert_true(gd_seqlock_check(slot, 3));
	assert_false(gd_seqlock_check(slot, 2));
	assert_false(gd_seqlock_check(slot, 0));
	assert_int_equal(gd_seqlock_read(slot, 2, dst, slot, sizeof(slot)), -1); /* another item */
	assert_int_equal(errno, EAGAIN);
	assert_int_equal(gd_seqlock_read(slot, 0, dst, slot, sizeof(slot)), -1);
	assert_int_equal(errno, EINVAL);
	assert_int_equal(gd_seqlock_read(slot, 3, dst, slot, 12), -1); /* not whole words */
	assert_int_equal(errno, EINVAL);
	assert_int_equal(gd_seqlock_read(slot, 3, (unsigned char *)dst + 4, slot, 8), -1);
	assert_int_equal(errno, EINVAL);
	gd_seqlock_store(&last, 9);
	assert_int_equal(gd_seqlock_load(&last), 9);
	gd_seqlock_write_end(slot, 4, NULL); /* no last_seq word */
	assert_int_equal(slot[0], 8);
}

static void test_racing_writer_never_yields_a_torn_copy(void **state)
{
	struct tally t;

	(void)state;
	t = race(1, 1.5, 1, 50);
	print_message("checked reader: %lu whole, %lu torn discarded, %lu moved on, %lu inconsistent\n", t.accepted,
		      t.torn, t.moved, t.bad);
	assert_int_equal(t.bad, 0);
	assert_true(t.accepted >= 50);
	assert_true(t.torn + t.moved >= 1); /* the writer did race the reader */
}

static void test_control_without_the_second_check_sees_torn_copies(void **state)
{
	struct tally t;

	(void)state;
	t = race(0, 20.0, 5, 0); /* stops at 5 torn copies, normally within milliseconds */
	print_message("unchecked reader: %lu copies, %lu inconsistent\n", t.accepted, t.bad);
	assert_true(t.bad >= 1);
}

/* The real frame ring: frame_ring.c's producer in a thread, the seqlock reader copying whole slots. */
struct fr_arg {
	struct gd_frame_ring *ring;
	int stop;
	uint64_t written;
};

static uint16_t pixel(uint64_t n, unsigned k) { return (uint16_t)((n * 4 + k) * 2654435761u >> 7); }

static void *frame_writer(void *arg)
{
	struct fr_arg *a = arg;

	for (uint64_t n = 1; !__atomic_load_n(&a->stop, __ATOMIC_RELAXED); n++) {
		struct gd_frame_ring_meta m = {.config_id = (uint32_t)n * 3u, .vehicle_time_ns = (int64_t)n * 7};

		gd_frame_ring_begin(a->ring, n);
		for (unsigned k = 0; k < GD_RING_IMAGES; k++) {
			uint16_t *img = gd_frame_ring_image(a->ring, k);

			for (size_t i = 0; i < (size_t)GD_RING_WIDTH * GD_RING_HEIGHT; i++)
				img[i] = pixel(n, k);
		}
		for (unsigned k = 0; k < GD_RING_IMAGES; k++)
			m.exposure_mono_ns[k] = (int64_t)(n * 10 + k);
		gd_frame_ring_publish(a->ring, &m);
		__atomic_store_n(&a->written, n, __ATOMIC_RELAXED);
	}
	return NULL;
}

static int frame_whole(const unsigned char *slot, uint64_t n)
{
	uint64_t seq;
	uint32_t config_id;
	int64_t vt, e3;

	memcpy(&seq, slot + GD_SLOT_OFF_FRAME_SEQ, 8);
	memcpy(&config_id, slot + GD_SLOT_OFF_CONFIG_ID, 4);
	memcpy(&vt, slot + GD_SLOT_OFF_VEHICLE_TIME_NS, 8);
	memcpy(&e3, slot + GD_SLOT_OFF_EXPOSURE_MONO_NS + 3 * 8, 8);
	if (seq != n || config_id != n * 3u || vt != (int64_t)n * 7 || e3 != (int64_t)(n * 10 + 3))
		return 0;
	for (unsigned k = 0; k < GD_RING_IMAGES; k++) {
		const uint16_t *img = (const uint16_t *)(const void *)(slot + GD_SLOT_OFF_IMAGES + (size_t)k * GD_RING_IMAGE_SIZE);

		for (size_t i = 0; i < (size_t)GD_RING_WIDTH * GD_RING_HEIGHT; i += 61)
			if (img[i] != pixel(n, k))
				return 0;
		if (img[(size_t)GD_RING_WIDTH * GD_RING_HEIGHT - 1] != pixel(n, k))
			return 0;
	}
	return 1;
}

static void test_frame_ring_reader_against_the_producer(void **state)
{
	char path[256], err[256];
	struct fr_arg a = {0};
	pthread_t th;
	unsigned char *copy = aligned_alloc(4096, GD_RING_SLOT_SIZE);
	unsigned long accepted = 0, rejected = 0, bad = 0;
	uint64_t end;

	(void)state;
	assert_non_null(copy);
	snprintf(path, sizeof(path), "%s/gd-test-seqlock-%d", getenv("TMPDIR") ? getenv("TMPDIR") : "/tmp",
		 (int)getpid());
	a.ring = gd_frame_ring_open(path, err, sizeof(err));
	assert_non_null(a.ring);
	assert_int_equal(pthread_create(&th, NULL, frame_writer, &a), 0);
	end = gd_monotime_ns() + 2000000000ull;
	while (gd_monotime_ns() < end) {
		unsigned char *base = gd_frame_ring_base(a.ring);
		uint64_t n = gd_seqlock_load((const uint64_t *)(const void *)(base + GD_RING_OFF_LAST_SEQ));
		const uint64_t *lock;

		if (n == 0)
			continue;
		lock = (const uint64_t *)(const void *)(base + GD_RING_HEADER_SIZE + ((n - 1) % GD_RING_SLOTS) * GD_RING_SLOT_SIZE);
		if (gd_seqlock_read(lock, n, copy, lock, GD_RING_SLOT_SIZE) != 0) {
			rejected++;
			continue;
		}
		accepted++;
		bad += !frame_whole(copy, n);
	}
	__atomic_store_n(&a.stop, 1, __ATOMIC_RELAXED);
	pthread_join(th, NULL);
	print_message("frame ring: %lu frame sets written, %lu whole copies, %lu discarded, %lu inconsistent\n",
		      (unsigned long)a.written, accepted, rejected, bad);
	assert_int_equal(bad, 0);
	assert_true(accepted >= 5);
	assert_true(a.written >= 2);
	gd_frame_ring_close(a.ring);
	unlink(path);
	free(copy);
}

int main(void)
{
	const struct CMUnitTest tests[] = {
		cmocka_unit_test(test_states_and_arguments),
		cmocka_unit_test(test_racing_writer_never_yields_a_torn_copy),
		cmocka_unit_test(test_control_without_the_second_check_sees_torn_copies),
		cmocka_unit_test(test_frame_ring_reader_against_the_producer),
	};
	return cmocka_run_group_tests(tests, NULL, NULL);
}
