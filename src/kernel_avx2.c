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

#include "kernel_avx2_sample.h"

/* The active lanes with some opacity (only those are lit). */
static AVX2 __m256i lit_lanes8(const lanes8 *e, __m256i active)
{
	return _mm256_and_si256(
	    active, _mm256_castps_si256(
			_mm256_cmp_ps(e->t, _mm256_set1_ps(1.0f), _CMP_LT_OQ)));
}

static AVX2 lanes8 classify8(const cb__frame *f, cb_interp interp,
			     cb__mode mode, __m256 x, __m256 y, __m256 z,
			     __m256i active)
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
		/* unrolled: the loop overhead is half of each load */
#pragma GCC unroll 8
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
		const __m256 corners[8] = {LO(w00), HI(w00), LO(w10), HI(w10),
					   LO(w01), HI(w01), LO(w11), HI(w11)};
#undef LO
#undef HI
		const __m256 v = trilerp8(corners, fx, fy, fz);
		if (mode == CB__MODE_ISO) { /* the value itself */
			const __m256 zero = _mm256_setzero_ps();
			return (lanes8){v, zero, zero, zero};
		}
		__m256i e = _mm256_cvttps_epi32(_mm256_add_ps(
		    _mm256_mul_ps(v, _mm256_set1_ps(CB__LINEAR_TABLE_SCALE)),
		    half));
		if (mode == CB__MODE_MAX || mode == CB__MODE_SUM)
			return value8(f, e, active);
		e = _mm256_blendv_epi8(ident, e, active);
		_mm256_store_si256((__m256i *)ent, e);
		lanes8 s = load_entries(f->table, ent);
		if (f->gradients) {
			const __m256i m = lit_lanes8(&s, active);
			if (!_mm256_testz_si256(m, m)) {
				const __m256i ia[3] = {ix, iy, iz};
				const __m256 w[3] = {fx, fy, fz};
				__m256 g[3];
				gradient_linear8(f, b, idx, ia, w, m, g);
				lit8(f, g, m, &s);
			}
		}
		return s;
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
		/* unrolled: the loop overhead is half of each load */
#pragma GCC unroll 8
		for (int k = 0; k < 8; k++)
			ent[k] |= o[off[k]];
		if (mode == CB__MODE_MAX || mode == CB__MODE_SUM)
			return value8(
			    f, _mm256_load_si256((const __m256i *)ent), active);
		if (mode == CB__MODE_ISO) { /* inactive lanes: masked later */
			const __m256 zero = _mm256_setzero_ps();
			return (lanes8){_mm256_cvtepi32_ps(_mm256_load_si256(
					    (const __m256i *)ent)),
					zero, zero, zero};
		}
		lanes8 s = load_entries(f->table, ent);
		if (f->gradients) {
			const __m256i m = lit_lanes8(&s, active);
			if (!_mm256_testz_si256(m, m)) {
				__m256 g[3];
				gradient_nearest8(f, idx, m, g);
				lit8(f, g, m, &s);
			}
		}
		return s;
	}
}

/*
 * Iso mode: the lanes of m whose value v reaches f->iso have found their
 * surface; each is finished by the scalar cb__iso_step (once per ray), on
 * the floats the scalar loop has, as kernel_avx512.c's iso_hits16.
 * Returns those lanes (they terminate).
 */
static AVX2 __m256i iso_hits8(const cb__frame *f, cb_interp interp, lanes8 *c,
			      __m256 v, __m256i n, const __m256 p[6], __m256 x,
			      __m256 y, __m256 z, __m256i m)
{
	const __m256i hits =
	    _mm256_and_si256(m, _mm256_castps_si256(_mm256_cmp_ps(
				    v, _mm256_set1_ps(f->iso), _CMP_GE_OQ)));
	const unsigned bits =
	    (unsigned)_mm256_movemask_ps(_mm256_castsi256_ps(hits));
	if (!bits)
		return hits;
	_Alignas(32) float lane[14][8];
	_Alignas(32) int32_t ln[8];
	const __m256 in[14] = {p[0], p[1], p[2], p[3], p[4], p[5], x,
			       y,    z,	   v,	 c->r, c->g, c->b, c->t};
	for (int i = 0; i < 14; i++)
		_mm256_store_ps(lane[i], in[i]);
	_mm256_store_si256((__m256i *)ln, n);
	for (unsigned h = bits; h; h &= h - 1) {
		const int k = __builtin_ctz(h);
		const float p0[3] = {lane[0][k], lane[1][k], lane[2][k]};
		const float r[3] = {lane[3][k], lane[4][k], lane[5][k]};
		float cc[4] = {lane[10][k], lane[11][k], lane[12][k],
			       lane[13][k]};
		cb__iso_step(f, interp, p0, r, ln[k], lane[6][k], lane[7][k],
			     lane[8][k], lane[9][k], cc);
		for (int i = 0; i < 4; i++)
			lane[10 + i][k] = cc[i];
	}
	c->r = _mm256_load_ps(lane[10]);
	c->g = _mm256_load_ps(lane[11]);
	c->b = _mm256_load_ps(lane[12]);
	c->t = _mm256_load_ps(lane[13]);
	return hits;
}

/*
 * Composites entries e into c, lane by lane the scalar cb__composite:
 * back to front c = c * t + ca; front to back c = c + T * ca, T = T * t;
 * max c.r = max(c.r, e.r); sum c.r += e.r. Returns the lanes that
 * terminate (front to back T < stop, max c.r >= stop).
 */
static AVX2 __m256i composite8(lanes8 *c, const lanes8 *e, cb__mode mode,
			       __m256 stop)
{
	if (mode == CB__MODE_MAX) {
		c->r = _mm256_max_ps(c->r, e->r);
		return _mm256_castps_si256(
		    _mm256_cmp_ps(c->r, stop, _CMP_GE_OQ));
	}
	if (mode == CB__MODE_SUM) {
		c->r = _mm256_add_ps(c->r, e->r);
		return _mm256_setzero_si256();
	}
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
	return _mm256_castps_si256(_mm256_cmp_ps(c->t, stop, _CMP_LT_OQ));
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
			  int max_mode, __m256 cur, long long *leapt, int *idle)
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
#pragma GCC unroll 8
	for (int k = 0; k < 8; k++)
		shift[k] = f->leap_shift[off[k]];
	__m256i s =
	    _mm256_and_si256(active, _mm256_load_si256((const __m256i *)shift));
	if (max_mode && f->brick_top) {
		/* a brick that cannot raise the lane's value: that brick */
		_Alignas(32) int32_t top[8];
#pragma GCC unroll 8
		for (int k = 0; k < 8; k++)
			top[k] = f->brick_top[off[k]];
		const __m256i low = _mm256_castps_si256(_mm256_cmp_ps(
		    _mm256_cvtepi32_ps(_mm256_load_si256((const __m256i *)top)),
		    cur, _CMP_LE_OQ));
		const __m256i brick = _mm256_and_si256(
		    _mm256_and_si256(active, low),
		    _mm256_cmpeq_epi32(s, _mm256_setzero_si256()));
		s = _mm256_or_si256(
		    s,
		    _mm256_and_si256(brick, _mm256_set1_epi32(CB_BRICK_SHIFT)));
	}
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

/* The planes of the box bx = {lo[3], hi[3]}, broadcast. */
static AVX2 void box_planes8(const float *bx, __m256 lo[3], __m256 hi[3])
{
	for (int a = 0; a < 3; a++) {
		lo[a] = _mm256_broadcast_ss(bx + a);
		hi[a] = _mm256_broadcast_ss(bx + 3 + a);
	}
}

/* Lanes of active (all bits set) whose position lies in the box [lo, hi). */
static AVX2 __m256i in_box8(__m256i active, __m256 x, __m256 y, __m256 z,
			    const __m256 lo[3], const __m256 hi[3])
{
	__m256 in = _mm256_and_ps(_mm256_cmp_ps(x, lo[0], _CMP_GE_OQ),
				  _mm256_cmp_ps(x, hi[0], _CMP_LT_OQ));
	in = _mm256_and_ps(in, _mm256_cmp_ps(y, lo[1], _CMP_GE_OQ));
	in = _mm256_and_ps(in, _mm256_cmp_ps(y, hi[1], _CMP_LT_OQ));
	in = _mm256_and_ps(in, _mm256_cmp_ps(z, lo[2], _CMP_GE_OQ));
	in = _mm256_and_ps(in, _mm256_cmp_ps(z, hi[2], _CMP_LT_OQ));
	return _mm256_and_si256(active, _mm256_castps_si256(in));
}

/* As exit_steps16 in kernel_avx512.c: an estimate of the samples the
 * lanes of in still take inside the box (a stopping point only). */
static AVX2 int exit_steps8(__m256i in, __m256 x, __m256 y, __m256 z, __m256 rx,
			    __m256 ry, __m256 rz, const __m256 lo[3],
			    const __m256 hi[3])
{
	const __m256 q[3] = {x, y, z}, r[3] = {rx, ry, rz};
	const __m256 zero = _mm256_setzero_ps();
	const __m256 sign = _mm256_set1_ps(-0.0f);
	__m256 k = _mm256_set1_ps(16777216.0f);
	for (int a = 0; a < 3; a++) {
		/* positions move by -r a sample: down to lo if r > 0 */
		const __m256 down = _mm256_cmp_ps(r[a], zero, _CMP_GT_OQ);
		const __m256 moves = _mm256_cmp_ps(r[a], zero, _CMP_NEQ_OQ);
		const __m256 d =
		    _mm256_blendv_ps(_mm256_sub_ps(hi[a], q[a]),
				     _mm256_sub_ps(q[a], lo[a]), down);
		const __m256 s = _mm256_mul_ps(
		    d, _mm256_rcp_ps(_mm256_andnot_ps(sign, r[a])));
		/* min(s, k) keeps k where s is NaN (0 * the infinite
		 * reciprocal of a denormal step) */
		k = _mm256_blendv_ps(k, _mm256_min_ps(s, k), moves);
	}
	/* the most over the lanes of in (the others count 0), at least one
	 * step: every round advances */
	__m256i m =
	    _mm256_and_si256(in, _mm256_max_epi32(_mm256_cvttps_epi32(k),
						  _mm256_setzero_si256()));
	m = _mm256_max_epi32(m, _mm256_permute2x128_si256(m, m, 1));
	m = _mm256_max_epi32(m, _mm256_shuffle_epi32(m, 0x4e));
	m = _mm256_max_epi32(m, _mm256_shuffle_epi32(m, 0xb1));
	return _mm256_cvtsi256_si32(m) + 1;
}

/* Positions of sample n of the 8 rays (p, r). */
static AVX2 void pos8(__m256i n, __m256 px, __m256 py, __m256 pz, __m256 rx,
		      __m256 ry, __m256 rz, __m256 *x, __m256 *y, __m256 *z)
{
	const __m256 fn = _mm256_cvtepi32_ps(n);
	*x = _mm256_sub_ps(px, _mm256_mul_ps(fn, rx));
	*y = _mm256_sub_ps(py, _mm256_mul_ps(fn, ry));
	*z = _mm256_sub_ps(pz, _mm256_mul_ps(fn, rz));
}

/* Bit k set where lane k of v has its bits set. */
static AVX2 unsigned lane_bits8(__m256i v)
{
	return (unsigned)_mm256_movemask_ps(_mm256_castsi256_ps(v));
}

/*
 * Rays i0..i0+7 of rs whose bit is set in mask, to their ends (box 0: pixel
 * and tiled order) or while their samples lie in the box bx (box 1: a
 * cuboid visit), as march16 in kernel_avx512.c (the comment there says why
 * a lane waiting in empty space jumps first). Positions, voxel offsets and
 * interpolation weights are computed 8-wide; voxels and table entries are
 * loaded lane by lane (an 8-lane gather costs more than the loads it
 * replaces: docs/BENCHMARKS.md, section 5, "Gathers against lane-by-lane
 * loads"); compositing is 8-wide again. Returns the lanes of mask with
 * samples left.
 */
static AVX2 unsigned march8(const cb__frame *f, cb_interp interp, cb__mode mode,
			    int leap, int box, int count, cb__rays *rs, int i0,
			    unsigned lane_mask, const float *bx,
			    cb__box_stats *bs)
{
	const __m256i bits = _mm256_setr_epi32(1, 2, 4, 8, 16, 32, 64, 128);
	const __m256i mine = _mm256_cmpeq_epi32(
	    _mm256_and_si256(_mm256_set1_epi32((int)lane_mask), bits), bits);
	__m256i n = _mm256_loadu_si256((const __m256i *)(rs->n + i0));
	const __m256i end =
	    _mm256_loadu_si256((const __m256i *)(rs->n_end + i0));
	__m256i active = _mm256_and_si256(mine, _mm256_cmpgt_epi32(end, n));
	if (_mm256_testz_si256(active, active))
		return 0;
	const __m256 px = _mm256_loadu_ps(rs->p0[0] + i0),
		     py = _mm256_loadu_ps(rs->p0[1] + i0),
		     pz = _mm256_loadu_ps(rs->p0[2] + i0);
	const __m256 rx = _mm256_loadu_ps(rs->r[0] + i0),
		     ry = _mm256_loadu_ps(rs->r[1] + i0),
		     rz = _mm256_loadu_ps(rs->r[2] + i0);
	const __m256 stop =
	    _mm256_set1_ps(mode == CB__MODE_MAX ? f->stop_at : f->t_min);
	long long leapt = 0;
	if (box) {
		/* broadcast where needed, not kept in registers across
		 * the loop: it has none to spare */
		__m256 lo[3], hi[3];
		box_planes8(bx, lo, hi);
		__m256 x, y, z;
		pos8(n, px, py, pz, rx, ry, rz, &x, &y, &z);
		__m256i in = in_box8(active, x, y, z, lo, hi);
		/* as in march16: lanes in empty space leap first only if no
		 * lane is in the box */
		__m256i wait = _mm256_testz_si256(in, in)
				   ? active
				   : _mm256_setzero_si256();
		if (leap && !_mm256_testz_si256(wait, wait)) {
			const __m256i n_before = n;
			for (;;) {
				int look = 0; /* never leave a lookup out */
				/* the frame's empty blocks only: the lanes'
				 * values are not loaded yet */
				wait =
				    leap8(f, x, y, z, px, py, pz, rx, ry, rz,
					  &n, end, wait, 0, _mm256_setzero_ps(),
					  &leapt, &look);
				wait = _mm256_and_si256(
				    wait, _mm256_cmpgt_epi32(end, n));
				if (_mm256_testz_si256(wait, wait))
					break;
				pos8(n, px, py, pz, rx, ry, rz, &x, &y, &z);
			}
			const __m256i moved = _mm256_andnot_si256(
			    _mm256_cmpeq_epi32(n, n_before), mine);
			if (!_mm256_testz_si256(moved, moved)) {
				_mm256_maskstore_epi32(rs->n + i0, moved, n);
				active = _mm256_and_si256(
				    mine, _mm256_cmpgt_epi32(end, n));
				pos8(n, px, py, pz, rx, ry, rz, &x, &y, &z);
				in = in_box8(active, x, y, z, lo, hi);
			}
			rs->leapt += leapt;
			leapt = 0;
		}
		if (_mm256_testz_si256(in, in))
			return lane_bits8(
			    _mm256_and_si256(mine, _mm256_cmpgt_epi32(end, n)));
		bs->entered += __builtin_popcount(lane_bits8(active));
	}
	lanes8 c = {
	    _mm256_loadu_ps(rs->c[0] + i0), _mm256_loadu_ps(rs->c[1] + i0),
	    _mm256_loadu_ps(rs->c[2] + i0), _mm256_loadu_ps(rs->c[3] + i0)};
	__m256i dead = _mm256_setzero_si256(); /* terminated (front to back) */
	int idle = 0; /* empty-space lookups still to leave out */
	long long steps = 0;
	__m256i composited = _mm256_setzero_si256();
	/* A box march goes in rounds, as march16's (kernel_avx512.c says
	 * why): within a round the loop is pixel order's, up to end_k. */
	__m256i end_k = end;
	for (;;) {
		if (box) {
			__m256 x, y, z;
			pos8(n, px, py, pz, rx, ry, rz, &x, &y, &z);
			__m256 lo[3], hi[3];
			box_planes8(bx, lo, hi);
			const __m256i live = _mm256_andnot_si256(dead, active);
			const __m256i in = in_box8(live, x, y, z, lo, hi);
			if (_mm256_testz_si256(in, in))
				break;
			const int k =
			    exit_steps8(in, x, y, z, rx, ry, rz, lo, hi);
			end_k = _mm256_min_epi32(
			    end, _mm256_add_epi32(n, _mm256_set1_epi32(k)));
			active = _mm256_and_si256(live,
						  _mm256_cmpgt_epi32(end_k, n));
		}
		for (;;) {
			__m256 x, y, z;
			pos8(n, px, py, pz, rx, ry, rz, &x, &y, &z);
			if (count)
				steps++;
			/* work: the active lanes that sample this step (the
			 * others composite the identity entry) */
			__m256i work = active;
			if (leap) {
				work = _mm256_andnot_si256(
				    leap8(f, x, y, z, px, py, pz, rx, ry, rz,
					  &n, end, active, mode == CB__MODE_MAX,
					  c.r, &leapt, &idle),
				    active);
				if (_mm256_testz_si256(work, work))
					goto next;
			}
			const lanes8 e =
			    classify8(f, interp, mode, x, y, z, work);
			if (count) /* lanes that composite (-1 each) */
				composited = _mm256_add_epi32(
				    composited,
				    _mm256_andnot_si256(dead, work));
			if (mode == CB__MODE_ISO) {
				const __m256 pr[6] = {px, py, pz, rx, ry, rz};
				dead = _mm256_or_si256(
				    dead,
				    iso_hits8(f, interp, &c, e.r, n, pr, x, y,
					      z,
					      _mm256_andnot_si256(dead, work)));
			} else if (mode == CB__MODE_FTB ||
				   mode == CB__MODE_MAX) {
				/* A ray that terminated keeps its colour while
				 * its index runs on with the others: the next
				 * sample's position and loads then never wait
				 * for this sample's compositing (loads, table,
				 * multiply, compare), which would otherwise be
				 * the loop's carried dependency. */
				const lanes8 before = c;
				const __m256i term =
				    composite8(&c, &e, mode, stop);
				const __m256 keep = _mm256_castsi256_ps(dead);
				c.r = _mm256_blendv_ps(c.r, before.r, keep);
				c.g = _mm256_blendv_ps(c.g, before.g, keep);
				c.b = _mm256_blendv_ps(c.b, before.b, keep);
				c.t = _mm256_blendv_ps(c.t, before.t, keep);
				dead = _mm256_or_si256(
				    dead, _mm256_and_si256(term, work));
			} else {
				composite8(&c, &e, mode, stop);
			}
			n = _mm256_sub_epi32(n, work); /* working lanes: -1 */
		next:
			active = _mm256_and_si256(active,
						  _mm256_cmpgt_epi32(end_k, n));
			const __m256i live = _mm256_andnot_si256(dead, active);
			if (_mm256_testz_si256(live, live))
				break;
		}
		if (!box)
			break;
		/* the round is over: the live rays with samples left go on */
		active = _mm256_andnot_si256(
		    dead, _mm256_and_si256(mine, _mm256_cmpgt_epi32(end, n)));
		if (_mm256_testz_si256(active, active))
			break;
	}
	/* a terminated ray is done: n = n_end (the others are where they
	 * stopped: at their end, or at their first sample past the box) */
	n = _mm256_blendv_epi8(n, end, dead);
	_mm256_maskstore_epi32(rs->n + i0, mine, n);
	_mm256_maskstore_ps(rs->c[0] + i0, mine, c.r);
	_mm256_maskstore_ps(rs->c[1] + i0, mine, c.g);
	_mm256_maskstore_ps(rs->c[2] + i0, mine, c.b);
	_mm256_maskstore_ps(rs->c[3] + i0, mine, c.t);
	rs->leapt += leapt;
	if (count) {
		bs->steps += steps;
		_Alignas(32) int32_t lane[8];
		_mm256_store_si256((__m256i *)lane, composited);
		for (int i = 0; i < 8; i++)
			bs->samples -= lane[i];
	}
	return lane_bits8(_mm256_and_si256(mine, _mm256_cmpgt_epi32(end, n)));
}

/* One specialised loop per (interp, compositing, leap), chosen per call. */
#define VARIANTS(NAME, INTERP, MODE, LEAP)                                     \
	__attribute__((target("avx2"))) static void march8_##NAME(             \
	    const cb__frame *f, cb__rays *rs, int i0, unsigned mask)           \
	{                                                                      \
		march8(f, INTERP, MODE, LEAP, 0, 0, rs, i0, mask, NULL, NULL); \
	}                                                                      \
	__attribute__((target("avx2"))) static unsigned box8_##NAME(           \
	    const cb__frame *f, cb__rays *rs, int i0, const float *box,        \
	    cb__box_stats *bs)                                                 \
	{                                                                      \
		return march8(f, INTERP, MODE, LEAP, 1, 0, rs, i0, 0xff, box,  \
			      bs);                                             \
	}                                                                      \
	__attribute__((target("avx2"))) static unsigned count8_##NAME(         \
	    const cb__frame *f, cb__rays *rs, int i0, const float *box,        \
	    cb__box_stats *bs)                                                 \
	{                                                                      \
		return march8(f, INTERP, MODE, LEAP, 1, 1, rs, i0, 0xff, box,  \
			      bs);                                             \
	}
CB__KERNEL_VARIANTS(VARIANTS)

void cb__march8_avx2(const cb__frame *f, cb__rays *rs, int i0, unsigned mask)
{
	CB__KERNEL_PICK(f, march8)(f, rs, i0, mask);
}

unsigned cb__march_box8_avx2(const cb__frame *f, cb__rays *rs, int i0,
			     const float box[6], cb__box_stats *bs)
{
	if (f->count_lanes)
		return CB__KERNEL_PICK(f, count8)(f, rs, i0, box, bs);
	return CB__KERNEL_PICK(f, box8)(f, rs, i0, box, bs);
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

unsigned cb__march_box8_avx2(const cb__frame *f, cb__rays *rs, int i0,
			     const float box[6], cb__box_stats *bs)
{
	(void)f, (void)rs, (void)i0, (void)box, (void)bs;
	return 0;
}

int cb__kernel_avx2_usable(const cb_volume *vol)
{
	(void)vol;
	return 0;
}
#endif
