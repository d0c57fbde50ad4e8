/* SecOC key file: 16 raw bytes or 32 hex digits, and only readable by its owner. */
#define _DEFAULT_SOURCE /* explicit_bzero */
#include "gatedepth/secoc_key.h"

#include <errno.h>
#include <fcntl.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

static int fail(int err, char *buf, size_t len, const char *fmt, ...)
{
	if (buf && len) {
		va_list ap;
		va_start(ap, fmt);
		vsnprintf(buf, len, fmt, ap);
		va_end(ap);
	}
	errno = err;
	return -1;
}

static int hexval(uint8_t c)
{
	if (c >= '0' && c <= '9')
		return c - '0';
	if (c >= 'a' && c <= 'f')
		return c - 'a' + 10;
	if (c >= 'A' && c <= 'F')
		return c - 'A' + 10;
	return -1;
}

int gd_secoc_key_load(const char *path, uint8_t key[16], char *err, size_t errlen)
{
	int fd = open(path, O_RDONLY | O_CLOEXEC | O_NOFOLLOW);
	if (fd < 0) {
		int e = errno;
		return fail(e, err, errlen, "key file %s: cannot open: %s", path, strerror(e));
	}
	struct stat st;
	if (fstat(fd, &st) != 0 || !S_ISREG(st.st_mode)) {
		close(fd);
		return fail(EINVAL, err, errlen, "key file %s: not a regular file", path);
	}
	if (st.st_mode & (S_IRWXG | S_IRWXO)) {
		close(fd);
		return fail(EACCES, err, errlen,
			    "key file %s: mode %04o is group/world accessible; chmod 600 it", path,
			    (unsigned)(st.st_mode & 07777));
	}
	uint8_t buf[40];
	ssize_t n = read(fd, buf, sizeof(buf));
	close(fd);
	if (n < 0) {
		int e = errno;
		return fail(e, err, errlen, "key file %s: read: %s", path, strerror(e));
	}
	if (n == 16) {
		memcpy(key, buf, 16);
		explicit_bzero(buf, sizeof(buf));
		return 0;
	}
	size_t hex_len = (size_t)n;
	if (hex_len == 33 && buf[32] == '\n')
		hex_len = 32;
	if (hex_len != 32) {
		explicit_bzero(buf, sizeof(buf));
		return fail(EINVAL, err, errlen,
			    "key file %s: %zd bytes; need 16 raw bytes or 32 hex digits", path, n);
	}
	for (unsigned i = 0; i < 16; i++) {
		int hi = hexval(buf[2 * i]), lo = hexval(buf[2 * i + 1]);
		if (hi < 0 || lo < 0) {
			explicit_bzero(buf, sizeof(buf));
			explicit_bzero(key, 16);
			return fail(EINVAL, err, errlen, "key file %s: not a hex digit at offset %u",
				    path, hi < 0 ? 2 * i : 2 * i + 1);
		}
		key[i] = (uint8_t)(hi << 4 | lo);
	}
	explicit_bzero(buf, sizeof(buf));
	return 0;
}
