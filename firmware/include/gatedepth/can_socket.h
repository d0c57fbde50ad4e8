/*
 * Thin SocketCAN raw socket (classic CAN). Non-blocking fd for poll(); reads
 * with a timeout; writes retry a bounded number of times on ENOBUFS (a full
 * interface tx queue, e.g. slcan with tx_queue_len 10). Extended, RTR and
 * error frames are dropped on read.
 */
#ifndef GATEDEPTH_CAN_SOCKET_H
#define GATEDEPTH_CAN_SOCKET_H

#include <stdint.h>

#include "gatedepth/can_codec.h"

#define GD_CANSOCK_ENOBUFS_RETRIES 20 /* 1 ms apart */

struct gd_cansock;

/* Open and bind a CAN_RAW socket on interface ifname ("can0", "vcan0", "slcan0"). NULL + errno. */
struct gd_cansock *gd_cansock_open(const char *ifname);
void gd_cansock_close(struct gd_cansock *s);

/* The non-blocking socket fd, for poll() (POLLIN). */
int gd_cansock_fd(const struct gd_cansock *s);

/*
 * Read one frame, waiting up to timeout_ms (0: do not wait, -1: forever).
 * 1: frame read (*mono_ns = CLOCK_MONOTONIC at reception if not NULL),
 * 0: nothing (timeout, or a dropped non-classic frame), -1: error (errno).
 */
int gd_cansock_read(struct gd_cansock *s, struct gd_can_frame *f, int timeout_ms, uint64_t *mono_ns);

/* Write one frame. 0, or -1 with errno (ENOBUFS after the bounded retries). */
int gd_cansock_write(struct gd_cansock *s, const struct gd_can_frame *f);

#endif /* GATEDEPTH_CAN_SOCKET_H */
