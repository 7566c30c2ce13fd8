/*
 * kernel_avx512_sample.h - the lanes of one sample, 16 at a time (AVX-512):
 * the lane type, table entries, gradients, shading and gradient opacity.
 * Included by kernel_avx512.c alone (static functions, inlined into its
 * loops), so that the loop file holds a packet's traversal
 * (classification, compositing, skipping, marching) and this one the
 * arithmetic of one sample's lanes, in the scalar loop's order of
 * operations (frame.h).
 */
#ifndef CUBOID_KERNEL_AVX512_SAMPLE_H
#define CUBOID_KERNEL_AVX512_SAMPLE_H

#include "kernel.h"

#if defined(__x86_64__) || defined(__i386__)
#include <immintrin.h>
#include <string.h>

#define TARGET_AVX512 target("avx512f,avx512bw,avx512dq,avx512vl")
#define AVX512 __attribute__((TARGET_AVX512, always_inline)) inline

static AVX512 __m512 lerp16(__m512 a, __m512 b, __m512 t)
{
	/* a + t * (b - a): subtract, multiply, add, as in frame.h */
	return _mm512_add_ps(a, _mm512_mul_ps(t, _mm512_sub_ps(b, a)));
}

/* Colour and transmittance of 16 rays, one register per component. */
typedef struct lanes16 {
	__m512 r, g, b, t;
} lanes16;

/* Four table rows (16 bytes each) in the four 128-bit lanes. */
static AVX512 __m512 rows4(const cb__rgbt *table, int32_t e0, int32_t e1,
			   int32_t e2, int32_t e3)
{
	__m512 v = _mm512_castps128_ps512(_mm_load_ps(&table[e0].r));
	v = _mm512_insertf32x4(v, _mm_load_ps(&table[e1].r), 1);
	v = _mm512_insertf32x4(v, _mm_load_ps(&table[e2].r), 2);
	return _mm512_insertf32x4(v, _mm_load_ps(&table[e3].r), 3);
}

/* The table entries of the 16 lanes: a 16 x 4 transpose of 16-byte rows,
 * done within 128-bit lanes so that lane k gets entry ent[k]. */
static AVX512 lanes16 load_entries16(const cb__rgbt *table, const int32_t *ent)
{
	const __m512 a = rows4(table, ent[0], ent[4], ent[8], ent[12]);
	const __m512 b = rows4(table, ent[1], ent[5], ent[9], ent[13]);
	const __m512 c = rows4(table, ent[2], ent[6], ent[10], ent[14]);
	const __m512 d = rows4(table, ent[3], ent[7], ent[11], ent[15]);
	const __m512 t0 = _mm512_unpacklo_ps(a, b); /* r0 r1 g0 g1 | ... */
	const __m512 t1 = _mm512_unpackhi_ps(a, b); /* b0 b1 t0 t1 | ... */
	const __m512 t2 = _mm512_unpacklo_ps(c, d);
	const __m512 t3 = _mm512_unpackhi_ps(c, d);
	lanes16 e;
	e.r = _mm512_shuffle_ps(t0, t2, 0x44);
	e.g = _mm512_shuffle_ps(t0, t2, 0xee);
	e.b = _mm512_shuffle_ps(t1, t3, 0x44);
	e.t = _mm512_shuffle_ps(t1, t3, 0xee);
	return e;
}

/* The value entries (table[e].r, frame.h) of table indices e, computed:
 * a max or sum mode reads no other field of the table. */
static AVX512 lanes16 value16(const cb__frame *f, __m512i e)
{
	/* a subtract, not a multiply by the step: vpmulld is slow
	 * (docs/BENCHMARKS.md, section 11) */
	const __m512i v =
	    f->value_step < 0
		? _mm512_sub_epi32(_mm512_set1_epi32(f->value_base), e)
		: e;
	const __m512 zero = _mm512_setzero_ps();
	return (lanes16){_mm512_cvtepi32_ps(v), zero, zero, zero};
}

/* ---- shading (frame.h, cb__gradient_* and cb__shade, lane by lane) ---- */

/* Byte k (0..3) of each dword, as float. */
static AVX512 __m512 byte16(__m512i w, int k)
{
	return _mm512_cvtepi32_ps(_mm512_and_si512(_mm512_srli_epi32(w, 8 * k),
						   _mm512_set1_epi32(0xff)));
}

/* One axis of cb__gradient_linear for two corner pairs: the gradients of
 * corners 0 and 1 along it from the values v0, v1 at them and the
 * values m, p at corner 0's lower and corner 1's upper neighbour. */
static AVX512 void corner_diff16(__m512 v0, __m512 v1, __m512 m, __m512 p,
				 __m512 *g0, __m512 *g1)
{
	*g0 = _mm512_sub_ps(v1, m);
	*g1 = _mm512_sub_ps(p, v0);
}

static AVX512 __m512 trilerp16(const __m512 v[8], __m512 fx, __m512 fy,
			       __m512 fz)
{
	const __m512 a00 = lerp16(v[0], v[1], fx);
	const __m512 a10 = lerp16(v[2], v[3], fx);
	const __m512 a01 = lerp16(v[4], v[5], fx);
	const __m512 a11 = lerp16(v[6], v[7], fx);
	const __m512 b0 = lerp16(a00, a10, fy);
	const __m512 b1 = lerp16(a01, a11, fy);
	return lerp16(b0, b1, fz);
}

/* The trilinear gradient of the lanes in m: idx is the offset of corner
 * 000 from b (= origin - 1 - pitch_y - pitch_z), rows the dwords from one
 * byte before each corner row (classify16 gathers them for the value),
 * ia the corners' voxel indices i (absolute: the border clamps depend on
 * them), w the weights. */
static AVX512 void gradient_linear16(const cb__frame *f, const uint8_t *b,
				     __m512i idx, const __m512i rows[4],
				     const __m512i ia[3], const __m512 w[3],
				     __mmask16 m, __m512 g[3])
{
	const int py = (int)f->pitch_y, pz = (int)f->pitch_z;
	const __m512i zero = _mm512_setzero_si512();
	/* x: a dword from one byte before corner 0 holds x - 2 .. x + 1:
	 * corner 0's lower neighbour, the two corners, corner 1's upper */
	const __mmask16 xm =
	    _mm512_cmpge_epi32_mask(ia[0], _mm512_set1_epi32(1));
	const __mmask16 xp =
	    _mm512_cmplt_epi32_mask(ia[0], _mm512_set1_epi32(f->dims[0]));
	__m512 v[8], gr[3][8]; /* the corners' gradients, per axis */
	for (int c = 0; c < 8; c += 2) {
		const __m512i wd = rows[c >> 1];
		const __m512 lo = byte16(wd, 0), c0 = byte16(wd, 1),
			     c1 = byte16(wd, 2), hi = byte16(wd, 3);
		v[c] = c0;
		v[c + 1] = c1;
		corner_diff16(c0, c1, _mm512_mask_mov_ps(c0, xm, lo),
			      _mm512_mask_mov_ps(c1, xp, hi), &gr[0][c],
			      &gr[0][c + 1]);
	}
	/* y and z: the rows beyond the corners (clamped to the border),
	 * two bytes each (the corners' x pair) */
	const __m512i one = _mm512_set1_epi32(1);
	for (int axis = 1; axis < 3; axis++) {
		const int pitch = axis == 1 ? py : pz,
			  other = axis == 1 ? pz : py;
		const __mmask16 lower = _mm512_cmpge_epi32_mask(ia[axis], one);
		const __mmask16 upper = _mm512_cmplt_epi32_mask(
		    ia[axis], _mm512_set1_epi32(f->dims[axis]));
		const __m512i below = _mm512_mask_sub_epi32(
		    idx, lower, idx, _mm512_set1_epi32(pitch));
		const __m512i above = _mm512_add_epi32(
		    idx,
		    _mm512_mask_blend_epi32(upper, _mm512_set1_epi32(pitch),
					    _mm512_set1_epi32(2 * pitch)));
		for (int o = 0; o < 2; o++) { /* the other axis's corner */
			const __m512i wm = _mm512_mask_i32gather_epi32(
			    zero, m, below, b + o * other, 1);
			const __m512i wp = _mm512_mask_i32gather_epi32(
			    zero, m, above, b + o * other, 1);
			for (int ox = 0; ox < 2; ox++) {
				/* corners (ox, 0|1 on axis, o on other) */
				const int c0 =
				    axis == 1 ? ox + 4 * o : ox + 2 * o;
				const int c1 = c0 + (axis == 1 ? 2 : 4);
				corner_diff16(v[c0], v[c1], byte16(wm, ox),
					      byte16(wp, ox), &gr[axis][c0],
					      &gr[axis][c1]);
			}
		}
	}
	for (int a = 0; a < 3; a++)
		g[a] = trilerp16(gr[a], w[0], w[1], w[2]);
}

/* The gradient of the voxels at offsets idx from origin (nearest). */
static AVX512 void gradient_nearest16(const cb__frame *f, const uint8_t *origin,
				      __m512i idx, __mmask16 m, __m512 g[3])
{
	const __m512i zero = _mm512_setzero_si512();
	const __m512i wx =
	    _mm512_mask_i32gather_epi32(zero, m, idx, origin - 1, 1);
	g[0] = _mm512_sub_ps(byte16(wx, 2), byte16(wx, 0));
	const ptrdiff_t pitch[2] = {f->pitch_y, f->pitch_z};
	for (int a = 0; a < 2; a++) {
		const __m512i up = _mm512_mask_i32gather_epi32(
		    zero, m, idx, origin + pitch[a], 1);
		const __m512i down = _mm512_mask_i32gather_epi32(
		    zero, m, idx, origin - pitch[a], 1);
		g[1 + a] = _mm512_sub_ps(byte16(up, 0), byte16(down, 0));
	}
}

/* cb__world_gradient: g in world units (w), and its squared length. */
static AVX512 __m512 world_gradient16(const cb__frame *f, const __m512 g[3],
				      __m512 w[3])
{
	for (int a = 0; a < 3; a++)
		w[a] = _mm512_mul_ps(g[a], _mm512_set1_ps(f->grad_scale[a]));
	return _mm512_add_ps(
	    _mm512_add_ps(_mm512_mul_ps(w[0], w[0]), _mm512_mul_ps(w[1], w[1])),
	    _mm512_mul_ps(w[2], w[2]));
}

/* cb__shade of the lanes in m (world gradient w, squared length len2);
 * the others keep e. */
static AVX512 lanes16 shade16(const cb__frame *f, const __m512 w[3],
			      __m512 len2, lanes16 e, __mmask16 m)
{
	const __m512 wx = w[0], wy = w[1], wz = w[2];
	const __m512 zero = _mm512_setzero_ps();
	const __mmask16 lit =
	    _mm512_mask_cmp_ps_mask(m, len2, zero, _CMP_GT_OQ);
	const __m512 len =
	    _mm512_sqrt_ps(_mm512_mask_mov_ps(_mm512_set1_ps(1.0f), lit, len2));
#define DOT(v)                                                                 \
	_mm512_add_ps(                                                         \
	    _mm512_add_ps(_mm512_mul_ps(wx, _mm512_set1_ps(f->v[0])),          \
			  _mm512_mul_ps(wy, _mm512_set1_ps(f->v[1]))),         \
	    _mm512_mul_ps(wz, _mm512_set1_ps(f->v[2])))
	const __m512 nl = _mm512_div_ps(_mm512_abs_ps(DOT(light)), len);
	const __m512 nh = _mm512_div_ps(_mm512_abs_ps(DOT(half)), len);
#undef DOT
	const __m512 ambient = _mm512_set1_ps(f->ambient);
	const __m512 k =
	    _mm512_mask_add_ps(ambient, lit, ambient,
			       _mm512_mul_ps(_mm512_set1_ps(f->diffuse), nl));
	/* cb__powi's products */
	__m512 pw = _mm512_set1_ps(1.0f), base = nh;
	for (int n = f->shininess;;) {
		if (n & 1)
			pw = _mm512_mul_ps(pw, base);
		n >>= 1;
		if (!n)
			break;
		base = _mm512_mul_ps(base, base);
	}
	const __m512 spec = _mm512_maskz_mul_ps(
	    lit, _mm512_mul_ps(_mm512_set1_ps(f->specular), pw),
	    _mm512_sub_ps(_mm512_set1_ps(1.0f), e.t));
	e.r = _mm512_mask_add_ps(e.r, m, _mm512_mul_ps(e.r, k), spec);
	e.g = _mm512_mask_add_ps(e.g, m, _mm512_mul_ps(e.g, k), spec);
	e.b = _mm512_mask_add_ps(e.b, m, _mm512_mul_ps(e.b, k), spec);
	return e;
}

/* cb__grad_opacity of the lanes in m; the others keep e. */
static AVX512 lanes16 grad_opacity16(const cb__frame *f, __m512 len2, lanes16 e,
				     __mmask16 m)
{
	const __m512 one = _mm512_set1_ps(1.0f);
	__m512 q =
	    _mm512_mul_ps(_mm512_sub_ps(_mm512_mul_ps(_mm512_set1_ps(0.5f),
						      _mm512_sqrt_ps(len2)),
					_mm512_set1_ps(f->grad_lo)),
			  _mm512_set1_ps(f->grad_inv));
	q = _mm512_min_ps(_mm512_max_ps(q, _mm512_setzero_ps()), one);
	e.r = _mm512_mask_mul_ps(e.r, m, e.r, q);
	e.g = _mm512_mask_mul_ps(e.g, m, e.g, q);
	e.b = _mm512_mask_mul_ps(e.b, m, e.b, q);
	e.t = _mm512_mask_sub_ps(e.t, m, one,
				 _mm512_mul_ps(_mm512_sub_ps(one, e.t), q));
	return e;
}

/* cb__lit of the lanes in m: gradient opacity, then shading. */
static AVX512 lanes16 lit16(const cb__frame *f, const __m512 g[3], lanes16 e,
			    __mmask16 m)
{
	__m512 w[3];
	const __m512 len2 = world_gradient16(f, g, w);
	if (f->grad_opacity)
		e = grad_opacity16(f, len2, e, m);
	if (f->shade)
		e = shade16(f, w, len2, e, m);
	return e;
}

#endif
#endif
