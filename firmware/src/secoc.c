/* SecOC-style authentication: truncated AES-128-CMAC over DataId | payload | full freshness. */
#include "gatedepth/secoc.h"

#include <errno.h>
#include <stdlib.h>
#include <string.h>

#include <openssl/core_names.h>
#include <openssl/crypto.h>
#include <openssl/evp.h>
#include <openssl/params.h>

#define MAC_TRUNC_LEN 3u
#define AUTH_INPUT_LEN (2u + GD_SECOC_PAYLOAD_LEN + 8u)

struct fresh_slot {
	int used;
	uint16_t data_id;
	uint64_t last;
};

struct gd_secoc {
	EVP_MAC *mac;
	EVP_MAC_CTX *ctx; /* keyed once; EVP_MAC_init(ctx, NULL, 0, NULL) reuses the key */
	struct fresh_slot slot[GD_SECOC_MAX_IDS];
};

struct gd_secoc *gd_secoc_new(const uint8_t key[GD_SECOC_KEY_LEN])
{
	struct gd_secoc *s = calloc(1, sizeof(*s));
	if (!s)
		return NULL;
	char cipher[] = "AES-128-CBC";
	OSSL_PARAM params[] = {
		OSSL_PARAM_construct_utf8_string(OSSL_MAC_PARAM_CIPHER, cipher, 0),
		OSSL_PARAM_construct_end(),
	};
	s->mac = EVP_MAC_fetch(NULL, "CMAC", NULL);
	s->ctx = s->mac ? EVP_MAC_CTX_new(s->mac) : NULL;
	if (!s->ctx || !EVP_MAC_init(s->ctx, key, GD_SECOC_KEY_LEN, params)) {
		gd_secoc_free(s);
		errno = ENOTSUP;
		return NULL;
	}
	return s;
}

void gd_secoc_free(struct gd_secoc *s)
{
	if (!s)
		return;
	EVP_MAC_CTX_free(s->ctx);
	EVP_MAC_free(s->mac);
	OPENSSL_cleanse(s, sizeof(*s));
	free(s);
}

int gd_secoc_cmac(struct gd_secoc *s, const uint8_t *msg, size_t len, uint8_t mac[16])
{
	size_t out = 0;
	if (!EVP_MAC_init(s->ctx, NULL, 0, NULL) || !EVP_MAC_update(s->ctx, msg, len) ||
	    !EVP_MAC_final(s->ctx, mac, &out, 16) || out != 16)
		return -1;
	return 0;
}

/* The first three CMAC bytes for (data_id, payload, fv). */
static int auth_mac(struct gd_secoc *s, uint16_t data_id, const uint8_t payload[4], uint64_t fv,
		    uint8_t out[MAC_TRUNC_LEN])
{
	uint8_t in[AUTH_INPUT_LEN], mac[16];
	in[0] = (uint8_t)(data_id >> 8);
	in[1] = (uint8_t)data_id;
	memcpy(in + 2, payload, GD_SECOC_PAYLOAD_LEN);
	for (unsigned i = 0; i < 8; i++)
		in[2 + GD_SECOC_PAYLOAD_LEN + i] = (uint8_t)(fv >> (56 - 8 * i));
	if (gd_secoc_cmac(s, in, sizeof(in), mac) != 0)
		return -1;
	memcpy(out, mac, MAC_TRUNC_LEN);
	return 0;
}

static struct fresh_slot *find_slot(struct gd_secoc *s, uint16_t data_id, int create)
{
	for (unsigned i = 0; i < GD_SECOC_MAX_IDS; i++)
		if (s->slot[i].used && s->slot[i].data_id == data_id)
			return &s->slot[i];
	if (!create)
		return NULL;
	for (unsigned i = 0; i < GD_SECOC_MAX_IDS; i++)
		if (!s->slot[i].used) {
			s->slot[i].used = 1;
			s->slot[i].data_id = data_id;
			s->slot[i].last = 0;
			return &s->slot[i];
		}
	return NULL;
}

uint64_t gd_secoc_reconstruct(uint64_t last, uint8_t trunc)
{
	uint64_t upper = last & ~(uint64_t)0xFF;
	if (trunc > (uint8_t)(last & 0xFFu))
		return upper | trunc;
	return (upper + 0x100u) | trunc;
}

enum gd_secoc_result gd_secoc_verify(struct gd_secoc *s, uint16_t data_id, const uint8_t frame[8],
				     uint64_t *fv)
{
	const struct fresh_slot *known = find_slot(s, data_id, 0);
	uint64_t last = known ? known->last : 0;
	uint8_t trunc = frame[4];
	uint8_t mac[MAC_TRUNC_LEN];

	uint64_t cand = gd_secoc_reconstruct(last, trunc);
	if (cand < last) /* the 64-bit counter wrapped: never accept */
		return GD_SECOC_REPLAY;
	if (auth_mac(s, data_id, frame, cand, mac) != 0)
		return GD_SECOC_ERROR;
	if (CRYPTO_memcmp(mac, frame + 5, MAC_TRUNC_LEN) == 0) {
		struct fresh_slot *slot = find_slot(s, data_id, 1);
		if (!slot)
			return GD_SECOC_ERROR;
		slot->last = cand;
		if (fv)
			*fv = cand;
		return GD_SECOC_OK;
	}
	/* Not fresh: does it authenticate with an old value (same upper bits)? Then it is a replay. */
	uint64_t old = (last & ~(uint64_t)0xFF) | trunc;
	if (old <= last) {
		if (auth_mac(s, data_id, frame, old, mac) != 0)
			return GD_SECOC_ERROR;
		if (CRYPTO_memcmp(mac, frame + 5, MAC_TRUNC_LEN) == 0)
			return GD_SECOC_REPLAY;
	}
	return GD_SECOC_AUTH;
}

int gd_secoc_sign(struct gd_secoc *s, uint16_t data_id, uint64_t fv, uint8_t frame[8])
{
	frame[4] = (uint8_t)fv;
	return auth_mac(s, data_id, frame, fv, frame + 5);
}

uint64_t gd_secoc_freshness(const struct gd_secoc *s, uint16_t data_id)
{
	for (unsigned i = 0; i < GD_SECOC_MAX_IDS; i++)
		if (s->slot[i].used && s->slot[i].data_id == data_id)
			return s->slot[i].last;
	return 0;
}

int gd_secoc_set_freshness(struct gd_secoc *s, uint16_t data_id, uint64_t fv)
{
	struct fresh_slot *slot = find_slot(s, data_id, 1);
	if (!slot) {
		errno = ENOSPC;
		return -1;
	}
	slot->last = fv;
	return 0;
}

const char *gd_secoc_result_name(enum gd_secoc_result r)
{
	switch (r) {
	case GD_SECOC_OK: return "ok";
	case GD_SECOC_AUTH: return "authentication";
	case GD_SECOC_REPLAY: return "replay";
	case GD_SECOC_ERROR: return "error";
	}
	return "?";
}
