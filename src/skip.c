/*
 * skip.c - empty-space skipping (see skip.h for why it is exact).
 *
 * A jump over an empty cuboid is computed on the exact line through the
 * float samples and kept 1/16 voxel short of the cuboid's boundary, far
 * more than the float error of a sample position (a few ulps of at most
 * 2 * 16384, i.e. < 0.008): every sample jumped over lies in the cuboid.
 * When the jump cannot advance, one sample is skipped (its cuboid was just
 * looked up and is empty), so the walk always progresses.
 */
#include "skip.h"

#include <math.h>
#include <string.h>

#define SAFE 0.0625 /* voxels kept between a jump and a boundary */

size_t cb_grid_bytes(const int dims[3], const int size[3])
{
	size_t bytes = 0, cells = 1;
	for (int a = 0; a < 3; a++) {
		bytes += (size_t)dims[a] * sizeof(uint16_t);
		cells *= (size_t)((dims[a] + size[a] - 1) / size[a]);
	}
	return bytes + cells;
}

/* Whether table entries lo..hi (inclusive) are all the identity. */
static int all_identity(const int32_t *opaque_before, int lo, int hi)
{
	return opaque_before[hi + 1] - opaque_before[lo] == 0;
}

void cb_grid_build(cb_grid *g, void *mem, const cb_volume *vol,
		   const cb_frame *f, const int size[3])
{
	uint8_t *p = mem;
	for (int a = 0; a < 3; a++) {
		g->size[a] = size[a];
		g->count[a] = (f->dims[a] + size[a] - 1) / size[a];
		uint16_t *col = (uint16_t *)(void *)p;
		for (int v = 0; v < f->dims[a]; v++)
			col[v] = (uint16_t)(v / size[a]);
		g->col_of[a] = col;
		p += (size_t)f->dims[a] * sizeof(uint16_t);
	}
	uint8_t *empty = p;
	g->empty = empty;

	/* Prefix counts of non-identity entries, for O(1) range tests. */
	const int linear = f->interp == CB_INTERP_LINEAR;
	const int size_t_ = linear ? CB_LINEAR_TABLE_SIZE : 256;
	int32_t opaque_before[CB_LINEAR_TABLE_SIZE + 1];
	opaque_before[0] = 0;
	for (int i = 0; i < size_t_; i++)
		opaque_before[i + 1] =
		    opaque_before[i] + (f->table[i].t != 1.0f);

	/* Metadata cuboids overlapped by each grid cuboid. */
	const int *mc = vol->cuboid, *mn = vol->ncuboids;
	for (int cz = 0; cz < g->count[2]; cz++)
		for (int cy = 0; cy < g->count[1]; cy++)
			for (int cx = 0; cx < g->count[0]; cx++) {
				int c[3] = {cx, cy, cz}, m0[3], m1[3];
				for (int a = 0; a < 3; a++) {
					int lo = c[a] * size[a];
					int hi = lo + size[a] - 1;
					hi = hi < f->dims[a] - 1
						 ? hi
						 : f->dims[a] - 1;
					m0[a] = lo / mc[a];
					m1[a] = hi / mc[a];
				}
				int is_empty = 1;
				for (int z = m0[2]; z <= m1[2] && is_empty; z++)
					for (int y = m0[1];
					     y <= m1[1] && is_empty; y++)
						for (int x = m0[0]; x <= m1[0];
						     x++) {
							const cb_range *r =
							    &vol->ranges
								 [((size_t)z *
								       mn[1] +
								   (size_t)y) *
								      mn[0] +
								  (size_t)x];
							int lo =
							    linear
								? r->lo_halo * 4
								: r->lo;
							int hi =
							    linear
								? r->hi_halo * 4
								: r->hi;
							if (!all_identity(
								opaque_before,
								lo, hi)) {
								is_empty = 0;
								break;
							}
						}
				*empty++ = (uint8_t)is_empty;
			}
}

/*
 * How many further samples (k) after n, walking in direction dir (+1
 * forward, -1 backward), provably lie in the cuboid [lo, hi) that sample n
 * lies in: the exact line through them stays SAFE inside every boundary.
 * Negative when none is provable.
 */
static double further_inside(const float p0[3], const float r[3], int32_t n,
			     const int lo[3], const int hi[3], int dir)
{
	double limit = INFINITY;
	for (int a = 0; a < 3; a++) {
		if (r[a] == 0.0f)
			continue; /* pos = p0 exactly: the same cell */
		const double rr = (double)r[a] * dir;
		/* pos(n + dir k) = start - k rr on the exact line */
		const double start = (double)p0[a] - (double)n * r[a];
		double k;
		if (rr > 0.0) { /* moving down: toward lo, away from hi */
			if (start > hi[a] - SAFE)
				return -1.0;
			k = (start - (lo[a] + SAFE)) / rr;
		} else { /* moving up: toward hi, away from lo */
			if (start < lo[a] + SAFE)
				return -1.0;
			k = ((hi[a] - SAFE) - start) / -rr;
		}
		limit = k < limit ? k : limit;
	}
	return limit;
}

static int32_t skip(const cb_grid *g, const float p0[3], const float r[3],
		    int32_t n, int32_t stop, int dir)
{
	/* forward: n in [n, stop); backward: n in (stop, n] */
	while (dir > 0 ? n < stop : n > stop) {
		int c[3], lo[3], hi[3];
		for (int a = 0; a < 3; a++) {
			c[a] = g->col_of[a][(int)cb_pos(p0[a], r[a], n)];
			lo[a] = c[a] * g->size[a];
			hi[a] = lo[a] + g->size[a];
		}
		if (!g->empty[(c[2] * g->count[1] + c[1]) * g->count[0] + c[0]])
			return n;
		/* sample n and the k after it are in this empty cuboid */
		const double k = further_inside(p0, r, n, lo, hi, dir);
		int64_t step = 1;
		if (k > (double)INT32_MAX)
			step = INT32_MAX;
		else if (k >= 0.0)
			step = (int64_t)floor(k) + 1;
		int64_t next = (int64_t)n + dir * step;
		if (dir > 0)
			n = next < stop ? (int32_t)next : stop;
		else
			n = next > stop ? (int32_t)next : stop;
	}
	return n;
}

int32_t cb_skip_forward(const cb_grid *g, const float p0[3], const float r[3],
			int32_t n, int32_t n_end)
{
	return skip(g, p0, r, n, n_end, 1);
}

int32_t cb_skip_backward(const cb_grid *g, const float p0[3], const float r[3],
			 int32_t n, int32_t n_end)
{
	if (n >= n_end)
		return n;
	int32_t last = skip(g, p0, r, n_end - 1, n - 1, -1);
	return last + 1;
}
