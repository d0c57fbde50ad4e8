/*
 * Persistence of the SecOC freshness values gatedd accepted, so that a restarted daemon
 * still rejects frames recorded before the restart (AUTOSAR keeps them in NVM). Text file,
 * one "<can id hex> <freshness decimal>" line per authenticated message; written atomically
 * (temporary file, fsync, rename), so a power cut leaves the old or the new file.
 *
 * Daemon use: gd_fresh_load() after gd_canrx_new(); gd_fresh_save() after every event whose
 * ev.freshness != 0 (an accepted authenticated frame), before acting on it.
 */
#ifndef GATEDEPTH_SECOC_FRESH_H
#define GATEDEPTH_SECOC_FRESH_H

#include <stddef.h>

#include "gatedepth/can_rx.h"

/*
 * Load values into rx. A missing file is not an error (first start: returns 1, nothing set).
 * 0 loaded; -1 with errno (EINVAL: malformed line / unknown id) and a message naming the
 * file and line in err.
 */
int gd_fresh_load(struct gd_canrx *rx, const char *path, char *err, size_t errlen);

/* Save rx's current values. 0, or -1 with errno. */
int gd_fresh_save(const struct gd_canrx *rx, const char *path);

#endif /* GATEDEPTH_SECOC_FRESH_H */
