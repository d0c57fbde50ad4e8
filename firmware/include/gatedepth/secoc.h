/*
 * AUTOSAR SecOC-like verification of gatedepth's authenticated frames.
 *
 * Frame layout (8 bytes): bytes 0..3 payload, byte 4 the 8 least significant
 * bits of the sender's 64-bit freshness value, bytes 5..7 the first three bytes
 * of AES-128-CMAC(key, DataId (2 bytes BE) | bytes 0..3 | freshness (8 bytes BE)).
 * The receiver reconstructs the full freshness from the truncated byte and the
 * last accepted value per DataId (trunc > low byte of last: same upper bits,
 * else upper + 1), so a valid frame always carries a strictly greater value;
 * a frame whose MAC matches a value not greater than the last accepted one is
 * reported as a replay. CMAC is OpenSSL 3 libcrypto's EVP_MAC "CMAC".
 */
#ifndef GATEDEPTH_SECOC_H
#define GATEDEPTH_SECOC_H

#include <stddef.h>
#include <stdint.h>

#define GD_SECOC_KEY_LEN 16u
#define GD_SECOC_PAYLOAD_LEN 4u
#define GD_SECOC_FRAME_LEN 8u
#define GD_SECOC_MAX_IDS 8u /* distinct DataIds tracked */

enum gd_secoc_result {
	GD_SECOC_OK = 0,
	GD_SECOC_AUTH,   /* MAC does not match any acceptable freshness */
	GD_SECOC_REPLAY, /* MAC matches, freshness not greater than the last accepted */
	GD_SECOC_ERROR,  /* crypto library failure or too many DataIds */
};

struct gd_secoc;

/* NULL if libcrypto has no AES-128-CBC CMAC or no memory. */
struct gd_secoc *gd_secoc_new(const uint8_t key[GD_SECOC_KEY_LEN]);
void gd_secoc_free(struct gd_secoc *s);

/* Full 16-byte AES-128-CMAC of msg (RFC 4493). 0 or -1. */
int gd_secoc_cmac(struct gd_secoc *s, const uint8_t *msg, size_t len, uint8_t mac[16]);

/*
 * Verify frame (8 bytes) for data_id; on GD_SECOC_OK the reconstructed
 * freshness becomes the last accepted one and is stored in *fv (if not NULL).
 * Nothing changes on any other result.
 */
enum gd_secoc_result gd_secoc_verify(struct gd_secoc *s, uint16_t data_id, const uint8_t frame[8],
				     uint64_t *fv);

/* Sender side: fill bytes 4..7 of frame (bytes 0..3 given) for freshness fv. */
int gd_secoc_sign(struct gd_secoc *s, uint16_t data_id, uint64_t fv, uint8_t frame[8]);

/* Last accepted freshness of data_id (0 if none); set it e.g. from storage. */
uint64_t gd_secoc_freshness(const struct gd_secoc *s, uint16_t data_id);
int gd_secoc_set_freshness(struct gd_secoc *s, uint16_t data_id, uint64_t fv);

/* Freshness reconstruction rule alone (exposed for tests). */
uint64_t gd_secoc_reconstruct(uint64_t last, uint8_t trunc);

const char *gd_secoc_result_name(enum gd_secoc_result r);

#endif /* GATEDEPTH_SECOC_H */
