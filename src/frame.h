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
/* The traversals declared below run their tasks with cb__parallel_run. */
#include "parallel.h"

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
	CB__MODE_SUM  /* sum of e.r, eye first */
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

	/* Camera, in world units. */
	int width, height;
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
	float stop_at; /* max mode: a ray stops once c[0] >= this, the
			  largest value entry the volume can give */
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
static inline const cb__rgbt *cb__classify_linear(const cb__frame *f, float x,
						  float y, float z)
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
	float v000 = b[0], v100 = b[1], v010 = b[py], v110 = b[py + 1];
	float v001 = b[pz], v101 = b[pz + 1], v011 = b[pz + py],
	      v111 = b[pz + py + 1];
	float a00 = v000 + fx * (v100 - v000);
	float a10 = v010 + fx * (v110 - v010);
	float a01 = v001 + fx * (v101 - v001);
	float a11 = v011 + fx * (v111 - v011);
	float b0 = a00 + fy * (a10 - a00);
	float b1 = a01 + fy * (a11 - a01);
	float v = b0 + fz * (b1 - b0);
	return &f->table[(int)(v * CB__LINEAR_TABLE_SCALE + 0.5f)];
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
	const cb__rgbt *s = interp == CB_INTERP_LINEAR
				? cb__classify_linear(f, x, y, z)
				: cb__classify_nearest(f, x, y, z);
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
