/* CRC8H2F against the AUTOSAR CRC library examples and the shared Python-generated vectors. */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <cmocka.h>

#include "can_vectors.h"
#include "gatedepth/crc8h2f.h"

static void test_autosar_examples(void **state)
{
	(void)state;
	static const struct { const char *hex; uint8_t crc; } ex[] = {
		{"00000000", 0x12}, {"F20183", 0xC2}, {"0FAA0055", 0xC6}, {"00FF5511", 0x77},
		{"332255AABBCCDDEEFF", 0x11}, {"926B55", 0x33}, {"FFFFFFFF", 0x6C},
	};
	for (size_t i = 0; i < sizeof(ex) / sizeof(ex[0]); i++) {
		uint8_t buf[16];
		int n = vec_hex(ex[i].hex, buf, sizeof(buf));
		assert_true(n > 0);
		assert_int_equal(gd_crc8h2f(buf, (size_t)n), ex[i].crc);
	}
	assert_int_equal(gd_crc8h2f((const uint8_t *)"123456789", 9), 0xDF); /* CRC-8/AUTOSAR check */
}

static void test_incremental_equals_one_shot(void **state)
{
	(void)state;
	uint8_t buf[32];
	for (size_t i = 0; i < sizeof(buf); i++)
		buf[i] = (uint8_t)(i * 37u + 11u);
	for (size_t split = 0; split <= sizeof(buf); split++) {
		uint8_t a = gd_crc8h2f_update(buf, split, 0xFF, 1);
		uint8_t b = gd_crc8h2f_update(buf + split, sizeof(buf) - split, a, 0);
		assert_int_equal(b, gd_crc8h2f(buf, sizeof(buf)));
	}
}

static void test_shared_vectors(void **state)
{
	(void)state;
	FILE *f = vec_open();
	assert_non_null(f);
	struct vec_line l;
	int n = 0;
	while (vec_next(f, "crc8h2f", &l)) {
		uint8_t buf[64], want[1];
		int len = vec_hex(l.tok[1], buf, sizeof(buf));
		assert_true(len >= 0);
		assert_int_equal(vec_hex(l.tok[2], want, 1), 1);
		assert_int_equal(gd_crc8h2f(buf, (size_t)len), want[0]);
		n++;
	}
	fclose(f);
	assert_true(n >= 10);
}

static void test_single_bit_flip_changes_crc(void **state)
{
	(void)state;
	uint8_t buf[7] = {0x12, 0x00, 0x00, 0x65, 0x53, 0xF1, 0x05};
	uint8_t ref = gd_crc8h2f(buf, sizeof(buf));
	for (unsigned bit = 0; bit < 8 * sizeof(buf); bit++) {
		buf[bit / 8] ^= (uint8_t)(1u << (bit % 8));
		assert_int_not_equal(gd_crc8h2f(buf, sizeof(buf)), ref);
		buf[bit / 8] ^= (uint8_t)(1u << (bit % 8));
	}
}

int main(void)
{
	const struct CMUnitTest tests[] = {
		cmocka_unit_test(test_autosar_examples),
		cmocka_unit_test(test_incremental_equals_one_shot),
		cmocka_unit_test(test_shared_vectors),
		cmocka_unit_test(test_single_bit_flip_changes_crc),
	};
	return cmocka_run_group_tests(tests, NULL, NULL);
}
