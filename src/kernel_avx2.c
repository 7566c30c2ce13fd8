/*
 * kernel_avx2.c - the sample loop for 8 rays at once (AVX2).
 *
 * Each lane performs exactly the float operations of the scalar loop in
 * frame.h, in the same order: pos = p0 - (float)n * r as a multiply then a
 * subtract (never fused), truncation to the voxel, the same table entry,
 * c = c * t + ca as a multiply then an add. IEEE single precision gives
 * every lane the scalar result bit for bit, so the traversals stay
 * identical whichever loop (scalar or vector, any lane) runs a ray.
 *
 * Eight independent compositing chains hide the latency that bounds the
 * scalar loop (one multiply-add chain per sample). Lanes that are done
 * read voxel offset 0 (always valid) and composite the identity entry, so
 * a finished lane's position (possibly outside the volume) is never used.
 *
 * Voxel offsets are computed in 32 bits: cb_kernel_avx2_usable() refuses
 * volumes whose storage is 2 GiB or more, which then take the scalar loop.
 */
#include "kernel.h"

#if defined(__x86_64__) || defined(__i386__)
#include <immintrin.h>
#include <string.h>

#define AVX2 __attribute__((target("avx2"), always_inline)) inline

/* The table entry that leaves a colour unchanged (t = 1, ca = 0): finished
 * lanes composite it, so no lane needs a branch. c * 1 + 0 == c exactly
 * for the non-negative finite colours compositing produces. The nearest
 * table repeats it at 256..511, so a voxel byte | 256 selects it. */
static inline int identity_entry(cb_interp interp)
{
	return interp == CB_INTERP_LINEAR ? CB_LINEAR_TABLE_SIZE : 256;
}

static AVX2 __m256 lerp(__m256 a, __m256 b, __m256 t)
{
	/* a + t * (b - a): subtract, multiply, add, as in frame.h */
	return _mm256_add_ps(a, _mm256_mul_ps(t, _mm256_sub_ps(b, a)));
}

static AVX2 __m128 composite(__m128 c, const cb_rgbt *e)
{
	/* (r, g, b, t) -> c * t + (r, g, b): lane by lane the scalar
	 * c[k] = c[k] * s->t + s->r (g, b); lane 3 is unused. */
	const __m128 s = _mm_load_ps(&e->r);
	return _mm_add_ps(_mm_mul_ps(c, _mm_shuffle_ps(s, s, 0xff)), s);
}

/*
 * Positions, voxel offsets and interpolation weights are computed for 8
 * rays in vector registers; voxels and table entries are then loaded lane
 * by lane with plain loads (on the CPUs measured, gathers are several
 * times slower than the 8 loads they replace), and each ray composites in
 * its own 128-bit register.
 */
static AVX2 void march8(const cb_frame *f, cb_interp interp, cb_rays *rs,
			int i0, unsigned lane_mask, int axis, int side,
			float plane, const int *lo, const int *hi)
{
	const __m256i lanes = _mm256_setr_epi32(1, 2, 4, 8, 16, 32, 64, 128);
	const __m256i mine = _mm256_cmpeq_epi32(
	    _mm256_and_si256(_mm256_set1_epi32((int)lane_mask), lanes), lanes);
	__m256i n = _mm256_loadu_si256((const __m256i *)(rs->n + i0));
	const __m256i end =
	    _mm256_loadu_si256((const __m256i *)(rs->n_end + i0));
	__m256i active = _mm256_and_si256(mine, _mm256_cmpgt_epi32(end, n));
	const __m256 px = _mm256_loadu_ps(rs->p0[0] + i0),
		     py = _mm256_loadu_ps(rs->p0[1] + i0),
		     pz = _mm256_loadu_ps(rs->p0[2] + i0);
	const __m256 rx = _mm256_loadu_ps(rs->r[0] + i0),
		     ry = _mm256_loadu_ps(rs->r[1] + i0),
		     rz = _mm256_loadu_ps(rs->r[2] + i0);
	const __m256i pitch_y = _mm256_set1_epi32((int)f->pitch_y),
		      pitch_z = _mm256_set1_epi32((int)f->pitch_z);
	if (lo) {
		/* Resume only rays whose next sample lies in the box. */
		__m256 fn = _mm256_cvtepi32_ps(n);
		__m256 q[3] = {_mm256_sub_ps(px, _mm256_mul_ps(fn, rx)),
			       _mm256_sub_ps(py, _mm256_mul_ps(fn, ry)),
			       _mm256_sub_ps(pz, _mm256_mul_ps(fn, rz))};
		for (int a = 0; a < 3; a++) {
			__m256i cell = _mm256_cvttps_epi32(q[a]);
			__m256i below =
			    _mm256_cmpgt_epi32(_mm256_set1_epi32(lo[a]), cell);
			__m256i inside =
			    _mm256_cmpgt_epi32(_mm256_set1_epi32(hi[a]), cell);
			active = _mm256_and_si256(
			    active, _mm256_andnot_si256(below, inside));
		}
	}
	if (_mm256_testz_si256(active, active))
		return;
	__m128 c[8];
	for (int k = 0; k < 8; k++)
		c[k] = _mm_setr_ps(rs->c[0][i0 + k], rs->c[1][i0 + k],
				   rs->c[2][i0 + k], 0.0f);
	const __m256 vplane = _mm256_set1_ps(plane);
	const __m256i ident = _mm256_set1_epi32(identity_entry(interp));
	const cb_rgbt *table = f->table;
	_Alignas(32) int32_t off[8], ent[8];
	_Alignas(32) int32_t w00[8], w10[8], w01[8], w11[8];
	for (;;) {
		const __m256 fn = _mm256_cvtepi32_ps(n);
		const __m256 x = _mm256_sub_ps(px, _mm256_mul_ps(fn, rx));
		const __m256 y = _mm256_sub_ps(py, _mm256_mul_ps(fn, ry));
		const __m256 z = _mm256_sub_ps(pz, _mm256_mul_ps(fn, rz));
		if (axis >= 0) {
			const __m256 q = axis == 0 ? x : (axis == 1 ? y : z);
			/* Leave when the sample crosses the face plane. */
			__m256 stay =
			    side ? _mm256_cmp_ps(q, vplane, _CMP_LT_OQ)
				 : _mm256_cmp_ps(q, vplane, _CMP_GE_OQ);
			active =
			    _mm256_and_si256(active, _mm256_castps_si256(stay));
			if (_mm256_testz_si256(active, active))
				break;
		}
		if (interp == CB_INTERP_LINEAR) {
			const __m256 half = _mm256_set1_ps(0.5f);
			const __m256 ux = _mm256_add_ps(x, half),
				     uy = _mm256_add_ps(y, half),
				     uz = _mm256_add_ps(z, half);
			const __m256i ix = _mm256_cvttps_epi32(ux),
				      iy = _mm256_cvttps_epi32(uy),
				      iz = _mm256_cvttps_epi32(uz);
			const __m256 fx = _mm256_sub_ps(ux,
							_mm256_cvtepi32_ps(ix)),
				     fy = _mm256_sub_ps(uy,
							_mm256_cvtepi32_ps(iy)),
				     fz = _mm256_sub_ps(uz,
							_mm256_cvtepi32_ps(iz));
			__m256i idx = _mm256_add_epi32(
			    ix,
			    _mm256_add_epi32(_mm256_mullo_epi32(iy, pitch_y),
					     _mm256_mullo_epi32(iz, pitch_z)));
			/* finished lanes read a harmless voxel */
			idx = _mm256_and_si256(idx, active);
			_mm256_store_si256((__m256i *)off, idx);
			const uint8_t *b =
			    f->origin - 1 - f->pitch_y - f->pitch_z;
			const ptrdiff_t sy = f->pitch_y, sz = f->pitch_z;
			for (int k = 0; k < 8; k++) {
				/* a voxel and its +x neighbour in one load */
				const uint8_t *p = b + off[k];
				uint16_t u;
				memcpy(&u, p, 2);
				w00[k] = u;
				memcpy(&u, p + sy, 2);
				w10[k] = u;
				memcpy(&u, p + sz, 2);
				w01[k] = u;
				memcpy(&u, p + sy + sz, 2);
				w11[k] = u;
			}
			const __m256i byte = _mm256_set1_epi32(0xff);
#define LO(w)                                                                  \
	_mm256_cvtepi32_ps(                                                    \
	    _mm256_and_si256(_mm256_load_si256((const __m256i *)w), byte))
#define HI(w)                                                                  \
	_mm256_cvtepi32_ps(                                                    \
	    _mm256_srli_epi32(_mm256_load_si256((const __m256i *)w), 8))
			const __m256 a00 = lerp(LO(w00), HI(w00), fx);
			const __m256 a10 = lerp(LO(w10), HI(w10), fx);
			const __m256 a01 = lerp(LO(w01), HI(w01), fx);
			const __m256 a11 = lerp(LO(w11), HI(w11), fx);
#undef LO
#undef HI
			const __m256 b0 = lerp(a00, a10, fy);
			const __m256 b1 = lerp(a01, a11, fy);
			const __m256 v = lerp(b0, b1, fz);
			__m256i e = _mm256_cvttps_epi32(_mm256_add_ps(
			    _mm256_mul_ps(
				v, _mm256_set1_ps(CB_LINEAR_TABLE_SCALE)),
			    half));
			e = _mm256_blendv_epi8(ident, e, active);
			_mm256_store_si256((__m256i *)ent, e);
			for (int k = 0; k < 8; k++)
				c[k] = composite(c[k], &table[ent[k]]);
		} else {
			__m256i idx = _mm256_add_epi32(
			    _mm256_cvttps_epi32(x),
			    _mm256_add_epi32(
				_mm256_mullo_epi32(_mm256_cvttps_epi32(y),
						   pitch_y),
				_mm256_mullo_epi32(_mm256_cvttps_epi32(z),
						   pitch_z)));
			idx = _mm256_and_si256(idx, active);
			_mm256_store_si256((__m256i *)off, idx);
			/* ent: 0 for active lanes, 256 (identity) otherwise */
			_mm256_store_si256((__m256i *)ent,
					   _mm256_andnot_si256(active, ident));
			const uint8_t *o = f->origin;
			for (int k = 0; k < 8; k++) {
				int e = o[off[k]] | ent[k];
				c[k] = composite(c[k], &table[e]);
			}
		}
		n = _mm256_sub_epi32(n, active); /* active lanes are -1 */
		active = _mm256_and_si256(active, _mm256_cmpgt_epi32(end, n));
		if (_mm256_testz_si256(active, active))
			break;
	}
	_mm256_maskstore_epi32(rs->n + i0, mine, n);
	_Alignas(16) float out[4];
	for (int k = 0; k < 8; k++) {
		if (!(lane_mask >> k & 1))
			continue;
		_mm_store_ps(out, c[k]);
		rs->c[0][i0 + k] = out[0];
		rs->c[1][i0 + k] = out[1];
		rs->c[2][i0 + k] = out[2];
	}
}

/* One specialised loop per (interp, stop rule), chosen once per call. */
#define VARIANT(NAME, INTERP, AXIS, SIDE)                                      \
	__attribute__((target("avx2"))) static void NAME(                      \
	    const cb_frame *f, cb_rays *rs, int i0, unsigned m, float pl,      \
	    const int *lo, const int *hi)                                      \
	{                                                                      \
		march8(f, INTERP, rs, i0, m, AXIS, SIDE, pl, lo, hi);          \
	}
#define VARIANTS(P, INTERP)                                                    \
	VARIANT(P##_end, INTERP, -1, 0)                                        \
	VARIANT(P##_x0, INTERP, 0, 0)                                          \
	VARIANT(P##_x1, INTERP, 0, 1)                                          \
	VARIANT(P##_y0, INTERP, 1, 0)                                          \
	VARIANT(P##_y1, INTERP, 1, 1)                                          \
	VARIANT(P##_z0, INTERP, 2, 0)                                          \
	VARIANT(P##_z1, INTERP, 2, 1)
VARIANTS(nearest, CB_INTERP_NEAREST)
VARIANTS(linear, CB_INTERP_LINEAR)

typedef void (*variant_fn)(const cb_frame *, cb_rays *, int, unsigned, float,
			   const int *, const int *);
static const variant_fn VARIANT_TABLE[2][7] = {
    {nearest_end, nearest_x0, nearest_x1, nearest_y0, nearest_y1, nearest_z0,
     nearest_z1},
    {linear_end, linear_x0, linear_x1, linear_y0, linear_y1, linear_z0,
     linear_z1}};

void cb_march8_avx2(const cb_frame *f, cb_rays *rs, int i0, unsigned mask,
		    int axis, int side, float plane, const int *lo,
		    const int *hi)
{
	int v = axis < 0 ? 0 : 1 + 2 * axis + (side != 0);
	VARIANT_TABLE[f->interp == CB_INTERP_LINEAR][v](f, rs, i0, mask, plane,
							lo, hi);
}

int cb_kernel_avx2_usable(const cb_volume *vol)
{
	if (vol->pitch_z * ((size_t)vol->dims[2] + 2) >=
	    ((size_t)1 << 31) - 4096)
		return 0;
	__builtin_cpu_init();
	return __builtin_cpu_supports("avx2");
}

#else
void cb_march8_avx2(const cb_frame *f, cb_rays *rs, int i0, unsigned mask,
		    int axis, int side, float plane, const int *lo,
		    const int *hi)
{
	(void)f, (void)rs, (void)i0, (void)mask, (void)axis, (void)side;
	(void)plane, (void)lo, (void)hi;
}

int cb_kernel_avx2_usable(const cb_volume *vol)
{
	(void)vol;
	return 0;
}
#endif
