/*
 * test_volume.c - volume storage: alignment, padding, the replicated
 * border, per-brick ranges, limits and allocation failure.
 */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <cmocka.h>

#include <stdlib.h>
#include <string.h>

#include "cuboid.h"
#include "cuboid_pool.h"
#include "failing_alloc.h"

static cb_volume *random_volume(int nx, int ny, int nz, unsigned seed)
{
	int dims[3] = {nx, ny, nz};
	cb_volume *v;
	cb_error err;
	assert_int_equal(cb_volume_create(&v, dims, NULL, 0, NULL, &err),
			 CB_OK);
	unsigned s = seed;
	for (int z = 0; z < nz; z++)
		for (int y = 0; y < ny; y++) {
			uint8_t *row = cb_volume_row(v, y, z);
			for (int x = 0; x < nx; x++) {
				s = s * 1103515245u + 12345u;
				/* mostly low values with sparse peaks, so
				 * ranges differ between bricks */
				row[x] = (uint8_t)((s >> 16) % 7 == 0
						       ? (s >> 8) & 0xff
						       : (s >> 20) % 16);
			}
		}
	assert_int_equal(cb_volume_finish(v, &err), CB_OK);
	return v;
}

static int clampi(int v, int lo, int hi)
{
	return v < lo ? lo : (v > hi ? hi : v);
}

static void test_layout_and_border(void **state)
{
	(void)state;
	cb_volume *v = random_volume(67, 13, 9, 7);
	assert_int_equal((uintptr_t)v->origin % 64, 0);
	assert_int_equal(v->pitch_y % 64, 0);
	assert_int_equal(v->pitch_z % 64, 0);
	assert_true(v->pitch_y >= 67 + 2);
	/* every voxel of the border equals the nearest edge voxel */
	for (int z = -1; z <= 9; z++)
		for (int y = -1; y <= 13; y++)
			for (int x = -1; x <= 67; x++)
				assert_int_equal(
				    cb_volume_voxel(v, x, y, z),
				    cb_volume_voxel(v, clampi(x, 0, 66),
						    clampi(y, 0, 12),
						    clampi(z, 0, 8)));
	cb_volume_free(v);
}

/* With a power-of-two size the lines of a 128 x 8 x 8 cuboid must not pile
 * into a few L1 sets (64 sets of 64 bytes). */
static void test_pitches_spread_cuboid_lines(void **state)
{
	(void)state;
	int dims[3] = {512, 512, 16};
	cb_volume *v;
	cb_error err;
	assert_int_equal(cb_volume_create(&v, dims, NULL, 0, NULL, &err),
			 CB_OK);
	int load[64] = {0}, worst = 0;
	for (int z = 0; z < 8; z++)
		for (int y = 0; y < 8; y++)
			for (int l = 0; l < 2; l++) {
				uintptr_t a =
				    (uintptr_t)(v->origin + y * v->pitch_y +
						z * v->pitch_z) +
				    64u * (unsigned)l;
				int s = (int)(a / 64 % 64);
				if (++load[s] > worst)
					worst = load[s];
			}
	/* 128 lines over 64 sets: 2 each at best; unpadded, 512-byte rows
	 * would put 16 lines into each of 8 sets */
	assert_true(worst <= 4);
	cb_volume_free(v);
}

/* Brute-force range of block c of the given size: its own voxels, and
 * with the one-voxel halo (the replicated border included). */
static cb_range scan_range(const cb_volume *v, const int c[3],
			   const int size[3])
{
	int lo[3], hi[3];
	for (int a = 0; a < 3; a++) {
		lo[a] = c[a] * size[a];
		hi[a] = lo[a] + size[a] - 1;
		if (hi[a] >= v->dims[a])
			hi[a] = v->dims[a] - 1;
	}
	int mn = 255, mx = 0, hmn = 255, hmx = 0;
	for (int z = lo[2] - 1; z <= hi[2] + 1; z++)
		for (int y = lo[1] - 1; y <= hi[1] + 1; y++)
			for (int x = lo[0] - 1; x <= hi[0] + 1; x++) {
				int val = cb_volume_voxel(v, x, y, z);
				hmn = val < hmn ? val : hmn;
				hmx = val > hmx ? val : hmx;
				if (x < lo[0] || x > hi[0] || y < lo[1] ||
				    y > hi[1] || z < lo[2] || z > hi[2])
					continue;
				mn = val < mn ? val : mn;
				mx = val > mx ? val : mx;
			}
	cb_range r = {(uint8_t)mn, (uint8_t)mx, (uint8_t)hmn, (uint8_t)hmx};
	return r;
}

static void check_brick_ranges(int nx, int ny, int nz, unsigned seed)
{
	cb_volume *v = random_volume(nx, ny, nz, seed);
	const int *nb = v->nbricks;
	assert_int_equal(nb[0], (nx + CB_BRICK - 1) / CB_BRICK);
	assert_int_equal(nb[1], (ny + CB_BRICK - 1) / CB_BRICK);
	assert_int_equal(nb[2], (nz + CB_BRICK - 1) / CB_BRICK);
	const int size[3] = {CB_BRICK, CB_BRICK, CB_BRICK};
	for (int bz = 0; bz < nb[2]; bz++)
		for (int by = 0; by < nb[1]; by++)
			for (int bx = 0; bx < nb[0]; bx++) {
				const int b[3] = {bx, by, bz};
				const cb_range want = scan_range(v, b, size);
				const cb_range *r =
				    &v->brick_ranges[(bz * nb[1] + by) * nb[0] +
						     bx];
				assert_int_equal(r->lo, want.lo);
				assert_int_equal(r->hi, want.hi);
				assert_int_equal(r->lo_halo, want.lo_halo);
				assert_int_equal(r->hi_halo, want.hi_halo);
			}
	/* and the whole volume's range, against a scan of every voxel */
	int lo = 255, hi = 0;
	for (int z = 0; z < nz; z++)
		for (int y = 0; y < ny; y++)
			for (int x = 0; x < nx; x++) {
				const int u = cb_volume_voxel(v, x, y, z);
				lo = u < lo ? u : lo;
				hi = u > hi ? u : hi;
			}
	assert_int_equal(v->value_lo, lo);
	assert_int_equal(v->value_hi, hi);
	cb_volume_free(v);
}

/* Brick ranges against a brute-force scan: own voxels, and with the
 * one-voxel halo, for bricks cut short by the volume's edge too, and for
 * a volume thinner than a brick. */
static void test_brick_ranges(void **state)
{
	(void)state;
	static const int shapes[][4] = {
	    {50, 23, 11, 7}, {50, 23, 11, 99}, {3, 17, 5, 3}};
	for (size_t k = 0; k < sizeof shapes / sizeof shapes[0]; k++)
		check_brick_ranges(shapes[k][0], shapes[k][1], shapes[k][2],
				   (unsigned)shapes[k][3]);
}

/* The histogram counts each voxel once by its value: against a count
 * made here, on shapes whose rows end off the 4-voxel groups (3, 50, 67)
 * and with a border that differs from the data's histogram. */
static void test_histogram(void **state)
{
	(void)state;
	static const int shapes[][4] = {
	    {67, 13, 9, 7}, {3, 17, 5, 3}, {50, 1, 1, 11}};
	for (size_t k = 0; k < sizeof shapes / sizeof shapes[0]; k++) {
		const int *sh = shapes[k];
		cb_volume *v =
		    random_volume(sh[0], sh[1], sh[2], (unsigned)sh[3]);
		uint64_t want[256] = {0}, sum = 0;
		for (int z = 0; z < sh[2]; z++)
			for (int y = 0; y < sh[1]; y++)
				for (int x = 0; x < sh[0]; x++)
					want[cb_volume_voxel(v, x, y, z)]++;
		for (int i = 0; i < 256; i++) {
			if (v->histogram[i] != want[i])
				fail_msg("%dx%dx%d: bin %d holds %llu, want "
					 "%llu",
					 sh[0], sh[1], sh[2], i,
					 (unsigned long long)v->histogram[i],
					 (unsigned long long)want[i]);
			sum += v->histogram[i];
		}
		assert_int_equal(sum, (uint64_t)sh[0] * sh[1] * sh[2]);
		cb_volume_free(v);
	}
	/* all zero: one full bin */
	int dims[3] = {5, 6, 7};
	cb_volume *v;
	cb_error err;
	assert_int_equal(cb_volume_create(&v, dims, NULL, 0, NULL, &err),
			 CB_OK);
	assert_int_equal(cb_volume_finish(v, &err), CB_OK);
	assert_int_equal(v->histogram[0], 5 * 6 * 7);
	assert_int_equal(v->histogram[255], 0);
	cb_volume_free(v);
}

/* cb_volume_finish_on over a pool gives what the serial finish gives:
 * the brick ranges, the value range and the histogram, byte for byte
 * (the layers are tasks in any order on any thread). */
static void test_finish_on_pool(void **state)
{
	(void)state;
	cb_pool *pool = cb_pool_create(3);
	assert_non_null(pool);
	cb_parallel_for pf = {cb_pool_parallel_for, pool};
	static const int shapes[][4] = {{67, 45, 61, 5}, {9, 8, 17, 6}};
	for (size_t k = 0; k < sizeof shapes / sizeof shapes[0]; k++) {
		const int *sh = shapes[k];
		cb_volume *a =
		    random_volume(sh[0], sh[1], sh[2], (unsigned)sh[3]);
		cb_volume *b =
		    random_volume(sh[0], sh[1], sh[2], (unsigned)sh[3]);
		/* b again, on the pool, from a clean slate */
		memset(b->brick_ranges, 0xa5,
		       (size_t)b->nbricks[0] * b->nbricks[1] * b->nbricks[2] *
			   sizeof *b->brick_ranges);
		memset(b->histogram, 0xa5, sizeof b->histogram);
		b->value_lo = 7, b->value_hi = 7;
		assert_int_equal(cb_volume_finish_on(b, &pf, NULL), CB_OK);
		size_t nb =
		    (size_t)a->nbricks[0] * a->nbricks[1] * a->nbricks[2];
		assert_memory_equal(a->brick_ranges, b->brick_ranges,
				    nb * sizeof *a->brick_ranges);
		assert_memory_equal(a->histogram, b->histogram,
				    sizeof a->histogram);
		assert_int_equal(a->value_lo, b->value_lo);
		assert_int_equal(a->value_hi, b->value_hi);
		cb_volume_free(a);
		cb_volume_free(b);
	}
	cb_pool_destroy(pool);
}

static void test_create_errors(void **state)
{
	(void)state;
	cb_volume *v = (cb_volume *)1;
	cb_error err;
	int zero[3] = {0, 4, 4}, huge[3] = {16384, 16384, 16384},
	    over[3] = {16385, 1, 1}, small[3] = {64, 64, 64};
	double bad_spacing[3] = {1, -2, 1};
	assert_int_equal(cb_volume_create(&v, zero, NULL, 0, NULL, &err),
			 CB_E_TOO_LARGE);
	assert_null(v);
	assert_non_null(strstr(err.message, "dimension"));
	assert_int_equal(cb_volume_create(&v, over, NULL, 0, NULL, &err),
			 CB_E_TOO_LARGE);
	/* 4 TiB: refused by the budget before any allocation */
	assert_int_equal(cb_volume_create(&v, huge, NULL, 1u << 30, NULL, &err),
			 CB_E_TOO_LARGE);
	assert_non_null(strstr(err.message, "allowed"));
	assert_int_equal(
	    cb_volume_create(&v, small, bad_spacing, 0, NULL, &err),
	    CB_E_INVALID);
	assert_non_null(strstr(err.message, "spacing"));
	/* Anisotropy up to CB_MAX_SPACING_RATIO is fine, beyond it refused. */
	double at_limit[3] = {0.01, 1, 0.5}, past_limit[3] = {1, 0.0099, 1};
	assert_int_equal(cb_volume_create(&v, small, at_limit, 0, NULL, &err),
			 CB_OK);
	cb_volume_free(v);
	assert_int_equal(cb_volume_create(&v, small, past_limit, 0, NULL, &err),
			 CB_E_INVALID);
	assert_null(v);
	assert_non_null(strstr(err.message, "times the smallest"));
	failing_allocator fa;
	for (long k = 0; k < 3; k++) {
		failing_allocator_init(&fa, k);
		assert_int_equal(
		    cb_volume_create(&v, small, NULL, 0, &fa.base, &err),
		    CB_E_NOMEM);
		assert_null(v);
		assert_int_equal(fa.live, 0);
	}
	failing_allocator_init(&fa, -1);
	assert_int_equal(cb_volume_create(&v, small, NULL, 0, &fa.base, &err),
			 CB_OK);
	assert_int_equal(fa.count, 3); /* header, voxels, brick ranges */
	assert_true(cb_volume_resident_bytes(v) >= 64 * 64 * 64);
	cb_volume_free(v);
	assert_int_equal(fa.live, 0);
}

int main(void)
{
	const struct CMUnitTest tests[] = {
	    cmocka_unit_test(test_layout_and_border),
	    cmocka_unit_test(test_pitches_spread_cuboid_lines),
	    cmocka_unit_test(test_brick_ranges),
	    cmocka_unit_test(test_histogram),
	    cmocka_unit_test(test_finish_on_pool),
	    cmocka_unit_test(test_create_errors),
	};
	return cmocka_run_group_tests(tests, NULL, NULL);
}
