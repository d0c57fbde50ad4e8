/*
 * Loading of the SecOC AES-128 key file. The file holds either 16 raw bytes or
 * 32 hex digits (optionally followed by one newline). It must be a regular file
 * that is not group or world accessible (mode & 077 == 0), otherwise it is
 * refused: a key anyone on the ECU can read lets anyone retarget the laser.
 */
#ifndef GATEDEPTH_SECOC_KEY_H
#define GATEDEPTH_SECOC_KEY_H

#include <stddef.h>
#include <stdint.h>

/*
 * 0 on success. -1 with errno set (EACCES: group/world accessible, EINVAL:
 * wrong size or bad hex, ENOENT etc. from open) and a message naming the file
 * and the problem written to err (if err != NULL, errlen > 0).
 */
int gd_secoc_key_load(const char *path, uint8_t key[16], char *err, size_t errlen);

#endif /* GATEDEPTH_SECOC_KEY_H */
