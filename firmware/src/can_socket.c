/* Thin SocketCAN CAN_RAW socket: bind by interface name, poll-friendly reads, bounded ENOBUFS retry. */
#define _DEFAULT_SOURCE
#include "gatedepth/can_socket.h"

#include <errno.h>
#include <net/if.h>
#include <poll.h>
#include <stdlib.h>
#include <string.h>
#include <sys/ioctl.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

#include <linux/can.h>
#include <linux/can/raw.h>

struct gd_cansock {
	int fd;
};

struct gd_cansock *gd_cansock_open(const char *ifname)
{
	if (!ifname || strlen(ifname) >= IFNAMSIZ) {
		errno = EINVAL;
		return NULL;
	}
	int fd = socket(PF_CAN, SOCK_RAW | SOCK_NONBLOCK | SOCK_CLOEXEC, CAN_RAW);
	if (fd < 0)
		return NULL;
	struct ifreq ifr;
	memset(&ifr, 0, sizeof(ifr));
	memcpy(ifr.ifr_name, ifname, strlen(ifname) + 1);
	struct sockaddr_can addr;
	memset(&addr, 0, sizeof(addr));
	addr.can_family = AF_CAN;
	if (ioctl(fd, SIOCGIFINDEX, &ifr) != 0)
		goto fail;
	addr.can_ifindex = ifr.ifr_ifindex;
	if (bind(fd, (struct sockaddr *)&addr, sizeof(addr)) != 0)
		goto fail;
	struct gd_cansock *s = malloc(sizeof(*s));
	if (!s)
		goto fail;
	s->fd = fd;
	return s;
fail:;
	int e = errno;
	close(fd);
	errno = e;
	return NULL;
}

void gd_cansock_close(struct gd_cansock *s)
{
	if (!s)
		return;
	close(s->fd);
	free(s);
}

int gd_cansock_fd(const struct gd_cansock *s)
{
	return s->fd;
}

static uint64_t mono_now(void)
{
	struct timespec t;
	clock_gettime(CLOCK_MONOTONIC, &t);
	return (uint64_t)t.tv_sec * 1000000000ull + (uint64_t)t.tv_nsec;
}

int gd_cansock_read(struct gd_cansock *s, struct gd_can_frame *f, int timeout_ms, uint64_t *mono_ns)
{
	if (timeout_ms != 0) {
		struct pollfd pfd = {.fd = s->fd, .events = POLLIN};
		int n = poll(&pfd, 1, timeout_ms);
		if (n < 0)
			return errno == EINTR ? 0 : -1;
		if (n == 0)
			return 0;
	}
	struct can_frame cf;
	ssize_t n = read(s->fd, &cf, sizeof(cf));
	if (n < 0)
		return (errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR) ? 0 : -1;
	if (mono_ns)
		*mono_ns = mono_now();
	if ((size_t)n != sizeof(cf) || (cf.can_id & (CAN_EFF_FLAG | CAN_RTR_FLAG | CAN_ERR_FLAG)) ||
	    cf.can_dlc > CAN_MAX_DLEN)
		return 0;
	f->id = cf.can_id & CAN_SFF_MASK;
	f->dlc = cf.can_dlc;
	memset(f->data, 0, sizeof(f->data));
	memcpy(f->data, cf.data, cf.can_dlc);
	return 1;
}

int gd_cansock_write(struct gd_cansock *s, const struct gd_can_frame *f)
{
	if (!f || f->dlc > CAN_MAX_DLEN || f->id > CAN_SFF_MASK) {
		errno = EINVAL;
		return -1;
	}
	struct can_frame cf;
	memset(&cf, 0, sizeof(cf));
	cf.can_id = f->id;
	cf.can_dlc = f->dlc;
	memcpy(cf.data, f->data, f->dlc);
	for (int attempt = 0;; attempt++) {
		ssize_t n = write(s->fd, &cf, sizeof(cf));
		if (n == (ssize_t)sizeof(cf))
			return 0;
		if (n >= 0) {
			errno = EIO;
			return -1;
		}
		/* A full tx queue (ENOBUFS) or a non-blocking socket without room (EAGAIN) drains soon. */
		if ((errno != ENOBUFS && errno != EAGAIN) || attempt >= GD_CANSOCK_ENOBUFS_RETRIES)
			return -1;
		struct timespec pause = {.tv_sec = 0, .tv_nsec = 1000000};
		nanosleep(&pause, NULL);
	}
}
