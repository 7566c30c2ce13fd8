/*
 * slab.h - what one volume across processes shares inside the library:
 * slab volumes (volume.c) and the frame of one slab (render.c, slab.c).
 */
#ifndef CUBOID_SLAB_H
#define CUBOID_SLAB_H

#include "cuboid.h"
#include "cuboid_slab.h"

/* cb_volume_create holding only the slices [slice_lo, slice_hi) of z
 * (clamped to [-1, dims[2] + 1), the border slices counted): a slab
 * volume when that is fewer than all (cb_volume.slab). */
int cb__volume_create_slices(cb_volume **out, const int dims[3],
			     const double spacing[3], size_t max_bytes,
			     const cb_allocator *alloc, int slice_lo,
			     int slice_hi, cb_error *err);

/* What cb_render and cb_render_slab check first: stats cleared, params
 * given and valid for vol. */
int cb__render_begin(const cb_volume *vol, const cb_render_params *params,
		     cb_render_stats *stats, cb_error *err);

/* cb_render's frame, and with slab its slab pass instead (rgb unused,
 * no empty-space skipping): cb_render_slab after its checks. */
int cb__render_frame(const cb_volume *vol, const cb_render_params *params,
		     const cb_parallel_for *pf, const cb_slab *slab,
		     uint8_t *rgb, cb_render_stats *stats, cb_error *err);

#endif /* CUBOID_SLAB_H */
