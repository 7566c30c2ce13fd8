/*
 * ray_rows.c - rows of rays set up in batches (cb__ray_setup_row).
 *
 * Set-up is a tenth of a frame once empty space is skipped, so rows of
 * rays are set up in batches: their lines four at a time (AVX2), their
 * intervals eight at a time (AVX-512) or four (AVX2), each lane with the
 * scalar operations of ray.c, so every ray gets the bytes cb__ray_setup
 * gives it; a lane the vector search does not settle, and every ray of a
 * frame with clip planes, goes through cb__ray_interval itself.
 */
#include "frame.h"
#include "kernel.h"
#include "ray_line.h"

#include <math.h>
#include <string.h>

#define ROW_BATCH 16

/* Where a batch of rays goes: rays (one struct each), or rays i0.. of the
 * structure-of-arrays rs. */
typedef struct row_out {
	cb__ray *rays;
	cb__rays *rs;
	int i0;
} row_out;

static void out_put(const row_out *out, int i, const cb__ray *ray)
{
	if (out->rs)
		cb__rays_put(out->rs, out->i0 + i, ray);
	else
		out->rays[i] = *ray;
}

/* The lines of a batch of pixels, one array per field (vector loads). */
typedef struct row_lines {
	double o[3][ROW_BATCH], r[3][ROW_BATCH], inv_r[3][ROW_BATCH];
} row_lines;

static void line_get(const row_lines *rl, int i, ray_line *l)
{
	for (int a = 0; a < 3; a++) {
		l->o[a] = rl->o[a][i];
		l->r[a] = rl->r[a][i];
		l->inv_r[a] = rl->inv_r[a][i];
	}
}

/* Lines of the count (<= ROW_BATCH) pixels px[i] of row py, one at a
 * time. */
static void lines_plain(const cb__frame *f, const double *px, double py,
			row_lines *rl, int count)
{
	for (int i = 0; i < count; i++) {
		ray_line l;
		line_of(f, px[i], py, &l);
		for (int a = 0; a < 3; a++) {
			rl->o[a][i] = l.o[a];
			rl->r[a][i] = l.r[a];
			rl->inv_r[a][i] = l.inv_r[a];
		}
	}
}

#if defined(__x86_64__) || defined(__i386__)
#include <immintrin.h>

/*
 * The same lines four pixels per instruction: line_of's operations in
 * line_of's order (each a correctly rounded IEEE operation, as in scalar
 * code), so every lane gets line_of's bits.
 */
__attribute__((target("avx2"))) static void lines_avx2(const cb__frame *f,
						       const double *px,
						       double py, row_lines *rl,
						       int count)
{
	const __m256d half = _mm256_set1_pd(0.5), one = _mm256_set1_pd(1.0);
	const __m256d hw = _mm256_set1_pd(0.5 * f->width);
	const __m256d ps = _mm256_set1_pd(f->pixel_size);
	const double sy = (0.5 * f->image_height - (py + 0.5)) * f->pixel_size;
	for (int i = 0; i < count; i += 4) { /* px has room; lanes < 16 */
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
		for (int a = 0; a < 3; a++) {
			const __m256d oa = _mm256_mul_pd(
			    origin[a], _mm256_set1_pd(f->inv_spacing[a]));
			const __m256d ra =
			    _mm256_mul_pd(_mm256_mul_pd(dir[a], inv_len),
					  _mm256_set1_pd(f->step_voxels[a]));
			_mm256_storeu_pd(rl->o[a] + i, oa);
			_mm256_storeu_pd(rl->r[a] + i, ra);
			_mm256_storeu_pd(rl->inv_r[a] + i,
					 _mm256_div_pd(one, ra));
		}
	}
}

/* What a vector interval search found for lanes k of lines j + k: p0, r
 * and the interval [lo, end); the lanes that meet the volume, and those it
 * left to cb__ray_interval. */
typedef struct lane_results {
	float p0[3][8], r[3][8];
	int32_t lo[8], end[8];
	unsigned hit, unsettled;
} lane_results;

/* Writes the lanes of valid to out with cb__ray_setup's bytes: unsettled
 * ones through cb__ray_interval; a miss gets its colour and n = n_end = 0, and
 * in out->rays keeps its p0 and r, as cb__ray_interval leaves them. */
static inline __attribute__((always_inline)) void
put_lanes(const cb__frame *f, const row_lines *rl, int j, unsigned valid,
	  const lane_results *lr, const row_out *out)
{
	for (unsigned m = valid; m; m &= m - 1) {
		const int k = __builtin_ctz(m);
		cb__ray ray;
		memset(&ray, 0, sizeof ray);
		cb__ray *dst = out->rs ? &ray : &out->rays[j + k];
		if (lr->unsettled >> k & 1) {
			ray_line l;
			line_get(rl, j + k, &l);
			cb__ray_interval(f, &l, dst);
		} else {
			dst->c[0] = dst->c[1] = dst->c[2] = 0.0f;
			dst->c[3] = 1.0f;
			dst->n = dst->n_end = 0;
			if (lr->hit >> k & 1) {
				for (int a = 0; a < 3; a++) {
					dst->p0[a] = lr->p0[a][k];
					dst->r[a] = lr->r[a][k];
				}
				dst->n = lr->lo[k];
				dst->n_end = lr->end[k];
				if (f->blend != CB_BLEND_COMPOSITE)
					dst->c[1] =
					    (float)(f->blend == CB_BLEND_ISO
							? dst->n
							: dst->n_end - dst->n);
			}
		}
		if (out->rs)
			cb__rays_put(out->rs, out->i0 + j + k, dst);
	}
}

#define AVX2 __attribute__((target("avx2"), always_inline)) inline

/* The lanes of a 4-bit mask as all-ones lanes of a vector (AVX2 has no
 * mask registers: the search keeps its masks as bits, as the AVX-512 one
 * does, and widens them where it blends). */
static AVX2 __m128i lanes4(unsigned m)
{
	const __m128i bits = _mm_setr_epi32(1, 2, 4, 8);
	return _mm_cmpeq_epi32(_mm_and_si128(_mm_set1_epi32((int)m), bits),
			       bits);
}

static AVX2 __m256d lanes4d(unsigned m)
{
	const __m256i bits = _mm256_setr_epi64x(1, 2, 4, 8);
	return _mm256_castsi256_pd(_mm256_cmpeq_epi64(
	    _mm256_and_si256(_mm256_set1_epi64x((long long)m), bits), bits));
}

/* b in the lanes of m, a in the others. */
static AVX2 __m128 blend4(unsigned m, __m128 a, __m128 b)
{
	return _mm_blendv_ps(a, b, _mm_castsi128_ps(lanes4(m)));
}

static AVX2 __m128i blend4i(unsigned m, __m128i a, __m128i b)
{
	return _mm_blendv_epi8(a, b, lanes4(m));
}

static AVX2 __m256d blend4d(unsigned m, __m256d a, __m256d b)
{
	return _mm256_blendv_pd(a, b, lanes4d(m));
}

#define CMP4(a, b, CMP) ((unsigned)_mm_movemask_ps(_mm_cmp_ps(a, b, CMP)))
#define CMP4D(a, b, CMP)                                                       \
	((unsigned)_mm256_movemask_pd(_mm256_cmp_pd(a, b, CMP)))

/* PRED8 for four lanes, as bits. */
#define PRED4(pos, bound, dec, DEC_CMP, INC_CMP)                               \
	((((dec)&CMP4(pos, bound, DEC_CMP)) |                                  \
	  (~(dec)&CMP4(pos, bound, INC_CMP))) &                                \
	 0xfu)

static AVX2 __m128 pos4(__m128 p0, __m128 r, __m128i n)
{
	return _mm_sub_ps(p0, _mm_mul_ps(_mm_cvtepi32_ps(n), r));
}

/* SEARCH8 for four lanes (h: __m128i, guess: __m256d, masks as bits). */
#define SEARCH4(p0, r, bound, dec, DEC_CMP, INC_CMP, guess, h, act, unsettled) \
	__extension__({                                                        \
		const __m128i one_ = _mm_set1_epi32(1);                        \
		const __m128i h1_ = _mm_add_epi32(h, one_);                    \
		const unsigned at0_ = PRED4(p0, bound, dec, DEC_CMP, INC_CMP); \
		const unsigned ath_ =                                          \
		    PRED4(pos4(p0, r, h), bound, dec, DEC_CMP, INC_CMP);       \
		const __m256d gd_ =                                            \
		    _mm256_min_pd(_mm256_max_pd(guess, _mm256_set1_pd(1.0)),   \
				  _mm256_cvtepi32_pd(h));                      \
		const __m128i g_ = _mm256_cvttpd_epi32(gd_);                   \
		const __m128i g1_ = _mm_add_epi32(g_, one_);                   \
		const unsigned before_ =                                       \
		    PRED4(pos4(p0, r, _mm_sub_epi32(g_, one_)), bound, dec,    \
			  DEC_CMP, INC_CMP);                                   \
		const unsigned at_ =                                           \
		    PRED4(pos4(p0, r, g_), bound, dec, DEC_CMP, INC_CMP);      \
		const unsigned after_ =                                        \
		    PRED4(pos4(p0, r, g1_), bound, dec, DEC_CMP, INC_CMP);     \
		const unsigned at_g_ = ath_ & ~before_ & at_;                  \
		const unsigned at_g1_ = ath_ & ~at_ & after_;                  \
		__m128i first_ = blend4i(at_g_, h1_, g_);                      \
		first_ = blend4i(at_g1_, first_, g1_);                         \
		first_ = blend4i(at0_, first_, _mm_setzero_si128());           \
		*(unsettled) |= (act) & ~at0_ & ath_ & ~(at_g_ | at_g1_);      \
		first_;                                                        \
	})

/* The lanes where a > b (signed 32-bit), as bits. */
static AVX2 unsigned gt4i(__m128i a, __m128i b)
{
	return (unsigned)_mm_movemask_ps(
	    _mm_castsi128_ps(_mm_cmpgt_epi32(a, b)));
}

/*
 * intervals_avx512 for four rays with AVX2: lines j .. j + 3 of rl, the
 * lanes in valid (bits 0-3). The same operations, searches and fallback,
 * so every ray gets cb__ray_interval's bytes.
 */
__attribute__((target("avx2"))) static void
intervals_avx2(const cb__frame *f, const row_lines *rl, int j, unsigned valid,
	       const row_out *out)
{
	const __m256d zero = _mm256_setzero_pd();
	const __m128 zf = _mm_setzero_ps();
	__m256d o[3], r[3];
	__m256d kmin = zero, kmax = _mm256_set1_pd(INFINITY);
	unsigned hit = valid;
	for (int a = 0; a < 3; a++) {
		o[a] = _mm256_loadu_pd(rl->o[a] + j);
		r[a] = _mm256_loadu_pd(rl->r[a] + j);
		const __m256d inv = _mm256_loadu_pd(rl->inv_r[a] + j);
		const __m256d dim = _mm256_set1_pd((double)f->box_hi[a]);
		const __m256d base = _mm256_set1_pd((double)f->box_lo[a]);
		const unsigned flat = CMP4D(r[a], zero, _CMP_EQ_OQ);
		const unsigned outside = CMP4D(o[a], base, _CMP_LT_OQ) |
					 CMP4D(o[a], dim, _CMP_GE_OQ);
		hit &= ~(flat & outside);
		const __m256d k1 =
		    _mm256_mul_pd(_mm256_sub_pd(base, o[a]), inv);
		const __m256d k2 = _mm256_mul_pd(_mm256_sub_pd(dim, o[a]), inv);
		const unsigned swap = CMP4D(k1, k2, _CMP_GT_OQ);
		const __m256d lo = blend4d(swap, k1, k2);
		const __m256d hi = blend4d(swap, k2, k1);
		kmin = blend4d(~flat & CMP4D(lo, kmin, _CMP_GT_OQ), kmin, lo);
		kmax = blend4d(~flat & CMP4D(hi, kmax, _CMP_LT_OQ), kmax, hi);
	}
	kmax = _mm256_add_pd(kmax, _mm256_set1_pd(1.0));
	kmin = _mm256_sub_pd(kmin, _mm256_set1_pd(1.0));
	kmin = blend4d(CMP4D(kmin, zero, _CMP_LT_OQ), kmin, zero);
	hit &= CMP4D(kmax, kmin, _CMP_GE_OQ);
	const __m256d kcap = _mm256_set1_pd((double)INT32_MAX / 2);
	kmax = blend4d(CMP4D(kmax, kcap, _CMP_GT_OQ), kmax, kcap);
	/* lanes that missed may hold anything: keep their conversions quiet */
	kmax = blend4d(hit, zero, kmax);
	kmin = blend4d(hit, zero, kmin);
	const __m128i k_far = _mm256_cvttpd_epi32(_mm256_floor_pd(kmax));
	const __m128i k_near = _mm256_cvttpd_epi32(_mm256_ceil_pd(kmin));
	hit &= ~gt4i(k_near, k_far);
	const int near_first = cb__near_first(f);
	const __m256d k0 = _mm256_cvtepi32_pd(near_first ? k_near : k_far);
	const __m128i h = _mm_sub_epi32(k_far, k_near);
	__m128 p0[3], rf[3];
	for (int a = 0; a < 3; a++) {
		p0[a] = _mm256_cvtpd_ps(
		    _mm256_add_pd(o[a], _mm256_mul_pd(k0, r[a])));
		rf[a] = _mm256_cvtpd_ps(r[a]);
		if (near_first)
			rf[a] = _mm_xor_ps(rf[a], _mm_set1_ps(-0.0f));
	}
	__m128i lo = _mm_setzero_si128();
	__m128i end = _mm_add_epi32(h, _mm_set1_epi32(1));
	unsigned unsettled = 0;
	for (int a = 0; a < 3; a++) {
		const __m128 dim = _mm_set1_ps(f->box_hi[a]);
		const __m128 base = _mm_set1_ps(f->box_lo[a]);
		const unsigned flat = CMP4(rf[a], zf, _CMP_EQ_OQ);
		const unsigned inside = CMP4(p0[a], base, _CMP_GE_OQ) &
					CMP4(p0[a], dim, _CMP_LT_OQ);
		hit &= ~(flat & ~inside);
		const unsigned act = hit & ~flat;
		if (!act)
			continue;
		const unsigned dec = CMP4(rf[a], zf, _CMP_GT_OQ);
		__m256d inv = _mm256_loadu_pd(rl->inv_r[a] + j);
		if (near_first)
			inv = _mm256_xor_pd(inv, _mm256_set1_pd(-0.0));
		const __m256d p0d = _mm256_cvtps_pd(p0[a]);
		const __m256d far_guess = _mm256_mul_pd(
		    _mm256_sub_pd(p0d, _mm256_set1_pd((double)f->box_hi[a])),
		    inv);
		const __m256d near_guess = _mm256_mul_pd(
		    _mm256_sub_pd(p0d, _mm256_set1_pd((double)f->box_lo[a])),
		    inv);
		const __m128 enter = blend4(dec, base, dim);
		const __m128 leave = blend4(dec, dim, base);
		const __m128i first = SEARCH4(
		    p0[a], rf[a], enter, dec, _CMP_LT_OQ, _CMP_GE_OQ,
		    blend4d(dec, near_guess, far_guess), h, act, &unsettled);
		const __m128i past = SEARCH4(
		    p0[a], rf[a], leave, dec, _CMP_LT_OQ, _CMP_GE_OQ,
		    blend4d(dec, far_guess, near_guess), h, act, &unsettled);
		lo = blend4i(act, lo, _mm_max_epi32(lo, first));
		end = blend4i(act, end, _mm_min_epi32(end, past));
		if (!f->ortho) {
			const float eye_voxel = f->eye_voxel[a];
			const __m128 eye = _mm_set1_ps(eye_voxel);
			const __m256d guess = _mm256_mul_pd(
			    _mm256_sub_pd(p0d,
					  _mm256_set1_pd((double)eye_voxel)),
			    inv);
			if (!near_first) {
				const __m128i e = SEARCH4(
				    p0[a], rf[a], eye, dec, _CMP_LT_OQ,
				    _CMP_GT_OQ, guess, h, act, &unsettled);
				end = blend4i(act, end, _mm_min_epi32(end, e));
			} else {
				const __m128i e = SEARCH4(
				    p0[a], rf[a], eye, dec, _CMP_LE_OQ,
				    _CMP_GE_OQ, guess, h, act, &unsettled);
				lo = blend4i(act, lo, _mm_max_epi32(lo, e));
			}
		}
	}
	hit &= gt4i(end, lo);
	_Alignas(32) lane_results lr;
	for (int a = 0; a < 3; a++) {
		_mm_store_ps(lr.p0[a], p0[a]);
		_mm_store_ps(lr.r[a], rf[a]);
	}
	_mm_store_si128((__m128i *)(void *)lr.lo, lo);
	_mm_store_si128((__m128i *)(void *)lr.end, end);
	lr.hit = hit;
	lr.unsettled = unsettled;
	put_lanes(f, rl, j, valid, &lr, out);
}

#define TARGET_AVX512 target("avx512f,avx512vl,avx512dq")
#define AVX512 __attribute__((TARGET_AVX512, always_inline)) inline

/* Of the predicates of first_where, in eight lanes at sample n: lanes in
 * dec (pos decreases with n) test pos DEC_CMP bound (LT or LE), the others
 * pos INC_CMP bound (GE or GT), each a _CMP_ constant. */
#define PRED8(pos, bound, dec, DEC_CMP, INC_CMP)                               \
	(__mmask8)(((dec)&_mm256_cmp_ps_mask(pos, bound, DEC_CMP)) |           \
		   (~(dec)&_mm256_cmp_ps_mask(pos, bound, INC_CMP)))

static AVX512 __m256 pos8(__m256 p0, __m256 r, __m256i n)
{
	return _mm256_sub_ps(p0, _mm256_mul_ps(_mm256_cvtepi32_ps(n), r));
}

/*
 * first_where over the whole interval [0, h] of eight rays at once: the
 * first n in [0, h] where the predicate holds, h + 1 if none. Settles the
 * lanes where it holds at 0, fails at h, or switches at the guess or one
 * past it; the lanes of act it cannot settle are added to *unsettled.
 * Any way of finding that n gives the same n, since the predicate is
 * monotone, so the caller may finish those lanes with first_where.
 */
#define SEARCH8(p0, r, bound, dec, DEC_CMP, INC_CMP, guess, h, act, unsettled) \
	__extension__({                                                        \
		const __m256i one_ = _mm256_set1_epi32(1);                     \
		const __m256i h1_ = _mm256_add_epi32(h, one_);                 \
		const __mmask8 at0_ = PRED8(p0, bound, dec, DEC_CMP, INC_CMP); \
		const __mmask8 ath_ =                                          \
		    PRED8(pos8(p0, r, h), bound, dec, DEC_CMP, INC_CMP);       \
		const __m512d gd_ =                                            \
		    _mm512_min_pd(_mm512_max_pd(guess, _mm512_set1_pd(1.0)),   \
				  _mm512_cvtepi32_pd(h));                      \
		const __m256i g_ = _mm512_cvttpd_epi32(gd_);                   \
		const __m256i g1_ = _mm256_add_epi32(g_, one_);                \
		const __mmask8 before_ =                                       \
		    PRED8(pos8(p0, r, _mm256_sub_epi32(g_, one_)), bound, dec, \
			  DEC_CMP, INC_CMP);                                   \
		const __mmask8 at_ =                                           \
		    PRED8(pos8(p0, r, g_), bound, dec, DEC_CMP, INC_CMP);      \
		const __mmask8 after_ =                                        \
		    PRED8(pos8(p0, r, g1_), bound, dec, DEC_CMP, INC_CMP);     \
		const __mmask8 at_g_ = ath_ & ~before_ & at_;                  \
		const __mmask8 at_g1_ = ath_ & ~at_ & after_;                  \
		__m256i first_ = _mm256_mask_mov_epi32(h1_, at_g_, g_);        \
		first_ = _mm256_mask_mov_epi32(first_, at_g1_, g1_);           \
		first_ = _mm256_mask_mov_epi32(first_, at0_,                   \
					       _mm256_setzero_si256());        \
		*(unsettled) |= (act) & ~at0_ & ath_ & ~(at_g_ | at_g1_);      \
		first_;                                                        \
	})

/*
 * interval_of for eight rays: lines j .. j + 7 of rl, the lanes in valid.
 * The same operations as cb__ray_interval (the box in double, p0 and r in
 * float), and the interval as cb__ray_interval's sequence of narrowing searches
 * leaves it: each first_where(lo, hi) equals its search over the whole
 * interval clamped to [lo, hi + 1], so lo is the largest and the end the
 * smallest of the whole-interval searches. Rays whose searches the fast
 * path does not settle go through cb__ray_interval.
 */
__attribute__((TARGET_AVX512)) static void
intervals_avx512(const cb__frame *f, const row_lines *rl, int j, __mmask8 valid,
		 const row_out *out)
{
	const __m512d zero = _mm512_setzero_pd();
	const __m256 zf = _mm256_setzero_ps();
	__m512d o[3], r[3];
	__m512d kmin = zero, kmax = _mm512_set1_pd(INFINITY);
	__mmask8 hit = valid;
	for (int a = 0; a < 3; a++) {
		o[a] = _mm512_loadu_pd(rl->o[a] + j);
		r[a] = _mm512_loadu_pd(rl->r[a] + j);
		const __m512d inv = _mm512_loadu_pd(rl->inv_r[a] + j);
		const __m512d dim = _mm512_set1_pd((double)f->box_hi[a]);
		const __m512d base = _mm512_set1_pd((double)f->box_lo[a]);
		const __mmask8 flat =
		    _mm512_cmp_pd_mask(r[a], zero, _CMP_EQ_OQ);
		const __mmask8 outside =
		    _mm512_cmp_pd_mask(o[a], base, _CMP_LT_OQ) |
		    _mm512_cmp_pd_mask(o[a], dim, _CMP_GE_OQ);
		hit &= (__mmask8) ~(flat & outside);
		const __m512d k1 =
		    _mm512_mul_pd(_mm512_sub_pd(base, o[a]), inv);
		const __m512d k2 = _mm512_mul_pd(_mm512_sub_pd(dim, o[a]), inv);
		const __mmask8 swap = _mm512_cmp_pd_mask(k1, k2, _CMP_GT_OQ);
		const __m512d lo = _mm512_mask_blend_pd(swap, k1, k2);
		const __m512d hi = _mm512_mask_blend_pd(swap, k2, k1);
		kmin = _mm512_mask_mov_pd(
		    kmin,
		    (__mmask8)(~flat &
			       _mm512_cmp_pd_mask(lo, kmin, _CMP_GT_OQ)),
		    lo);
		kmax = _mm512_mask_mov_pd(
		    kmax,
		    (__mmask8)(~flat &
			       _mm512_cmp_pd_mask(hi, kmax, _CMP_LT_OQ)),
		    hi);
	}
	kmax = _mm512_add_pd(kmax, _mm512_set1_pd(1.0));
	kmin = _mm512_sub_pd(kmin, _mm512_set1_pd(1.0));
	kmin = _mm512_mask_mov_pd(
	    kmin, _mm512_cmp_pd_mask(kmin, zero, _CMP_LT_OQ), zero);
	hit &= _mm512_cmp_pd_mask(kmax, kmin, _CMP_GE_OQ);
	const __m512d kcap = _mm512_set1_pd((double)INT32_MAX / 2);
	kmax = _mm512_mask_mov_pd(
	    kmax, _mm512_cmp_pd_mask(kmax, kcap, _CMP_GT_OQ), kcap);
	/* lanes that missed may hold anything: keep their conversions quiet */
	kmax = _mm512_mask_mov_pd(zero, hit, kmax);
	kmin = _mm512_mask_mov_pd(zero, hit, kmin);
	const __m256i k_far = _mm512_cvttpd_epi32(_mm512_roundscale_pd(
	    kmax, _MM_FROUND_TO_NEG_INF | _MM_FROUND_NO_EXC));
	const __m256i k_near = _mm512_cvttpd_epi32(_mm512_roundscale_pd(
	    kmin, _MM_FROUND_TO_POS_INF | _MM_FROUND_NO_EXC));
	hit &= (__mmask8)~_mm256_cmpgt_epi32_mask(k_near, k_far);
	const int near_first = cb__near_first(f);
	const __m512d k0 = _mm512_cvtepi32_pd(near_first ? k_near : k_far);
	const __m256i h = _mm256_sub_epi32(k_far, k_near);
	__m256 p0[3], rf[3];
	for (int a = 0; a < 3; a++) {
		p0[a] = _mm512_cvtpd_ps(
		    _mm512_add_pd(o[a], _mm512_mul_pd(k0, r[a])));
		rf[a] = _mm512_cvtpd_ps(r[a]);
		if (near_first)
			rf[a] = _mm256_xor_ps(rf[a], _mm256_set1_ps(-0.0f));
	}
	__m256i lo = _mm256_setzero_si256();
	__m256i end = _mm256_add_epi32(h, _mm256_set1_epi32(1));
	__mmask8 unsettled = 0;
	for (int a = 0; a < 3; a++) {
		const __m256 dim = _mm256_set1_ps(f->box_hi[a]);
		const __m256 base = _mm256_set1_ps(f->box_lo[a]);
		const __mmask8 flat = _mm256_cmp_ps_mask(rf[a], zf, _CMP_EQ_OQ);
		const __mmask8 inside =
		    _mm256_cmp_ps_mask(p0[a], base, _CMP_GE_OQ) &
		    _mm256_cmp_ps_mask(p0[a], dim, _CMP_LT_OQ);
		hit &= (__mmask8) ~(flat & ~inside);
		const __mmask8 act = hit & (__mmask8)~flat;
		if (!act)
			continue;
		const __mmask8 dec = _mm256_cmp_ps_mask(rf[a], zf, _CMP_GT_OQ);
		__m512d inv = _mm512_loadu_pd(rl->inv_r[a] + j);
		if (near_first)
			inv = _mm512_xor_pd(inv, _mm512_set1_pd(-0.0));
		const __m512d p0d = _mm512_cvtps_pd(p0[a]);
		const __m512d far_guess = _mm512_mul_pd(
		    _mm512_sub_pd(p0d, _mm512_set1_pd((double)f->box_hi[a])),
		    inv);
		const __m512d near_guess = _mm512_mul_pd(
		    _mm512_sub_pd(p0d, _mm512_set1_pd((double)f->box_lo[a])),
		    inv);
		/* decreasing: from pos < dim on, until pos < base;
		 * increasing: from pos >= base on, until pos >= dim */
		const __m256 enter = _mm256_mask_blend_ps(dec, base, dim);
		const __m256 leave = _mm256_mask_blend_ps(dec, dim, base);
		const __m256i first =
		    SEARCH8(p0[a], rf[a], enter, dec, _CMP_LT_OQ, _CMP_GE_OQ,
			    _mm512_mask_blend_pd(dec, near_guess, far_guess), h,
			    act, &unsettled);
		const __m256i past =
		    SEARCH8(p0[a], rf[a], leave, dec, _CMP_LT_OQ, _CMP_GE_OQ,
			    _mm512_mask_blend_pd(dec, far_guess, near_guess), h,
			    act, &unsettled);
		lo = _mm256_mask_max_epi32(lo, act, lo, first);
		end = _mm256_mask_min_epi32(end, act, end, past);
		if (!f->ortho) {
			const float eye_voxel = f->eye_voxel[a];
			const __m256 eye = _mm256_set1_ps(eye_voxel);
			const __m512d guess = _mm512_mul_pd(
			    _mm512_sub_pd(p0d,
					  _mm512_set1_pd((double)eye_voxel)),
			    inv);
			if (!near_first) {
				/* a prefix is valid: until pos < eye
				 * (decreasing) or pos > eye */
				const __m256i e = SEARCH8(
				    p0[a], rf[a], eye, dec, _CMP_LT_OQ,
				    _CMP_GT_OQ, guess, h, act, &unsettled);
				end = _mm256_mask_min_epi32(end, act, end, e);
			} else {
				/* a suffix: from pos <= eye (decreasing) or
				 * pos >= eye on */
				const __m256i e = SEARCH8(
				    p0[a], rf[a], eye, dec, _CMP_LE_OQ,
				    _CMP_GE_OQ, guess, h, act, &unsettled);
				lo = _mm256_mask_max_epi32(lo, act, lo, e);
			}
		}
	}
	hit &= _mm256_cmplt_epi32_mask(lo, end);
	if (out->rs) {
		/* Straight into the arrays. A ray that misses gets n = n_end
		 * = 0 and the colour; its p0 and r are never read. */
		cb__rays *rs = out->rs;
		const int b = out->i0 + j;
		const __mmask8 ok = valid & (__mmask8)~unsettled;
		for (int a = 0; a < 3; a++) {
			_mm256_mask_storeu_ps(rs->p0[a] + b, ok, p0[a]);
			_mm256_mask_storeu_ps(rs->r[a] + b, ok, rf[a]);
			_mm256_mask_storeu_ps(rs->c[a] + b, ok, zf);
		}
		_mm256_mask_storeu_ps(rs->c[3] + b, ok, _mm256_set1_ps(1.0f));
		if (f->blend != CB_BLEND_COMPOSITE) /* cb__resolve's count,
							 iso's first sample */
			_mm256_mask_storeu_ps(
			    rs->c[1] + b, ok & hit,
			    _mm256_cvtepi32_ps(
				f->blend == CB_BLEND_ISO
				    ? lo
				    : _mm256_sub_epi32(end, lo)));
		_mm256_mask_storeu_epi32(rs->n + b, ok,
					 _mm256_maskz_mov_epi32(hit, lo));
		_mm256_mask_storeu_epi32(rs->n_end + b, ok,
					 _mm256_maskz_mov_epi32(hit, end));
		for (unsigned m = unsettled & valid; m; m &= m - 1) {
			const int k = __builtin_ctz(m);
			ray_line l;
			cb__ray ray;
			memset(&ray, 0, sizeof ray);
			line_get(rl, j + k, &l);
			cb__ray_interval(f, &l, &ray);
			cb__rays_put(rs, b + k, &ray);
		}
		return;
	}
	_Alignas(32) lane_results lr;
	for (int a = 0; a < 3; a++) {
		_mm256_store_ps(lr.p0[a], p0[a]);
		_mm256_store_ps(lr.r[a], rf[a]);
	}
	_mm256_store_si256((__m256i *)(void *)lr.lo, lo);
	_mm256_store_si256((__m256i *)(void *)lr.end, end);
	lr.hit = hit;
	lr.unsettled = unsettled;
	put_lanes(f, rl, j, valid, &lr, out);
}
#endif

/* A slab frame's narrowing of the count rays done.. of out, pixels px0..
 * of row py. */
static void slab_batch(const cb__frame *f, const row_out *out, int done,
		       int count, int px0, int py)
{
	for (int i = 0; i < count; i++) {
		if (!out->rs) {
			cb__slab_narrow(f, px0 + i, py, &out->rays[done + i]);
			continue;
		}
		cb__ray ray;
		cb__rays_get(out->rs, out->i0 + done + i, &ray);
		cb__slab_narrow(f, px0 + i, py, &ray);
		cb__rays_put(out->rs, out->i0 + done + i, &ray);
	}
}

static void setup_row(const cb__frame *f, int px0, int py, int count,
		      const row_out *out)
{
	row_lines rl;
	double px[ROW_BATCH + 4];
	for (int done = 0; done < count; done += ROW_BATCH) {
		const int n =
		    count - done < ROW_BATCH ? count - done : ROW_BATCH;
		for (int i = 0; i < ROW_BATCH + 4; i++)
			px[i] = (double)(px0 + done + i);
#if defined(__x86_64__) || defined(__i386__)
		/* clip planes: cb__ray_interval's own narrowing, ray by ray */
		if (f->isa != CB_ISA_SCALAR && !f->nclip) {
			lines_avx2(f, px, (double)(py + f->row0), &rl, n);
			/* lanes past n go through the vector search too
			 * (masked out at the end): give them numbers */
			for (int a = 0; a < 3; a++)
				for (int i = n; i < ROW_BATCH; i++)
					rl.o[a][i] = rl.r[a][i] =
					    rl.inv_r[a][i] = 1.0;
			const unsigned all = n >= 16 ? 0xffffu : (1u << n) - 1;
			const row_out part = {out->rays ? out->rays + done
							: NULL,
					      out->rs, out->i0 + done};
			if (f->isa == CB_ISA_AVX512) {
				intervals_avx512(f, &rl, 0,
						 (__mmask8)(all & 0xff), &part);
				if (all >> 8)
					intervals_avx512(f, &rl, 8,
							 (__mmask8)(all >> 8),
							 &part);
			} else {
				for (int j = 0; j < n; j += 4)
					intervals_avx2(f, &rl, j,
						       all >> j & 0xfu, &part);
			}
			if (f->slab)
				slab_batch(f, out, done, n, px0 + done, py);
			continue;
		}
#endif
		lines_plain(f, px, (double)(py + f->row0), &rl, n);
		for (int i = 0; i < n; i++) {
			ray_line l;
			line_get(&rl, i, &l);
			if (out->rs) {
				cb__ray ray;
				memset(&ray, 0, sizeof ray);
				cb__ray_interval(f, &l, &ray);
				out_put(out, done + i, &ray);
			} else {
				cb__ray_interval(f, &l, &out->rays[done + i]);
			}
		}
		if (f->slab)
			slab_batch(f, out, done, n, px0 + done, py);
	}
}

void cb__ray_setup_row(const cb__frame *f, int px0, int py, int count,
		       cb__ray *rays)
{
	const row_out out = {rays, NULL, 0};
	setup_row(f, px0, py, count, &out);
}

void cb__ray_setup_row_soa(const cb__frame *f, int px0, int py, int count,
			   cb__rays *rs, int i0)
{
	const row_out out = {NULL, rs, i0};
	setup_row(f, px0, py, count, &out);
}
