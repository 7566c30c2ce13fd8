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
 * a finished lane's position (possibly outside the volume) is never used
 * and its colour does not change. A ray that terminated (front to back)
 * is not done: it keeps reading the real voxels of its remaining samples
 * (inside its interval, so valid) while its colour is blended back, and
 * its index is set to n_end when it is written back.
 *
 * Voxel offsets are computed in 32 bits: cb__kernel_avx2_usable() refuses
 * volumes whose storage is 2 GiB or more, which then take the scalar loop.
 */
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
static AVX2 lanes8 classify8(const cb__frame *f, cb_interp interp, __m256 x,
			     __m256 y, __m256 z, __m256i active)
{
	const __m256i pitch_y = _mm256_set1_epi32((int)f->pitch_y),
		      pitch_z = _mm256_set1_epi32((int)f->pitch_z);
	const __m256i ident = _mm256_set1_epi32(identity_entry(interp));
	_Alignas(32) int32_t off[8], ent[8];
	if (interp == CB_INTERP_LINEAR) {
		_Alignas(32) int32_t w00[8], w10[8], w01[8], w11[8];
		const __m256 half = _mm256_set1_ps(0.5f);
		const __m256 ux = _mm256_add_ps(x, half),
			     uy = _mm256_add_ps(y, half),
			     uz = _mm256_add_ps(z, half);
		const __m256i ix = _mm256_cvttps_epi32(ux),
			      iy = _mm256_cvttps_epi32(uy),
			      iz = _mm256_cvttps_epi32(uz);
		const __m256 fx = _mm256_sub_ps(ux, _mm256_cvtepi32_ps(ix)),
			     fy = _mm256_sub_ps(uy, _mm256_cvtepi32_ps(iy)),
			     fz = _mm256_sub_ps(uz, _mm256_cvtepi32_ps(iz));
		__m256i idx = _mm256_add_epi32(
		    ix, _mm256_add_epi32(_mm256_mullo_epi32(iy, pitch_y),
					 _mm256_mullo_epi32(iz, pitch_z)));
		/* finished lanes read a harmless voxel */
		idx = _mm256_and_si256(idx, active);
		_mm256_store_si256((__m256i *)off, idx);
		const uint8_t *b = f->origin - 1 - f->pitch_y - f->pitch_z;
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
		    _mm256_mul_ps(v, _mm256_set1_ps(CB__LINEAR_TABLE_SCALE)),
		    half));
		e = _mm256_blendv_epi8(ident, e, active);
		_mm256_store_si256((__m256i *)ent, e);
	} else {
		__m256i idx = _mm256_add_epi32(
		    _mm256_cvttps_epi32(x),
		    _mm256_add_epi32(
			_mm256_mullo_epi32(_mm256_cvttps_epi32(y), pitch_y),
			_mm256_mullo_epi32(_mm256_cvttps_epi32(z), pitch_z)));
		idx = _mm256_and_si256(idx, active);
		_mm256_store_si256((__m256i *)off, idx);
		/* 0 for active lanes, 256 (identity) otherwise */
		_mm256_store_si256((__m256i *)ent,
				   _mm256_andnot_si256(active, ident));
		const uint8_t *o = f->origin;
		for (int k = 0; k < 8; k++)
			ent[k] |= o[off[k]];
	}
	return load_entries(f->table, ent);
}

/*
 * Composites entries e into c, lane by lane the scalar cb__composite:
 * back to front c = c * t + ca; front to back c = c + T * ca, T = T * t.
 * Returns the lanes that terminate (front to back, T < t_min).
 */
static AVX2 __m256i composite8(lanes8 *c, const lanes8 *e, cb__mode mode,
			       __m256 t_min)
{
	if (mode == CB__MODE_BTF) {
		c->r = _mm256_add_ps(_mm256_mul_ps(c->r, e->t), e->r);
		c->g = _mm256_add_ps(_mm256_mul_ps(c->g, e->t), e->g);
		c->b = _mm256_add_ps(_mm256_mul_ps(c->b, e->t), e->b);
		return _mm256_setzero_si256();
	}
	c->r = _mm256_add_ps(c->r, _mm256_mul_ps(c->t, e->r));
	c->g = _mm256_add_ps(c->g, _mm256_mul_ps(c->t, e->g));
	c->b = _mm256_add_ps(c->b, _mm256_mul_ps(c->t, e->b));
	c->t = _mm256_mul_ps(c->t, e->t);
	return _mm256_castps_si256(_mm256_cmp_ps(c->t, t_min, _CMP_LT_OQ));
}

/* Samples from x to the boundary of the block [lo, lo + side) along an
 * axis on which positions move by -r per sample (+inf if r = 0). */
static AVX2 __m256 steps8(__m256 x, __m256i lo, __m256i side, __m256 r)
{
	const __m256 flo = _mm256_cvtepi32_ps(lo);
	const __m256 fhi = _mm256_cvtepi32_ps(_mm256_add_epi32(lo, side));
	const __m256 down = _mm256_cmp_ps(r, _mm256_setzero_ps(), _CMP_GT_OQ);
	const __m256 d = _mm256_blendv_ps(_mm256_sub_ps(fhi, x),
					  _mm256_sub_ps(x, flo), down);
	const __m256 abs_r = _mm256_andnot_ps(_mm256_set1_ps(-0.0f), r);
	return _mm256_div_ps(d, abs_r);
}

/* Start of the aligned block of 2^s voxels that holds voxel i. */
static AVX2 __m256i block8(__m256i i, __m256i s)
{
	return _mm256_sllv_epi32(_mm256_srlv_epi32(i, s), s);
}

/*
 * Empty-space skipping inside the loop, as leap16 in kernel_avx512.c (the
 * comment there says why it is exact, and how *idle leaves lookups out):
 * the active lanes whose sample n lies in an empty block move n past the
 * samples that lie in it; returns them (all bits of a lane set).
 */
static AVX2 __m256i leap8(const cb__frame *f, __m256 x, __m256 y, __m256 z,
			  __m256 px, __m256 py, __m256 pz, __m256 rx, __m256 ry,
			  __m256 rz, __m256i *n, __m256i end, __m256i active,
			  long long *leapt, int *idle)
{
	if (*idle > 0) {
		--*idle;
		return _mm256_setzero_si256();
	}
	const __m256i ix = _mm256_cvttps_epi32(x), iy = _mm256_cvttps_epi32(y),
		      iz = _mm256_cvttps_epi32(z);
	__m256i idx = _mm256_add_epi32(
	    _mm256_srli_epi32(ix, CB_BRICK_SHIFT),
	    _mm256_add_epi32(
		_mm256_mullo_epi32(_mm256_srli_epi32(iy, CB_BRICK_SHIFT),
				   _mm256_set1_epi32(f->brick_pitch_y)),
		_mm256_mullo_epi32(_mm256_srli_epi32(iz, CB_BRICK_SHIFT),
				   _mm256_set1_epi32(f->brick_pitch_z))));
	/* finished lanes (positions possibly outside) look up brick 0 */
	idx = _mm256_and_si256(idx, active);
	_Alignas(32) int32_t off[8], shift[8];
	_mm256_store_si256((__m256i *)off, idx);
	for (int k = 0; k < 8; k++)
		shift[k] = f->leap_shift[off[k]];
	const __m256i s =
	    _mm256_and_si256(active, _mm256_load_si256((const __m256i *)shift));
	const __m256i empty =
	    _mm256_xor_si256(_mm256_cmpeq_epi32(s, _mm256_setzero_si256()),
			     _mm256_set1_epi32(-1));
	*idle = _mm256_testz_si256(empty, empty) ? CB__LEAP_IDLE : 0;
	if (*idle)
		return empty;
	const __m256i one = _mm256_set1_epi32(1);
	const __m256i side = _mm256_sllv_epi32(one, s);
	const __m256i lx = block8(ix, s), ly = block8(iy, s),
		      lz = block8(iz, s);
	__m256 k =
	    _mm256_min_ps(steps8(x, lx, side, rx), steps8(y, ly, side, ry));
	k = _mm256_min_ps(k, steps8(z, lz, side, rz));
	k = _mm256_min_ps(k, _mm256_set1_ps(16777216.0f));
	__m256i kk = _mm256_sub_epi32(_mm256_cvttps_epi32(k), one);
	kk = _mm256_max_epi32(kk, _mm256_setzero_si256());
	kk = _mm256_min_epi32(kk,
			      _mm256_sub_epi32(_mm256_sub_epi32(end, *n), one));
	const __m256i m = _mm256_add_epi32(*n, kk);
	const __m256 fm = _mm256_cvtepi32_ps(m);
	const __m256 xm = _mm256_sub_ps(px, _mm256_mul_ps(fm, rx)),
		     ym = _mm256_sub_ps(py, _mm256_mul_ps(fm, ry)),
		     zm = _mm256_sub_ps(pz, _mm256_mul_ps(fm, rz));
	const __m256i same = _mm256_and_si256(
	    _mm256_cmpeq_epi32(lx, block8(_mm256_cvttps_epi32(xm), s)),
	    _mm256_and_si256(
		_mm256_cmpeq_epi32(ly, block8(_mm256_cvttps_epi32(ym), s)),
		_mm256_cmpeq_epi32(lz, block8(_mm256_cvttps_epi32(zm), s))));
	kk = _mm256_and_si256(kk, same);
	const __m256i skipped =
	    _mm256_and_si256(empty, _mm256_add_epi32(kk, one));
	_Alignas(32) int32_t lane[8];
	_mm256_store_si256((__m256i *)lane, skipped);
	for (int i = 0; i < 8; i++)
		*leapt += lane[i];
	*n = _mm256_add_epi32(*n, skipped);
	return empty;
}

/*
 * Pixel and tiled order: rays i0..i0+7 of rs whose bit is set in mask, to
 * their ends. Positions, voxel offsets and interpolation weights are
 * computed 8-wide; voxels and table entries are loaded lane by lane (an
 * 8-lane gather costs more than the loads it replaces: docs/BENCHMARKS.md,
 * section 5, "Gathers against lane-by-lane loads"); compositing is 8-wide
 * again.
 */
static AVX2 void march8(const cb__frame *f, cb_interp interp, cb__mode mode,
			int leap, cb__rays *rs, int i0, unsigned lane_mask)
{
	const __m256i bits = _mm256_setr_epi32(1, 2, 4, 8, 16, 32, 64, 128);
	const __m256i mine = _mm256_cmpeq_epi32(
	    _mm256_and_si256(_mm256_set1_epi32((int)lane_mask), bits), bits);
	__m256i n = _mm256_loadu_si256((const __m256i *)(rs->n + i0));
	const __m256i end =
	    _mm256_loadu_si256((const __m256i *)(rs->n_end + i0));
	__m256i active = _mm256_and_si256(mine, _mm256_cmpgt_epi32(end, n));
	if (_mm256_testz_si256(active, active))
		return;
	const __m256 px = _mm256_loadu_ps(rs->p0[0] + i0),
		     py = _mm256_loadu_ps(rs->p0[1] + i0),
		     pz = _mm256_loadu_ps(rs->p0[2] + i0);
	const __m256 rx = _mm256_loadu_ps(rs->r[0] + i0),
		     ry = _mm256_loadu_ps(rs->r[1] + i0),
		     rz = _mm256_loadu_ps(rs->r[2] + i0);
	const __m256 t_min = _mm256_set1_ps(f->t_min);
	lanes8 c = {
	    _mm256_loadu_ps(rs->c[0] + i0), _mm256_loadu_ps(rs->c[1] + i0),
	    _mm256_loadu_ps(rs->c[2] + i0), _mm256_loadu_ps(rs->c[3] + i0)};
	__m256i dead = _mm256_setzero_si256(); /* terminated (front to back) */
	long long leapt = 0;
	int idle = 0; /* empty-space lookups still to leave out */
	for (;;) {
		const __m256 fn = _mm256_cvtepi32_ps(n);
		const __m256 x = _mm256_sub_ps(px, _mm256_mul_ps(fn, rx));
		const __m256 y = _mm256_sub_ps(py, _mm256_mul_ps(fn, ry));
		const __m256 z = _mm256_sub_ps(pz, _mm256_mul_ps(fn, rz));
		/* work: the active lanes that sample this step (the others
		 * composite the identity entry) */
		__m256i work = active;
		if (leap) {
			work = _mm256_andnot_si256(leap8(f, x, y, z, px, py, pz,
							 rx, ry, rz, &n, end,
							 active, &leapt, &idle),
						   active);
			if (_mm256_testz_si256(work, work))
				goto next;
		}
		const lanes8 e = classify8(f, interp, x, y, z, work);
		if (mode == CB__MODE_FTB) {
			/* A ray that terminated keeps its colour while its
			 * index runs on with the others: the next sample's
			 * position and loads then never wait for this
			 * sample's compositing (loads, table, multiply,
			 * compare), which would otherwise be the loop's
			 * carried dependency. */
			const lanes8 before = c;
			const __m256i term = composite8(&c, &e, mode, t_min);
			const __m256 keep = _mm256_castsi256_ps(dead);
			c.r = _mm256_blendv_ps(c.r, before.r, keep);
			c.g = _mm256_blendv_ps(c.g, before.g, keep);
			c.b = _mm256_blendv_ps(c.b, before.b, keep);
			c.t = _mm256_blendv_ps(c.t, before.t, keep);
			dead =
			    _mm256_or_si256(dead, _mm256_and_si256(term, work));
		} else {
			composite8(&c, &e, mode, t_min);
		}
		n = _mm256_sub_epi32(n, work); /* working lanes are -1 */
	next:
		active = _mm256_and_si256(active, _mm256_cmpgt_epi32(end, n));
		const __m256i live = _mm256_andnot_si256(dead, active);
		if (_mm256_testz_si256(live, live))
			break;
	}
	/* a terminated ray is done: n = n_end */
	n = _mm256_blendv_epi8(n, end, dead);
	_mm256_maskstore_epi32(rs->n + i0, mine, n);
	_mm256_maskstore_ps(rs->c[0] + i0, mine, c.r);
	_mm256_maskstore_ps(rs->c[1] + i0, mine, c.g);
	_mm256_maskstore_ps(rs->c[2] + i0, mine, c.b);
	_mm256_maskstore_ps(rs->c[3] + i0, mine, c.t);
	rs->leapt += leapt;
}

/*
 * Cuboid order: marches a list of rays, each until it crosses the plane of
 * the face it was listed for (or ends, or terminates), keeping all 8 lanes
 * busy: a lane whose ray leaves writes it back and takes the next ray of
 * the list. Cuboid visits give short segments of varied length, so fixed
 * groups of 8 would idle about half their lanes (docs/BENCHMARKS.md,
 * section 3, "Lane use in cuboid order").
 */
static AVX2 void march_list(const cb__frame *f, cb_interp interp, cb__mode mode,
			    int leap, cb__rays *rs, const uint32_t *list,
			    int count, const cb__face_rule *rules)
{
	_Alignas(32) int32_t l_idx[8], l_n[8], l_end[8], l_ax0[8], l_ax1[8],
	    l_side0[8];
	_Alignas(32) float l_p[3][8], l_r[3][8], l_c[4][8], l_plane[8];
	const __m256 t_min = _mm256_set1_ps(f->t_min);
	int next = 0;
	for (int k = 0; k < 8; k++)
		l_idx[k] = -1;
	unsigned refill = 0xff;
	long long leapt = 0;
	int idle = 0; /* empty-space lookups still to leave out */
	__m256i n = _mm256_setzero_si256(), end = n, valid = n, dead = n,
		ax0 = n, ax1 = n, side0 = n;
	__m256 px = _mm256_setzero_ps(), py = px, pz = px, rx = px, ry = px,
	       rz = px, plane = px;
	lanes8 c = {px, px, px, px};
	for (;;) {
		if (refill) {
			/* a terminated ray is done: n = n_end; every dead
			 * lane is among the refilled ones */
			n = _mm256_blendv_epi8(n, end, dead);
			dead = _mm256_setzero_si256();
			_mm256_store_si256((__m256i *)l_n, n);
			_mm256_store_ps(l_c[0], c.r);
			_mm256_store_ps(l_c[1], c.g);
			_mm256_store_ps(l_c[2], c.b);
			_mm256_store_ps(l_c[3], c.t);
			for (unsigned m = refill; m; m &= m - 1) {
				const int k = __builtin_ctz(m);
				int i = l_idx[k];
				if (i >= 0) { /* write back the finished ray */
					rs->n[i] = l_n[k];
					for (int a = 0; a < 4; a++)
						rs->c[a][i] = l_c[a][k];
				}
				if (next == count) {
					l_idx[k] = -1;
					l_n[k] = l_end[k] = 0;
					continue;
				}
				const uint32_t e = list[next++];
				const cb__face_rule *rule = &rules[e & 7];
				i = (int)(e >> 3);
				l_idx[k] = i;
				l_n[k] = rs->n[i];
				l_end[k] = rs->n_end[i];
				for (int a = 0; a < 3; a++) {
					l_p[a][k] = rs->p0[a][i];
					l_r[a][k] = rs->r[a][i];
				}
				for (int a = 0; a < 4; a++)
					l_c[a][k] = rs->c[a][i];
				l_plane[k] = rule->plane;
				l_ax0[k] = rule->axis == 0 ? -1 : 0;
				l_ax1[k] = rule->axis == 1 ? -1 : 0;
				l_side0[k] = rule->side ? 0 : -1;
			}
			refill = 0;
			n = _mm256_load_si256((const __m256i *)l_n);
			end = _mm256_load_si256((const __m256i *)l_end);
			valid = _mm256_cmpgt_epi32(
			    _mm256_load_si256((const __m256i *)l_idx),
			    _mm256_set1_epi32(-1));
			if (_mm256_testz_si256(valid, valid)) {
				rs->leapt += leapt;
				break;
			}
			ax0 = _mm256_load_si256((const __m256i *)l_ax0);
			ax1 = _mm256_load_si256((const __m256i *)l_ax1);
			side0 = _mm256_load_si256((const __m256i *)l_side0);
			px = _mm256_load_ps(l_p[0]);
			py = _mm256_load_ps(l_p[1]);
			pz = _mm256_load_ps(l_p[2]);
			rx = _mm256_load_ps(l_r[0]);
			ry = _mm256_load_ps(l_r[1]);
			rz = _mm256_load_ps(l_r[2]);
			c.r = _mm256_load_ps(l_c[0]);
			c.g = _mm256_load_ps(l_c[1]);
			c.b = _mm256_load_ps(l_c[2]);
			c.t = _mm256_load_ps(l_c[3]);
			plane = _mm256_load_ps(l_plane);
		}
		const __m256 fn = _mm256_cvtepi32_ps(n);
		const __m256 x = _mm256_sub_ps(px, _mm256_mul_ps(fn, rx));
		const __m256 y = _mm256_sub_ps(py, _mm256_mul_ps(fn, ry));
		const __m256 z = _mm256_sub_ps(pz, _mm256_mul_ps(fn, rz));
		__m256 q = _mm256_blendv_ps(z, y, _mm256_castsi256_ps(ax1));
		q = _mm256_blendv_ps(q, x, _mm256_castsi256_ps(ax0));
		/* side 1 leaves at q >= plane, side 0 at q < plane */
		const __m256i ge =
		    _mm256_castps_si256(_mm256_cmp_ps(q, plane, _CMP_GE_OQ));
		const __m256i ended = _mm256_xor_si256(
		    _mm256_cmpgt_epi32(end, n), _mm256_set1_epi32(-1));
		const __m256i leave = _mm256_or_si256(
		    _mm256_or_si256(_mm256_xor_si256(ge, side0), ended), dead);
		const __m256i done = _mm256_and_si256(valid, leave);
		if (!_mm256_testz_si256(done, done)) {
			refill = (unsigned)_mm256_movemask_ps(
			    _mm256_castsi256_ps(done));
			continue;
		}
		__m256i work = valid;
		if (leap) {
			/* a lane may leap past the face: the next step's test
			 * sees it and refills the lane */
			work = _mm256_andnot_si256(leap8(f, x, y, z, px, py, pz,
							 rx, ry, rz, &n, end,
							 valid, &leapt, &idle),
						   valid);
			if (_mm256_testz_si256(work, work)) {
				dead = _mm256_setzero_si256();
				continue;
			}
		}
		const lanes8 e = classify8(f, interp, x, y, z, work);
		const __m256i term = composite8(&c, &e, mode, t_min);
		n = _mm256_sub_epi32(n, work); /* working lanes are -1 */
		/* A terminated ray leaves at the next step (refill sets its n
		 * to n_end); n itself never waits for the compositing. */
		dead = _mm256_and_si256(term, work);
	}
}

/* One specialised loop per (interp, compositing, leap), chosen per call. */
#define VARIANTS(NAME, INTERP, MODE, LEAP)                                     \
	__attribute__((target("avx2"))) static void march8_##NAME(             \
	    const cb__frame *f, cb__rays *rs, int i0, unsigned mask)           \
	{                                                                      \
		march8(f, INTERP, MODE, LEAP, rs, i0, mask);                   \
	}                                                                      \
	__attribute__((target("avx2"))) static void list_##NAME(               \
	    const cb__frame *f, cb__rays *rs, const uint32_t *list, int count, \
	    const cb__face_rule *rules)                                        \
	{                                                                      \
		march_list(f, INTERP, MODE, LEAP, rs, list, count, rules);     \
	}
CB__KERNEL_VARIANTS(VARIANTS)

void cb__march8_avx2(const cb__frame *f, cb__rays *rs, int i0, unsigned mask)
{
	CB__KERNEL_PICK(f, march8)(f, rs, i0, mask);
}

void cb__march_list_avx2(const cb__frame *f, cb__rays *rs, const uint32_t *list,
			 int count, const cb__face_rule *rules)
{
	CB__KERNEL_PICK(f, list)(f, rs, list, count, rules);
}

int cb__kernel_avx2_usable(const cb_volume *vol)
{
	if (vol && !cb__kernel_offsets_fit(vol))
		return 0;
	__builtin_cpu_init();
	return __builtin_cpu_supports("avx2");
}

#else
void cb__march8_avx2(const cb__frame *f, cb__rays *rs, int i0, unsigned mask)
{
	(void)f, (void)rs, (void)i0, (void)mask;
}

void cb__march_list_avx2(const cb__frame *f, cb__rays *rs, const uint32_t *list,
			 int count, const cb__face_rule *rules)
{
	(void)f, (void)rs, (void)list, (void)count, (void)rules;
}

int cb__kernel_avx2_usable(const cb_volume *vol)
{
	(void)vol;
	return 0;
}
#endif
