/*
 * cuboid_slab.h - one volume across processes: a frame rendered in slabs
 * of z, each by the process that holds that slab of the volume, with the
 * same bytes as cb_render (docs/SCALING.md, "One volume across MPI
 * ranks"). The volumes are cuboid.h's, slab volumes among them
 * (cb_volume.slab, cb_volume_keep_slices, cb_load_options.slices_set).
 */
#ifndef CUBOID_SLAB_PUBLIC_H
#define CUBOID_SLAB_PUBLIC_H

#include "cuboid.h"

#ifdef __cplusplus
extern "C" {
#endif

/*
 * A frame in slabs of z (docs/SCALING.md, "One volume across MPI ranks").
 * Every ray's samples n (sample n at p0 - n r, frame's contract) are
 * split by their z, computed in float exactly as the kernels compute it:
 * a slab [z0, z1) takes the samples whose z lies there. z is monotone in
 * n, so a ray crosses the slabs in one order: increasing z for the rays
 * whose samples walk toward +z, and those parallel to the planes (all of
 * their samples in one slab), the up sweep; decreasing z for the others,
 * the down sweep. A ray's state (4 floats) leaves one slab and enters the
 * next; passing through every slab of its sweep in order, it takes the
 * single walk's samples in the single walk's order with the same float
 * operations, so the pixels are cb_render's, byte for byte. A ray whose
 * walk stopped (early termination, MIP's top, iso's surface) takes no
 * more samples; one with none in a slab passes it unchanged.
 */
#define CB_SLAB_UP 1
#define CB_SLAB_DOWN 2

typedef struct cb_slab {
	int z0, z1;	       /* the slab: 0 <= z0 <= z1 <= dims[2] */
	int direction;	       /* CB_SLAB_UP or CB_SLAB_DOWN: the sweep whose
				  rays this pass takes; the others' states pass
				  unchanged */
	int row0, rows;	       /* the image rows [row0, row0 + rows) only, a
				  band (pipelining); rows 0: all; the arrays
				  below hold the band's rows (height = rows) */
	const float *state_in; /* width * height * 4 floats, row-major: each
				  ray's state from the slabs before this one
				  in its sweep (for the down sweep's first
				  slab, the up sweep's last states); NULL
				  where no ray has crossed a slab yet */
	float *state_out;      /* the same, leaving this slab (may be
				  state_in) */
	uint8_t *carried_out;  /* NULL, or width * height bytes: 1 where the
				  ray is of this sweep and has samples in this
				  slab or the ones before it, 0 elsewhere: the
				  states the next slab of the sweep (or the
				  pixels) read, all that need to be passed on
				  to it (the same rays as its a > n) */
	uint8_t *rgb;	       /* NULL, or width * height * 3 bytes: every
				  pixel from its state leaving this slab,
				  for the last slab of the last sweep (an
				  empty slab z0 = z1 = dims[2] after an up
				  sweep resolves without sampling) */
} cb_slab;

/*
 * Renders the part of every ray of params' frame that lies in slab (see
 * above): vol may be a slab volume that holds the slices [z0 - h, z1 + h)
 * (h = cb_slab_halo(params), clamped to the border slices) with the
 * whole volume's dims, spacing, orientation and value_lo, value_hi. No
 * empty-space skipping (exact either way). The bands of rows of a pass
 * may be rendered in any order, each with its part of the arrays.
 * Returns cb_render's errors, and CB_E_INVALID for a slab outside the
 * volume, rows outside the image, a direction not one of the two, no
 * state_out, or slices that vol does not hold.
 */
int cb_render_slab(const cb_volume *vol, const cb_render_params *params,
		   const cb_parallel_for *pf, const cb_slab *slab,
		   cb_render_stats *stats, cb_error *err);

/* The sweeps a frame of params needs, CB_SLAB_UP | CB_SLAB_DOWN bits: one
 * for an orthographic frame, perhaps both for perspective. */
int cb_slab_directions(const cb_volume *vol, const cb_render_params *params);

/* The slices either side of a slab that its samples read with params: 2
 * (trilinear corners and their gradients); iso 3 + ceil(sample_distance),
 * for the sample before a crossing and the gradient between (one step,
 * at most sample_distance slices, into an earlier slab). */
int cb_slab_halo(const cb_render_params *params);

/* Counts the voxels of each value in the slices [z0, z1) of vol into out
 * (cleared first): a slab volume's share of the whole volume's histogram
 * when [z0, z1) is its own slab (not the halo), so that the ranks' counts
 * add up to it. CB_E_INVALID for slices vol does not hold. */
int cb_volume_histogram_slices(const cb_volume *vol, int z0, int z1,
			       uint64_t out[256], cb_error *err);

/* Slab k of count over nz slices: [k nz / count, (k + 1) nz / count). */
void cb_slab_bounds(int nz, int count, int k, int *z0, int *z1);

#ifdef __cplusplus
}
#endif

#endif /* CUBOID_SLAB_PUBLIC_H */
