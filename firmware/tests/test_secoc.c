/*
 * SecOC: AES-128-CMAC against RFC 4493, Python-signed frames (the shared sequence with replays
 * and forgeries) verified and re-signed byte for byte, freshness reconstruction and replay
 * rejection, and the key file rules.
 */
#define _DEFAULT_SOURCE /* mkdtemp */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <cmocka.h>

#include <errno.h>
#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include "can_vectors.h"
#include "gatedepth/secoc.h"
#include "gatedepth/secoc_key.h"

static const uint8_t rfc_key[16] = {0x2b, 0x7e, 0x15, 0x16, 0x28, 0xae, 0xd2, 0xa6,
				    0xab, 0xf7, 0x15, 0x88, 0x09, 0xcf, 0x4f, 0x3c};

static void test_rfc4493_examples(void **state)
{
	(void)state;
	/* Examples 1 and 2 written out here, all four from the shared file. */
	struct gd_secoc *s = gd_secoc_new(rfc_key);
	assert_non_null(s);
	uint8_t mac[16], want[16], msg[64];
	assert_int_equal(vec_hex("bb1d6929e95937287fa37d129b756746", want, 16), 16);
	assert_int_equal(gd_secoc_cmac(s, msg, 0, mac), 0);
	assert_memory_equal(mac, want, 16);
	assert_int_equal(vec_hex("6bc1bee22e409f96e93d7e117393172a", msg, 64), 16);
	assert_int_equal(vec_hex("070a16b46b4d4144f79bdd9dd04a287c", want, 16), 16);
	assert_int_equal(gd_secoc_cmac(s, msg, 16, mac), 0);
	assert_memory_equal(mac, want, 16);

	FILE *f = vec_open();
	assert_non_null(f);
	struct vec_line l;
	int n = 0;
	while (vec_next(f, "cmac", &l)) {
		uint8_t key[16];
		assert_int_equal(vec_hex(l.tok[1], key, 16), 16);
		assert_memory_equal(key, rfc_key, 16);
		int len = vec_hex(l.tok[2], msg, sizeof(msg));
		assert_true(len >= 0);
		assert_int_equal(vec_hex(l.tok[3], want, 16), 16);
		assert_int_equal(gd_secoc_cmac(s, msg, (size_t)len, mac), 0);
		assert_memory_equal(mac, want, 16);
		n++;
	}
	fclose(f);
	assert_int_equal(n, 4);
	gd_secoc_free(s);
}

static enum gd_secoc_result result_of(const char *name)
{
	if (strcmp(name, "ok") == 0)
		return GD_SECOC_OK;
	if (strcmp(name, "replay") == 0)
		return GD_SECOC_REPLAY;
	return GD_SECOC_AUTH;
}

static void test_python_signed_sequence(void **state)
{
	(void)state;
	struct gd_secoc *rx = gd_secoc_new(rfc_key), *tx = gd_secoc_new(rfc_key);
	assert_non_null(rx);
	assert_non_null(tx);
	FILE *f = vec_open();
	assert_non_null(f);
	struct vec_line l;
	int n = 0, ok = 0, replay = 0, auth = 0;
	while (vec_next(f, "secoc", &l)) {
		uint8_t frame[8];
		uint16_t data_id = (uint16_t)vec_u64(l.tok[3]);
		assert_int_equal(vec_hex(l.tok[4], frame, 8), 8);
		enum gd_secoc_result want = result_of(l.tok[5]);
		uint64_t want_fv = vec_u64(l.tok[6]);
		uint64_t fv = 0;
		enum gd_secoc_result got = gd_secoc_verify(rx, data_id, frame, &fv);
		if (got != want)
			fail_msg("line %d (%s %s): got %s want %s", n, l.tok[2], l.tok[4], gd_secoc_result_name(got),
				 l.tok[5]);
		if (want == GD_SECOC_OK) {
			assert_int_equal(fv, want_fv);
			/* C signs the same bytes Python did. */
			uint8_t resigned[8];
			memcpy(resigned, frame, 4);
			assert_int_equal(gd_secoc_sign(tx, data_id, want_fv, resigned), 0);
			assert_memory_equal(resigned, frame, 8);
			ok++;
		}
		replay += want == GD_SECOC_REPLAY;
		auth += want == GD_SECOC_AUTH;
		n++;
	}
	fclose(f);
	assert_true(ok > 50 && replay > 0 && auth > 0);
	gd_secoc_free(rx);
	gd_secoc_free(tx);
}

static void test_reconstruct_rule(void **state)
{
	(void)state;
	assert_int_equal(gd_secoc_reconstruct(0, 1), 1);
	assert_int_equal(gd_secoc_reconstruct(0x1FE, 0xFF), 0x1FF);
	assert_int_equal(gd_secoc_reconstruct(0x1FF, 0x00), 0x200); /* low byte wrapped */
	assert_int_equal(gd_secoc_reconstruct(0x1FF, 0x05), 0x205);
	assert_int_equal(gd_secoc_reconstruct(0x150, 0x50), 0x250); /* equal low byte: next epoch */
	assert_int_equal(gd_secoc_reconstruct(0x150, 0x10), 0x210);
}

static void sign_payload(struct gd_secoc *tx, uint16_t id, uint64_t fv, uint8_t b0, uint8_t frame[8])
{
	memset(frame, 0, 8);
	frame[0] = b0;
	frame[1] = 0x5A;
	assert_int_equal(gd_secoc_sign(tx, id, fv, frame), 0);
}

static void test_replay_and_freshness(void **state)
{
	(void)state;
	struct gd_secoc *rx = gd_secoc_new(rfc_key), *tx = gd_secoc_new(rfc_key);
	uint8_t a[8], b[8];
	uint64_t fv = 0;
	/* Counting across the 8-bit boundary, with lost frames in between. */
	for (uint64_t v = 250; v < 270; v += 3) {
		sign_payload(tx, 0x1200, v, (uint8_t)v, a);
		assert_int_equal(gd_secoc_verify(rx, 0x1200, a, &fv), GD_SECOC_OK);
		assert_int_equal(fv, v);
		assert_int_equal(gd_secoc_verify(rx, 0x1200, a, NULL), GD_SECOC_REPLAY);
	}
	assert_int_equal(gd_secoc_freshness(rx, 0x1200), 268);
	/* A value not above the last accepted one (same epoch) that authenticates is a replay. */
	sign_payload(tx, 0x1200, 260, 1, b);
	assert_int_equal(gd_secoc_verify(rx, 0x1200, b, NULL), GD_SECOC_REPLAY);
	sign_payload(tx, 0x1200, 200, 1, b); /* from the previous epoch, low byte above: no match */
	assert_int_equal(gd_secoc_verify(rx, 0x1200, b, NULL), GD_SECOC_AUTH);
	/* Freshness is per DataId: a frame valid for 0x1200 is not valid for 0x1201. */
	sign_payload(tx, 0x1200, 300, 7, a);
	assert_int_equal(gd_secoc_verify(rx, 0x1201, a, NULL), GD_SECOC_AUTH);
	assert_int_equal(gd_secoc_verify(rx, 0x1200, a, NULL), GD_SECOC_OK);
	sign_payload(tx, 0x1201, 1, 7, b);
	assert_int_equal(gd_secoc_verify(rx, 0x1201, b, NULL), GD_SECOC_OK);
	/* Any single flipped bit fails, and state stays unchanged. */
	sign_payload(tx, 0x1200, 301, 9, a);
	for (unsigned bit = 0; bit < 64; bit++) {
		memcpy(b, a, 8);
		b[bit / 8] ^= (uint8_t)(1u << (bit % 8));
		assert_int_not_equal(gd_secoc_verify(rx, 0x1200, b, NULL), GD_SECOC_OK);
	}
	assert_int_equal(gd_secoc_freshness(rx, 0x1200), 300);
	assert_int_equal(gd_secoc_verify(rx, 0x1200, a, NULL), GD_SECOC_OK);
	/* A restored freshness (e.g. from storage) rejects everything up to it. */
	assert_int_equal(gd_secoc_set_freshness(rx, 0x1203, 1000), 0);
	sign_payload(tx, 0x1203, 1000, 1, a);
	assert_int_equal(gd_secoc_verify(rx, 0x1203, a, NULL), GD_SECOC_REPLAY);
	sign_payload(tx, 0x1203, 1001, 1, a);
	assert_int_equal(gd_secoc_verify(rx, 0x1203, a, NULL), GD_SECOC_OK);
	/* A different key never verifies. */
	uint8_t k2[16] = {1};
	struct gd_secoc *evil = gd_secoc_new(k2);
	sign_payload(evil, 0x1200, 302, 9, a);
	assert_int_equal(gd_secoc_verify(rx, 0x1200, a, NULL), GD_SECOC_AUTH);
	gd_secoc_free(evil);
	gd_secoc_free(rx);
	gd_secoc_free(tx);
}

/* --- key file --- */

static char tmpdir[64];

static int setup_dir(void **state)
{
	(void)state;
	strcpy(tmpdir, "/tmp/gd_keytest.XXXXXX");
	return mkdtemp(tmpdir) ? 0 : -1;
}

static int teardown_dir(void **state)
{
	(void)state;
	char p[128];
	const char *names[] = {"k", NULL};
	for (int i = 0; names[i]; i++) {
		snprintf(p, sizeof(p), "%s/%s", tmpdir, names[i]);
		unlink(p);
	}
	return rmdir(tmpdir);
}

static const char *write_key(const void *data, size_t len, mode_t mode)
{
	static char p[128];
	snprintf(p, sizeof(p), "%s/k", tmpdir);
	unlink(p);
	int fd = open(p, O_WRONLY | O_CREAT | O_TRUNC, 0600);
	assert_true(fd >= 0);
	assert_int_equal(write(fd, data, len), (ssize_t)len);
	close(fd);
	assert_int_equal(chmod(p, mode), 0);
	return p;
}

static void test_key_file_formats(void **state)
{
	(void)state;
	uint8_t key[16];
	char err[256];
	assert_int_equal(gd_secoc_key_load(write_key(rfc_key, 16, 0600), key, err, sizeof(err)), 0);
	assert_memory_equal(key, rfc_key, 16);
	memset(key, 0, 16);
	const char *hex = "2b7e151628aed2a6abf7158809cf4f3c\n";
	assert_int_equal(gd_secoc_key_load(write_key(hex, 33, 0400), key, err, sizeof(err)), 0);
	assert_memory_equal(key, rfc_key, 16);
	memset(key, 0, 16);
	assert_int_equal(gd_secoc_key_load(write_key("2B7E151628AED2A6ABF7158809CF4F3C", 32, 0600), key, err,
					   sizeof(err)), 0);
	assert_memory_equal(key, rfc_key, 16);
}

static void test_key_file_refused(void **state)
{
	(void)state;
	uint8_t key[16];
	char err[256];
	const char *p = write_key(rfc_key, 16, 0640);
	assert_int_equal(gd_secoc_key_load(p, key, err, sizeof(err)), -1);
	assert_int_equal(errno, EACCES);
	assert_non_null(strstr(err, "group/world"));
	assert_non_null(strstr(err, p));
	assert_int_equal(gd_secoc_key_load(write_key(rfc_key, 16, 0604), key, err, sizeof(err)), -1);
	assert_int_equal(errno, EACCES);
	assert_int_equal(gd_secoc_key_load(write_key(rfc_key, 15, 0600), key, err, sizeof(err)), -1);
	assert_int_equal(errno, EINVAL);
	assert_non_null(strstr(err, "15 bytes"));
	assert_int_equal(gd_secoc_key_load(write_key("2b7e151628aed2a6abf7158809cf4fZZ", 32, 0600), key, err,
					   sizeof(err)), -1);
	assert_int_equal(errno, EINVAL);
	assert_non_null(strstr(err, "hex"));
	char big[40] = {0};
	assert_int_equal(gd_secoc_key_load(write_key(big, sizeof(big), 0600), key, err, sizeof(err)), -1);
	assert_int_equal(errno, EINVAL);
	assert_int_equal(gd_secoc_key_load("/nonexistent/gd.key", key, err, sizeof(err)), -1);
	assert_int_equal(errno, ENOENT);
	assert_non_null(strstr(err, "/nonexistent/gd.key"));
	assert_int_equal(gd_secoc_key_load(tmpdir, key, NULL, 0), -1); /* a directory */
}

int main(void)
{
	const struct CMUnitTest tests[] = {
		cmocka_unit_test(test_rfc4493_examples),
		cmocka_unit_test(test_python_signed_sequence),
		cmocka_unit_test(test_reconstruct_rule),
		cmocka_unit_test(test_replay_and_freshness),
		cmocka_unit_test_setup_teardown(test_key_file_formats, setup_dir, teardown_dir),
		cmocka_unit_test_setup_teardown(test_key_file_refused, setup_dir, teardown_dir),
	};
	return cmocka_run_group_tests(tests, NULL, NULL);
}
