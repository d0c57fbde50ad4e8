/* SecOC freshness persistence: "<id hex> <value>" lines, written via tmp + fsync + rename. */
#define _DEFAULT_SOURCE
#include "gatedepth/secoc_fresh.h"

#include <errno.h>
#include <fcntl.h>
#include <inttypes.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "gatedepth/can_codec.h"

static const uint32_t secured_ids[] = {GD_CAN_ID_GATE_TIMING, GD_CAN_ID_GATE_PULSE, GD_CAN_ID_CONFIG_COMMIT,
				       GD_CAN_ID_MODE_COMMAND};
#define N_SECURED (sizeof(secured_ids) / sizeof(secured_ids[0]))

static int fail(int e, char *err, size_t errlen, const char *fmt, ...)
{
	if (err && errlen) {
		va_list ap;
		va_start(ap, fmt);
		vsnprintf(err, errlen, fmt, ap);
		va_end(ap);
	}
	errno = e;
	return -1;
}

int gd_fresh_load(struct gd_canrx *rx, const char *path, char *err, size_t errlen)
{
	FILE *f = fopen(path, "re");
	if (!f) {
		if (errno == ENOENT)
			return 1;
		int e = errno;
		return fail(e, err, errlen, "freshness file %s: %s", path, strerror(e));
	}
	char line[128];
	unsigned n = 0;
	int rc = 0;
	while (fgets(line, sizeof(line), f)) {
		n++;
		char *end;
		unsigned long id = strtoul(line, &end, 16);
		if (end == line || *end != ' ') {
			rc = fail(EINVAL, err, errlen, "freshness file %s:%u: expected '<id hex> <value>'", path, n);
			break;
		}
		char *num = end + 1;
		errno = 0;
		unsigned long long v = strtoull(num, &end, 10);
		if (errno || end == num || (*end != '\n' && *end != '\0')) {
			rc = fail(EINVAL, err, errlen, "freshness file %s:%u: bad value", path, n);
			break;
		}
		const struct gd_can_msg_info *info = gd_codec_rx_info((uint32_t)id);
		if (!info || !info->secoc_data_id || gd_canrx_set_freshness(rx, (uint32_t)id, v) != 0) {
			rc = fail(EINVAL, err, errlen, "freshness file %s:%u: 0x%lX is no authenticated message",
				  path, n, id);
			break;
		}
	}
	fclose(f);
	return rc;
}

int gd_fresh_save(const struct gd_canrx *rx, const char *path)
{
	char tmp[4096];
	if (snprintf(tmp, sizeof(tmp), "%s.tmp", path) >= (int)sizeof(tmp)) {
		errno = ENAMETOOLONG;
		return -1;
	}
	int fd = open(tmp, O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0600);
	if (fd < 0)
		return -1;
	char buf[256];
	size_t len = 0;
	for (size_t i = 0; i < N_SECURED; i++)
		len += (size_t)snprintf(buf + len, sizeof(buf) - len, "%03" PRIX32 " %" PRIu64 "\n", secured_ids[i],
					gd_canrx_freshness(rx, secured_ids[i]));
	int ok = write(fd, buf, len) == (ssize_t)len && fsync(fd) == 0;
	int e = errno;
	if (close(fd) != 0 && ok) {
		ok = 0;
		e = errno;
	}
	if (!ok || rename(tmp, path) != 0) {
		if (ok)
			e = errno;
		unlink(tmp);
		errno = e;
		return -1;
	}
	return 0;
}
