/*
 * Gate configuration of one frame set: the shared vocabulary of the CAN layer
 * (which stages and commits it), the sequencer (which validates, converts to
 * ticks and applies it at a frame-set boundary), the laser-safety budget, the
 * camera backends (which program it) and the frame ring (which records it).
 */
#ifndef GATEDEPTH_GATE_CONFIG_H
#define GATEDEPTH_GATE_CONFIG_H

#include <stdint.h>

#define GD_GATED_SLICES 3u  /* gated slices per frame set; the ambient exposure follows */
#define GD_EXPOSURES 4u     /* slices 0..2 then ambient (laser inhibited) */

struct gd_slice_gate {
	uint32_t delay_ns;       /* laser pulse start to gate open */
	uint32_t gate_width_ns;  /* gate open time per pulse */
	uint32_t pulse_width_ns; /* laser pulse width */
	uint32_t pulse_count;    /* pulses integrated in this exposure */
};

struct gd_gate_config {
	uint16_t config_id; /* chosen by the configuring node; echoed in status and every frame set */
	struct gd_slice_gate slice[GD_GATED_SLICES];
};

#endif /* GATEDEPTH_GATE_CONFIG_H */
