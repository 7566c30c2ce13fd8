/*
 * skip.h - empty-space skipping over a grid of cuboids (internal).
 *
 * A cuboid is empty for a frame when every table entry its voxels can
 * select (its value range; with the one-voxel halo for trilinear sampling)
 * is the identity: zero opacity, so t = 1 and ca = 0. Compositing such a
 * sample leaves a ray unchanged bit for bit in both orders (c * 1 + 0 and
 * c + T * 0, T * 1), so skipping it is exact: images with and without
 * skipping are identical, in every traversal.
 */
#ifndef CUBOID_SKIP_H
#define CUBOID_SKIP_H

#include "frame.h"

typedef struct cb_grid {
	int size[3];		   /* cuboid size in voxels */
	int count[3];		   /* cuboids per axis */
	const uint16_t *col_of[3]; /* voxel coordinate -> cuboid column */
	const uint8_t *empty;	   /* per cuboid, x fastest */
} cb_grid;

/* Bytes cb_grid_build needs for a grid of this size over dims voxels. */
size_t cb_grid_bytes(const int dims[3], const int size[3]);

/*
 * Builds the grid of cuboids of `size` over the volume in mem
 * (cb_grid_bytes), deciding emptiness from the volume's per-cuboid ranges
 * and the frame's table: a grid cuboid is empty iff every metadata cuboid
 * it overlaps is.
 */
void cb_grid_build(cb_grid *g, void *mem, const cb_volume *vol,
		   const cb_frame *f, const int size[3]);

/*
 * First sample index >= n (and <= n_end) whose cuboid is not empty: skips
 * the samples of empty cuboids, several at a time. Exact (see above).
 */
int32_t cb_skip_forward(const cb_grid *g, const float p0[3], const float r[3],
			int32_t n, int32_t n_end);

/* One past the last sample index in [n, n_end) whose cuboid is not empty
 * (n if none): the trailing empty samples of a ray. */
int32_t cb_skip_backward(const cb_grid *g, const float p0[3], const float r[3],
			 int32_t n, int32_t n_end);

/* Cuboid index of sample n (x fastest). */
static inline int32_t cb_grid_index(const cb_grid *g, const float p0[3],
				    const float r[3], int32_t n)
{
	int c[3];
	for (int a = 0; a < 3; a++)
		c[a] = g->col_of[a][(int)cb_pos(p0[a], r[a], n)];
	return (c[2] * g->count[1] + c[1]) * g->count[0] + c[0];
}

#endif
