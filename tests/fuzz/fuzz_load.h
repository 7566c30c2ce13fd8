/*
 * fuzz_load.h - the loader check every volume target runs on the file it
 * wrote: cb_volume_load with a 64 MiB budget (a lying header fails fast,
 * never allocates gigabytes) through a counting allocator, then
 *   - on error: the volume is NULL, the code is one of CB_E_*, the message
 *     is set and names the file, and no allocation is left behind;
 *   - on success: the volume is sane (dims 1..CB_MAX_DIM, finite positive
 *     spacing, ranges consistent with the voxels, names terminated), it
 *     renders a small frame identically with every algorithm, and freeing
 *     it returns every allocation.
 */
#ifndef CUBOID_FUZZ_LOAD_H
#define CUBOID_FUZZ_LOAD_H

#include "../failing_alloc.h"
#include "fuzz_common.h"

#include <math.h>

#define FZ_MAX_BYTES ((size_t)64 << 20)

/* Frames rendered on a loaded volume: small, and only for volumes whose
 * spacing is not wildly anisotropic. The sample step is the smallest
 * spacing, so a spacing ratio of 100 (CB_MAX_SPACING_RATIO, the most the
 * loaders accept since F2) makes one frame take 100 samples per voxel
 * (docs/RELIABILITY.md), kept out of the fuzzer's way here so that it does
 * not time out on every such input. */
#define FZ_RENDER_W 12
#define FZ_RENDER_H 10
#define FZ_RENDER_MAX_ANISO 64.0
#define FZ_RENDER_MAX_VOXELS (1 << 20)

static inline int fz_is_error_code(int rc)
{
	return rc == CB_E_INVALID || rc == CB_E_NOMEM || rc == CB_E_IO ||
	       rc == CB_E_FORMAT || rc == CB_E_TOO_LARGE;
}

static inline void fz_check_volume(const cb_volume *v)
{
	for (int a = 0; a < 3; a++) {
		FZ_CHECK(v->dims[a] >= 1 && v->dims[a] <= CB_MAX_DIM,
			 "dims[%d] = %d", a, v->dims[a]);
		FZ_CHECK(isfinite(v->spacing[a]) && v->spacing[a] > 0,
			 "spacing[%d] = %g", a, v->spacing[a]);
		FZ_CHECK(v->nbricks[a] ==
			     (v->dims[a] + CB_BRICK - 1) / CB_BRICK,
			 "nbricks[%d] = %d", a, v->nbricks[a]);
	}
	FZ_CHECK(memchr(v->name, '\0', sizeof v->name) != NULL,
		 "name not terminated");
	FZ_CHECK(memchr(v->source, '\0', sizeof v->source) != NULL,
		 "source not terminated");
	FZ_CHECK(isfinite(v->window_lo) && isfinite(v->window_hi) &&
		     v->window_lo <= v->window_hi,
		 "window %g..%g", v->window_lo, v->window_hi);
	/* Every voxel (and the replicated border, a copy of the edge)
	 * within its brick's range: what empty-space skipping relies on. */
	if ((double)v->dims[0] * v->dims[1] * v->dims[2] > FZ_RENDER_MAX_VOXELS)
		return;
	for (int z = -1; z <= v->dims[2]; z++)
		for (int y = -1; y <= v->dims[1]; y++)
			for (int x = -1; x <= v->dims[0]; x++) {
				int c[3] = {x, y, z};
				for (int a = 0; a < 3; a++) {
					c[a] = c[a] < 0 ? 0 : c[a];
					c[a] = c[a] >= v->dims[a]
						   ? v->dims[a] - 1
						   : c[a];
					c[a] /= CB_BRICK;
				}
				const cb_range *r =
				    &v->brick_ranges[((size_t)c[2] *
							  v->nbricks[1] +
						      (size_t)c[1]) *
							 v->nbricks[0] +
						     (size_t)c[0]];
				uint8_t s = cb_volume_voxel(v, x, y, z);
				FZ_CHECK(s >= r->lo && s <= r->hi &&
					     r->lo_halo <= r->lo &&
					     r->hi <= r->hi_halo,
					 "voxel (%d,%d,%d) = %d outside its "
					 "brick's range %d..%d (halo %d..%d)",
					 x, y, z, s, r->lo, r->hi, r->lo_halo,
					 r->hi_halo);
			}
}

static inline void fz_render_volume(const cb_volume *v, uint8_t seed)
{
	double mn = v->spacing[0], mx = v->spacing[0];
	for (int a = 1; a < 3; a++) {
		mn = v->spacing[a] < mn ? v->spacing[a] : mn;
		mx = v->spacing[a] > mx ? v->spacing[a] : mx;
	}
	if (mx / mn > FZ_RENDER_MAX_ANISO ||
	    (double)v->dims[0] * v->dims[1] * v->dims[2] > FZ_RENDER_MAX_VOXELS)
		return;
	cb_render_params p;
	cb_render_params_default(&p);
	p.camera.azimuth_deg = 25.0 + 45.0 * (seed & 7);
	p.camera.elevation_deg = -60.0 + 15.0 * ((seed >> 3) & 7);
	p.camera.orthographic = (seed >> 6) & 1;
	p.interp = (seed >> 7) & 1 ? CB_INTERP_LINEAR : CB_INTERP_NEAREST;
	p.task_tile = 4;
	p.tile = 3;
	int rc = fz_render_all_equal(v, p, FZ_RENDER_W, FZ_RENDER_H);
	FZ_CHECK(rc == CB_OK, "a loaded volume does not render: %d", rc);
}

/* Loads path and checks everything above; seed varies the view. */
static inline void fz_load_check(const char *path, uint8_t seed)
{
	failing_allocator fa;
	failing_allocator_init(&fa, -1);
	cb_load_options o;
	cb_load_options_default(&o);
	o.max_bytes = FZ_MAX_BYTES;
	o.alloc = &fa.base;
	cb_volume *v = (cb_volume *)&o; /* must become NULL on error */
	cb_error err = {0};
	int rc = cb_volume_load(path, &o, &v, &err);
	if (rc != CB_OK) {
		FZ_CHECK(fz_is_error_code(rc), "unknown error code %d", rc);
		FZ_CHECK(v == NULL, "volume not NULL after error %d", rc);
		FZ_CHECK(err.code == rc, "err.code %d, returned %d", err.code,
			 rc);
		FZ_CHECK(err.message[0] != '\0', "error %d without a message",
			 rc);
		const char *slash = strrchr(path, '/');
		FZ_CHECK(strstr(err.message, slash ? slash + 1 : path),
			 "message does not name the file: %s", err.message);
		FZ_CHECK(fa.live == 0,
			 "%ld allocations left after error %d "
			 "(%s)",
			 fa.live, rc, err.message);
		return;
	}
	FZ_CHECK(v != NULL, "success without a volume");
	fz_check_volume(v);
	fz_render_volume(v, seed);
	cb_volume_free(v);
	FZ_CHECK(fa.live == 0, "%ld allocations left after freeing", fa.live);
}

#endif /* CUBOID_FUZZ_LOAD_H */
