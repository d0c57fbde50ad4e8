/*
 * AUTOSAR CanTSyn time slave (classic CAN, CRC-secured SYNC 0x20 / FUP 0x28).
 *
 * SYNC carries the master's seconds at SYNC transmission, FUP the nanoseconds
 * and overflow seconds. At FUP reception the slave knows
 *   global = SyncTimeSec + FupOverflowSec * 2^32 + FupTimeNsec
 *            + (mono at FUP - mono at SYNC)
 * and the vehicle time of any local monotonic instant t is
 *   vehicle(t) = global + (t - mono at FUP).
 * Checks (each failure counted and the frame discarded): DLC 8, CRC8H2F over
 * bytes 2..7 + DataID[sequence counter] (separate SYNC/FUP lists), time domain,
 * SYNC sequence counter jump (0 < jump <= max_seq_jump, modulo 16; any value is
 * accepted for the first SYNC and after sync was lost), FUP sequence counter
 * equal to its SYNC's, FUP within fup_timeout after SYNC, FUP ns < 10^9.
 * Times are uint64_t nanoseconds (vehicle time: since the master's epoch).
 *
 * Minimum-delay filter (optional, filter_window_ns > 0): the SYNC's reception
 * stamp can only be late (bus, serial adapter, interrupt and scheduling delay
 * before the kernel stamps it), never early, so every pair's estimate of
 * vehicle(t) errs on the low side by that pair's SYNC delay. With the filter,
 * vehicle(t) is the largest of the estimates of the accepted pairs whose FUP
 * came within filter_window_ns before the last one (up to GD_TSYN_FILTER_PAIRS):
 * the least-delayed pair wins (the NTP clock-filter idea). The price is the
 * local/master rate difference over the window (100 ppm x 4 s = 0.4 ms). Two
 * pairs in a row, agreeing with each other, that put the time more than filter_step_ns before the filtered
 * estimate are a master time step back: the history is dropped and the second
 * is taken (one such pair alone is a SYNC held up, outvoted like any late one).
 */
#ifndef GATEDEPTH_TIMESYNC_H
#define GATEDEPTH_TIMESYNC_H

#include <stdint.h>

#define GD_TSYN_TYPE_SYNC 0x20u
#define GD_TSYN_TYPE_FUP 0x28u

struct gd_timesync_params {
	uint8_t time_domain;         /* 0..15: frames of other domains are ignored */
	uint8_t max_seq_jump;        /* CanTSynGlobalTimeSequenceCounterJumpWidth, 1..15 */
	uint64_t fup_timeout_ns;     /* FUP must follow its SYNC within this */
	uint64_t sync_lost_ns;       /* synced -> lost after this long without a valid pair */
	const uint8_t *sync_data_ids; /* 16 entries; NULL = the DBC's list */
	const uint8_t *fup_data_ids;  /* 16 entries; NULL = the DBC's list */
	uint64_t filter_window_ns;    /* 0: the last pair alone (plain CanTSyn) */
	uint64_t filter_step_ns;      /* a step back larger than this resets the filter */
};

#define GD_TSYN_FILTER_PAIRS 64

/* Fill params with defaults: domain 0, jump 1, FUP timeout 100 ms, lost 3 s, no filter (step 250 ms). */
void gd_timesync_params_default(struct gd_timesync_params *p);

enum gd_tsyn_result {
	GD_TSYN_OK_SYNC = 0,     /* SYNC stored, waiting for its FUP */
	GD_TSYN_OK_FUP,          /* FUP matched: time base updated */
	GD_TSYN_ERR_DLC,
	GD_TSYN_ERR_TYPE,        /* not 0x20/0x28 (e.g. unsecured 0x10/0x18) */
	GD_TSYN_ERR_CRC,
	GD_TSYN_ERR_DOMAIN,
	GD_TSYN_ERR_SEQ_JUMP,    /* SYNC counter repeated or jumped too far */
	GD_TSYN_ERR_FUP_NO_SYNC, /* FUP without a pending SYNC */
	GD_TSYN_ERR_FUP_SEQ,     /* FUP counter differs from its SYNC's */
	GD_TSYN_ERR_FUP_TIMEOUT, /* FUP arrived too late; the SYNC is discarded */
	GD_TSYN_ERR_NSEC,        /* FUP nanoseconds >= 10^9 */
	GD_TSYN_RESULT_COUNT
};

enum gd_sync_state {
	GD_SYNC_NEVER = 0, /* values as GatedStatus.SyncState */
	GD_SYNC_SYNCED = 1,
	GD_SYNC_LOST = 2,
};

struct gd_timesync;

/* NULL on a bad parameter (errno EINVAL) or no memory. */
struct gd_timesync *gd_timesync_new(const struct gd_timesync_params *p);
void gd_timesync_free(struct gd_timesync *ts);

/* Handle one frame of the TimeSync id received at local monotonic mono_ns. */
enum gd_tsyn_result gd_timesync_handle(struct gd_timesync *ts, const uint8_t *data, uint8_t dlc,
				       uint64_t mono_ns);

/* never / synced / lost (lost once sync_lost_ns passed since the last FUP). */
enum gd_sync_state gd_timesync_state(const struct gd_timesync *ts, uint64_t now_mono_ns);

/*
 * Vehicle time of local monotonic instant mono_ns (may precede the last FUP).
 * Returns 0, or -1 if never synced. The value is valid even while "lost" (it is
 * then extrapolated on the local clock): check gd_timesync_state for the flag.
 */
int gd_timesync_vehicle_time(const struct gd_timesync *ts, uint64_t mono_ns, uint64_t *vehicle_ns);

/* Frames discarded for a reason (or accepted, for the two OK results). */
uint64_t gd_timesync_count(const struct gd_timesync *ts, enum gd_tsyn_result r);
const char *gd_timesync_result_name(enum gd_tsyn_result r);

#endif /* GATEDEPTH_TIMESYNC_H */
