/*
 * CRC8H2F: the AUTOSAR 8-bit CRC with polynomial 0x2F, start value 0xFF and
 * final XOR 0xFF (CRC-8/AUTOSAR, check value 0xDF over "123456789"). Used by
 * CanTSyn to secure SYNC/FUP time-synchronisation frames.
 */
#ifndef GATEDEPTH_CRC8H2F_H
#define GATEDEPTH_CRC8H2F_H

#include <stddef.h>
#include <stdint.h>

/* CRC of len bytes in one call (start 0xFF, final XOR 0xFF applied). */
uint8_t gd_crc8h2f(const uint8_t *data, size_t len);

/*
 * Incremental form, AUTOSAR Crc_CalculateCRC8H2F style: pass start = 0xFF and
 * first = 1 for the first block; for a following block pass the previous
 * result and first = 0. The returned value is final (XORed) every time.
 */
uint8_t gd_crc8h2f_update(const uint8_t *data, size_t len, uint8_t start, int first);

#endif /* GATEDEPTH_CRC8H2F_H */
