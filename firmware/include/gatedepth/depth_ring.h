/*
 * gatedepth depth ring: the one definition of the shared-memory layout through which the depth
 * service (`gatedepth serve`, one producer) hands depth maps to any number of readers on the ECU.
 *
 * The Python writer (runtime/gatedepth/depth_ring.py) parses the GD_DRING_* / GD_DSLOT_* / GD_DEPTH_*
 * defines of this file; the C reader is depth_ring_reader.h. Tests fail when the sides disagree.
 * Keep every value a plain integer literal or a simple expression of earlier defines.
 *
 * Layout (all integers little-endian, offsets in bytes):
 *
 *   [ring header, GD_DRING_HEADER_SIZE]
 *   [slot 0: slot header GD_DSLOT_HEADER_SIZE | depth plane | confidence plane]
 *   ...
 *   [slot GD_DRING_SLOTS-1]
 *
 * Depth plane: GD_DRING_WIDTH x GD_DRING_HEIGHT IEEE-754 float32 metres, row-major, the pixels of
 * the camera image; 0 = no estimate at this pixel. float32, not uint16 millimetres: the decoders
 * answer up to 150 m (the last gate's range) and uint16 mm ends at 65.535 m; float32 is also what
 * the decoders produce, so a reader gets exactly their output (resolution at 150 m: 15 um).
 *
 * Confidence plane: GD_DRING_WIDTH x GD_DRING_HEIGHT uint8, row-major:
 *   GD_DEPTH_CONF_NONE (0)       no estimate (depth 0);
 *   1 .. 254                     the decoder's confidence c in [0, 1] as 1 + round(253 c);
 *   GD_DEPTH_CONF_UNKNOWN (255)  an estimate whose decoder gives no confidence.
 * One byte: the decoders' confidence is a probability-like score, 253 steps are finer than any
 * threshold a consumer applies, and the plane costs a quarter of the depth plane.
 *
 * Depth frames are numbered n = 1, 2, ... by the service (its own count: it decodes the newest
 * frame set and skips the ones it is too slow for; frame_set_seq names the frame set decoded).
 * Publication: the per-slot seqlock of frame_ring.h, implemented by seqlock.h:
 *   depth frame n goes to slot (n - 1) % GD_DRING_SLOTS.
 *   producer: seqlock = 2n - 1, release fence, write the slot, seqlock = 2n (release),
 *             then ring.last_seq = n (release).
 *   reader:   n = last_seq (acquire); copy the slot under gd_seqlock_read(); the copy is whole
 *             only if the lock read 2n before and after it.
 * Times are CLOCK_MONOTONIC ns of the ECU (gatedd and the service share the kernel's clock), except
 * vehicle_time_ns (the CanTSyn global time of slice 0, copied from the frame set).
 */
#ifndef GATEDEPTH_DEPTH_RING_H
#define GATEDEPTH_DEPTH_RING_H

#include "gatedepth_enums.h"

#define GD_DRING_MAGIC 0x50444447u /* bytes "GDDP" */
#define GD_DRING_VERSION 1u

#define GD_DRING_SLOTS 4u
#define GD_DRING_WIDTH 1280u
#define GD_DRING_HEIGHT 720u

#define GD_DRING_HEADER_SIZE 4096u
#define GD_DSLOT_HEADER_SIZE 4096u
#define GD_DRING_DEPTH_SIZE (GD_DRING_WIDTH * GD_DRING_HEIGHT * 4u)
#define GD_DRING_CONF_SIZE (GD_DRING_WIDTH * GD_DRING_HEIGHT)
#define GD_DRING_SLOT_SIZE (GD_DSLOT_HEADER_SIZE + GD_DRING_DEPTH_SIZE + GD_DRING_CONF_SIZE)
#define GD_DRING_TOTAL_SIZE (GD_DRING_HEADER_SIZE + GD_DRING_SLOTS * GD_DRING_SLOT_SIZE)

/* Default POSIX shared-memory name (shm_open); `gatedepth serve --depth-ring` may override it. */
#define GD_DRING_DEFAULT_NAME "/gatedepth-depth"

/* Ring header field offsets. */
#define GD_DRING_OFF_MAGIC 0u         /* u32 GD_DRING_MAGIC, written last at creation */
#define GD_DRING_OFF_VERSION 4u       /* u32 GD_DRING_VERSION */
#define GD_DRING_OFF_HEADER_SIZE 8u   /* u32 GD_DRING_HEADER_SIZE */
#define GD_DRING_OFF_SLOT_COUNT 12u   /* u32 GD_DRING_SLOTS */
#define GD_DRING_OFF_SLOT_SIZE 16u    /* u32 GD_DRING_SLOT_SIZE */
#define GD_DRING_OFF_WIDTH 20u        /* u32 GD_DRING_WIDTH */
#define GD_DRING_OFF_HEIGHT 24u       /* u32 GD_DRING_HEIGHT */
#define GD_DRING_OFF_PRODUCER_PID 28u /* u32 pid of the producer, informational */
#define GD_DRING_OFF_LAST_SEQ 32u     /* u64 atomic: last published depth frame, 0 = none */
#define GD_DRING_OFF_SESSION 40u      /* u64: changes every producer start; readers reset on change */

/* Slot header field offsets (relative to the slot start). */
#define GD_DSLOT_OFF_SEQLOCK 0u             /* u64 atomic: 2n stable for depth frame n, odd while written */
#define GD_DSLOT_OFF_SEQ 8u                 /* u64 depth frame number n */
#define GD_DSLOT_OFF_FRAME_SET_SEQ 16u      /* u64 frame-set number decoded (frame_ring.h numbering) */
#define GD_DSLOT_OFF_FRAME_SESSION 24u      /* u64 frame ring session of that frame set */
#define GD_DSLOT_OFF_VEHICLE_TIME_NS 32u    /* i64 vehicle (CanTSyn global) time of slice 0, ns */
#define GD_DSLOT_OFF_EXPOSURE_MONO_NS 40u   /* i64 CLOCK_MONOTONIC of the first exposure (slice 0) */
#define GD_DSLOT_OFF_LAST_EXPOSURE_MONO_NS 48u /* i64 CLOCK_MONOTONIC of the last exposure (ambient) */
#define GD_DSLOT_OFF_READ_MONO_NS 56u       /* i64 CLOCK_MONOTONIC: frame set copied out of the frame ring */
#define GD_DSLOT_OFF_DONE_MONO_NS 64u       /* i64 CLOCK_MONOTONIC: decode done, before this slot was written */
#define GD_DSLOT_OFF_MODEL_ID 72u           /* u32 model id (first 4 bytes of the ONNX file's sha256,
                                               big-endian as the card writes it); 0 = no model loaded */
#define GD_DSLOT_OFF_CONFIG_ID 76u          /* u32 gate configuration id of the frame set */
#define GD_DSLOT_OFF_FALLBACK 80u           /* u32 GD_DEPTH_FALLBACK_*: why least squares decoded it */
#define GD_DSLOT_OFF_FLAGS 84u              /* u32 GD_DEPTH_FLAG_* */
#define GD_DSLOT_OFF_VALID_PIXELS 88u       /* u32 pixels with an estimate (depth > 0) */
#define GD_DSLOT_OFF_RESERVED0 92u          /* u32, zero */
#define GD_DSLOT_OFF_DEPTH GD_DSLOT_HEADER_SIZE
#define GD_DSLOT_OFF_CONF (GD_DSLOT_HEADER_SIZE + GD_DRING_DEPTH_SIZE)

/* Fallback: 0 = the INT8 model decoded the frame set; otherwise least squares did, because: */
/* GD_DEPTH_FALLBACK_* are DepthStatus.Fallback (enum gd_depth_fallback of gatedepth_enums.h, generated
 * from the DBC): none, no_model (no usable model: missing, corrupt, onnxruntime refused it),
 * gate_mismatch (the frame set's gates are not the ones the model is bound to). */

/* Depth-frame flags. */
#define GD_DEPTH_FLAG_SYNCED 0x1u     /* vehicle time valid (copied from the frame set) */
/* the laser fired for every gated slice (copied); clear: depth from position and ambient light alone,
 * confidence "unknown" */
#define GD_DEPTH_FLAG_LASER_ON 0x2u
#define GD_DEPTH_FLAG_CONFIDENCE 0x4u /* the confidence plane holds the decoder's confidence */
/* the frame set has GD_FRAME_FLAG_CAMERA_ERROR (a blank image): not decoded, depth 0 and confidence
 * NONE at every pixel */
#define GD_DEPTH_FLAG_CAMERA_ERROR 0x8u

/* Confidence values (see above). */
#define GD_DEPTH_CONF_NONE 0u
#define GD_DEPTH_CONF_UNKNOWN 255u
#define GD_DEPTH_CONF_SCALE 253u

#endif /* GATEDEPTH_DEPTH_RING_H */
