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
 */
#include "frame.h"

#include <math.h>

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
		    holds(op, cb_pos(p0, r, (int32_t)g - 1), bound);
		const int at = holds(op, cb_pos(p0, r, (int32_t)g), bound);
		const int after =
		    holds(op, cb_pos(p0, r, (int32_t)g + 1), bound);
		if ((!before) & after)
			return (int32_t)g + !at;
	}
	/* Bracket: a = last index known false (or lo - 1), b = first known
	 * true (or hi + 1). */
	int64_t a, b;
	if (holds(op, cb_pos(p0, r, (int32_t)g), bound)) {
		b = g;
		int64_t step = 1;
		a = b - step;
		while (a >= lo && holds(op, cb_pos(p0, r, (int32_t)a), bound)) {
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
		       !holds(op, cb_pos(p0, r, (int32_t)b), bound)) {
			a = b;
			step *= 2;
			b = a + step;
		}
		if (b > hi)
			b = hi + 1;
	}
	while (b - a > 1) {
		int64_t m = a + (b - a) / 2;
		if (holds(op, cb_pos(p0, r, (int32_t)m), bound))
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
 * the batched set-up (cb_ray_setup_row) runs it for many pixels at once,
 * with the same operations in the same order (IEEE arithmetic, no fused
 * multiply-add): the same bits as one at a time.
 */
static inline __attribute__((always_inline)) void
line_of(const cb_frame *f, double px, double py, ray_line *l)
{
	const double sx = (px + 0.5 - 0.5 * f->width) * f->pixel_size;
	const double sy = (0.5 * f->height - (py + 0.5)) * f->pixel_size;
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

/* The rest of the set-up: the float samples and their interval. */
static void interval_of(const cb_frame *f, const ray_line *l, cb_ray *ray)
{
	ray->c[0] = ray->c[1] = ray->c[2] = 0.0f;
	ray->c[3] = 1.0f; /* transmittance, front to back */
	ray->n = ray->n_end = 0;
	const double *o = l->o, *r = l->r, *inv_r = l->inv_r;

	/* Exact intersection of o + k r with the box [0, dims), k >= 0. */
	double kmin = 0.0, kmax = INFINITY;
	for (int a = 0; a < 3; a++) {
		if (r[a] == 0.0) {
			if (o[a] < 0.0 || o[a] >= f->dims[a])
				return;
			continue;
		}
		double k1 = (0.0 - o[a]) * inv_r[a];
		double k2 = ((double)f->dims[a] - o[a]) * inv_r[a];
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
	const int ftb = f->ftb;
	const int32_t k0 = ftb ? k_near : k_far;
	float p0[3], rf[3];
	for (int a = 0; a < 3; a++) {
		p0[a] = (float)(o[a] + (double)k0 * r[a]);
		rf[a] = ftb ? -(float)r[a] : (float)r[a];
	}

	/* Samples n in [0, k_far - k_near], narrowed per axis. */
	int32_t lo = 0, hi = k_far - k_near; /* inclusive */
	for (int a = 0; a < 3 && lo <= hi; a++) {
		const float dim = (float)f->dims[a];
		if (rf[a] == 0.0f) {
			/* Constant coordinate: all samples or none. */
			if (!(p0[a] >= 0.0f && p0[a] < dim))
				return;
			continue;
		}
		/* only a guess for the search: 1 / rf to rounding */
		const double inv = ftb ? -inv_r[a] : inv_r[a];
		const double far_guess = ((double)p0[a] - dim) * inv;
		const double near_guess = (double)p0[a] * inv;
		int32_t end;
		if (rf[a] > 0.0f) {
			/* pos decreases with n: valid from pos < dim on,
			 * until pos < 0. */
			lo = first_where(p0[a], rf[a], POS_LT, dim, lo, hi,
					 far_guess);
			end = first_where(p0[a], rf[a], POS_LT, 0.0f, lo, hi,
					  near_guess);
		} else {
			/* pos increases with n: valid from pos >= 0 on,
			 * until pos >= dim. */
			lo = first_where(p0[a], rf[a], POS_GE, 0.0f, lo, hi,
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
			if (!ftb) {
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
	for (int a = 0; a < 3; a++) {
		ray->p0[a] = p0[a];
		ray->r[a] = rf[a];
	}
	ray->n = lo;
	ray->n_end = end;
}

void cb_ray_setup(const cb_frame *f, int px, int py, cb_ray *ray)
{
	ray_line l;
	line_of(f, (double)px, (double)py, &l);
	interval_of(f, &l, ray);
}

#define ROW_BATCH 16

/* Lines of the count (<= ROW_BATCH) pixels px[i] of row py, one at a
 * time. */
static void lines_plain(const cb_frame *f, const double *px, double py,
			ray_line *l, int count)
{
	for (int i = 0; i < count; i++)
		line_of(f, px[i], py, &l[i]);
}

#if defined(__x86_64__) || defined(__i386__)
#include <immintrin.h>

/*
 * The same lines four pixels per instruction: line_of's operations in
 * line_of's order (each a correctly rounded IEEE operation, as in scalar
 * code), so every lane gets line_of's bits.
 */
__attribute__((target("avx2"))) static void lines_avx2(const cb_frame *f,
						       const double *px,
						       double py, ray_line *l,
						       int count)
{
	const __m256d half = _mm256_set1_pd(0.5), one = _mm256_set1_pd(1.0);
	const __m256d hw = _mm256_set1_pd(0.5 * f->width);
	const __m256d ps = _mm256_set1_pd(f->pixel_size);
	const double sy = (0.5 * f->height - (py + 0.5)) * f->pixel_size;
	for (int i = 0; i < count; i += 4) { /* px has room for 4 past */
		const __m256d x = _mm256_loadu_pd(px + i);
		const __m256d sx = _mm256_mul_pd(
		    _mm256_sub_pd(_mm256_add_pd(x, half), hw), ps);
		__m256d origin[3], dir[3];
		for (int a = 0; a < 3; a++) {
			if (f->ortho) {
				origin[a] = _mm256_add_pd(
				    _mm256_add_pd(
					_mm256_set1_pd(f->eye[a]),
					_mm256_mul_pd(
					    sx, _mm256_set1_pd(f->right[a]))),
				    _mm256_set1_pd(sy * f->up[a]));
				dir[a] = _mm256_set1_pd(f->fwd[a]);
			} else {
				origin[a] = _mm256_set1_pd(f->eye[a]);
				dir[a] = _mm256_add_pd(
				    _mm256_add_pd(
					_mm256_set1_pd(f->fwd[a]),
					_mm256_mul_pd(
					    sx, _mm256_set1_pd(f->right[a]))),
				    _mm256_set1_pd(sy * f->up[a]));
			}
		}
		const __m256d sq =
		    _mm256_add_pd(_mm256_add_pd(_mm256_mul_pd(dir[0], dir[0]),
						_mm256_mul_pd(dir[1], dir[1])),
				  _mm256_mul_pd(dir[2], dir[2]));
		const __m256d inv_len = _mm256_div_pd(one, _mm256_sqrt_pd(sq));
		_Alignas(32) double o[3][4], r[3][4], inv_r[3][4];
		for (int a = 0; a < 3; a++) {
			const __m256d oa = _mm256_mul_pd(
			    origin[a], _mm256_set1_pd(f->inv_spacing[a]));
			const __m256d ra =
			    _mm256_mul_pd(_mm256_mul_pd(dir[a], inv_len),
					  _mm256_set1_pd(f->step_voxels[a]));
			_mm256_store_pd(o[a], oa);
			_mm256_store_pd(r[a], ra);
			_mm256_store_pd(inv_r[a], _mm256_div_pd(one, ra));
		}
		for (int k = 0; k < 4; k++)
			for (int a = 0; a < 3; a++) {
				l[i + k].o[a] = o[a][k];
				l[i + k].r[a] = r[a][k];
				l[i + k].inv_r[a] = inv_r[a][k];
			}
	}
}
#endif

void cb_ray_setup_row(const cb_frame *f, int px0, int py, int count,
		      cb_ray *rays)
{
	ray_line l[ROW_BATCH];
	double px[ROW_BATCH];
	for (int done = 0; done < count; done += ROW_BATCH) {
		const int n =
		    count - done < ROW_BATCH ? count - done : ROW_BATCH;
		for (int i = 0; i < ROW_BATCH; i++)
			px[i] = (double)(px0 + done + i);
#if defined(__x86_64__) || defined(__i386__)
		if (f->isa != CB_ISA_SCALAR)
			lines_avx2(f, px, (double)py, l, n);
		else
#endif
			lines_plain(f, px, (double)py, l, n);
		for (int i = 0; i < n; i++)
			interval_of(f, &l[i], &rays[done + i]);
	}
}
