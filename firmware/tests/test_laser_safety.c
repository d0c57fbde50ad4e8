/* Eye-safety budget: per-exposure / per-set pulses, duty and average power, sliding window. */
#define _GNU_SOURCE
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <string.h>

#include <cmocka.h>

#include "gatedepth/laser_safety.h"

static const struct gd_safety_limits SL = {.max_pulses_per_exposure = 2000, .max_pulses_per_frame_set = 4000,
					   .max_duty_cycle = 0.025, .peak_power_w = 1000, .max_avg_power_w = 25,
					   .window_ns = 1000000000ull};
static const struct gd_gate_config CAL = {1, {{112, 259, 101, 500}, {357, 460, 324, 630}, {584, 749, 245, 1270}}};

static void test_figures_of_calibration(void **state)
{
	struct gd_safety_figures f;

	(void)state;
	gd_safety_figures_of(&CAL, 30.0, 1000.0, &f);
	assert_int_equal(f.pulses_per_set, 2400);
	assert_true(f.duty_cycle > 0.016973 && f.duty_cycle < 0.016974); /* 565770 ns x 30 /s */
	assert_true(f.avg_power_w > 16.97 && f.avg_power_w < 16.98);
	assert_int_equal(gd_safety_check_config(&SL, &CAL, 30.0, NULL, 0), 0);
}

static void test_each_limit_rejects_with_a_reason(void **state)
{
	struct gd_safety_limits sl;
	struct gd_gate_config c;
	char why[200];

	(void)state;
	c = CAL; c.slice[1].pulse_count = 2001;
	assert_int_equal(gd_safety_check_config(&SL, &c, 30.0, why, sizeof(why)), -1);
	assert_non_null(strstr(why, "max_pulses_per_exposure"));
	sl = SL; sl.max_pulses_per_frame_set = 2399;
	assert_int_equal(gd_safety_check_config(&sl, &CAL, 30.0, why, sizeof(why)), -1);
	assert_non_null(strstr(why, "max_pulses_per_frame_set"));
	sl = SL; sl.max_duty_cycle = 0.0169;
	assert_int_equal(gd_safety_check_config(&sl, &CAL, 30.0, why, sizeof(why)), -1);
	assert_non_null(strstr(why, "max_duty_cycle"));
	sl = SL; sl.max_avg_power_w = 16.9;
	assert_int_equal(gd_safety_check_config(&sl, &CAL, 30.0, why, sizeof(why)), -1);
	assert_non_null(strstr(why, "max_avg_power_w"));
	/* the same config at a higher frame-set rate exceeds the duty budget */
	assert_int_equal(gd_safety_check_config(&SL, &CAL, 60.0, why, sizeof(why)), -1);
	assert_int_equal(gd_safety_limits_check(&SL, why, sizeof(why)), 0);
	sl = SL; sl.max_duty_cycle = 0;
	assert_int_equal(gd_safety_limits_check(&sl, why, sizeof(why)), -1);
}

static void test_sliding_window(void **state)
{
	struct gd_safety_limits sl = SL;
	struct gd_safety *s;
	uint64_t t = 0;
	int n = 0;

	(void)state;
	sl.max_duty_cycle = 0.001; /* 1 ms of laser on-time per second */
	sl.max_avg_power_w = 1000;
	s = gd_safety_new(&sl);
	/* 1000 pulses x 100 ns = 100 us per exposure: exactly 10 fit the window */
	while (gd_safety_allow(s, t, 1000, 100)) {
		gd_safety_frame_set_begin(s);
		gd_safety_record(s, t, 1000, 100);
		n++;
		t += 10000000ull; /* 10 ms apart */
	}
	assert_int_equal(n, 10);
	assert_true(gd_safety_window_duty(s, t) <= 0.001 + 1e-12);
	assert_int_equal(gd_safety_refused(s), 1);
	/* still refused until the first exposure (t = 0) leaves the window at t = 1 s */
	assert_false(gd_safety_allow(s, 999999999ull, 1000, 100));
	assert_true(gd_safety_allow(s, 1000000000ull, 1000, 100));
	gd_safety_free(s);
}

static void test_per_set_and_per_exposure_counts(void **state)
{
	struct gd_safety *s = gd_safety_new(&SL);

	(void)state;
	assert_false(gd_safety_allow(s, 0, 2001, 10));
	gd_safety_frame_set_begin(s);
	gd_safety_record(s, 0, 2000, 10);
	gd_safety_record(s, 1, 1900, 10);
	assert_false(gd_safety_allow(s, 2, 101, 10)); /* 4001 in this set */
	assert_true(gd_safety_allow(s, 2, 100, 10));
	gd_safety_frame_set_begin(s);
	assert_true(gd_safety_allow(s, 3, 2000, 10));
	gd_safety_free(s);
}

int main(void)
{
	const struct CMUnitTest tests[] = {
		cmocka_unit_test(test_figures_of_calibration),
		cmocka_unit_test(test_each_limit_rejects_with_a_reason),
		cmocka_unit_test(test_sliding_window),
		cmocka_unit_test(test_per_set_and_per_exposure_counts),
	};
	return cmocka_run_group_tests(tests, NULL, NULL);
}
