/*
 * Eye-safety budget of the illuminator, enforced by gatedd whatever the
 * configuration asks:
 *  - pulses per exposure and per frame set,
 *  - duty cycle (laser on-time / time) and average optical power
 *    (peak power x duty) over a sliding window.
 * A configuration whose steady state exceeds any limit is rejected
 * (gd_safety_check_config -> NACK safety_budget), never clipped. At run time
 * every gated exposure asks gd_safety_allow() before firing and is recorded
 * with gd_safety_record(); an exposure that would push the window over the
 * budget (timer jitter, a burst) is taken with the laser off instead.
 */
#ifndef GATEDEPTH_LASER_SAFETY_H
#define GATEDEPTH_LASER_SAFETY_H

#include <stddef.h>
#include <stdint.h>

#include "gatedepth/gate_config.h"

struct gd_safety_limits {
	uint32_t max_pulses_per_exposure;
	uint32_t max_pulses_per_frame_set;
	double max_duty_cycle;   /* 0..1 over the window */
	double peak_power_w;     /* optical peak power of the illuminator */
	double max_avg_power_w;  /* average optical power over the window */
	uint64_t window_ns;      /* sliding window length */
};

/* Steady-state figures of a configuration at a frame-set rate. */
struct gd_safety_figures {
	uint64_t pulses_per_set;
	double duty_cycle;
	double avg_power_w;
};

void gd_safety_figures_of(const struct gd_gate_config *cfg, double frame_set_rate_hz,
			  double peak_power_w, struct gd_safety_figures *fig);

/*
 * 0 if the configuration stays inside every limit at frame_set_rate_hz, else -1
 * with a message naming the limit written to why (if why != NULL).
 */
int gd_safety_check_config(const struct gd_safety_limits *lim, const struct gd_gate_config *cfg,
			   double frame_set_rate_hz, char *why, size_t whylen);

/* -1 if the limits themselves are unusable (zero/negative), with a message. */
int gd_safety_limits_check(const struct gd_safety_limits *lim, char *why, size_t whylen);

struct gd_safety;

struct gd_safety *gd_safety_new(const struct gd_safety_limits *lim);
void gd_safety_free(struct gd_safety *s);

/* Start of a frame set: resets the per-set pulse count. */
void gd_safety_frame_set_begin(struct gd_safety *s);
/* Would firing `pulses` pulses of `pulse_width_ns` at now_ns stay inside every limit? 1 / 0. */
int gd_safety_allow(struct gd_safety *s, uint64_t now_ns, uint32_t pulses, uint32_t pulse_width_ns);
/* Account an exposure that was fired. */
void gd_safety_record(struct gd_safety *s, uint64_t now_ns, uint32_t pulses, uint32_t pulse_width_ns);
/* Duty cycle of the window ending at now_ns. */
double gd_safety_window_duty(struct gd_safety *s, uint64_t now_ns);
uint64_t gd_safety_refused(const struct gd_safety *s);

#endif /* GATEDEPTH_LASER_SAFETY_H */
