/* AUTOSAR CanTSyn time slave: SYNC/FUP pairs -> vehicle time of local monotonic instants. */
#include "gatedepth/timesync.h"

#include <errno.h>
#include <stdlib.h>
#include <string.h>

#include "gatedepth.h"
#include "gatedepth/can_codec.h"
#include "gatedepth/crc8h2f.h"

#define NSEC_PER_SEC 1000000000ull

struct gd_timesync {
	struct gd_timesync_params p;
	uint8_t sync_ids[16];
	uint8_t fup_ids[16];

	int have_seq;         /* last_seq valid */
	uint8_t last_seq;     /* sequence counter of the last SYNC with a good CRC */
	uint64_t last_sync_mono;
	int sync_pending;     /* SYNC received, waiting for its FUP */
	uint32_t pend_sec;
	uint64_t pend_mono;

	int synced_once;
	uint64_t base_global; /* global time at the last FUP */
	uint64_t base_mono;   /* local monotonic time at the last FUP */
	/* accepted pairs (global, mono at FUP) for the minimum-delay filter, newest at hist[head - 1] */
	struct { uint64_t global, mono; } hist[GD_TSYN_FILTER_PAIRS];
	unsigned n_hist, head;
	unsigned step_backs;           /* 1: the last pair was far below the filtered estimate */
	uint64_t step_global, step_mono; /* that pair */

	uint64_t counts[GD_TSYN_RESULT_COUNT];
};

void gd_timesync_params_default(struct gd_timesync_params *p)
{
	memset(p, 0, sizeof(*p));
	p->time_domain = 0;
	p->max_seq_jump = 1;
	p->fup_timeout_ns = 100ull * 1000000ull;
	p->sync_lost_ns = 3ull * NSEC_PER_SEC;
	p->filter_window_ns = 0;
	p->filter_step_ns = 250ull * 1000000ull;
}

struct gd_timesync *gd_timesync_new(const struct gd_timesync_params *p)
{
	if (!p || p->time_domain > 15 || p->max_seq_jump < 1 || p->max_seq_jump > 15 ||
	    p->fup_timeout_ns == 0 || p->sync_lost_ns == 0) {
		errno = EINVAL;
		return NULL;
	}
	struct gd_timesync *ts = calloc(1, sizeof(*ts));
	if (!ts)
		return NULL;
	ts->p = *p;
	memcpy(ts->sync_ids, p->sync_data_ids ? p->sync_data_ids : gd_codec_tsyn_sync_data_ids(), 16);
	memcpy(ts->fup_ids, p->fup_data_ids ? p->fup_data_ids : gd_codec_tsyn_fup_data_ids(), 16);
	ts->p.sync_data_ids = ts->sync_ids;
	ts->p.fup_data_ids = ts->fup_ids;
	return ts;
}

void gd_timesync_free(struct gd_timesync *ts)
{
	free(ts);
}

/* CRC8H2F over bytes 2..7, then the DataID byte. */
static uint8_t tsyn_crc(const uint8_t *data, uint8_t data_id)
{
	uint8_t crc = gd_crc8h2f_update(data + 2, 6, 0xFFu, 1);
	return gd_crc8h2f_update(&data_id, 1, crc, 0);
}

static enum gd_tsyn_result count(struct gd_timesync *ts, enum gd_tsyn_result r)
{
	ts->counts[r]++;
	return r;
}

static int lost(const struct gd_timesync *ts, uint64_t now)
{
	return ts->synced_once && now > ts->base_mono && now - ts->base_mono > ts->p.sync_lost_ns;
}

static enum gd_tsyn_result handle_sync(struct gd_timesync *ts, const struct gatedepth_time_sync_t *m,
				       uint64_t mono)
{
	/* The first SYNC, or one after sync_lost_ns without any, may carry any counter. */
	int check = ts->have_seq && mono >= ts->last_sync_mono &&
		    mono - ts->last_sync_mono <= ts->p.sync_lost_ns;
	uint8_t jump = (uint8_t)((m->sequence_counter - ts->last_seq) & 0x0Fu);
	/* The counter is tracked even from a rejected SYNC, so that a master restart
	 * costs one SYNC period rather than a full counter wrap. */
	ts->have_seq = 1;
	ts->last_seq = m->sequence_counter;
	ts->last_sync_mono = mono;
	if (check && (jump == 0 || jump > ts->p.max_seq_jump)) {
		ts->sync_pending = 0;
		return count(ts, GD_TSYN_ERR_SEQ_JUMP);
	}
	ts->sync_pending = 1;
	ts->pend_sec = m->sync_time_sec;
	ts->pend_mono = mono;
	return count(ts, GD_TSYN_OK_SYNC);
}

static enum gd_tsyn_result handle_fup(struct gd_timesync *ts, const struct gatedepth_time_sync_t *m,
				      uint64_t mono)
{
	if (!ts->sync_pending)
		return count(ts, GD_TSYN_ERR_FUP_NO_SYNC);
	if (m->sequence_counter != ts->last_seq)
		return count(ts, GD_TSYN_ERR_FUP_SEQ);
	if (mono < ts->pend_mono || mono - ts->pend_mono > ts->p.fup_timeout_ns) {
		ts->sync_pending = 0;
		return count(ts, GD_TSYN_ERR_FUP_TIMEOUT);
	}
	if (m->fup_time_nsec >= NSEC_PER_SEC)
		return count(ts, GD_TSYN_ERR_NSEC);
	uint64_t sec = (uint64_t)ts->pend_sec + ((uint64_t)m->fup_overflow_sec << 32);
	uint64_t global = sec * NSEC_PER_SEC + m->fup_time_nsec + (mono - ts->pend_mono);
	uint64_t predicted;
	/*
	 * A pair far below the filtered estimate is a SYNC held up (host load, a stalled adapter) or
	 * the master's time set back; only the latter persists: the second such pair in a row drops
	 * the older pairs (a single late one is outvoted by the max, as any late pair).
	 */
	if (ts->synced_once && gd_timesync_vehicle_time(ts, mono, &predicted) == 0 &&
	    (int64_t)(predicted - global) > (int64_t)ts->p.filter_step_ns) {
		/* the two must agree with each other too (a late SYNC does not confirm a step) */
		uint64_t prev = ts->step_global + (mono - ts->step_mono);
		int64_t d = (int64_t)(prev - global);
		if (ts->step_backs && d <= (int64_t)ts->p.filter_step_ns && -d <= (int64_t)ts->p.filter_step_ns) {
			ts->n_hist = 0;
			ts->step_backs = 0;
		} else {
			ts->step_backs = 1;
			ts->step_global = global;
			ts->step_mono = mono;
		}
	} else {
		ts->step_backs = 0;
	}
	ts->base_global = global;
	ts->base_mono = mono;
	ts->hist[ts->head].global = global;
	ts->hist[ts->head].mono = mono;
	ts->head = (ts->head + 1) % GD_TSYN_FILTER_PAIRS;
	if (ts->n_hist < GD_TSYN_FILTER_PAIRS)
		ts->n_hist++;
	ts->synced_once = 1;
	ts->sync_pending = 0;
	return count(ts, GD_TSYN_OK_FUP);
}

enum gd_tsyn_result gd_timesync_handle(struct gd_timesync *ts, const uint8_t *data, uint8_t dlc,
				       uint64_t mono_ns)
{
	if (dlc != GATEDEPTH_TIME_SYNC_LENGTH)
		return count(ts, GD_TSYN_ERR_DLC);
	struct gatedepth_time_sync_t m;
	if (gatedepth_time_sync_unpack(&m, data, dlc) != 0)
		return count(ts, GD_TSYN_ERR_DLC);
	int is_sync = m.type == GD_TSYN_TYPE_SYNC;
	if (!is_sync && m.type != GD_TSYN_TYPE_FUP)
		return count(ts, GD_TSYN_ERR_TYPE);
	uint8_t data_id = is_sync ? ts->sync_ids[m.sequence_counter] : ts->fup_ids[m.sequence_counter];
	if (tsyn_crc(data, data_id) != m.crc)
		return count(ts, GD_TSYN_ERR_CRC);
	if (m.time_domain != ts->p.time_domain)
		return count(ts, GD_TSYN_ERR_DOMAIN);
	return is_sync ? handle_sync(ts, &m, mono_ns) : handle_fup(ts, &m, mono_ns);
}

enum gd_sync_state gd_timesync_state(const struct gd_timesync *ts, uint64_t now_mono_ns)
{
	if (!ts->synced_once)
		return GD_SYNC_NEVER;
	return lost(ts, now_mono_ns) ? GD_SYNC_LOST : GD_SYNC_SYNCED;
}

int gd_timesync_vehicle_time(const struct gd_timesync *ts, uint64_t mono_ns, uint64_t *vehicle_ns)
{
	if (!ts->synced_once) {
		errno = EAGAIN;
		return -1;
	}
	/* modulo-2^64 arithmetic: exact whenever the true result is in range, either side of the FUP */
	uint64_t best = ts->base_global + mono_ns - ts->base_mono;
	if (ts->p.filter_window_ns) {
		for (unsigned i = 0; i < ts->n_hist; i++) {
			unsigned j = (ts->head + GD_TSYN_FILTER_PAIRS - 1 - i) % GD_TSYN_FILTER_PAIRS;
			if (ts->base_mono - ts->hist[j].mono > ts->p.filter_window_ns)
				break; /* older ones are older still */
			uint64_t est = ts->hist[j].global + mono_ns - ts->hist[j].mono;
			if ((int64_t)(est - best) > 0)
				best = est;
		}
	}
	*vehicle_ns = best;
	return 0;
}

uint64_t gd_timesync_count(const struct gd_timesync *ts, enum gd_tsyn_result r)
{
	return (unsigned)r < GD_TSYN_RESULT_COUNT ? ts->counts[r] : 0;
}

const char *gd_timesync_result_name(enum gd_tsyn_result r)
{
	static const char *const names[GD_TSYN_RESULT_COUNT] = {
		"sync", "fup", "dlc", "type", "crc", "domain", "seq_jump",
		"fup_no_sync", "fup_seq", "fup_timeout", "nsec",
	};
	return (unsigned)r < GD_TSYN_RESULT_COUNT ? names[r] : "?";
}
