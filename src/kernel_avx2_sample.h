/*
 * kernel_avx2_sample.h - the lanes of one sample, 8 at a time (AVX2):
 * the lane type, table entries, gradients, shading and gradient opacity.
 * Included by kernel_avx2.c alone (static functions, inlined into its
 * loops), so that the loop file holds a packet's traversal
 * (classification, compositing, skipping, marching) and this one the
 * arithmetic of one sample's lanes, in the scalar loop's order of
 * operations (frame.h).
 */
#ifndef CUBOID_KERNEL_AVX2_SAMPLE_H
#define CUBOID_KERNEL_AVX2_SAMPLE_H

#include "kernel.h"

#if defined(__x86_64__) || defined(__i386__)
#include <immintrin.h>
#include <string.h>

#define AVX2 __attribute__((target("avx2"), always_inline)) inline

/* The table entry that leaves a colour unchanged (t = 1, ca = 0): finished
 * lanes composite it, so no lane needs a branch. c * 1 + 0 == c and
 * c + T * 0 == c exactly for the non-negative finite values compositing
 * produces. The nearest table repeats it at 256..511, so a voxel byte | 256
 * selects it. */
static inline int identity_entry(cb_interp interp)
{
	return interp == CB_INTERP_LINEAR ? CB__LINEAR_TABLE_SIZE : 256;
}

static AVX2 __m256 lerp(__m256 a, __m256 b, __m256 t)
{
	/* a + t * (b - a): subtract, multiply, add, as in frame.h */
	return _mm256_add_ps(a, _mm256_mul_ps(t, _mm256_sub_ps(b, a)));
}

/* Colour and transmittance of 8 rays, one register per component. */
typedef struct lanes8 {
	__m256 r, g, b, t;
} lanes8;

/* The table entries of the 8 lanes (an 8 x 4 transpose of 16-byte rows). */
static AVX2 lanes8 load_entries(const cb__rgbt *table, const int32_t *ent)
{
	__m256 r04 = _mm256_set_m128(_mm_load_ps(&table[ent[4]].r),
				     _mm_load_ps(&table[ent[0]].r));
	__m256 r15 = _mm256_set_m128(_mm_load_ps(&table[ent[5]].r),
				     _mm_load_ps(&table[ent[1]].r));
	__m256 r26 = _mm256_set_m128(_mm_load_ps(&table[ent[6]].r),
				     _mm_load_ps(&table[ent[2]].r));
	__m256 r37 = _mm256_set_m128(_mm_load_ps(&table[ent[7]].r),
				     _mm_load_ps(&table[ent[3]].r));
	__m256 t0 =
	    _mm256_unpacklo_ps(r04, r15); /* r0 r1 g0 g1 | r4 r5 g4 g5 */
	__m256 t1 = _mm256_unpackhi_ps(r04, r15); /* b0 b1 t0 t1 | ... */
	__m256 t2 = _mm256_unpacklo_ps(r26, r37);
	__m256 t3 = _mm256_unpackhi_ps(r26, r37);
	lanes8 e;
	e.r = _mm256_shuffle_ps(t0, t2, 0x44);
	e.g = _mm256_shuffle_ps(t0, t2, 0xee);
	e.b = _mm256_shuffle_ps(t1, t3, 0x44);
	e.t = _mm256_shuffle_ps(t1, t3, 0xee);
	return e;
}

/* Table entries of one sample of each active lane at (x, y, z); finished
 * lanes get the identity entry. */
/* The value entries (table[e].r, frame.h) of table indices e, computed
 * (a max or sum mode reads no other field); 0 in the lanes not active,
 * as their identity entry would give. */
static AVX2 lanes8 value8(const cb__frame *f, __m256i e, __m256i active)
{
	/* a subtract, not a multiply by the step: vpmulld is slow */
	const __m256i v =
	    f->value_step < 0
		? _mm256_sub_epi32(_mm256_set1_epi32(f->value_base), e)
		: e;
	const __m256 zero = _mm256_setzero_ps();
	const __m256 r =
	    _mm256_and_ps(_mm256_castsi256_ps(active), _mm256_cvtepi32_ps(v));
	return (lanes8){r, zero, zero, zero};
}

/* ---- shading (frame.h, cb__gradient_* and cb__shade, lane by lane) ---- */

/* Byte k (0..3) of each dword, as float. */
static AVX2 __m256 byte8(__m256i w, int k)
{
	return _mm256_cvtepi32_ps(_mm256_and_si256(_mm256_srli_epi32(w, 8 * k),
						   _mm256_set1_epi32(0xff)));
}

static AVX2 __m256i gather8(const uint8_t *base, __m256i idx, __m256i m)
{
	return _mm256_mask_i32gather_epi32(
	    _mm256_setzero_si256(), (const int *)(const void *)base, idx, m, 1);
}

static AVX2 __m256 trilerp8(const __m256 v[8], __m256 fx, __m256 fy, __m256 fz)
{
	const __m256 a00 = lerp(v[0], v[1], fx);
	const __m256 a10 = lerp(v[2], v[3], fx);
	const __m256 a01 = lerp(v[4], v[5], fx);
	const __m256 a11 = lerp(v[6], v[7], fx);
	const __m256 b0 = lerp(a00, a10, fy);
	const __m256 b1 = lerp(a01, a11, fy);
	return lerp(b0, b1, fz);
}

/* The trilinear gradient of the lanes in m (kernel_avx512.c's
 * gradient_linear16 on 8 lanes): idx the offset of corner 000 from b, ia
 * the corners' voxel indices i, w the weights. */
static AVX2 void gradient_linear8(const cb__frame *f, const uint8_t *b,
				  __m256i idx, const __m256i ia[3],
				  const __m256 w[3], __m256i m, __m256 g[3])
{
	const int py = (int)f->pitch_y, pz = (int)f->pitch_z;
	const __m256i zero = _mm256_setzero_si256();
	/* clamps: a lower neighbour where i >= 1, an upper where i < dims */
	__m256i lower[3], upper[3];
	for (int a = 0; a < 3; a++) {
		lower[a] = _mm256_cmpgt_epi32(ia[a], zero);
		upper[a] =
		    _mm256_cmpgt_epi32(_mm256_set1_epi32(f->dims[a]), ia[a]);
	}
	__m256 v[8], gr[3][8];
	for (int c = 0; c < 8; c += 2) {
		const int row = (c >> 1 & 1) * py + (c >> 2) * pz;
		const __m256i wd = gather8(b - 1 + row, idx, m);
		const __m256 lo = byte8(wd, 0), c0 = byte8(wd, 1),
			     c1 = byte8(wd, 2), hi = byte8(wd, 3);
		v[c] = c0;
		v[c + 1] = c1;
		gr[0][c] = _mm256_sub_ps(
		    c1,
		    _mm256_blendv_ps(c0, lo, _mm256_castsi256_ps(lower[0])));
		gr[0][c + 1] = _mm256_sub_ps(
		    _mm256_blendv_ps(c1, hi, _mm256_castsi256_ps(upper[0])),
		    c0);
	}
	for (int axis = 1; axis < 3; axis++) {
		const int pitch = axis == 1 ? py : pz,
			  other = axis == 1 ? pz : py;
		const __m256i below = _mm256_sub_epi32(
		    idx,
		    _mm256_and_si256(lower[axis], _mm256_set1_epi32(pitch)));
		const __m256i above = _mm256_add_epi32(
		    idx, _mm256_blendv_epi8(_mm256_set1_epi32(pitch),
					    _mm256_set1_epi32(2 * pitch),
					    upper[axis]));
		for (int o = 0; o < 2; o++) { /* the other axis's corner */
			const __m256i wm = gather8(b + o * other, below, m);
			const __m256i wp = gather8(b + o * other, above, m);
			for (int ox = 0; ox < 2; ox++) {
				const int c0 =
				    axis == 1 ? ox + 4 * o : ox + 2 * o;
				const int c1 = c0 + (axis == 1 ? 2 : 4);
				gr[axis][c0] =
				    _mm256_sub_ps(v[c1], byte8(wm, ox));
				gr[axis][c1] =
				    _mm256_sub_ps(byte8(wp, ox), v[c0]);
			}
		}
	}
	for (int a = 0; a < 3; a++)
		g[a] = trilerp8(gr[a], w[0], w[1], w[2]);
}

/* The gradient of the voxels at offsets idx from the origin (nearest). */
static AVX2 void gradient_nearest8(const cb__frame *f, __m256i idx, __m256i m,
				   __m256 g[3])
{
	const __m256i wx = gather8(f->origin - 1, idx, m);
	g[0] = _mm256_sub_ps(byte8(wx, 2), byte8(wx, 0));
	const ptrdiff_t pitch[2] = {f->pitch_y, f->pitch_z};
	for (int a = 0; a < 2; a++)
		g[1 + a] = _mm256_sub_ps(
		    byte8(gather8(f->origin + pitch[a], idx, m), 0),
		    byte8(gather8(f->origin - pitch[a], idx, m), 0));
}

/* cb__world_gradient: g in world units (w), and its squared length. */
static AVX2 __m256 world_gradient8(const cb__frame *f, const __m256 g[3],
				   __m256 w[3])
{
	for (int a = 0; a < 3; a++)
		w[a] = _mm256_mul_ps(g[a], _mm256_set1_ps(f->grad_scale[a]));
	return _mm256_add_ps(
	    _mm256_add_ps(_mm256_mul_ps(w[0], w[0]), _mm256_mul_ps(w[1], w[1])),
	    _mm256_mul_ps(w[2], w[2]));
}

/* cb__shade of the lanes in m (world gradient w, squared length len2);
 * the others keep e. */
static AVX2 void shade8(const cb__frame *f, const __m256 w[3], __m256 len2,
			__m256i m, lanes8 *e)
{
	const __m256 wx = w[0], wy = w[1], wz = w[2];
	const __m256 one = _mm256_set1_ps(1.0f);
	const __m256 lit =
	    _mm256_and_ps(_mm256_castsi256_ps(m),
			  _mm256_cmp_ps(len2, _mm256_setzero_ps(), _CMP_GT_OQ));
	const __m256 len = _mm256_sqrt_ps(_mm256_blendv_ps(one, len2, lit));
	const __m256 sign = _mm256_set1_ps(-0.0f);
#define DOT(v)                                                                 \
	_mm256_add_ps(                                                         \
	    _mm256_add_ps(_mm256_mul_ps(wx, _mm256_set1_ps(f->v[0])),          \
			  _mm256_mul_ps(wy, _mm256_set1_ps(f->v[1]))),         \
	    _mm256_mul_ps(wz, _mm256_set1_ps(f->v[2])))
	const __m256 nl =
	    _mm256_div_ps(_mm256_andnot_ps(sign, DOT(light)), len);
	const __m256 nh = _mm256_div_ps(_mm256_andnot_ps(sign, DOT(half)), len);
#undef DOT
	const __m256 ambient = _mm256_set1_ps(f->ambient);
	const __m256 k = _mm256_blendv_ps(
	    ambient,
	    _mm256_add_ps(ambient,
			  _mm256_mul_ps(_mm256_set1_ps(f->diffuse), nl)),
	    lit);
	/* cb__powi's products */
	__m256 pw = one, base = nh;
	for (int n = f->shininess;;) {
		if (n & 1)
			pw = _mm256_mul_ps(pw, base);
		n >>= 1;
		if (!n)
			break;
		base = _mm256_mul_ps(base, base);
	}
	const __m256 spec = _mm256_and_ps(
	    lit, _mm256_mul_ps(_mm256_mul_ps(_mm256_set1_ps(f->specular), pw),
			       _mm256_sub_ps(one, e->t)));
	const __m256 mf = _mm256_castsi256_ps(m);
	e->r = _mm256_blendv_ps(
	    e->r, _mm256_add_ps(_mm256_mul_ps(e->r, k), spec), mf);
	e->g = _mm256_blendv_ps(
	    e->g, _mm256_add_ps(_mm256_mul_ps(e->g, k), spec), mf);
	e->b = _mm256_blendv_ps(
	    e->b, _mm256_add_ps(_mm256_mul_ps(e->b, k), spec), mf);
}

/* cb__grad_opacity of the lanes in m; the others keep e. */
static AVX2 void grad_opacity8(const cb__frame *f, __m256 len2, __m256i m,
			       lanes8 *e)
{
	const __m256 one = _mm256_set1_ps(1.0f);
	__m256 q =
	    _mm256_mul_ps(_mm256_sub_ps(_mm256_mul_ps(_mm256_set1_ps(0.5f),
						      _mm256_sqrt_ps(len2)),
					_mm256_set1_ps(f->grad_lo)),
			  _mm256_set1_ps(f->grad_inv));
	q = _mm256_min_ps(_mm256_max_ps(q, _mm256_setzero_ps()), one);
	const __m256 mf = _mm256_castsi256_ps(m);
	e->r = _mm256_blendv_ps(e->r, _mm256_mul_ps(e->r, q), mf);
	e->g = _mm256_blendv_ps(e->g, _mm256_mul_ps(e->g, q), mf);
	e->b = _mm256_blendv_ps(e->b, _mm256_mul_ps(e->b, q), mf);
	e->t = _mm256_blendv_ps(
	    e->t,
	    _mm256_sub_ps(one, _mm256_mul_ps(_mm256_sub_ps(one, e->t), q)), mf);
}

/* cb__lit of the lanes in m: gradient opacity, then shading. */
static AVX2 void lit8(const cb__frame *f, const __m256 g[3], __m256i m,
		      lanes8 *e)
{
	__m256 w[3];
	const __m256 len2 = world_gradient8(f, g, w);
	if (f->grad_opacity)
		grad_opacity8(f, len2, m, e);
	if (f->shade)
		shade8(f, w, len2, m, e);
}

#endif
#endif
