/*
 * ray_line.h - what ray.c and ray_slab.c share of a ray's set-up: the
 * float searches for where a predicate on the sample positions starts to
 * hold, and the double-precision line of a pixel. Inline: every user
 * computes the same bits with the same operations.
 */
#ifndef CUBOID_RAY_LINE_H
#define CUBOID_RAY_LINE_H

#include "frame.h"

#include <math.h>
#include <stdint.h>

enum pred { POS_LT, POS_GE, POS_GT, POS_LE };

static inline int holds(enum pred op, float pos, float bound)
{
	switch (op) {
	case POS_LT:
		return pos < bound;
	case POS_GE:
		return pos >= bound;
	case POS_GT:
		return pos > bound;
	default:
		return pos <= bound;
	}
}

/*
 * Smallest n in [lo, hi] where pred(pos(n), bound) holds, or hi + 1 if it
 * never does. pred must be monotone in n (false ... false true ... true),
 * which the callers ensure by choosing the predicate from the sign of r.
 * guess is where the exact line crosses the bound.
 */
static inline __attribute__((always_inline)) int32_t
first_where(float p0, float r, enum pred op, float bound, int32_t lo,
	    int32_t hi, double guess)
{
	if (lo > hi)
		return hi + 1;
	int64_t g = (guess != guess)	 ? lo
		    : guess < (double)lo ? lo
		    : guess > (double)hi ? hi
					 : (int64_t)guess;
	/* Nearly always the crossing is at g or g + 1 (float rounding moves
	 * it by a fraction of a step). Testing g - 1, g and g + 1 at once
	 * settles that without a branch on which way rounding went, which
	 * mispredicts half the time and dominated a ray's set-up. */
	if (g > lo && g < hi) {
		const int before =
		    holds(op, cb__pos(p0, r, (int32_t)g - 1), bound);
		const int at = holds(op, cb__pos(p0, r, (int32_t)g), bound);
		const int after =
		    holds(op, cb__pos(p0, r, (int32_t)g + 1), bound);
		if ((!before) & after)
			return (int32_t)g + !at;
	}
	/* Bracket: a = last index known false (or lo - 1), b = first known
	 * true (or hi + 1). */
	int64_t a, b;
	if (holds(op, cb__pos(p0, r, (int32_t)g), bound)) {
		b = g;
		int64_t step = 1;
		a = b - step;
		while (a >= lo &&
		       holds(op, cb__pos(p0, r, (int32_t)a), bound)) {
			b = a;
			step *= 2;
			a = b - step;
		}
		if (a < lo)
			a = lo - 1;
	} else {
		a = g;
		int64_t step = 1;
		b = a + step;
		while (b <= hi &&
		       !holds(op, cb__pos(p0, r, (int32_t)b), bound)) {
			a = b;
			step *= 2;
			b = a + step;
		}
		if (b > hi)
			b = hi + 1;
	}
	while (b - a > 1) {
		int64_t m = a + (b - a) / 2;
		if (holds(op, cb__pos(p0, r, (int32_t)m), bound))
			b = m;
		else
			a = m;
	}
	return (int32_t)b;
}

/* The ray's line in voxel coordinates: origin o and step r (o + k r is
 * the k-th sample from the eye), and 1 / r. */
typedef struct ray_line {
	double o[3], r[3], inv_r[3];
} ray_line;

/*
 * The double-precision part of a ray's set-up, in which the divisions and
 * the square root are most of its cost. A pure function of the pixel, so
 * the batched set-up (cb__ray_setup_row) runs it for many pixels at once,
 * with the same operations in the same order (IEEE arithmetic, no fused
 * multiply-add): the same bits as one at a time.
 */
static inline __attribute__((always_inline)) void
line_of(const cb__frame *f, double px, double py, ray_line *l)
{
	const double sx = (px + 0.5 - 0.5 * f->width) * f->pixel_size;
	const double sy = (0.5 * f->image_height - (py + 0.5)) * f->pixel_size;
	double origin_w[3], dir_w[3];
	for (int a = 0; a < 3; a++) {
		if (f->ortho) {
			origin_w[a] =
			    f->eye[a] + sx * f->right[a] + sy * f->up[a];
			dir_w[a] = f->fwd[a];
		} else {
			origin_w[a] = f->eye[a];
			dir_w[a] = f->fwd[a] + sx * f->right[a] + sy * f->up[a];
		}
	}
	const double inv_len =
	    1.0 / sqrt(dir_w[0] * dir_w[0] + dir_w[1] * dir_w[1] +
		       dir_w[2] * dir_w[2]);
	/* In voxel coordinates (world / spacing), per step. */
	for (int a = 0; a < 3; a++) {
		l->o[a] = origin_w[a] * f->inv_spacing[a];
		l->r[a] = dir_w[a] * inv_len * f->step_voxels[a];
		l->inv_r[a] = 1.0 / l->r[a]; /* inf for r = 0, unused then */
	}
}

/* The rest of a ray's set-up from its line l (ray.c): the float samples
 * and their interval, narrowed by the frame's box and clip planes. */
void cb__ray_interval(const cb__frame *f, const ray_line *l, cb__ray *ray);

#endif /* CUBOID_RAY_LINE_H */
