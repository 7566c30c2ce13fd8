/*
 * test_ray.c - the ray set-up that every traversal shares (ray.c), checked
 * directly: the bit-exact sweep of test_render cannot see a set-up bug,
 * since every traversal and loop would share it. The batched set-up
 * (cb__ray_setup_row: plain, AVX2 lines, AVX2 and AVX-512 intervals with
 * their scalar fallback; and cb__ray_setup_row_soa into the arrays) gives
 * cb__ray_setup's bytes, and every
 * sample of a ray's interval lies in the volume, the interval being as
 * long as the box allows for orthographic rays.
 */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#include <cmocka.h>

#include "camera.h"
#include "cuboid.h"
#include "frame.h"
#include "kernel.h"

#define W 37
#define H 29

static int inside(const cb__frame *f, const cb__ray *ray, int32_t n)
{
	for (int a = 0; a < 3; a++) {
		const float q = cb__pos(ray->p0[a], ray->r[a], n);
		if (!(q >= 0.0f && q < (float)f->dims[a]))
			return 0;
	}
	return 1;
}

static void check_camera_step(const cb_volume *v, double az, double el,
			      double dist, int ortho, int ftb, double step,
			      long *hits)
{
	cb_camera cam = {.azimuth_deg = az,
			 .elevation_deg = el,
			 .distance = dist,
			 .fov_deg = 30,
			 .orthographic = ortho,
			 .width = W,
			 .height = H};
	cb__frame f;
	memset(&f, 0, sizeof f);
	cb__camera_setup(&cam, v, step, &f);
	f.mode = ftb ? CB__MODE_FTB : CB__MODE_BTF;
	const cb_isa isas[3] = {CB_ISA_SCALAR, CB_ISA_AVX2, CB_ISA_AVX512};
	void *soa_mem = aligned_alloc(64, cb__rays_bytes(W + 3));
	assert_non_null(soa_mem);
	cb__rays soa;
	cb__rays_init(&soa, soa_mem, W + 3);
	for (int li = 0; li < 3; li++) {
		if (!cb_isa_available(isas[li]))
			continue;
		f.isa = isas[li];
		for (int y = 0; y < H; y++) {
			/* a ray that misses leaves its line unset: zero both
			 * sides first */
			cb__ray row[W];
			memset(row, 0, sizeof row);
			/* in pieces, as the traversals ask: 5, 16, the rest */
			cb__ray_setup_row(&f, 0, y, 5, row);
			cb__ray_setup_row(&f, 5, y, 16, row + 5);
			cb__ray_setup_row(&f, 21, y, W - 21, row + 21);
			/* and straight into arrays, from lane 3 on, in two
			 * pieces (the second first, so that the first
			 * writing past its end would show): every field a
			 * traversal reads, and nothing outside the lanes */
			for (int i = 0; i < soa.capacity; i++) {
				soa.n[i] = soa.n_end[i] = -7;
				for (int a = 0; a < 4; a++)
					soa.c[a][i] = -7.0f;
				for (int a = 0; a < 3; a++)
					soa.p0[a][i] = soa.r[a][i] = -7.0f;
			}
			cb__ray_setup_row_soa(&f, 19, y, W - 19, &soa, 22);
			cb__ray_setup_row_soa(&f, 0, y, 19, &soa, 3);
			for (int i = 0; i < soa.capacity; i++) {
				if (i >= 3 && i < 3 + W)
					continue;
				assert_int_equal(soa.n[i], -7);
				assert_int_equal(soa.n_end[i], -7);
				for (int a = 0; a < 4; a++)
					assert_true(soa.c[a][i] == -7.0f);
				for (int a = 0; a < 3; a++)
					assert_true(soa.p0[a][i] == -7.0f &&
						    soa.r[a][i] == -7.0f);
			}
			for (int x = 0; x < W; x++) {
				cb__ray got;
				cb__rays_get(&soa, 3 + x, &got);
				const cb__ray *want = &row[x];
				assert_int_equal(got.n, want->n);
				assert_int_equal(got.n_end, want->n_end);
				assert_memory_equal(got.c, want->c,
						    sizeof got.c);
				if (want->n < want->n_end) {
					assert_memory_equal(got.p0, want->p0,
							    sizeof got.p0);
					assert_memory_equal(got.r, want->r,
							    sizeof got.r);
				}
			}
			for (int x = 0; x < W; x++) {
				cb__ray one;
				memset(&one, 0, sizeof one);
				cb__ray_setup(&f, x, y, &one);
				if (memcmp(&one, &row[x], sizeof one))
					fail_msg("row set-up != one ray at "
						 "(%d, %d), isa %d, az %g el "
						 "%g",
						 x, y, (int)f.isa, az, el);
				if (li)
					continue;
				const cb__ray *r = &one;
				if (r->n >= r->n_end)
					continue;
				(*hits)++;
				if (step < 0.01)
					continue;
				for (int32_t n = r->n; n < r->n_end; n++)
					if (!inside(&f, r, n))
						fail_msg(
						    "sample %d of ray (%d, "
						    "%d) outside the "
						    "volume",
						    (int)n, x, y);
				/* orthographic rays have no eye side: with
				 * the image plane outside the volume, the
				 * interval is all the box allows */
				if (ortho && (dist == 0 || dist > 1)) {
					assert_false(inside(&f, r, r->n_end));
					assert_true(r->n == 0 ||
						    !inside(&f, r, r->n - 1));
				}
			}
		}
	}
	free(soa_mem);
}

static void check_camera(const cb_volume *v, double az, double el, double dist,
			 int ortho, int ftb, long *hits)
{
	check_camera_step(v, az, el, dist, ortho, ftb, 0.7, hits);
}

static cb_volume *empty_volume(const double spacing[3])
{
	const int dims[3] = {41, 23, 30};
	cb_volume *v;
	cb_error err;
	assert_int_equal(cb_volume_create(&v, dims, spacing, 0, NULL, &err),
			 CB_OK);
	assert_int_equal(cb_volume_finish(v, &err), CB_OK);
	return v;
}

static void test_setup_row_and_interval(void **state)
{
	(void)state;
	static const double aniso[3] = {1.0, 1.7, 2.3};
	const double *spacings[2] = {NULL, aniso};
	static const double views[][3] = {
	    {0, 0, 0},	   {90, 0, 0},	   {0, 90, 0},	  {30, 20, 0},
	    {160, -40, 0}, {45, 35.26, 0}, {30, 20, 0.6}, /* eye inside */
	    {200, 10, 3},  {-90, 89.9, 0}};
	long hits = 0;
	for (int sp = 0; sp < 2; sp++) {
		cb_volume *v = empty_volume(spacings[sp]);
		for (size_t i = 0; i < sizeof views / sizeof views[0]; i++)
			for (int ortho = 0; ortho < 2; ortho++)
				for (int ftb = 0; ftb < 2; ftb++)
					check_camera(v, views[i][0],
						     views[i][1], views[i][2],
						     ortho, ftb, &hits);
		cb_volume_free(v);
	}
	/* most rays of a fitted view meet the volume */
	assert_true(hits > 2 * 9 * 4 * W * H / 4);
}

static uint32_t next_random(uint32_t *seed)
{
	*seed = *seed * 1664525u + 1013904223u;
	return *seed >> 8;
}

/* Many cameras drawn at random (a fixed seed): the vector interval
 * search's fast path and its fallback must both give cb__ray_setup's
 * bytes, whatever the view, distance and spacing. */
static void test_random_cameras(void **state)
{
	(void)state;
	uint32_t seed = 12345;
#define NEXT() next_random(&seed)
	long hits = 0;
	for (int i = 0; i < 120; i++) {
		double spacing[3];
		for (int a = 0; a < 3; a++)
			spacing[a] = 0.5 + NEXT() % 1000 / 500.0;
		cb_volume *v = empty_volume(spacing);
		const double az = NEXT() % 36000 / 100.0 - 180.0;
		const double el = NEXT() % 18000 / 100.0 - 90.0;
		/* 0 (fit), inside the volume, or far */
		const double dists[4] = {0, 0.3, 0.9, 2.5};
		const double dist = dists[NEXT() % 4];
		const int ortho = (int)(NEXT() % 2);
		const int ftb = (int)(NEXT() % 2);
		check_camera(v, az, el, dist, ortho, ftb, &hits);
		cb_volume_free(v);
	}
#undef NEXT
	assert_true(hits > 0);
}

/* Samples far closer than a float's resolution at the volume's far side:
 * many samples share a position, so where the float positions leave the
 * box is far from where the exact line does, and the vector search falls
 * back to the scalar one. (Its samples are not walked: too many.) */
static void test_tiny_step(void **state)
{
	(void)state;
	cb_volume *v = empty_volume(NULL);
	long hits = 0;
	for (int ortho = 0; ortho < 2; ortho++)
		for (int ftb = 0; ftb < 2; ftb++) {
			check_camera_step(v, 30, 20, 0, ortho, ftb, 1e-6,
					  &hits);
			check_camera_step(v, 90, 0, 0, ortho, ftb, 1e-6, &hits);
		}
	cb_volume_free(v);
	assert_true(hits > 0);
}

int main(void)
{
	const struct CMUnitTest tests[] = {
	    cmocka_unit_test(test_setup_row_and_interval),
	    cmocka_unit_test(test_random_cameras),
	    cmocka_unit_test(test_tiny_step),
	};
	return cmocka_run_group_tests(tests, NULL, NULL);
}
