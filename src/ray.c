/*
 * ray.c - the definition of a ray: first sample, step and sample interval.
 *
 * Samples sit at whole multiples k of the step from the eye (perspective)
 * or from the image plane through the eye (orthographic), k >= 0, so that
 * an orbiting camera does not make the sampling shimmer. The far-most
 * sample inside the box becomes p0 (n = 0, k = k_far) and sample n is
 * pos(n) = p0 - n * r in float (frame.h).
 *
 * The interval [n, n_end) is then decided on the float positions that the
 * kernels will really compute, not on the exact line: a sample is valid iff
 * 0 <= pos < dims on every axis and, for perspective rays, pos lies on the
 * far side of the eye on every axis along which the ray moves (the eye's
 * side test in float). Each condition is monotone in n (each coordinate is
 * a monotone function of n in float), so the valid samples form one
 * interval, found from the exact solution with a short gallop and binary
 * search. The eye-side condition only drops samples within rounding
 * distance of the eye; it guarantees what cuboid order relies on: along
 * every axis a ray's samples move toward the eye, never past it.
 *
 * Rows of rays are set up in batches by ray_rows.c, with the same
 * operations.
 */
#include "frame.h"
#include "kernel.h"
#include "ray_line.h"

#include <math.h>
#include <string.h>

/*
 * Narrows the samples [*lo, *end) to the kept side of every clip plane,
 * on the exact line o + k r (voxel units; sample n at k = k0 + n front to
 * back, k0 - n back to front): the interval is one interval still, a
 * function of the pixel alone, so every traversal gets it. Returns 0 when
 * no sample is left.
 */
static int clip_interval(const cb__frame *f, const double o[3],
			 const double r[3], int32_t k0, int near_first,
			 int32_t *lo, int32_t *end)
{
	for (int p = 0; p < f->nclip; p++) {
		const double *q = f->clip[p];
		/* s(k) = at0 + k slope: kept where s >= 0 */
		const double at0 =
		    q[0] * o[0] + q[1] * o[1] + q[2] * o[2] + q[3];
		const double slope = q[0] * r[0] + q[1] * r[1] + q[2] * r[2];
		if (slope == 0.0) {
			if (!(at0 >= 0.0))
				return 0;
			continue;
		}
		const double kc = -at0 / slope; /* s(kc) = 0 */
		/* the kept k: k >= kc (slope > 0) or k <= kc; as samples n:
		 * front to back n = k - k0, back to front n = k0 - k */
		const int keep_up = (slope > 0.0) == (near_first != 0);
		const double nc =
		    near_first ? kc - (double)k0 : (double)k0 - kc;
		if (keep_up) { /* n >= nc */
			const double first = ceil(nc);
			if (first > (double)*lo)
				*lo = first >= (double)*end ? *end
							    : (int32_t)first;
		} else { /* n <= nc */
			const double past = floor(nc) + 1.0;
			if (past < (double)*end)
				*end =
				    past <= (double)*lo ? *lo : (int32_t)past;
		}
		if (*lo >= *end)
			return 0;
	}
	return 1;
}

void cb__ray_interval(const cb__frame *f, const ray_line *l, cb__ray *ray)
{
	ray->c[0] = ray->c[1] = ray->c[2] = 0.0f;
	ray->c[3] = 1.0f; /* transmittance, front to back */
	ray->n = ray->n_end = 0;
	const double *o = l->o, *r = l->r, *inv_r = l->inv_r;

	/* Exact intersection of o + k r with the box [box_lo, box_hi) (the
	 * volume, or its crop), k >= 0. */
	double kmin = 0.0, kmax = INFINITY;
	for (int a = 0; a < 3; a++) {
		const double blo = f->box_lo[a], bhi = f->box_hi[a];
		if (r[a] == 0.0) {
			if (o[a] < blo || o[a] >= bhi)
				return;
			continue;
		}
		double k1 = (blo - o[a]) * inv_r[a];
		double k2 = (bhi - o[a]) * inv_r[a];
		if (k1 > k2) {
			double t = k1;
			k1 = k2;
			k2 = t;
		}
		kmin = k1 > kmin ? k1 : kmin;
		kmax = k2 < kmax ? k2 : kmax;
	}
	/* A little slack: the float test below has the last word. */
	kmax += 1.0;
	kmin -= 1.0;
	if (kmin < 0.0)
		kmin = 0.0;
	if (!(kmax >= kmin))
		return;
	if (kmax > (double)INT32_MAX / 2)
		kmax = (double)INT32_MAX / 2;
	const int32_t k_far = (int32_t)floor(kmax);
	const int32_t k_near = (int32_t)ceil(kmin);
	if (k_near > k_far)
		return;
	/* Back to front, sample n is at k = k_far - n; front to back at
	 * k = k_near + n (same points, walked the other way). */
	const int near_first = cb__near_first(f);
	const int32_t k0 = near_first ? k_near : k_far;
	float p0[3], rf[3];
	for (int a = 0; a < 3; a++) {
		p0[a] = (float)(o[a] + (double)k0 * r[a]);
		rf[a] = near_first ? -(float)r[a] : (float)r[a];
	}

	/* Samples n in [0, k_far - k_near], narrowed per axis. */
	int32_t lo = 0, hi = k_far - k_near; /* inclusive */
	for (int a = 0; a < 3 && lo <= hi; a++) {
		const float dim = f->box_hi[a], base = f->box_lo[a];
		if (rf[a] == 0.0f) {
			/* Constant coordinate: all samples or none. */
			if (!(p0[a] >= base && p0[a] < dim))
				return;
			continue;
		}
		/* only a guess for the search: 1 / rf to rounding */
		const double inv = near_first ? -inv_r[a] : inv_r[a];
		const double far_guess = ((double)p0[a] - dim) * inv;
		const double near_guess = ((double)p0[a] - base) * inv;
		int32_t end;
		if (rf[a] > 0.0f) {
			/* pos decreases with n: valid from pos < dim on,
			 * until pos < base. */
			lo = first_where(p0[a], rf[a], POS_LT, dim, lo, hi,
					 far_guess);
			end = first_where(p0[a], rf[a], POS_LT, base, lo, hi,
					  near_guess);
		} else {
			/* pos increases with n: valid from pos >= base on,
			 * until pos >= dim. */
			lo = first_where(p0[a], rf[a], POS_GE, base, lo, hi,
					 near_guess);
			end = first_where(p0[a], rf[a], POS_GE, dim, lo, hi,
					  far_guess);
		}
		if (!f->ortho && lo < end) {
			/* The eye side: back to front the samples approach the
			 * eye (a prefix of n is valid), front to back they
			 * leave it (a suffix is). */
			const float eye = f->eye_voxel[a];
			const double g = ((double)p0[a] - eye) * inv;
			if (!near_first) {
				int32_t e =
				    first_where(p0[a], rf[a],
						rf[a] > 0.0f ? POS_LT : POS_GT,
						eye, lo, end - 1, g);
				end = e < end ? e : end;
			} else {
				lo = first_where(p0[a], rf[a],
						 rf[a] > 0.0f ? POS_LE : POS_GE,
						 eye, lo, end - 1, g);
			}
		}
		hi = end - 1;
	}
	if (lo > hi)
		return;
	int32_t end = hi + 1;
	if (f->nclip && !clip_interval(f, o, r, k0, near_first, &lo, &end))
		return;
	for (int a = 0; a < 3; a++) {
		ray->p0[a] = p0[a];
		ray->r[a] = rf[a];
	}
	ray->n = lo;
	ray->n_end = end;
	if (f->blend != CB_BLEND_COMPOSITE) /* cb__resolve's sample count */
		ray->c[1] = (float)(f->blend == CB_BLEND_ISO ? lo : end - lo);
}

void cb__ray_setup(const cb__frame *f, int px, int py, cb__ray *ray)
{
	ray_line l;
	line_of(f, (double)px, (double)(py + f->row0), &l);
	cb__ray_interval(f, &l, ray);
	if (f->slab)
		cb__slab_narrow(f, px, py, ray);
}
