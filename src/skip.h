/*
 * skip.h - empty-space skipping over a pyramid of bricks (internal).
 *
 * A brick (CB_BRICK^3 voxels) is empty for a frame when every table entry
 * its voxels can select (its value range; with the one-voxel halo for
 * trilinear sampling) is the identity: zero opacity, so t = 1 and ca = 0.
 * Compositing such a sample leaves a ray unchanged bit for bit in both
 * orders (c * 1 + 0 and c + T * 0, T * 1), so skipping it is exact: images
 * with and without skipping are identical, in every traversal and loop.
 *
 * Aligned blocks of 2^k bricks whose bricks are all empty form an octree;
 * per brick, f->leap_shift (frame.h) holds the size of the largest empty
 * block around it, so one lookup per sample tells a ray how far it may
 * jump. The jump itself is checked on the float positions the loops
 * compute (cb__leap, and leap16/leap8 in the vector loops), not on the
 * exact line: no margin, no double precision.
 */
#ifndef CUBOID_SKIP_H
#define CUBOID_SKIP_H

#include "frame.h"

/* Bytes cb__leap_build needs for vol. */
size_t cb__leap_bytes(const cb_volume *vol);

/*
 * Builds f->leap_shift (frame.h) in mem (cb__leap_bytes): a brick is empty
 * when every table entry its range can select (with the halo for
 * trilinear sampling) is the identity; an aligned block of 2^k bricks is
 * empty when its 8 octants are (parts outside the volume hold no samples,
 * so they count as empty). Runs its tasks over pf (NULL: serially).
 * Returns the number of empty bricks.
 */
size_t cb__leap_build(uint8_t *mem, const cb_volume *vol, cb__frame *f,
		      const cb_parallel_for *pf);

/* Whether a frame of vol with empty_bricks empty bricks should skip
 * (CB_SKIP_AUTO): where the samples it saves pay for the lookups (skip.c
 * has the rule, docs/BENCHMARKS.md section 4 the measurements). */
int cb__leap_pays(const cb_volume *vol, size_t empty_bricks);

/* Whether every sample of the box [lo, hi) (voxel coordinates) lies in
 * an empty brick of f (f->leap_shift set). */
int cb__leap_box_empty(const cb__frame *f, const int lo[3], const int hi[3]);

/* The first sample >= n (and <= n_end) that does not lie in an empty
 * block: cb__leap until it stops moving (the frame's empty blocks only,
 * whatever the ray's value: cur = -1). */
static inline int32_t cb__leap_through(const cb__frame *f, const float p0[3],
				       const float r[3], int32_t n,
				       int32_t n_end, long long *leapt)
{
	while (n < n_end) {
		const int32_t m = cb__leap(f, p0, r, n, n_end, -1.0f);
		if (m == n)
			break;
		*leapt += m - n;
		n = m;
	}
	return n;
}

#endif
