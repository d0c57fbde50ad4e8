/* Eye-safety budget: config check (steady state) and the run-time sliding window. */
#define _GNU_SOURCE
#include "gatedepth/laser_safety.h"
#include "gatedepth/log.h"

#include <stdio.h>
#include <stdlib.h>

#define WINDOW_EVENTS 4096u /* exposures remembered; a full window refuses (safe side) */

struct event {
	uint64_t t_ns;
	uint64_t on_ns; /* laser on-time of the exposure: pulses x pulse width */
};

struct gd_safety {
	struct gd_safety_limits lim;
	struct event ev[WINDOW_EVENTS];
	unsigned head, count; /* oldest at head */
	uint64_t window_on_ns;
	uint64_t set_pulses;
	uint64_t refused;
};

void gd_safety_figures_of(const struct gd_gate_config *cfg, double frame_set_rate_hz, double peak_power_w,
			  struct gd_safety_figures *fig)
{
	double on_ns = 0;

	fig->pulses_per_set = 0;
	for (unsigned i = 0; i < GD_GATED_SLICES; i++) {
		fig->pulses_per_set += cfg->slice[i].pulse_count;
		on_ns += (double)cfg->slice[i].pulse_count * (double)cfg->slice[i].pulse_width_ns;
	}
	fig->duty_cycle = on_ns * 1e-9 * frame_set_rate_hz;
	fig->avg_power_w = fig->duty_cycle * peak_power_w;
}

int gd_safety_limits_check(const struct gd_safety_limits *lim, char *why, size_t whylen)
{
	if (lim->max_pulses_per_exposure == 0 || lim->max_pulses_per_frame_set == 0) {
		gd_errf(why, whylen, "safety: max pulses per exposure / per frame set must be > 0");
		return -1;
	}
	if (!(lim->max_duty_cycle > 0 && lim->max_duty_cycle <= 1)) {
		gd_errf(why, whylen, "safety: max_duty_cycle must be in (0, 1]");
		return -1;
	}
	if (!(lim->peak_power_w > 0) || !(lim->max_avg_power_w > 0)) {
		gd_errf(why, whylen, "safety: peak_power_w and max_avg_power_w must be > 0");
		return -1;
	}
	if (lim->window_ns < 1000000ull) {
		gd_errf(why, whylen, "safety: window_ms must be >= 1");
		return -1;
	}
	return 0;
}

int gd_safety_check_config(const struct gd_safety_limits *lim, const struct gd_gate_config *cfg,
			   double frame_set_rate_hz, char *why, size_t whylen)
{
	struct gd_safety_figures fig;

	for (unsigned i = 0; i < GD_GATED_SLICES; i++)
		if (cfg->slice[i].pulse_count > lim->max_pulses_per_exposure) {
			gd_errf(why, whylen, "slice %u: %u pulses > max_pulses_per_exposure %u", i, cfg->slice[i].pulse_count,
			    lim->max_pulses_per_exposure);
			return -1;
		}
	gd_safety_figures_of(cfg, frame_set_rate_hz, lim->peak_power_w, &fig);
	if (fig.pulses_per_set > lim->max_pulses_per_frame_set) {
		gd_errf(why, whylen, "%llu pulses per frame set > max_pulses_per_frame_set %u",
		    (unsigned long long)fig.pulses_per_set, lim->max_pulses_per_frame_set);
		return -1;
	}
	if (fig.duty_cycle > lim->max_duty_cycle) {
		gd_errf(why, whylen, "duty cycle %.6f > max_duty_cycle %.6f", fig.duty_cycle, lim->max_duty_cycle);
		return -1;
	}
	if (fig.avg_power_w > lim->max_avg_power_w) {
		gd_errf(why, whylen, "average optical power %.3f W > max_avg_power_w %.3f W", fig.avg_power_w,
		    lim->max_avg_power_w);
		return -1;
	}
	return 0;
}

struct gd_safety *gd_safety_new(const struct gd_safety_limits *lim)
{
	struct gd_safety *s = calloc(1, sizeof(*s));

	if (s)
		s->lim = *lim;
	return s;
}

void gd_safety_free(struct gd_safety *s) { free(s); }

void gd_safety_frame_set_begin(struct gd_safety *s) { s->set_pulses = 0; }

/* Drop exposures that left the window (now - window, now]. */
static void expire(struct gd_safety *s, uint64_t now_ns)
{
	while (s->count) {
		const struct event *e = &s->ev[s->head];

		if (e->t_ns + s->lim.window_ns > now_ns)
			break;
		s->window_on_ns -= e->on_ns;
		s->head = (s->head + 1) % WINDOW_EVENTS;
		s->count--;
	}
}

int gd_safety_allow(struct gd_safety *s, uint64_t now_ns, uint32_t pulses, uint32_t pulse_width_ns)
{
	double duty;

	expire(s, now_ns);
	duty = (double)(s->window_on_ns + (uint64_t)pulses * pulse_width_ns) / (double)s->lim.window_ns;
	if (pulses > s->lim.max_pulses_per_exposure || s->set_pulses + pulses > s->lim.max_pulses_per_frame_set ||
	    duty > s->lim.max_duty_cycle || duty * s->lim.peak_power_w > s->lim.max_avg_power_w ||
	    s->count == WINDOW_EVENTS) {
		s->refused++;
		return 0;
	}
	return 1;
}

void gd_safety_record(struct gd_safety *s, uint64_t now_ns, uint32_t pulses, uint32_t pulse_width_ns)
{
	expire(s, now_ns);
	if (s->count == WINDOW_EVENTS) { /* cannot happen after allow(); keep the oldest, merge */
		s->ev[(s->head + s->count - 1) % WINDOW_EVENTS].on_ns += (uint64_t)pulses * pulse_width_ns;
	} else {
		struct event *e = &s->ev[(s->head + s->count) % WINDOW_EVENTS];

		e->t_ns = now_ns;
		e->on_ns = (uint64_t)pulses * pulse_width_ns;
		s->count++;
	}
	s->window_on_ns += (uint64_t)pulses * pulse_width_ns;
	s->set_pulses += pulses;
}

double gd_safety_window_duty(struct gd_safety *s, uint64_t now_ns)
{
	expire(s, now_ns);
	return (double)s->window_on_ns / (double)s->lim.window_ns;
}

uint64_t gd_safety_refused(const struct gd_safety *s) { return s->refused; }
