/*
 * kernel.h - ray state in structure-of-arrays form and the vector sample
 * loops that march several rays at once (internal).
 */
#ifndef CUBOID_KERNEL_H
#define CUBOID_KERNEL_H

#include "frame.h"

#include <string.h>

/* State of a block of rays, one array per field, so that the state of 8
 * consecutive rays loads as one vector. Arrays hold `capacity` entries:
 * a multiple of 16 with room for a vector load past the last ray. */
typedef struct cb__rays {
	float *p0[3], *r[3], *c[4];
	int32_t *n, *n_end;
	int capacity;
	long long leapt; /* samples the vector loops skipped (empty space) */
} cb__rays;

/* Empty-space lookups the vector loops leave out after one that found no
 * lane in empty space. A lookup is a gather, cheap beside a sample but not
 * free, and inside occupied space it rarely finds anything; a lookup that
 * finds something is followed by one every step, as before. Leaving one
 * out only composites identity samples, so the image is the same. Leaving
 * out 3 beat a lookup every step on the MRI and the phantoms; 7 and a
 * doubling back-off did no better (docs/BENCHMARKS.md, section 8, "Each
 * change" and "Tried and dropped"). */
#define CB__LEAP_IDLE 3

/* Bytes of memory cb__rays_init needs for count rays. */
static inline int cb__rays_capacity(int count)
{
	/* Room for a vector load of 8 starting at the last ray. */
	return (count + 8 + 15) / 16 * 16;
}

static inline size_t cb__rays_bytes(int count)
{
	return (size_t)cb__rays_capacity(count) * 12 * sizeof(float);
}

/* Carves the arrays out of mem (64-byte aligned, cb__rays_bytes(count)). */
static inline void cb__rays_init(cb__rays *rs, void *mem, int count)
{
	int cap = cb__rays_capacity(count);
	float *p = mem;
	memset(mem, 0, cb__rays_bytes(count));
	for (int a = 0; a < 3; a++) {
		rs->p0[a] = p + (size_t)cap * a;
		rs->r[a] = p + (size_t)cap * (3 + a);
	}
	for (int a = 0; a < 4; a++)
		rs->c[a] = p + (size_t)cap * (6 + a);
	rs->n = (int32_t *)(void *)(p + (size_t)cap * 10);
	rs->n_end = (int32_t *)(void *)(p + (size_t)cap * 11);
	rs->capacity = cap;
	rs->leapt = 0;
}

static inline void cb__rays_put(cb__rays *rs, int i, const cb__ray *ray)
{
	for (int a = 0; a < 3; a++) {
		rs->p0[a][i] = ray->p0[a];
		rs->r[a][i] = ray->r[a];
	}
	for (int a = 0; a < 4; a++)
		rs->c[a][i] = ray->c[a];
	rs->n[i] = ray->n;
	rs->n_end[i] = ray->n_end;
}

static inline void cb__rays_get(const cb__rays *rs, int i, cb__ray *ray)
{
	for (int a = 0; a < 3; a++) {
		ray->p0[a] = rs->p0[a][i];
		ray->r[a] = rs->r[a][i];
	}
	for (int a = 0; a < 4; a++)
		ray->c[a] = rs->c[a][i];
	ray->n = rs->n[i];
	ray->n_end = rs->n_end[i];
}

/* The rays of pixels px0 .. px0 + count - 1 of row py, as
 * cb__ray_setup_row sets them up, stored as rays i0 .. i0 + count - 1 of rs
 * (AVX-512 frames store them straight from the vector registers). A ray
 * that misses (n = n_end = 0) may get any p0 and r. Defined in ray.c. */
void cb__ray_setup_row_soa(const cb__frame *f, int px0, int py, int count,
			   cb__rays *rs, int i0);

/* Marches the rays i0..i0+7 of rs whose bit is set in mask (bit k = ray
 * i0 + k) to their ends, 8 at a time. Bit-identical to the scalar loop.
 * Needs AVX2. */
void cb__march8_avx2(const cb__frame *f, cb__rays *rs, int i0, unsigned mask);

/* What the box marches of a cuboid visit did (cuboid order's breakdown). */
typedef struct cb__box_stats {
	long long entered; /* rays marched: next sample inside the box */
	long long steps;   /* vector loop iterations */
	long long samples; /* samples composited */
} cb__box_stats;

/*
 * Cuboid order: marches the rays i0..i0+7 of rs while their samples lie in
 * the box [box[0..2], box[3..5]) (voxel coordinates; a ray's samples in a
 * box are consecutive), in step: while any live ray is in the box, all the
 * rays with samples left march, those outside it beyond it (exact: each
 * composites its own samples in order). If none is in the box, the ones
 * in empty space first jump over it (skipping frames). Returns the lanes
 * with samples left (bit k = ray i0 + k); adds to *bs (steps and samples
 * only with f->count_lanes). Bit-identical to the scalar loop. Needs
 * AVX2.
 */
unsigned cb__march_box8_avx2(const cb__frame *f, cb__rays *rs, int i0,
			     const float box[6], cb__box_stats *bs);

/* Whether the voxel offsets of vol (from origin, with the border that
 * trilinear sampling reads) fit the 32-bit lanes of the vector loops. */
static inline int cb__kernel_offsets_fit(const cb_volume *vol)
{
	return vol->pitch_z * ((size_t)vol->dims[2] + 2) <
	       ((size_t)1 << 31) - 4096;
}

/* Whether the AVX2 loop may run: the CPU has it and the volume's offsets
 * fit in 32 bits (vol NULL: the CPU alone). */
int cb__kernel_avx2_usable(const cb_volume *vol);

/* The same 16 rays at a time with AVX-512 (F, BW, DQ, VL): rays i0..i0+15
 * of rs in mask; a box as cb__march_box8_avx2 (all 16 rays). Bit-identical
 * to the scalar loop. kernel_avx512.c. */
void cb__march16_avx512(const cb__frame *f, cb__rays *rs, int i0,
			unsigned mask);
unsigned cb__march_box16_avx512(const cb__frame *f, cb__rays *rs, int i0,
				const float box[6], cb__box_stats *bs);
int cb__kernel_avx512_usable(const cb_volume *vol);

/* The bytes cb__store_pixel gives the colours of rays i0 .. i0 + 15 of rs:
 * channel a of ray i0 + k in out[a][k]. Needs AVX-512. */
void cb__pixel_bytes16_avx512(const cb__frame *f, const cb__rays *rs, int i0,
			      uint8_t out[3][16]);

/* Whether rays i0 .. i0 + 15 of rs have no samples left. */
static inline int cb__rays_done16(const cb__rays *rs, int i0)
{
	int left = 0;
	for (int k = 0; k < 16; k++)
		left |= rs->n[i0 + k] < rs->n_end[i0 + k];
	return !left;
}

/* The twenty specialised loops each vector file defines, as
 * V(name, interpolation, mode, leap) (CB__KERNEL_PICK picks). */
#define CB__KERNEL_VARIANTS(V)                                                 \
	V(nearest_btf, CB_INTERP_NEAREST, CB__MODE_BTF, 0)                     \
	V(nearest_ftb, CB_INTERP_NEAREST, CB__MODE_FTB, 0)                     \
	V(nearest_max, CB_INTERP_NEAREST, CB__MODE_MAX, 0)                     \
	V(nearest_sum, CB_INTERP_NEAREST, CB__MODE_SUM, 0)                     \
	V(linear_btf, CB_INTERP_LINEAR, CB__MODE_BTF, 0)                       \
	V(linear_ftb, CB_INTERP_LINEAR, CB__MODE_FTB, 0)                       \
	V(linear_max, CB_INTERP_LINEAR, CB__MODE_MAX, 0)                       \
	V(linear_sum, CB_INTERP_LINEAR, CB__MODE_SUM, 0)                       \
	V(leap_nearest_btf, CB_INTERP_NEAREST, CB__MODE_BTF, 1)                \
	V(leap_nearest_ftb, CB_INTERP_NEAREST, CB__MODE_FTB, 1)                \
	V(leap_nearest_max, CB_INTERP_NEAREST, CB__MODE_MAX, 1)                \
	V(leap_nearest_sum, CB_INTERP_NEAREST, CB__MODE_SUM, 1)                \
	V(leap_linear_btf, CB_INTERP_LINEAR, CB__MODE_BTF, 1)                  \
	V(leap_linear_ftb, CB_INTERP_LINEAR, CB__MODE_FTB, 1)                  \
	V(leap_linear_max, CB_INTERP_LINEAR, CB__MODE_MAX, 1)                  \
	V(leap_linear_sum, CB_INTERP_LINEAR, CB__MODE_SUM, 1)                  \
	V(nearest_iso, CB_INTERP_NEAREST, CB__MODE_ISO, 0)                     \
	V(linear_iso, CB_INTERP_LINEAR, CB__MODE_ISO, 0)                       \
	V(leap_nearest_iso, CB_INTERP_NEAREST, CB__MODE_ISO, 1)                \
	V(leap_linear_iso, CB_INTERP_LINEAR, CB__MODE_ISO, 1)

/* Of the loops NAME[_leap]_{nearest,linear}_{btf,ftb,max,sum,iso} specialised
 * for interpolation, mode and skipping inside the loop (f->leap_shift),
 * the one for f. */
#define CB__KERNEL_PICK_MODE(f, NAME)                                          \
	((f)->mode == CB__MODE_FTB   ? NAME##_ftb                              \
	 : (f)->mode == CB__MODE_MAX ? NAME##_max                              \
	 : (f)->mode == CB__MODE_SUM ? NAME##_sum                              \
	 : (f)->mode == CB__MODE_ISO ? NAME##_iso                              \
				     : NAME##_btf)
#define CB__KERNEL_PICK4(f, NAME)                                              \
	((f)->interp == CB_INTERP_LINEAR                                       \
	     ? CB__KERNEL_PICK_MODE(f, NAME##_linear)                          \
	     : CB__KERNEL_PICK_MODE(f, NAME##_nearest))
#define CB__KERNEL_PICK(f, NAME)                                               \
	((f)->leap_shift ? CB__KERNEL_PICK4(f, NAME##_leap)                    \
			 : CB__KERNEL_PICK4(f, NAME))

/* Rays per call of the frame's vector loop (f->isa AVX2 or AVX512). */
static inline int cb__lanes(const cb__frame *f)
{
	return f->isa == CB_ISA_AVX512 ? 16 : 8;
}

/* The frame's vector loop: rays i0..i0+cb__lanes(f)-1 of rs in mask. */
static inline void cb__march_group(const cb__frame *f, cb__rays *rs, int i0,
				   unsigned mask)
{
	if (f->isa == CB_ISA_AVX512)
		cb__march16_avx512(f, rs, i0, mask);
	else
		cb__march8_avx2(f, rs, i0, mask);
}

/* Cuboid order: the frame's vector loop over the 16 rays i0..i0+15 while
 * they are in the box (two calls of eight with AVX2). Returns the rays
 * with samples left. */
static inline unsigned cb__march_box16(const cb__frame *f, cb__rays *rs, int i0,
				       const float box[6], cb__box_stats *bs)
{
	if (f->isa == CB_ISA_AVX512)
		return cb__march_box16_avx512(f, rs, i0, box, bs);
	return cb__march_box8_avx2(f, rs, i0, box, bs) |
	       cb__march_box8_avx2(f, rs, i0 + 8, box, bs) << 8;
}

#endif
