/*
 * slab.c - one volume across processes: a frame in slabs of z
 * (cuboid_slab.h, cb_render_slab). The ray's split is cb__slab_narrow
 * (ray_slab.c) and its hand-over cb__put_ray (frame.h); this file checks
 * a slab pass and runs it as a frame of its own.
 */
#include "camera.h"
#include "frame.h"
#include "slab.h"

#include <math.h>
#include <string.h>

int cb_slab_halo(const cb_render_params *params)
{
	if (params && params->blend == CB_BLEND_ISO)
		return 3 + (int)ceil(params->sample_distance);
	return 2;
}

void cb_slab_bounds(int nz, int count, int k, int *z0, int *z1)
{
	*z0 = (int)((long long)k * nz / count);
	*z1 = (int)((long long)(k + 1) * nz / count);
}

int cb_slab_directions(const cb_volume *vol, const cb_render_params *params)
{
	cb__frame f;
	memset(&f, 0, sizeof f);
	cb__camera_setup(&params->camera, vol, params->sample_distance, &f);
	/* the walk's direction: only back-to-front compositing starts at
	 * the far end (render.c's choice of mode) */
	f.mode = params->compositing == CB_FRONT_TO_BACK ||
			 params->blend != CB_BLEND_COMPOSITE
		     ? CB__MODE_FTB
		     : CB__MODE_BTF;
	return cb__slab_directions(&f);
}

int cb_render_slab(const cb_volume *vol, const cb_render_params *params,
		   const cb_parallel_for *pf, const cb_slab *slab,
		   cb_render_stats *stats, cb_error *err)
{
	int rc = cb__render_begin(vol, params, stats, err);
	if (rc)
		return rc;
	if (!slab || !slab->state_out)
		return cb_error_set(err, CB_E_INVALID,
				    "slab: no state to write");
	if (slab->direction != CB_SLAB_UP && slab->direction != CB_SLAB_DOWN)
		return cb_error_set(err, CB_E_INVALID,
				    "slab: direction %d is neither up nor down",
				    slab->direction);
	const int nz = vol->dims[2];
	if (slab->row0 < 0 || slab->rows < 0 ||
	    slab->row0 + slab->rows > params->camera.height ||
	    (slab->rows == 0 && slab->row0 != 0))
		return cb_error_set(
		    err, CB_E_INVALID, "slab: rows %d..%d outside 0..%d",
		    slab->row0, slab->row0 + slab->rows, params->camera.height);
	if (!(0 <= slab->z0 && slab->z0 <= slab->z1 && slab->z1 <= nz))
		return cb_error_set(err, CB_E_INVALID,
				    "slab: slices %d..%d outside 0..%d",
				    slab->z0, slab->z1, nz);
	if (slab->z0 < slab->z1) {
		const int h = cb_slab_halo(params);
		const int lo = slab->z0 - h < -1 ? -1 : slab->z0 - h;
		const int hi = slab->z1 + h > nz + 1 ? nz + 1 : slab->z1 + h;
		if (lo < vol->slice_lo || hi > vol->slice_hi)
			return cb_error_set(
			    err, CB_E_INVALID,
			    "slab: slices %d..%d with their halo need %d..%d; "
			    "the volume holds %d..%d",
			    slab->z0, slab->z1, lo, hi, vol->slice_lo,
			    vol->slice_hi);
	}
	return cb__render_frame(vol, params, pf, slab, NULL, stats, err);
}
