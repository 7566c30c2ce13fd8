/*
 * frame.h - what every traversal shares for one frame: the camera, the
 * classification table, the ray definition and the per-sample kernels.
 *
 * The bit-exactness contract lives here. A ray is defined once, by
 * ray_setup(): its first sample point p0 (the far end), its step r, and the
 * interval [n, n_end) of sample indices. Sample n is at
 *     pos(n) = p0 - (float)n * r        (float, no fused multiply-add)
 * which is a pure function of n, so a ray can be suspended after any sample
 * and resumed later (cuboid order) with exactly the arithmetic of an
 * uninterrupted walk (pixel order). Samples are composited in increasing n,
 * i.e. back to front, with c = c * t + ca (the paper's loop, t being
 * transparency and ca the opacity-weighted colour). Front to back, p0 is
 * the near end and a ray carries its transmittance T: c = c + T * ca,
 * T = T * t, and the ray terminates after the first sample that leaves
 * T < t_min. Every traversal calls the same inline kernels below, so they
 * compute the same bytes.
 */
#ifndef CUBOID_FRAME_H
#define CUBOID_FRAME_H

#include "cuboid.h"
#include "cuboid_slab.h"
/* The traversals declared below run their tasks with cb__parallel_run. */
#include "parallel.h"

#include <math.h>
#include <stdint.h>

/* Classified sample: colour premultiplied by opacity, and transparency. */
typedef struct cb__rgbt {
	float r, g, b, t;
} cb__rgbt;

/* Linear interpolation classifies at quarter-value resolution. */
#define CB__LINEAR_TABLE_SCALE 4.0f
#define CB__LINEAR_TABLE_SIZE (255 * 4 + 1)
/* Allocated table entries: the larger table plus its identity entries. */
#define CB__TABLE_ENTRIES 1024

/* State of one ray: where its samples are and how far it has got. */
typedef struct cb__ray {
	float p0[3];   /* sample 0: the far end (back to front) or the near
			  end (front to back) */
	float r[3];    /* pos(n) = p0 - n * r */
	float c[4];    /* colour so far; c[3]: transmittance (front to back) */
	int32_t n;     /* next sample to composite */
	int32_t n_end; /* one past the last sample */
} cb__ray;

/* What a ray does with its samples: the kernels are specialised for each
 * mode. Compositing back to front (the paper's c = c * t + ca) or front to
 * back (c += T * ca, T *= t, with early ray termination); or, for the
 * blend modes that reduce a ray to one value (cb_blend), the largest
 * (c[0] = max(c[0], e.r)) or the sum (c[0] += e.r) of the table's value
 * entries e.r, resolved to a colour when the pixel is stored. */
typedef enum cb__mode {
	CB__MODE_BTF, /* composite, far end first */
	CB__MODE_FTB, /* composite, eye first, early termination */
	CB__MODE_MAX, /* largest e.r, eye first; stops at f->stop_at */
	CB__MODE_SUM, /* sum of e.r, eye first */
	CB__MODE_ISO  /* the first sample at or above f->iso, eye first:
			 the lit colour of the refined crossing */
} cb__mode;

typedef struct cb__frame {
	/* Volume, as the kernels see it. */
	const uint8_t *origin;
	ptrdiff_t pitch_y, pitch_z;
	int dims[3];
	double spacing[3];

	/* Classification: 256 entries (nearest) or CB__LINEAR_TABLE_SIZE. */
	cb_interp interp;
	const cb__rgbt *table;

	/* Camera, in world units. The frame renders rows [row0, row0 +
	 * height) of an image of image_height rows (a band of cb_slab; a
	 * whole frame: row0 0, height image_height), its pixels (px, py)
	 * counting from row0. */
	int width, height;
	int row0, image_height;
	int ortho;
	double eye[3];
	double fwd[3], right[3], up[3];
	double pixel_size;     /* world units per pixel (at unit depth if
				  perspective) */
	double step;	       /* world units between samples */
	double inv_spacing[3]; /* 1 / spacing: world to voxel units */
	double step_voxels[3]; /* step / spacing: a unit ray's step in
				  voxels along each axis */
	float eye_voxel[3];    /* eye in voxel coordinates, for the camera-side
				  clip of perspective rays */
	float box_lo[3], box_hi[3]; /* where samples lie: the volume [0,
				       dims), or its crop (whole voxels) */
	int nclip;		    /* clip planes (voxel coordinates) */
	double clip[CB_MAX_CLIP_PLANES][4];
	cb_isa isa;	 /* the sample loop: scalar, or 8 (AVX2) or 16
			    (AVX-512) rays at a time; never auto */
	cb__mode mode;	 /* what a ray does with its samples */
	int count_lanes; /* cuboid order: count the lanes' samples */
	int rel_window;	 /* cuboid order, AVX-512: voxel offsets count
			    from each visited cuboid (x, y from its
			    corner, z from its middle) for lanes within
			    this many slices of its middle (0: from the
			    origin) */
	float t_min;	 /* front to back: a ray terminates once its
			    transmittance falls below this (0: never) */
	/* Blend modes other than composite (cb__resolve): f->table holds
	 * each index's value entry (r: the value the mode reduces, MinIP's
	 * reversed so that it too takes the largest; g = b = 0; t = 1 where
	 * skipping the sample cannot change the pixel, else 0) and colour
	 * the TF's colour times opacity at each index. */
	cb_blend blend;
	const float (*colour)[3];
	int entries; /* table entries (256, or CB__LINEAR_TABLE_SIZE) */
	/* the value entry of index i is value_base + value_step * i (MIP
	 * 0 + i, MinIP entries - 1 - i): what table[i].r holds, which the
	 * vector loops compute rather than load */
	int value_base, value_step;
	float stop_at;	  /* max mode: a ray stops once c[0] >= this, the
			     largest value entry the volume can give */
	float iso;	  /* iso mode: the surface's value */
	float iso_rgb[3]; /* and the TF's colour there (full opacity) */
	/* Gradient shading of composited samples (cb__shade): off, or the
	 * light l and half vector h (unit, world), the voxel gradient's
	 * scale to world units per axis (1 / spacing) and the
	 * coefficients. */
	int shade;
	float light[3], half[3];
	float grad_scale[3];
	/* Gradient opacity of composited samples (cb__grad_opacity): off,
	 * or the ramp's start and 1 / its length (cb_render_params). */
	int grad_opacity;
	float grad_lo, grad_inv;
	int gradients; /* shade or grad_opacity: samples need gradients */
	float ambient, diffuse, specular;
	int shininess;
	const cb_volume *vol;
	/* Empty-space skipping inside the sample loops, per brick of
	 * CB_BRICK^3 voxels (x fastest): 0 if the brick may hold a sample
	 * that is not the identity for this frame's table, else log2 of the
	 * side, in voxels, of the largest aligned empty block (a cube of
	 * 2^k bricks, aligned to its side) that holds it. NULL: off. Four
	 * bytes of slack follow the last brick (lanes load a dword). */
	const uint8_t *leap_shift;
	int32_t brick_pitch_y, brick_pitch_z; /* bricks per row, per slice */
	/* Max mode with skipping: per brick, the largest value entry any of
	 * its samples can give; a ray whose c[0] is already at least that
	 * skips the brick (its samples cannot raise it). NULL otherwise. Two
	 * entries of slack follow (the loops gather a dword at a time). */
	const uint16_t *brick_top;
	/* cb_render_slab (slab.c): only the samples of the slab's rays that
	 * lie in it, from and into per-pixel states instead of pixels
	 * (cb__slab_narrow, cb__put_ray). NULL: a whole frame. */
	const cb_slab *slab;
} cb__frame;

/* Whether a ray's sample 0 is its near end (the eye's side): every mode
 * but back-to-front compositing walks from the eye outward. */
static inline int cb__near_first(const cb__frame *f)
{
	return f->mode != CB__MODE_BTF;
}

/* Sets up the ray through the centre of pixel (px, py). The ray meets the
 * volume iff ray->n < ray->n_end afterwards. Defined in ray.c. */
void cb__ray_setup(const cb__frame *f, int px, int py, cb__ray *ray);

/* The rays of pixels px0 .. px0 + count - 1 of row py, the same bits as
 * cb__ray_setup one by one, set up several at a time (vector code where
 * f->isa is not scalar: the lines with AVX2, the intervals with f->isa's
 * instruction set). */
void cb__ray_setup_row(const cb__frame *f, int px0, int py, int count,
		       cb__ray *rays);

/* In a slab frame (f->slab), narrows ray (pixel (px, py), just set up)
 * to its samples in the slab and gives it its state there (cb_slab's
 * contract); a whole frame's ray is left alone. Defined in ray_slab.c,
 * as is the next. */
void cb__slab_narrow(const cb__frame *f, int px, int py, cb__ray *ray);

/* The sweeps (CB_SLAB_UP, CB_SLAB_DOWN bits) of the rays of frame f. */
int cb__slab_directions(const cb__frame *f);

/* The sample position along one axis (see the contract above). */
static inline float cb__pos(float p0, float r, int32_t n)
{
	return p0 - (float)n * r;
}

/* Nearest sampling: the voxel containing the point (x, y, z >= 0). */
static inline const cb__rgbt *cb__classify_nearest(const cb__frame *f, float x,
						   float y, float z)
{
	ptrdiff_t i = (ptrdiff_t)(int)x + (ptrdiff_t)(int)y * f->pitch_y +
		      (ptrdiff_t)(int)z * f->pitch_z;
	return &f->table[f->origin[i]];
}

/* Trilinear sampling between voxel centres (voxel i's centre is at i+0.5),
 * then classification of the interpolated value. Reads the border. */
/* Trilinear interpolation of corners v (x fastest: v000, v100, v010, v110,
 * v001, ...) in the order every loop repeats. */
static inline float cb__trilerp(const float v[8], float fx, float fy, float fz)
{
	float a00 = v[0] + fx * (v[1] - v[0]);
	float a10 = v[2] + fx * (v[3] - v[2]);
	float a01 = v[4] + fx * (v[5] - v[4]);
	float a11 = v[6] + fx * (v[7] - v[6]);
	float b0 = a00 + fy * (a10 - a00);
	float b1 = a01 + fy * (a11 - a01);
	return b0 + fz * (b1 - b0);
}

static inline float cb__value_linear(const cb__frame *f, float x, float y,
				     float z)
{
	/* Shift by +1 into border-inclusive coordinates so that truncation
	 * is floor (the coordinate is >= 0.5 there). */
	float ux = x + 0.5f, uy = y + 0.5f, uz = z + 0.5f;
	int ix = (int)ux, iy = (int)uy, iz = (int)uz;
	float fx = ux - (float)ix, fy = uy - (float)iy, fz = uz - (float)iz;
	const uint8_t *b = f->origin - 1 - f->pitch_y - f->pitch_z + ix +
			   (ptrdiff_t)iy * f->pitch_y +
			   (ptrdiff_t)iz * f->pitch_z;
	const ptrdiff_t py = f->pitch_y, pz = f->pitch_z;
	const float v[8] = {b[0],  b[1],      b[py],	  b[py + 1],
			    b[pz], b[pz + 1], b[pz + py], b[pz + py + 1]};
	return cb__trilerp(v, fx, fy, fz);
}

/* The interpolated value's table entry (quarter values, rounded). */
static inline const cb__rgbt *cb__classify_linear(const cb__frame *f, float x,
						  float y, float z)
{
	const float v = cb__value_linear(f, x, y, z);
	return &f->table[(int)(v * CB__LINEAR_TABLE_SCALE + 0.5f)];
}

/*
 * Gradients (docs/DESIGN.md, "Shading"). The gradient of voxel c, per
 * axis, is V(c + 1) - V(c - 1), V being the volume with its edge voxels
 * extended without end (so the border voxels' own gradient across the
 * border is 0); a sample's is its voxel's (nearest) or the trilinear
 * interpolation of its eight corners' with the value's weights, in the
 * value's order of operations. The differences are small integers, exact
 * in float, so every loop that interpolates them in that order gets the
 * same bits.
 */
static inline void cb__gradient_nearest(const cb__frame *f, float x, float y,
					float z, float g[3])
{
	/* the voxel is inside the volume: its neighbours, at worst the
	 * border, are stored */
	const uint8_t *v = f->origin + (ptrdiff_t)(int)x +
			   (ptrdiff_t)(int)y * f->pitch_y +
			   (ptrdiff_t)(int)z * f->pitch_z;
	const ptrdiff_t py = f->pitch_y, pz = f->pitch_z;
	g[0] = (float)(v[1] - v[-1]);
	g[1] = (float)(v[py] - v[-py]);
	g[2] = (float)(v[pz] - v[-pz]);
}

/* The corners' gradient along one axis, as above: corner 0 at b, corner 1
 * at b + step; m and p are the offsets of corner 0's lower and corner 1's
 * upper neighbour (clamped to the border). */
#define CB__CORNER_DIFF(b, step, m, p, g0, g1)                                 \
	do {                                                                   \
		(g0) = (float)((b)[(step)] - (b)[(m)]);                        \
		(g1) = (float)((b)[(p)] - (b)[0]);                             \
	} while (0)

static inline void cb__gradient_linear(const cb__frame *f, float x, float y,
				       float z, float g[3])
{
	float ux = x + 0.5f, uy = y + 0.5f, uz = z + 0.5f;
	int ix = (int)ux, iy = (int)uy, iz = (int)uz;
	float fx = ux - (float)ix, fy = uy - (float)iy, fz = uz - (float)iz;
	const ptrdiff_t py = f->pitch_y, pz = f->pitch_z;
	/* corner 0 is voxel i - 1 (the border at i = 0), corner 1 voxel i
	 * (the border at i = dims) */
	const uint8_t *b = f->origin - 1 - py - pz + ix + (ptrdiff_t)iy * py +
			   (ptrdiff_t)iz * pz;
	const ptrdiff_t mx = ix >= 1 ? -1 : 0, px = ix < f->dims[0] ? 2 : 1;
	const ptrdiff_t my = iy >= 1 ? -py : 0,
			pY = iy < f->dims[1] ? 2 * py : py;
	const ptrdiff_t mz = iz >= 1 ? -pz : 0,
			pZ = iz < f->dims[2] ? 2 * pz : pz;
	float gx[8], gy[8], gz[8];
	for (int c = 0; c < 8; c += 2) {
		/* the x pair of corners (0 or 1 in y, z) */
		const uint8_t *r = b + (c >> 1 & 1) * py + (c >> 2) * pz;
		CB__CORNER_DIFF(r, 1, mx, px, gx[c], gx[c + 1]);
	}
	for (int c = 0; c < 8; c++) {
		const int ox = c & 1, oy = c >> 1 & 1, oz = c >> 2;
		const uint8_t *r = b + ox + oz * pz;
		float g0, g1;
		CB__CORNER_DIFF(r, py, my, pY, g0, g1);
		gy[c] = oy ? g1 : g0;
		r = b + ox + oy * py;
		CB__CORNER_DIFF(r, pz, mz, pZ, g0, g1);
		gz[c] = oz ? g1 : g0;
	}
	g[0] = cb__trilerp(gx, fx, fy, fz);
	g[1] = cb__trilerp(gy, fx, fy, fz);
	g[2] = cb__trilerp(gz, fx, fy, fz);
}

/* x^n for n >= 1 by squaring, from the lowest bit up: a fixed sequence of
 * products for each n, which the vector loops repeat. */
static inline float cb__powi(float x, int n)
{
	float result = 1.0f, base = x;
	for (;;) {
		if (n & 1)
			result = result * base;
		n >>= 1;
		if (!n)
			return result;
		base = base * base;
	}
}

/* Voxel gradient g in world units (w), and its squared length. */
static inline float cb__world_gradient(const cb__frame *f, const float g[3],
				       float w[3])
{
	for (int a = 0; a < 3; a++)
		w[a] = g[a] * f->grad_scale[a];
	return w[0] * w[0] + w[1] * w[1] + w[2] * w[2];
}

/* The shaded entry of classified sample e with world gradient w of
 * squared length len2 (cb__world_gradient; cb_shading's formula; e
 * unchanged where it is fully transparent, the caller's shortcut). */
static inline cb__rgbt cb__shade(const cb__frame *f, const float w[3],
				 float len2, const cb__rgbt *e)
{
	const float wx = w[0], wy = w[1], wz = w[2];
	float k = f->ambient, spec = 0.0f;
	if (len2 > 0.0f) {
		const float len = sqrtf(len2);
		const float nl = fabsf(wx * f->light[0] + wy * f->light[1] +
				       wz * f->light[2]) /
				 len;
		const float nh =
		    fabsf(wx * f->half[0] + wy * f->half[1] + wz * f->half[2]) /
		    len;
		k = f->ambient + f->diffuse * nl;
		spec = f->specular * cb__powi(nh, f->shininess) * (1.0f - e->t);
	}
	cb__rgbt s;
	s.r = e->r * k + spec;
	s.g = e->g * k + spec;
	s.b = e->b * k + spec;
	s.t = e->t;
	return s;
}

/* Classified sample e under gradient opacity, len2 the squared length
 * of its world gradient w: the fraction q = clamp((|w| / 2 - lo) / (hi -
 * lo), 0, 1) of its opacity and premultiplied colour. */
static inline cb__rgbt cb__grad_opacity(const cb__frame *f, float len2,
					const cb__rgbt *e)
{
	float q = (0.5f * sqrtf(len2) - f->grad_lo) * f->grad_inv;
	q = q > 0.0f ? q : 0.0f; /* as maxps and minps */
	q = q < 1.0f ? q : 1.0f;
	cb__rgbt s;
	s.r = e->r * q;
	s.g = e->g * q;
	s.b = e->b * q;
	s.t = 1.0f - (1.0f - e->t) * q;
	return s;
}

/* What the voxel gradient g does to classified sample e: gradient
 * opacity, then shading, as the frame asks, on one world gradient. */
static inline cb__rgbt cb__lit(const cb__frame *f, const float g[3],
			       const cb__rgbt *e)
{
	float w[3];
	const float len2 = cb__world_gradient(f, g, w);
	cb__rgbt s = *e;
	if (f->grad_opacity)
		s = cb__grad_opacity(f, len2, &s);
	if (f->shade)
		s = cb__shade(f, w, len2, &s);
	return s;
}

/* The value a sample at (x, y, z) sees: its voxel's, or trilinear. */
static inline float cb__value(const cb__frame *f, cb_interp interp, float x,
			      float y, float z)
{
	if (interp == CB_INTERP_LINEAR)
		return cb__value_linear(f, x, y, z);
	return (float)
	    f->origin[(ptrdiff_t)(int)x + (ptrdiff_t)(int)y * f->pitch_y +
		      (ptrdiff_t)(int)z * f->pitch_z];
}

/*
 * Iso mode, sample n at (x, y, z) of value v: if v >= f->iso, the ray's
 * surface is here. The crossing is refined between this sample and the
 * one before (v' < iso): q = p' + t (p - p'), t = (iso - v') / (v - v'),
 * unless this is the ray's first sample (c[1], set with its interval),
 * where the surface is the sample itself; c gets the TF's colour at iso
 * lit with the gradient at q (cb__shade at full opacity). Returns
 * nonzero at the surface (the ray is done).
 */
static inline int cb__iso_step(const cb__frame *f, cb_interp interp,
			       const float p0[3], const float r[3], int32_t n,
			       float x, float y, float z, float v, float c[4])
{
	if (!(v >= f->iso))
		return 0;
	float q[3] = {x, y, z};
	if (n != (int32_t)c[1]) {
		const float px = cb__pos(p0[0], r[0], n - 1);
		const float py = cb__pos(p0[1], r[1], n - 1);
		const float pz = cb__pos(p0[2], r[2], n - 1);
		const float vp = cb__value(f, interp, px, py, pz);
		const float t = (f->iso - vp) / (v - vp);
		q[0] = px + t * (x - px);
		q[1] = py + t * (y - py);
		q[2] = pz + t * (z - pz);
	}
	float g[3];
	if (interp == CB_INTERP_LINEAR)
		cb__gradient_linear(f, q[0], q[1], q[2], g);
	else
		cb__gradient_nearest(f, q[0], q[1], q[2], g);
	const cb__rgbt surface = {f->iso_rgb[0], f->iso_rgb[1], f->iso_rgb[2],
				  0.0f};
	float w[3];
	const float len2 = cb__world_gradient(f, g, w);
	const cb__rgbt lit = cb__shade(f, w, len2, &surface);
	c[0] = lit.r;
	c[1] = lit.g;
	c[2] = lit.b;
	c[3] = 0.0f; /* found (cb__resolve) */
	return 1;
}

/* Composites sample n of ray state (p0, r) into colour c (c[3]: the
 * transmittance, front to back). Returns nonzero if the ray terminates. */
static inline __attribute__((always_inline)) int
cb__composite(const cb__frame *f, cb_interp interp, const float p0[3],
	      const float r[3], int32_t n, float c[4])
{
	float x = cb__pos(p0[0], r[0], n);
	float y = cb__pos(p0[1], r[1], n);
	float z = cb__pos(p0[2], r[2], n);
	if (f->mode == CB__MODE_ISO)
		return cb__iso_step(f, interp, p0, r, n, x, y, z,
				    cb__value(f, interp, x, y, z), c);
	const cb__rgbt *s = interp == CB_INTERP_LINEAR
				? cb__classify_linear(f, x, y, z)
				: cb__classify_nearest(f, x, y, z);
	cb__rgbt shaded;
	if (f->gradients && s->t < 1.0f) {
		float g[3];
		if (interp == CB_INTERP_LINEAR)
			cb__gradient_linear(f, x, y, z, g);
		else
			cb__gradient_nearest(f, x, y, z, g);
		shaded = cb__lit(f, g, s);
		s = &shaded;
	}
	if (f->mode == CB__MODE_MAX) {
		/* as maxps: the second operand unless the first is larger */
		c[0] = c[0] > s->r ? c[0] : s->r;
		return c[0] >= f->stop_at;
	}
	if (f->mode == CB__MODE_SUM) {
		c[0] = c[0] + s->r;
		return 0;
	}
	if (f->mode == CB__MODE_FTB) {
		const float T = c[3];
		c[0] = c[0] + T * s->r;
		c[1] = c[1] + T * s->g;
		c[2] = c[2] + T * s->b;
		c[3] = T * s->t;
		return c[3] < f->t_min;
	}
	c[0] = c[0] * s->t + s->r;
	c[1] = c[1] * s->t + s->g;
	c[2] = c[2] * s->t + s->b;
	return 0;
}

/*
 * Empty-space skipping (f->leap_shift set): if sample n (< n_end) lies in
 * an empty block, or (f->brick_top) in a brick whose samples cannot raise
 * the ray's value cur = c[0], the index past the samples of that block
 * that it may skip (> n, <= n_end; none skipped changes the ray), else n.
 * skip.c; the vector loops do the same lane by lane.
 */
int32_t cb__leap(const cb__frame *f, const float p0[3], const float r[3],
		 int32_t n, int32_t n_end, float cur);

/* Composites the rest of a ray, from ray->n to ray->n_end, skipping empty
 * space if the frame does (adding the samples skipped to *leapt). */
static inline __attribute__((always_inline)) void
cb__march_to_end(const cb__frame *f, cb_interp interp, cb__ray *ray,
		 long long *leapt)
{
	float c[4] = {ray->c[0], ray->c[1], ray->c[2], ray->c[3]};
	for (int32_t n = ray->n; n < ray->n_end;) {
		if (f->leap_shift) {
			const int32_t m =
			    cb__leap(f, ray->p0, ray->r, n, ray->n_end, c[0]);
			if (m != n) {
				*leapt += m - n;
				n = m;
				continue;
			}
		}
		if (cb__composite(f, interp, ray->p0, ray->r, n, c))
			break;
		n++;
	}
	for (int k = 0; k < 4; k++)
		ray->c[k] = c[k];
	ray->n = ray->n_end;
}

/* The colour of a ray whose samples are all taken, from its state c: the
 * composited colour, or for a blend mode the TF's colour at the ray's
 * value (c[0]: the largest value entry, or their sum; c[1]: the samples
 * in the ray's interval, set by cb__ray_setup; none: black). */
static inline void cb__resolve(const cb__frame *f, const float c[4],
			       float rgb[3])
{
	if (f->blend == CB_BLEND_COMPOSITE) {
		rgb[0] = c[0], rgb[1] = c[1], rgb[2] = c[2];
		return;
	}
	if (f->blend == CB_BLEND_ISO) {
		/* a surface's colour (cb__iso_step), or black: c[1] holds
		 * the first sample's index until the surface is found */
		const int found = c[3] == 0.0f;
		rgb[0] = found ? c[0] : 0.0f;
		rgb[1] = found ? c[1] : 0.0f;
		rgb[2] = found ? c[2] : 0.0f;
		return;
	}
	rgb[0] = rgb[1] = rgb[2] = 0.0f;
	if (!(c[1] > 0.0f))
		return;
	if (f->blend == CB_BLEND_AVERAGE) {
		/* the mean falls between entries: the colour between theirs
		 * (the TF itself where it is linear between them) */
		float m = c[0] / c[1];
		const float last = (float)(f->entries - 1);
		m = m < 0.0f ? 0.0f : (m > last ? last : m);
		int i = (int)m;
		i = i < f->entries - 1 ? i : f->entries - 2;
		const float t = m - (float)i;
		for (int k = 0; k < 3; k++)
			rgb[k] = f->colour[i][k] +
				 t * (f->colour[i + 1][k] - f->colour[i][k]);
		return;
	}
	int i =
	    f->blend == CB_BLEND_MINIP ? f->entries - 1 - (int)c[0] : (int)c[0];
	i = i < 0 ? 0 : (i >= f->entries ? f->entries - 1 : i);
	for (int k = 0; k < 3; k++)
		rgb[k] = f->colour[i][k];
}

/* Final colour of a ray as bytes. */
static inline void cb__store_pixel(const cb__frame *f, const cb__ray *ray,
				   uint8_t *rgb)
{
	float c[3];
	cb__resolve(f, ray->c, c);
	for (int k = 0; k < 3; k++) {
		float v = c[k];
		v = v < 0.0f ? 0.0f : (v > 1.0f ? 1.0f : v);
		rgb[k] = (uint8_t)(v * 255.0f + 0.5f);
	}
}

/* Whether a ray's colour so far, c, is where its walk stops (the test
 * that ends cb__composite's loop, on the state it leaves): front to back
 * below t_min, the max mode at stop_at, iso once found. These tests are
 * monotone along a ray, so a ray that arrives at a slab in such a state
 * stopped in an earlier one. */
static inline int cb__ray_stopped(const cb__frame *f, const float c[4])
{
	switch (f->mode) {
	case CB__MODE_FTB:
		return c[3] < f->t_min;
	case CB__MODE_MAX:
		return c[0] >= f->stop_at;
	case CB__MODE_ISO:
		return c[3] == 0.0f;
	default:
		return 0;
	}
}

/* A finished ray of pixel (px, py): its bytes into image (3 a pixel,
 * rows of f->width), or in a slab frame its state (cb_slab.state_out, and
 * with cb_slab.rgb its bytes there too). */
static inline void cb__put_ray(const cb__frame *f, const cb__ray *ray,
			       uint8_t *image, int px, int py)
{
	const size_t i = (size_t)py * (size_t)f->width + (size_t)px;
	if (f->slab) {
		float *s = f->slab->state_out + i * 4;
		for (int k = 0; k < 4; k++)
			s[k] = ray->c[k];
		if (f->slab->rgb)
			cb__store_pixel(f, ray, f->slab->rgb + i * 3);
		return;
	}
	cb__store_pixel(f, ray, image + i * 3);
}

/* Per-task counters, summed by cb_render. */
typedef struct cb__task_stats {
	long long rays, samples, skipped, cuboids, resumes, late_rays;
	long long packet_visits, cuboids_idle, lane_steps, lane_samples;
} cb__task_stats;

/* Traversals (render_pixel.c, render_cuboid.c). Each renders the whole
 * frame with tasks over pf and returns CB_OK or CB_E_NOMEM. */
struct cb__render_job;
int cb__render_pixel_order(const cb__frame *f, const cb_render_params *p,
			   const cb_parallel_for *pf, uint8_t *rgb,
			   cb__task_stats *total);
int cb__render_cuboid_order(const cb__frame *f, const cb_render_params *p,
			    const cb_parallel_for *pf, uint8_t *rgb,
			    cb__task_stats *total);

/* The cuboid size cuboid order uses for this frame: params->cuboid when
 * given, else a view-dependent shape of params->cuboid_budget voxels, else
 * (budget 0) the paper's 128 x 8 x 8; clamped to the volume. */
void cb__cuboid_shape(const cb__frame *f, const cb_render_params *p,
		      int size[3]);

#endif /* CUBOID_FRAME_H */
