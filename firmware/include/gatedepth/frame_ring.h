/*
 * gatedepth frame ring: the one definition of the shared-memory layout through
 * which gatedd (one producer) hands frame sets to any number of readers.
 *
 * The Python reader (runtime/gatedepth/ring.py) parses the GD_RING_* / GD_SLOT_*
 * defines of this file; tests fail when the two sides disagree. Keep every
 * value a plain integer literal or a simple expression of earlier defines.
 *
 * Layout (all integers little-endian, offsets in bytes):
 *
 *   [ring header, GD_RING_HEADER_SIZE]
 *   [slot 0: slot header GD_SLOT_HEADER_SIZE | image 0 | image 1 | image 2 | image 3]
 *   ...
 *   [slot GD_RING_SLOTS-1]
 *
 * Images are GD_RING_WIDTH x GD_RING_HEIGHT uint16, 10-bit values, row-major:
 * image 0..2 are gated slices 0..2, image 3 is the ambient exposure (laser off).
 *
 * Publication (per-slot seqlock, lock-free, the producer never waits):
 *   frame set n (n >= 1) goes to slot (n - 1) % GD_RING_SLOTS.
 *   producer: seqlock = 2n - 1 (odd: being written), release fence,
 *             write slot header fields and images,
 *             seqlock = 2n (release store), then ring.last_seq = n (release store).
 *   reader:   n = last_seq (acquire); s1 = seqlock (acquire); require s1 == 2n;
 *             use the data; acquire fence; s2 = seqlock; the read is whole only if
 *             s2 == s1, otherwise it was torn by the producer lapping the ring.
 */
#ifndef GATEDEPTH_FRAME_RING_H
#define GATEDEPTH_FRAME_RING_H

#include <stddef.h>
#include <stdint.h>

#define GD_RING_MAGIC 0x47524447u /* bytes "GDRG" */
#define GD_RING_VERSION 1u

#define GD_RING_SLOTS 8u
#define GD_RING_WIDTH 1280u
#define GD_RING_HEIGHT 720u
#define GD_RING_IMAGES 4u
#define GD_RING_AMBIENT_IMAGE 3u

#define GD_RING_HEADER_SIZE 4096u
#define GD_SLOT_HEADER_SIZE 4096u
#define GD_RING_IMAGE_SIZE (GD_RING_WIDTH * GD_RING_HEIGHT * 2u)
#define GD_RING_SLOT_SIZE (GD_SLOT_HEADER_SIZE + GD_RING_IMAGES * GD_RING_IMAGE_SIZE)
#define GD_RING_TOTAL_SIZE (GD_RING_HEADER_SIZE + GD_RING_SLOTS * GD_RING_SLOT_SIZE)

/* Default POSIX shared-memory name (shm_open); hw/ecu config may override it. */
#define GD_RING_DEFAULT_NAME "/gatedepth-ring"

/* Ring header field offsets. */
#define GD_RING_OFF_MAGIC 0u        /* u32 GD_RING_MAGIC, written last at creation */
#define GD_RING_OFF_VERSION 4u      /* u32 GD_RING_VERSION */
#define GD_RING_OFF_HEADER_SIZE 8u  /* u32 GD_RING_HEADER_SIZE */
#define GD_RING_OFF_SLOT_COUNT 12u  /* u32 GD_RING_SLOTS */
#define GD_RING_OFF_SLOT_SIZE 16u   /* u32 GD_RING_SLOT_SIZE */
#define GD_RING_OFF_WIDTH 20u       /* u32 GD_RING_WIDTH */
#define GD_RING_OFF_HEIGHT 24u      /* u32 GD_RING_HEIGHT */
#define GD_RING_OFF_IMAGES 28u      /* u32 GD_RING_IMAGES */
#define GD_RING_OFF_PRODUCER_PID 32u /* u32 pid of the producer, informational */
#define GD_RING_OFF_RESERVED0 36u   /* u32, zero */
#define GD_RING_OFF_LAST_SEQ 40u    /* u64 atomic: last published frame-set number, 0 = none */
#define GD_RING_OFF_SESSION 48u     /* u64: changes every producer start; readers reset on change */

/* Slot header field offsets (relative to the slot start). */
#define GD_SLOT_OFF_SEQLOCK 0u          /* u64 atomic: 2n stable for frame set n, odd while written */
#define GD_SLOT_OFF_FRAME_SEQ 8u        /* u64 frame-set number n */
#define GD_SLOT_OFF_VEHICLE_TIME_NS 16u /* i64 vehicle (CanTSyn global) time of slice 0, ns */
#define GD_SLOT_OFF_MONO_TIME_NS 24u    /* i64 CLOCK_MONOTONIC of slice 0, ns */
#define GD_SLOT_OFF_CONFIG_ID 32u       /* u32 id of the gate configuration in force */
#define GD_SLOT_OFF_FLAGS 36u           /* u32 GD_FRAME_FLAG_* */
#define GD_SLOT_OFF_EXPOSURE_MONO_NS 40u /* i64[GD_RING_IMAGES] CLOCK_MONOTONIC of each exposure */
#define GD_SLOT_OFF_GATES 72u           /* u32[3][4] per slice: delay_ns, gate_width_ns,
                                           pulse_width_ns, pulse_count as programmed */
#define GD_SLOT_OFF_IMAGES GD_SLOT_HEADER_SIZE

#define GD_SLOT_GATE_FIELDS 4u

/* Frame-set flags. */
#define GD_FRAME_FLAG_SYNCED 0x1u       /* vehicle time valid (time slave synchronised) */
#define GD_FRAME_FLAG_LASER_ON 0x2u     /* laser was enabled for the three gated slices */
#define GD_FRAME_FLAG_CAMERA_ERROR 0x4u /* an exposure failed; images may be zero */

#endif /* GATEDEPTH_FRAME_RING_H */
