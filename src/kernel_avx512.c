/*
 * kernel_avx512.c - the sample loop for 16 rays at once (AVX-512F/BW/DQ/VL).
 *
 * The float operations of each lane are those of the scalar loop in
 * frame.h, in the same order, as in kernel_avx2.c: pos = p0 - (float)n * r
 * as a multiply then a subtract, truncation to the voxel, the same
 * interpolation steps, c = c * t + ca (or c + T * ca, T * t) as a multiply
 * then an add; no fused multiply-add, no reciprocal or min/max
 * approximations in a sample's arithmetic (the exit estimates of a cuboid
 * visit use an approximate reciprocal: they only decide when to look at
 * the box again). Every ray therefore gets the same bytes in any lane of
 * either vector loop or in the scalar one.
 *
 * What differs from the AVX2 loop is bookkeeping, not arithmetic:
 * - Mask registers: a lane that is done keeps its colour through a masked
 *   add/multiply (no identity table entry is needed) and reads voxel 0.
 * - A ray that terminates (front to back) stops compositing through the
 *   mask, but its sample index keeps advancing; the index is set to n_end
 *   when the ray is written back. The position and the voxel loads of the
 *   next sample therefore never wait for this sample's compositing, whose
 *   latency (load, table, transpose, multiply, compare) the AVX2 loop puts
 *   on its loop-carried chain.
 * - Cuboid visits of volumes of 2 GiB or more count voxel offsets from the
 *   visited cuboid (x and y from its corner, z from its middle), within a
 *   window of slices (rel_base16, f->rel_window); elsewhere offsets are
 *   32-bit from the origin, as in the AVX2 loop, and
 *   cb__kernel_avx512_usable() refuses such storage.
 */
#include "kernel.h"

#if defined(__x86_64__) || defined(__i386__)
#include <immintrin.h>
#include <string.h>

#include "kernel_avx512_sample.h"

/* Trilinear sampling's four corner rows (y, z = 0 or 1) of the lanes in
 * go: dword gathers from sh bytes before corner 0 (1: frames that read
 * gradients, shaded or with gradient opacity, which use the bytes beside
 * the corners too), the corners' values in
 * bytes sh and sh + 1 (lo: x = 0, hi: x = 1). */
static AVX512 void corner_rows16(const cb__frame *f, const uint8_t *b,
				 __m512i idx, __mmask16 go, int sh,
				 __m512i w[4], __m512 lo[4], __m512 hi[4])
{
	const __m512i zero = _mm512_setzero_si512();
	for (int r = 0; r < 4; r++) {
		w[r] = _mm512_mask_i32gather_epi32(
		    zero, go, idx,
		    b - sh + (r & 1) * f->pitch_y + (r >> 1) * f->pitch_z, 1);
		lo[r] = byte16(w[r], sh);
		hi[r] = byte16(w[r], sh + 1);
	}
}

/* Where voxel offsets count from: f->origin (rb NULL), or, in a cuboid
 * visit of a volume too large for 32-bit offsets from the origin, the
 * box's corner lo (f->rel_window; docs/DESIGN.md, Vector kernels). */
typedef struct rel_base16 {
	const uint8_t *origin; /* voxel lo */
	__m512i lx, ly, lz;
} rel_base16;

/* Table entries of one sample of each lane in go at (x, y, z); the other
 * lanes read voxel 0 (of rb's origin) and get entry 0, which the caller
 * masks out. */
static AVX512 lanes16 classify16(const cb__frame *f, cb_interp interp,
				 cb__mode mode, __m512 x, __m512 y, __m512 z,
				 __mmask16 go, const rel_base16 *rb)
{
	const uint8_t *origin = rb ? rb->origin : f->origin;
	const __m512i pitch_y = _mm512_set1_epi32((int)f->pitch_y),
		      pitch_z = _mm512_set1_epi32((int)f->pitch_z);
	_Alignas(64) int32_t ent[16];
	if (interp == CB_INTERP_LINEAR) {
		const __m512 half = _mm512_set1_ps(0.5f);
		const __m512 ux = _mm512_add_ps(x, half),
			     uy = _mm512_add_ps(y, half),
			     uz = _mm512_add_ps(z, half);
		__m512i ix = _mm512_cvttps_epi32(ux),
			iy = _mm512_cvttps_epi32(uy),
			iz = _mm512_cvttps_epi32(uz);
		const __m512 fx = _mm512_sub_ps(ux, _mm512_cvtepi32_ps(ix)),
			     fy = _mm512_sub_ps(uy, _mm512_cvtepi32_ps(iy)),
			     fz = _mm512_sub_ps(uz, _mm512_cvtepi32_ps(iz));
		const __m512i ia[3] = {ix, iy, iz};
		if (rb) {
			ix = _mm512_sub_epi32(ix, rb->lx);
			iy = _mm512_sub_epi32(iy, rb->ly);
			iz = _mm512_sub_epi32(iz, rb->lz);
		}
		const __m512i idx = _mm512_maskz_add_epi32(
		    go, ix,
		    _mm512_add_epi32(_mm512_mullo_epi32(iy, pitch_y),
				     _mm512_mullo_epi32(iz, pitch_z)));
		/* Four gathers of a voxel and its +x neighbour (the low two
		 * bytes of each dword; the storage has slack after its last
		 * row for the two bytes beyond). */
		const uint8_t *b = origin - 1 - f->pitch_y - f->pitch_z;
		/* Frames that read gradients (shading, gradient opacity)
		 * gather from one byte earlier: the dword then
		 * holds the x neighbours the gradient needs as well (x - 2 ..
		 * x + 1; gradient_linear16), the corners in bytes 1 and 2. */
		__m512i w[4];
		__m512 lo[4], hi[4];
		/* two specialised copies: a shift by a run-time count cost the
		 * unshaded loop 1.12-1.16x its frame time */
		if (f->gradients)
			corner_rows16(f, b, idx, go, 1, w, lo, hi);
		else
			corner_rows16(f, b, idx, go, 0, w, lo, hi);
		const __m512 corners[8] = {lo[0], hi[0], lo[1], hi[1],
					   lo[2], hi[2], lo[3], hi[3]};
		const __m512 v = trilerp16(corners, fx, fy, fz);
		if (mode == CB__MODE_ISO) { /* the value itself */
			const __m512 zero = _mm512_setzero_ps();
			return (lanes16){v, zero, zero, zero};
		}
		const __m512i e = _mm512_maskz_cvttps_epi32(
		    go,
		    _mm512_add_ps(_mm512_mul_ps(v, _mm512_set1_ps(
						       CB__LINEAR_TABLE_SCALE)),
				  half));
		if (mode == CB__MODE_MAX || mode == CB__MODE_SUM)
			return value16(f, e);
		_mm512_store_si512(ent, e);
		lanes16 s = load_entries16(f->table, ent);
		if (f->gradients) {
			/* only samples with some opacity are lit */
			const __mmask16 m = _mm512_mask_cmp_ps_mask(
			    go, s.t, _mm512_set1_ps(1.0f), _CMP_LT_OQ);
			if (m) {
				const __m512 wt[3] = {fx, fy, fz};
				__m512 g[3];
				gradient_linear16(f, b, idx, w, ia, wt, m, g);
				s = lit16(f, g, s, m);
			}
		}
		return s;
	} else {
		__m512i ix = _mm512_cvttps_epi32(x),
			iy = _mm512_cvttps_epi32(y),
			iz = _mm512_cvttps_epi32(z);
		if (rb) {
			ix = _mm512_sub_epi32(ix, rb->lx);
			iy = _mm512_sub_epi32(iy, rb->ly);
			iz = _mm512_sub_epi32(iz, rb->lz);
		}
		const __m512i idx = _mm512_maskz_add_epi32(
		    go, ix,
		    _mm512_add_epi32(_mm512_mullo_epi32(iy, pitch_y),
				     _mm512_mullo_epi32(iz, pitch_z)));
		_Alignas(64) int32_t off[16];
		_mm512_store_si512(off, idx);
		const uint8_t *o = origin;
		/* unrolled: the loop overhead is half of each load */
#pragma GCC unroll 16
		for (int k = 0; k < 16; k++)
			ent[k] = o[off[k]];
		if (mode == CB__MODE_MAX || mode == CB__MODE_SUM)
			return value16(f, _mm512_load_si512(ent));
		if (mode == CB__MODE_ISO) {
			const __m512 zero = _mm512_setzero_ps();
			return (lanes16){
			    _mm512_cvtepi32_ps(_mm512_load_si512(ent)), zero,
			    zero, zero};
		}
		lanes16 s = load_entries16(f->table, ent);
		if (f->gradients) {
			const __mmask16 m = _mm512_mask_cmp_ps_mask(
			    go, s.t, _mm512_set1_ps(1.0f), _CMP_LT_OQ);
			if (m) {
				__m512 g[3];
				gradient_nearest16(f, origin, idx, m, g);
				s = lit16(f, g, s, m);
			}
		}
		return s;
	}
}

/*
 * Iso mode: the lanes of m whose value v reaches f->iso have found their
 * surface; each is finished by the scalar cb__iso_step (the refinement,
 * the gradient and the light, once per ray), on the same floats the
 * scalar loop has. Returns those lanes (they terminate).
 */
static AVX512 __mmask16 iso_hits16(const cb__frame *f, cb_interp interp,
				   lanes16 *c, __m512 v, __m512i n,
				   const __m512 p[6], __m512 x, __m512 y,
				   __m512 z, __mmask16 m)
{
	const __mmask16 hits =
	    _mm512_mask_cmp_ps_mask(m, v, _mm512_set1_ps(f->iso), _CMP_GE_OQ);
	if (!hits)
		return 0;
	_Alignas(64) float lane[13][16];
	_Alignas(64) int32_t ln[16];
	const __m512 in[13] = {p[0], p[1], p[2], p[3], p[4], p[5], x,
			       y,    z,	   v,	 c->r, c->g, c->b};
	for (int i = 0; i < 13; i++)
		_mm512_store_ps(lane[i], in[i]);
	_mm512_store_si512(ln, n);
	_Alignas(64) float lt[16];
	_mm512_store_ps(lt, c->t);
	for (unsigned h = hits; h; h &= h - 1) {
		const int k = __builtin_ctz(h);
		const float p0[3] = {lane[0][k], lane[1][k], lane[2][k]};
		const float r[3] = {lane[3][k], lane[4][k], lane[5][k]};
		float cc[4] = {lane[10][k], lane[11][k], lane[12][k], lt[k]};
		cb__iso_step(f, interp, p0, r, ln[k], lane[6][k], lane[7][k],
			     lane[8][k], lane[9][k], cc);
		lane[10][k] = cc[0];
		lane[11][k] = cc[1];
		lane[12][k] = cc[2];
		lt[k] = cc[3];
	}
	c->r = _mm512_load_ps(lane[10]);
	c->g = _mm512_load_ps(lane[11]);
	c->b = _mm512_load_ps(lane[12]);
	c->t = _mm512_load_ps(lt);
	return hits;
}

/*
 * Composites entries e into the lanes of c in live, lane by lane the
 * scalar cb__composite: back to front c = c * t + ca; front to back
 * c = c + T * ca, T = T * t; max c.r = max(c.r, e.r); sum c.r += e.r.
 * Returns the live lanes that terminate (front to back T < stop, max
 * c.r >= stop).
 */
static AVX512 __mmask16 composite16(lanes16 *c, const lanes16 *e, cb__mode mode,
				    __m512 stop, __mmask16 live)
{
	if (mode == CB__MODE_MAX) {
		c->r = _mm512_mask_max_ps(c->r, live, c->r, e->r);
		return _mm512_mask_cmp_ps_mask(live, c->r, stop, _CMP_GE_OQ);
	}
	if (mode == CB__MODE_SUM) {
		c->r = _mm512_mask_add_ps(c->r, live, c->r, e->r);
		return 0;
	}
	if (mode == CB__MODE_BTF) {
		c->r = _mm512_mask_add_ps(c->r, live, _mm512_mul_ps(c->r, e->t),
					  e->r);
		c->g = _mm512_mask_add_ps(c->g, live, _mm512_mul_ps(c->g, e->t),
					  e->g);
		c->b = _mm512_mask_add_ps(c->b, live, _mm512_mul_ps(c->b, e->t),
					  e->b);
		return 0;
	}
	c->r = _mm512_mask_add_ps(c->r, live, c->r, _mm512_mul_ps(c->t, e->r));
	c->g = _mm512_mask_add_ps(c->g, live, c->g, _mm512_mul_ps(c->t, e->g));
	c->b = _mm512_mask_add_ps(c->b, live, c->b, _mm512_mul_ps(c->t, e->b));
	c->t = _mm512_mask_mul_ps(c->t, live, c->t, e->t);
	return _mm512_mask_cmp_ps_mask(live, c->t, stop, _CMP_LT_OQ);
}

/* Samples from x to the boundary of the block [lo, lo + side) along an
 * axis on which positions move by -r per sample (+inf if r = 0). */
static AVX512 __m512 steps16(__m512 x, __m512i lo, __m512i side, __m512 r)
{
	const __m512 flo = _mm512_cvtepi32_ps(lo);
	const __m512 fhi = _mm512_cvtepi32_ps(_mm512_add_epi32(lo, side));
	const __mmask16 down =
	    _mm512_cmp_ps_mask(r, _mm512_setzero_ps(), _CMP_GT_OQ);
	const __m512 d =
	    _mm512_mask_sub_ps(_mm512_sub_ps(fhi, x), down, x, flo);
	return _mm512_div_ps(d, _mm512_abs_ps(r));
}

/* Start of the aligned block of 2^s voxels that holds voxel i. */
static AVX512 __m512i block16(__m512i i, __m512i s)
{
	return _mm512_sllv_epi32(_mm512_srlv_epi32(i, s), s);
}

/*
 * Empty-space skipping inside the loop: the lanes of go whose sample n
 * lies in an empty block (f->leap_shift: the largest aligned empty block
 * that holds the sample's brick) jump past the samples that lie in it,
 * and are returned. Exact without margins: the jump goes to the last
 * sample m estimated to lie in the block, and is taken only if pos(m),
 * computed as the loop computes it, does lie in the block; every
 * coordinate of pos is monotone in the sample index, so the samples n..m
 * all lie in the block, and every one is the identity. Otherwise just
 * sample n (whose block was looked up) is skipped. n moves to m + 1.
 * *idle counts the lookups still to leave out: after one that finds no
 * lane in empty space, the next CB__LEAP_IDLE are (kernel.h says why).
 * max_mode (a constant in each specialised loop): also jump a brick whose
 * f->brick_top is at most the lane's value cur.
 */
static AVX512 __mmask16 leap16(const cb__frame *f, __m512 x, __m512 y, __m512 z,
			       __m512 px, __m512 py, __m512 pz, __m512 rx,
			       __m512 ry, __m512 rz, __m512i *n, __m512i end,
			       __mmask16 go, int max_mode, __m512 cur,
			       long long *leapt, int *idle)
{
	if (*idle > 0) {
		--*idle;
		return 0;
	}
	const __m512i ix = _mm512_cvttps_epi32(x), iy = _mm512_cvttps_epi32(y),
		      iz = _mm512_cvttps_epi32(z);
	const __m512i idx = _mm512_add_epi32(
	    _mm512_srli_epi32(ix, CB_BRICK_SHIFT),
	    _mm512_add_epi32(
		_mm512_mullo_epi32(_mm512_srli_epi32(iy, CB_BRICK_SHIFT),
				   _mm512_set1_epi32(f->brick_pitch_y)),
		_mm512_mullo_epi32(_mm512_srli_epi32(iz, CB_BRICK_SHIFT),
				   _mm512_set1_epi32(f->brick_pitch_z))));
	__m512i s = _mm512_and_si512(
	    _mm512_mask_i32gather_epi32(_mm512_setzero_si512(), go, idx,
					f->leap_shift, 1),
	    _mm512_set1_epi32(0xff));
	if (max_mode && f->brick_top) {
		/* a brick that cannot raise the lane's value: that brick */
		const __m512i top = _mm512_and_si512(
		    _mm512_mask_i32gather_epi32(_mm512_setzero_si512(), go, idx,
						f->brick_top, 2),
		    _mm512_set1_epi32(0xffff));
		const __mmask16 low = _mm512_mask_cmp_ps_mask(
		    go & _mm512_testn_epi32_mask(s, s), _mm512_cvtepi32_ps(top),
		    cur, _CMP_LE_OQ);
		s = _mm512_mask_mov_epi32(s, low,
					  _mm512_set1_epi32(CB_BRICK_SHIFT));
	}
	const __mmask16 empty = _mm512_mask_test_epi32_mask(go, s, s);
	*idle = empty ? 0 : CB__LEAP_IDLE;
	if (!empty)
		return 0;
	const __m512i side = _mm512_sllv_epi32(_mm512_set1_epi32(1), s);
	const __m512i lx = block16(ix, s), ly = block16(iy, s),
		      lz = block16(iz, s);
	__m512 k =
	    _mm512_min_ps(steps16(x, lx, side, rx), steps16(y, ly, side, ry));
	k = _mm512_min_ps(k, steps16(z, lz, side, rz));
	k = _mm512_min_ps(k, _mm512_set1_ps(16777216.0f));
	const __m512i one = _mm512_set1_epi32(1);
	__m512i kk = _mm512_sub_epi32(_mm512_cvttps_epi32(k), one);
	kk = _mm512_max_epi32(kk, _mm512_setzero_si512());
	kk = _mm512_min_epi32(kk,
			      _mm512_sub_epi32(_mm512_sub_epi32(end, *n), one));
	const __m512i m = _mm512_add_epi32(*n, kk);
	const __m512 fm = _mm512_cvtepi32_ps(m);
	const __m512 xm = _mm512_sub_ps(px, _mm512_mul_ps(fm, rx)),
		     ym = _mm512_sub_ps(py, _mm512_mul_ps(fm, ry)),
		     zm = _mm512_sub_ps(pz, _mm512_mul_ps(fm, rz));
	__mmask16 same =
	    _mm512_cmpeq_epi32_mask(lx, block16(_mm512_cvttps_epi32(xm), s));
	same = _mm512_mask_cmpeq_epi32_mask(
	    same, ly, block16(_mm512_cvttps_epi32(ym), s));
	same = _mm512_mask_cmpeq_epi32_mask(
	    same, lz, block16(_mm512_cvttps_epi32(zm), s));
	kk = _mm512_maskz_mov_epi32(same, kk);
	const __m512i skipped = _mm512_maskz_add_epi32(empty, kk, one);
	*leapt += _mm512_reduce_add_epi32(skipped);
	*n = _mm512_add_epi32(*n, skipped);
	return empty;
}

/* Lanes of go whose position (x, y, z) lies in the box [lo, hi). */
static AVX512 __mmask16 in_box16(__mmask16 go, __m512 x, __m512 y, __m512 z,
				 const __m512 lo[3], const __m512 hi[3])
{
	go = _mm512_mask_cmp_ps_mask(go, x, lo[0], _CMP_GE_OQ);
	go = _mm512_mask_cmp_ps_mask(go, x, hi[0], _CMP_LT_OQ);
	go = _mm512_mask_cmp_ps_mask(go, y, lo[1], _CMP_GE_OQ);
	go = _mm512_mask_cmp_ps_mask(go, y, hi[1], _CMP_LT_OQ);
	go = _mm512_mask_cmp_ps_mask(go, z, lo[2], _CMP_GE_OQ);
	return _mm512_mask_cmp_ps_mask(go, z, hi[2], _CMP_LT_OQ);
}

/*
 * An estimate of how many samples the lanes of in (whose position (x, y,
 * z) lies in the box [lo, hi)) still take inside it: the most, over the
 * lanes, of the samples to the plane each leaves through, plus one. Only
 * a stopping point: the loop checks the box again when they are taken, so
 * an approximate reciprocal does (and a division costs more than the
 * rest).
 */
static AVX512 int exit_steps16(__mmask16 in, __m512 x, __m512 y, __m512 z,
			       __m512 rx, __m512 ry, __m512 rz,
			       const __m512 lo[3], const __m512 hi[3])
{
	const __m512 q[3] = {x, y, z}, r[3] = {rx, ry, rz};
	const __m512 zero = _mm512_setzero_ps();
	__m512 k = _mm512_set1_ps(16777216.0f);
	for (int a = 0; a < 3; a++) {
		/* positions move by -r a sample: down to lo if r > 0 */
		const __mmask16 down =
		    _mm512_cmp_ps_mask(r[a], zero, _CMP_GT_OQ);
		const __mmask16 up = _mm512_cmp_ps_mask(r[a], zero, _CMP_LT_OQ);
		const __m512 d = _mm512_mask_sub_ps(_mm512_sub_ps(hi[a], q[a]),
						    down, q[a], lo[a]);
		/* min(s, k) keeps k where s is NaN (0 * the infinite
		 * reciprocal of a denormal step) */
		k = _mm512_mask_min_ps(
		    k, down | up,
		    _mm512_mul_ps(d, _mm512_rcp14_ps(_mm512_abs_ps(r[a]))), k);
	}
	/* at least one step, whatever the estimate: every round advances */
	const __m512i steps = _mm512_add_epi32(
	    _mm512_max_epi32(_mm512_cvttps_epi32(k), _mm512_setzero_si512()),
	    _mm512_set1_epi32(1));
	return _mm512_mask_reduce_max_epi32(in, steps);
}

/* Lanes of go whose z lies in [lo, hi): the window in which offsets from
 * a relative base fit 32 bits. */
static AVX512 __mmask16 in_window16(__mmask16 go, __m512 z, __m512 lo,
				    __m512 hi)
{
	go = _mm512_mask_cmp_ps_mask(go, z, lo, _CMP_GE_OQ);
	return _mm512_mask_cmp_ps_mask(go, z, hi, _CMP_LT_OQ);
}

/* Positions of sample n of the 16 rays (p, r). */
static AVX512 void pos16(__m512i n, __m512 px, __m512 py, __m512 pz, __m512 rx,
			 __m512 ry, __m512 rz, __m512 *x, __m512 *y, __m512 *z)
{
	const __m512 fn = _mm512_cvtepi32_ps(n);
	*x = _mm512_sub_ps(px, _mm512_mul_ps(fn, rx));
	*y = _mm512_sub_ps(py, _mm512_mul_ps(fn, ry));
	*z = _mm512_sub_ps(pz, _mm512_mul_ps(fn, rz));
}

/*
 * Rays i0..i0+15 of rs whose bit is set in mask, to their ends (box 0:
 * pixel and tiled order), or while their samples lie in the box
 * bx = {lo[3], hi[3]} (box 1: a cuboid visit; every coordinate is monotone
 * in n, so a ray's samples in a box are consecutive). go: lanes with
 * samples left (in the box), which drives the sample index and the loads;
 * dead: lanes that terminated (they stop compositing, and end the loop
 * once every lane in go is dead). Returns the lanes of mask with samples
 * left.
 *
 * In a cuboid visit where no lane's next sample lies in the box, the lanes
 * in empty space first jump over it: they may be waiting at a cuboid that
 * is never visited because all its bricks are empty. That leaves out only
 * identity samples; if a lane lands in the box the packet is marched now,
 * else the lanes wait where they landed, at cuboids still to come.
 */
static AVX512 unsigned march16(const cb__frame *f, cb_interp interp,
			       cb__mode mode, int leap, int box, int count,
			       int rel, cb__rays *rs, int i0,
			       unsigned lane_mask, const float *bx,
			       cb__box_stats *bs)
{
	const __mmask16 mine = (__mmask16)lane_mask;
	__m512i n = _mm512_maskz_loadu_epi32(mine, rs->n + i0);
	const __m512i end = _mm512_maskz_loadu_epi32(mine, rs->n_end + i0);
	__mmask16 go = _mm512_mask_cmpgt_epi32_mask(mine, end, n);
	if (!go)
		return 0;
	const __m512 px = _mm512_maskz_loadu_ps(mine, rs->p0[0] + i0),
		     py = _mm512_maskz_loadu_ps(mine, rs->p0[1] + i0),
		     pz = _mm512_maskz_loadu_ps(mine, rs->p0[2] + i0);
	const __m512 rx = _mm512_maskz_loadu_ps(mine, rs->r[0] + i0),
		     ry = _mm512_maskz_loadu_ps(mine, rs->r[1] + i0),
		     rz = _mm512_maskz_loadu_ps(mine, rs->r[2] + i0);
	const __m512 stop =
	    _mm512_set1_ps(mode == CB__MODE_MAX ? f->stop_at : f->t_min);
	const __m512i one = _mm512_set1_epi32(1);
	long long leapt = 0;
	__m512 lo[3], hi[3];
	rel_base16 rb; /* rel: offsets from the box's corner */
	__m512 win_lo = _mm512_setzero_ps(), win_hi = win_lo;
	if (box) {
		for (int a = 0; a < 3; a++) {
			lo[a] = _mm512_set1_ps(bx[a]);
			hi[a] = _mm512_set1_ps(bx[3 + a]);
		}
		if (rel) {
			/* offsets from the box's corner, its z halfway (the
			 * frame keeps boxes under 2 rel_window slices tall,
			 * so the window holds the box) */
			const int lx = (int)bx[0], ly = (int)bx[1],
				  lz = ((int)bx[2] + (int)bx[5]) / 2;
			rb.origin = f->origin + lx +
				    (ptrdiff_t)ly * f->pitch_y +
				    (ptrdiff_t)lz * f->pitch_z;
			rb.lx = _mm512_set1_epi32(lx);
			rb.ly = _mm512_set1_epi32(ly);
			rb.lz = _mm512_set1_epi32(lz);
			win_lo = _mm512_set1_ps((float)(lz - f->rel_window));
			win_hi = _mm512_set1_ps((float)(lz + f->rel_window));
		}
		__m512 x, y, z;
		pos16(n, px, py, pz, rx, ry, rz, &x, &y, &z);
		__mmask16 in = in_box16(go, x, y, z, lo, hi);
		/* Lanes out of the box march along with those in it, leaping
		 * in the loop; if none is in it, those in empty space leap
		 * first (the comment above says why). With offsets from the
		 * box, lanes beyond its window do not march along, so those
		 * in empty space leap here at every visit: otherwise one
		 * could wait in a never-visited cuboid for good. */
		__mmask16 wait = rel ? go & (__mmask16)~in : in ? 0 : go;
		if (leap && wait) {
			const __m512i n_before = n;
			for (;;) {
				int look = 0; /* never leave a lookup out */
				/* the frame's empty blocks only: the lanes'
				 * values are not loaded yet */
				wait =
				    leap16(f, x, y, z, px, py, pz, rx, ry, rz,
					   &n, end, wait, 0,
					   _mm512_setzero_ps(), &leapt, &look);
				wait =
				    _mm512_mask_cmpgt_epi32_mask(wait, end, n);
				if (!wait)
					break;
				pos16(n, px, py, pz, rx, ry, rz, &x, &y, &z);
			}
			const __mmask16 moved =
			    _mm512_mask_cmpneq_epi32_mask(mine, n, n_before);
			if (moved) {
				_mm512_mask_storeu_epi32(rs->n + i0, moved, n);
				go = _mm512_mask_cmpgt_epi32_mask(mine, end, n);
				pos16(n, px, py, pz, rx, ry, rz, &x, &y, &z);
				in = in_box16(go, x, y, z, lo, hi);
			}
			rs->leapt += leapt;
			leapt = 0;
		}
		if (rel) /* the box lies in the window */
			go = in_window16(go, z, win_lo, win_hi);
		if (!in)
			return _mm512_mask_cmpgt_epi32_mask(mine, end, n);
		bs->entered += __builtin_popcount(go);
	}
	lanes16 c = {_mm512_maskz_loadu_ps(mine, rs->c[0] + i0),
		     _mm512_maskz_loadu_ps(mine, rs->c[1] + i0),
		     _mm512_maskz_loadu_ps(mine, rs->c[2] + i0),
		     _mm512_maskz_loadu_ps(mine, rs->c[3] + i0)};
	__mmask16 dead = 0, live = go;
	int idle = 0; /* empty-space lookups still to leave out */
	long long steps = 0;
	__m512i composited = _mm512_setzero_si512();
	/* A box march goes in rounds. Each marches the packet in step while
	 * any of its live rays is in the box, the others going on beyond it
	 * (in order, so exactly) rather than idling: the round stops after
	 * an estimate of the samples the rays inside still take (end_k), so
	 * within a round the loop is pixel order's, with no box test. */
	__m512i end_k = end;
	for (;;) {
		if (box) {
			__m512 x, y, z;
			pos16(n, px, py, pz, rx, ry, rz, &x, &y, &z);
			const __mmask16 in = in_box16(live, x, y, z, lo, hi);
			if (!in)
				break;
			const int k =
			    exit_steps16(in, x, y, z, rx, ry, rz, lo, hi);
			end_k = _mm512_min_epi32(
			    end, _mm512_add_epi32(n, _mm512_set1_epi32(k)));
			go = _mm512_mask_cmpgt_epi32_mask(live, end_k, n);
		}
		for (;;) {
			__m512 x, y, z;
			pos16(n, px, py, pz, rx, ry, rz, &x, &y, &z);
			if (rel) { /* a lane that leaves the window waits */
				go = in_window16(go, z, win_lo, win_hi);
				live = go & (__mmask16)~dead;
				if (!live)
					break;
			}
			if (count)
				steps++;
			__mmask16 work = go;
			if (leap)
				work &= (__mmask16)~leap16(
				    f, x, y, z, px, py, pz, rx, ry, rz, &n, end,
				    go, mode == CB__MODE_MAX, c.r, &leapt,
				    &idle);
			if (work) {
				const lanes16 e =
				    classify16(f, interp, mode, x, y, z, work,
					       rel ? &rb : NULL);
				if (mode == CB__MODE_ISO) {
					const __m512 pr[6] = {px, py, pz,
							      rx, ry, rz};
					dead |= iso_hits16(f, interp, &c, e.r,
							   n, pr, x, y, z,
							   live & work);
				} else {
					dead |= composite16(&c, &e, mode, stop,
							    live & work);
				}
				if (count) /* lanes that composited */
					composited = _mm512_mask_add_epi32(
					    composited, live & work, composited,
					    one);
				n = _mm512_mask_add_epi32(n, work, n, one);
			}
			go = _mm512_mask_cmpgt_epi32_mask(go, end_k, n);
			live = go & (__mmask16)~dead;
			if (!live)
				break;
		}
		if (!box)
			break;
		/* the round is over: the live rays with samples left go on
		 * (within the window) */
		live = _mm512_mask_cmpgt_epi32_mask(mine & (__mmask16)~dead,
						    end, n);
		if (rel) {
			__m512 x, y, z;
			pos16(n, px, py, pz, rx, ry, rz, &x, &y, &z);
			live = in_window16(live, z, win_lo, win_hi);
		}
		if (!live)
			break;
	}
	/* a terminated ray is done: n = n_end (the others are where they
	 * stopped: at their end, or at their first sample past the box) */
	n = _mm512_mask_mov_epi32(n, dead, end);
	_mm512_mask_storeu_epi32(rs->n + i0, mine, n);
	_mm512_mask_storeu_ps(rs->c[0] + i0, mine, c.r);
	_mm512_mask_storeu_ps(rs->c[1] + i0, mine, c.g);
	_mm512_mask_storeu_ps(rs->c[2] + i0, mine, c.b);
	_mm512_mask_storeu_ps(rs->c[3] + i0, mine, c.t);
	rs->leapt += leapt;
	if (count) {
		bs->steps += steps;
		bs->samples += _mm512_reduce_add_epi32(composited);
	}
	return _mm512_mask_cmpgt_epi32_mask(mine, end, n);
}

/* One specialised loop per (interp, compositing, leap), chosen per call;
 * the box loops also per (counting lanes, offsets from the box). */
#define BOX_VARIANT(KIND, NAME, INTERP, MODE, LEAP, COUNT, REL)                \
	__attribute__((TARGET_AVX512)) static unsigned KIND##_##NAME(          \
	    const cb__frame *f, cb__rays *rs, int i0, const float *box,        \
	    cb__box_stats *bs)                                                 \
	{                                                                      \
		return march16(f, INTERP, MODE, LEAP, 1, COUNT, REL, rs, i0,   \
			       0xffff, box, bs);                               \
	}
#define VARIANTS(NAME, INTERP, MODE, LEAP)                                     \
	__attribute__((TARGET_AVX512)) static void march16_##NAME(             \
	    const cb__frame *f, cb__rays *rs, int i0, unsigned mask)           \
	{                                                                      \
		march16(f, INTERP, MODE, LEAP, 0, 0, 0, rs, i0, mask, NULL,    \
			NULL);                                                 \
	}                                                                      \
	BOX_VARIANT(box16, NAME, INTERP, MODE, LEAP, 0, 0)                     \
	BOX_VARIANT(count16, NAME, INTERP, MODE, LEAP, 1, 0)                   \
	BOX_VARIANT(rel16, NAME, INTERP, MODE, LEAP, 0, 1)                     \
	BOX_VARIANT(relcount16, NAME, INTERP, MODE, LEAP, 1, 1)
CB__KERNEL_VARIANTS(VARIANTS)

void cb__march16_avx512(const cb__frame *f, cb__rays *rs, int i0, unsigned mask)
{
	CB__KERNEL_PICK(f, march16)(f, rs, i0, mask);
}

unsigned cb__march_box16_avx512(const cb__frame *f, cb__rays *rs, int i0,
				const float box[6], cb__box_stats *bs)
{
	if (f->rel_window)
		return f->count_lanes
			   ? CB__KERNEL_PICK(f, relcount16)(f, rs, i0, box, bs)
			   : CB__KERNEL_PICK(f, rel16)(f, rs, i0, box, bs);
	return f->count_lanes ? CB__KERNEL_PICK(f, count16)(f, rs, i0, box, bs)
			      : CB__KERNEL_PICK(f, box16)(f, rs, i0, box, bs);
}

__attribute__((TARGET_AVX512)) void cb__pixel_bytes16_avx512(const cb__frame *f,
							     const cb__rays *rs,
							     int i0,
							     uint8_t out[3][16])
{
	if (f->blend != CB_BLEND_COMPOSITE) {
		/* one table lookup per ray: cb__store_pixel's own code */
		for (int k = 0; k < 16; k++) {
			cb__ray ray;
			cb__rays_get(rs, i0 + k, &ray);
			uint8_t px[3];
			cb__store_pixel(f, &ray, px);
			for (int a = 0; a < 3; a++)
				out[a][k] = px[a];
		}
		return;
	}
	/* cb__store_pixel's clamp (max then min give its bytes, -0 and all),
	 * multiply, add and truncation, sixteen at a time */
	for (int a = 0; a < 3; a++) {
		__m512 v = _mm512_loadu_ps(rs->c[a] + i0);
		v = _mm512_min_ps(_mm512_max_ps(v, _mm512_setzero_ps()),
				  _mm512_set1_ps(1.0f));
		v = _mm512_add_ps(_mm512_mul_ps(v, _mm512_set1_ps(255.0f)),
				  _mm512_set1_ps(0.5f));
		_mm_storeu_si128((__m128i *)(void *)out[a],
				 _mm512_cvtepi32_epi8(_mm512_cvttps_epi32(v)));
	}
}

int cb__kernel_avx512_usable(const cb_volume *vol)
{
	if (vol && !cb__kernel_offsets_fit(vol))
		return 0;
	__builtin_cpu_init();
	return __builtin_cpu_supports("avx512f") &&
	       __builtin_cpu_supports("avx512bw") &&
	       __builtin_cpu_supports("avx512dq") &&
	       __builtin_cpu_supports("avx512vl");
}

#else
void cb__march16_avx512(const cb__frame *f, cb__rays *rs, int i0, unsigned mask)
{
	(void)f, (void)rs, (void)i0, (void)mask;
}

unsigned cb__march_box16_avx512(const cb__frame *f, cb__rays *rs, int i0,
				const float box[6], cb__box_stats *bs)
{
	(void)f, (void)rs, (void)i0, (void)box, (void)bs;
	return 0;
}

void cb__pixel_bytes16_avx512(const cb__frame *f, const cb__rays *rs, int i0,
			      uint8_t out[3][16])
{
	(void)f, (void)rs, (void)i0, (void)out;
}

int cb__kernel_avx512_usable(const cb_volume *vol)
{
	(void)vol;
	return 0;
}
#endif
