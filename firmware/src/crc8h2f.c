/* CRC8H2F (AUTOSAR CRC library): polynomial 0x2F, MSB first, start/final XOR 0xFF. */
#include "gatedepth/crc8h2f.h"

#define CRC8H2F_POLY 0x2Fu
#define CRC8H2F_INIT 0xFFu
#define CRC8H2F_XOR 0xFFu

static uint8_t table[256];
static int table_ready;

/* Table built on first use; single-threaded daemon, and a racing rebuild writes the same bytes. */
static void build_table(void)
{
	for (unsigned i = 0; i < 256u; i++) {
		uint8_t c = (uint8_t)i;
		for (int b = 0; b < 8; b++)
			c = (uint8_t)((c & 0x80u) ? (uint8_t)(c << 1) ^ CRC8H2F_POLY : (uint8_t)(c << 1));
		table[i] = c;
	}
	table_ready = 1;
}

uint8_t gd_crc8h2f_update(const uint8_t *data, size_t len, uint8_t start, int first)
{
	if (!table_ready)
		build_table();
	/* AUTOSAR: a continued calculation undoes the previous final XOR. */
	uint8_t crc = first ? CRC8H2F_INIT : (uint8_t)(start ^ CRC8H2F_XOR);
	for (size_t i = 0; i < len; i++)
		crc = table[crc ^ data[i]];
	return (uint8_t)(crc ^ CRC8H2F_XOR);
}

uint8_t gd_crc8h2f(const uint8_t *data, size_t len)
{
	return gd_crc8h2f_update(data, len, CRC8H2F_INIT, 1);
}
