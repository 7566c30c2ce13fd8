/*
 * test_skip.c - empty-space skipping's invariants, checked directly on the
 * scalar jump (cb__leap) and the per-frame pyramid (cb__leap_build), against
 * brute force: every sample a jump skips is the identity, a ray in an empty
 * brick always moves on, and every block a brick's shift names is empty,
 * also for rays that creep toward a face far below a float's resolution.
 * The vector loops' jumps are checked through their images by test_render's
 * bit-exact sweep.
 */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>

#include "cuboid.h"
#include "frame.h"
#include "skip.h"

#define NX 45
#define NY 29
#define NZ 37

/* A volume with empty space around, between and inside blobs: values
 * below 40 are transparent under the table below. */
static cb_volume *blob_volume(void)
{
	const int dims[3] = {NX, NY, NZ};
	cb_volume *v;
	cb_error err;
	assert_int_equal(cb_volume_create(&v, dims, NULL, 0, NULL, &err),
			 CB_OK);
	for (int z = 0; z < NZ; z++)
		for (int y = 0; y < NY; y++) {
			uint8_t *row = cb_volume_row(v, y, z);
			for (int x = 0; x < NX; x++) {
				const int dx = x - 14, dy = y - 14, dz = z - 18;
				const int ex = x - 36, ey = y - 8, ez = z - 30;
				int val = 0;
				if (dx * dx + dy * dy + dz * dz < 100)
					val = 200; /* a ball */
				if (dx * dx + dy * dy + dz * dz < 16)
					val = 10; /* hollow inside */
				if (ex * ex + ey * ey + ez * ez < 9)
					val = 90;
				if (x == 40 && y == 25)
					val = 41; /* a thin rod */
				row[x] = (uint8_t)val;
			}
		}
	assert_int_equal(cb_volume_finish(v, &err), CB_OK);
	return v;
}

/* Entries 0..(40 in table units) transparent, the rest not. */
static void make_table(cb__rgbt *table, cb_interp interp)
{
	const int linear = interp == CB_INTERP_LINEAR;
	const int n = linear ? CB__LINEAR_TABLE_SIZE : 256;
	for (int i = 0; i < CB__TABLE_ENTRIES; i++) {
		const int value = linear ? i / 4 : i;
		const int clear = i >= n || value < 40;
		table[i].r = table[i].g = table[i].b = clear ? 0.0f : 0.1f;
		table[i].t = clear ? 1.0f : 0.8f;
	}
}

static void make_frame(const cb_volume *v, cb_interp interp,
		       const cb__rgbt *table, cb__frame *f)
{
	memset(f, 0, sizeof *f);
	f->origin = v->origin;
	f->pitch_y = (ptrdiff_t)v->pitch_y;
	f->pitch_z = (ptrdiff_t)v->pitch_z;
	for (int a = 0; a < 3; a++)
		f->dims[a] = v->dims[a];
	f->interp = interp;
	f->table = table;
	f->vol = v;
}

/* The table entry sample (p0, r, n) selects, as the loops compute it. */
static const cb__rgbt *sample_entry(const cb__frame *f, const float p0[3],
				    const float r[3], int32_t n)
{
	const float x = cb__pos(p0[0], r[0], n), y = cb__pos(p0[1], r[1], n),
		    z = cb__pos(p0[2], r[2], n);
	return f->interp == CB_INTERP_LINEAR ? cb__classify_linear(f, x, y, z)
					     : cb__classify_nearest(f, x, y, z);
}

static int brick_empty(const cb__frame *f, const cb_volume *v, int bx, int by,
		       int bz)
{
	const cb_range *r =
	    &v->brick_ranges[((size_t)bz * v->nbricks[1] + (size_t)by) *
				 v->nbricks[0] +
			     (size_t)bx];
	const int lo = f->interp == CB_INTERP_LINEAR ? r->lo_halo * 4 : r->lo;
	const int hi = f->interp == CB_INTERP_LINEAR ? r->hi_halo * 4 : r->hi;
	for (int i = lo; i <= hi; i++)
		if (f->table[i].t != 1.0f)
			return 0;
	return 1;
}

static unsigned next_rand(unsigned *s)
{
	*s = *s * 1103515245u + 12345u;
	return *s >> 8;
}

static float rand_in(unsigned *s, float lo, float hi)
{
	return lo + (hi - lo) * (float)(next_rand(s) & 0xffff) / 65536.0f;
}

/* How many samples from n = 0 lie inside the volume (positions are
 * monotone in n, so they form a prefix). */
static int32_t inside_count(const float p0[3], const float r[3])
{
	const float dims[3] = {NX, NY, NZ};
	int32_t n = 0;
	for (; n < 4000; n++)
		for (int a = 0; a < 3; a++) {
			const float q = cb__pos(p0[a], r[a], n);
			if (!(q >= 0.0f && q < dims[a]))
				return n;
		}
	return n;
}

/* The blob volume, a frame over it and its pyramid. */
typedef struct skip_fixture {
	cb_volume *v;
	cb__rgbt table[CB__TABLE_ENTRIES];
	cb__frame f;
	uint8_t *mem;
	size_t empty; /* empty bricks */
} skip_fixture;

static void fixture_open(skip_fixture *fx, cb_interp interp)
{
	fx->v = blob_volume();
	make_table(fx->table, interp);
	make_frame(fx->v, interp, fx->table, &fx->f);
	fx->mem = aligned_alloc(64, (cb__leap_bytes(fx->v) + 63) / 64 * 64);
	assert_non_null(fx->mem);
	fx->empty = cb__leap_build(fx->mem, fx->v, &fx->f, NULL);
	assert_true(fx->empty > 0);
}

static void fixture_close(skip_fixture *fx)
{
	free(fx->mem);
	cb_volume_free(fx->v);
}

/* Walks a ray with cb__leap from sample 0 to its end, checking that it
 * moves on exactly where its brick is empty and that every sample a jump
 * skips is the identity; counts the jumps and the samples skipped. */
static void walk(const cb__frame *f, const cb_volume *v, const float p0[3],
		 const float r[3], int ray, long long *jumps,
		 long long *skipped)
{
	const int32_t n_end = inside_count(p0, r);
	int32_t n = 0;
	while (n < n_end) {
		const int32_t m = cb__leap(f, p0, r, n, n_end, -1.0f);
		assert_true(m >= n && m <= n_end);
		int ix[3];
		for (int a = 0; a < 3; a++)
			ix[a] = (int)cb__pos(p0[a], r[a], n) >> CB_BRICK_SHIFT;
		const int in_empty = brick_empty(f, v, ix[0], ix[1], ix[2]);
		/* progress exactly where the brick is empty */
		assert_int_equal(m > n, in_empty);
		for (int32_t k = n; k < m; k++) {
			const cb__rgbt *e = sample_entry(f, p0, r, k);
			if (e->t != 1.0f || e->r != 0.0f)
				fail_msg("sample %d of ray %d (p0 %.9g %.9g "
					 "%.9g, r %.3g %.3g %.3g) skipped but "
					 "not the identity",
					 (int)k, ray, (double)p0[0],
					 (double)p0[1], (double)p0[2],
					 (double)r[0], (double)r[1],
					 (double)r[2]);
		}
		if (m > n) {
			(*jumps)++;
			*skipped += m - n;
			n = m;
		} else {
			n++;
		}
	}
}

/*
 * Rays creeping along axis a (1e-7 voxel a step: far below a float's
 * resolution at these coordinates, as a ray nearly parallel to a face
 * moves along that axis) toward the side face of empty brick b, where the
 * neighbouring brick holds a sample that is not the identity just across
 * the face, from a few 1e-5 voxel before it. The jump's estimate then
 * lands within rounding of the face, and only its check of pos(m) keeps
 * that sample from being skipped. Returns the rays walked (0 when b is
 * not such a brick).
 */
static int graze(const cb__frame *f, const cb_volume *v, const int b[3], int a,
		 int side, long long *jumps, long long *skipped)
{
	int c[3] = {b[0], b[1], b[2]};
	c[a] += side;
	if (!brick_empty(f, v, b[0], b[1], b[2]) || c[a] < 0 ||
	    c[a] >= v->nbricks[a] || brick_empty(f, v, c[0], c[1], c[2]))
		return 0;
	const float face = (float)((b[a] + (side > 0)) * CB_BRICK);
	const int u = (a + 1) % 3, w = (a + 2) % 3;
	const float zero[3] = {0, 0, 0};
	for (int i = 0; i < CB_BRICK; i++)
		for (int j = 0; j < CB_BRICK; j++) {
			/* where a ray crossing the face here lands */
			float across[3];
			across[a] = side > 0 ? face : nextafterf(face, -1.0f);
			across[u] = (float)(b[u] * CB_BRICK + i) + 0.5f;
			across[w] = (float)(b[w] * CB_BRICK + j) + 0.5f;
			if (across[u] >= v->dims[u] || across[w] >= v->dims[w])
				continue;
			const cb__rgbt *e = sample_entry(f, across, zero, 0);
			if (e->t == 1.0f && e->r == 0.0f)
				continue;
			static const float before[] = {1e-4f, 6.1e-5f, 2.3e-5f};
			for (int k = 0; k < 3; k++) {
				float p0[3] = {across[0], across[1], across[2]};
				float r[3] = {0, 0, 0};
				p0[a] = face - (float)side * before[k];
				r[a] = -(float)side * 1e-7f; /* p0 - n r */
				walk(f, v, p0, r, -1, jumps, skipped);
			}
			return 3;
		}
	return 0;
}

static void check_jumps(cb_interp interp)
{
	skip_fixture fx;
	fixture_open(&fx, interp);
	const cb_volume *v = fx.v;
	const cb__frame f = fx.f;
	const size_t empty = fx.empty;

	/* Every block a shift names is made of empty bricks. */
	const int *nb = v->nbricks;
	size_t counted = 0, merged = 0;
	for (int bz = 0; bz < nb[2]; bz++)
		for (int by = 0; by < nb[1]; by++)
			for (int bx = 0; bx < nb[0]; bx++) {
				const int s =
				    f.leap_shift[(size_t)bz * f.brick_pitch_z +
						 (size_t)by * f.brick_pitch_y +
						 (size_t)bx];
				assert_int_equal(
				    s != 0, brick_empty(&f, v, bx, by, bz));
				counted += s != 0;
				if (!s)
					continue;
				assert_true(s >= CB_BRICK_SHIFT);
				const int k = s - CB_BRICK_SHIFT;
				merged += k > 0;
				const int b[3] = {bx, by, bz};
				int lo[3], hi[3];
				for (int a = 0; a < 3; a++) {
					lo[a] = b[a] >> k << k;
					hi[a] = lo[a] + (1 << k);
					hi[a] = hi[a] < nb[a] ? hi[a] : nb[a];
				}
				for (int z = lo[2]; z < hi[2]; z++)
					for (int y = lo[1]; y < hi[1]; y++)
						for (int x = lo[0]; x < hi[0];
						     x++)
							assert_true(brick_empty(
							    &f, v, x, y, z));
			}
	assert_int_equal(counted, empty);
	assert_true(merged > 0); /* blocks larger than a brick occur */

	/* Jumps along random rays, including axis-parallel ones and steps
	 * far below and above a voxel. */
	unsigned seed = 12345u + (unsigned)interp;
	long long jumps = 0, skipped = 0;
	for (int ray = 0; ray < 3000; ray++) {
		float p0[3], r[3];
		const float dims[3] = {NX, NY, NZ};
		const float scale = ray % 3 == 0   ? 0.07f
				    : ray % 3 == 1 ? 0.9f
						   : 2.5f;
		for (int a = 0; a < 3; a++) {
			p0[a] = rand_in(&seed, 0.0f, dims[a]);
			r[a] = rand_in(&seed, -scale, scale);
			const unsigned pick = next_rand(&seed) % 10;
			if (pick < 2)
				r[a] = 0.0f;
			else if (pick == 2)
				r[a] = -0.0f; /* front to back negates r */
		}
		walk(&f, v, p0, r, ray, &jumps, &skipped);
	}
	/* the rays met empty space, and jumps went past more than one
	 * sample on average */
	assert_true(jumps > 1000);
	assert_true(skipped > 2 * jumps);

	/* Grazing rays (graze): wherever an empty brick has a neighbour
	 * that is not. */
	int grazing = 0;
	for (int bz = 0; bz < nb[2]; bz++)
		for (int by = 0; by < nb[1]; by++)
			for (int bx = 0; bx < nb[0]; bx++)
				for (int a = 0; a < 3; a++)
					for (int side = -1; side <= 1;
					     side += 2) {
						const int b[3] = {bx, by, bz};
						grazing +=
						    graze(&f, v, b, a, side,
							  &jumps, &skipped);
					}
	/* trilinear: a brick beside one that is not empty sees it through
	 * its halo and is not empty either, so there are none */
	if (interp == CB_INTERP_NEAREST)
		assert_true(grazing > 10);
	fixture_close(&fx);
}

static void test_jumps_nearest(void **state)
{
	(void)state;
	check_jumps(CB_INTERP_NEAREST);
}

static void test_jumps_linear(void **state)
{
	(void)state;
	check_jumps(CB_INTERP_LINEAR);
}

/* A box query (cuboid order's culling) agrees with brute force. */
static void test_box_empty(void **state)
{
	(void)state;
	skip_fixture fx;
	fixture_open(&fx, CB_INTERP_LINEAR);
	const cb_volume *v = fx.v;
	const cb__frame f = fx.f;
	unsigned seed = 7;
	int empties = 0, fulls = 0;
	for (int i = 0; i < 2000; i++) {
		const int dims[3] = {NX, NY, NZ};
		int lo[3], hi[3];
		for (int a = 0; a < 3; a++) {
			lo[a] = (int)(next_rand(&seed) % (unsigned)dims[a]);
			hi[a] = lo[a] + 1 +
				(int)(next_rand(&seed) %
				      (unsigned)(dims[a] - lo[a]));
		}
		int want = 1;
		for (int z = lo[2] >> CB_BRICK_SHIFT;
		     z <= (hi[2] - 1) >> CB_BRICK_SHIFT; z++)
			for (int y = lo[1] >> CB_BRICK_SHIFT;
			     y <= (hi[1] - 1) >> CB_BRICK_SHIFT; y++)
				for (int x = lo[0] >> CB_BRICK_SHIFT;
				     x <= (hi[0] - 1) >> CB_BRICK_SHIFT; x++)
					want &= brick_empty(&f, v, x, y, z);
		assert_int_equal(cb__leap_box_empty(&f, lo, hi), want);
		empties += want;
		fulls += !want;
	}
	assert_true(empties > 10 && fulls > 10);
	fixture_close(&fx);
}

int main(void)
{
	const struct CMUnitTest tests[] = {
	    cmocka_unit_test(test_jumps_nearest),
	    cmocka_unit_test(test_jumps_linear),
	    cmocka_unit_test(test_box_empty),
	};
	return cmocka_run_group_tests(tests, NULL, NULL);
}
