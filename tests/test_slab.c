/*
 * test_slab.c - a frame in slabs of z (cb_render_slab) gives cb_render's
 * image byte for byte: every slab count 1..5, views along +z and -z,
 * edge-on (rays parallel to the slab planes), oblique, perspective from
 * outside and from inside the volume, every traversal, nearest and
 * trilinear, every blend mode, shading, both compositing orders, the
 * scalar and the vector loops; each slab volume holds only its slices and
 * halo (cb_volume_keep_slices), so a read outside them would not find the
 * data; in one band of rows and in three, and with only the states that
 * cb_slab.carried_out marks passed on. Also the slab volume's bytes and the
 * checks of cb_render_slab. What tests/e2e/mpi.sh does across processes, in
 * one.
 */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>
#include <cmocka.h>

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

#include "cuboid.h"
#include "cuboid_slab.h"
#include "blobs.h"
#include "cuboid_pool.h"

/* tests/test_render.c's volume (tests/blobs.h). */
static cb_volume *make_volume(int nx, int ny, int nz, const double *spacing)
{
	cb_volume *v = test_blobs_volume(nx, ny, nz, spacing, 1);
	assert_non_null(v);
	return v;
}

#define MAX_SLABS 5

typedef struct fixture {
	int nx, ny, nz;
	const double *spacing;
	cb_volume *whole;
	/* [halo 2 or 6][count][k]: slab k of count, only its slices and
	 * halo held */
	cb_volume *slab[2][MAX_SLABS + 1][MAX_SLABS];
	cb_tf tf;
	cb_pool *pool;
} fixture;

static int setup(void **state)
{
	static const double aniso[3] = {1.0, 1.5, 2.5};
	fixture *fx = calloc(1, sizeof *fx);
	fx->nx = 40, fx->ny = 33, fx->nz = 29;
	fx->spacing = aniso;
	fx->whole = make_volume(fx->nx, fx->ny, fx->nz, fx->spacing);
	cb_error err;
	for (int i = 0; i < 2; i++)
		for (int count = 1; count <= MAX_SLABS; count++)
			for (int k = 0; k < count; k++) {
				/* cb_slab_halo: 2; iso at sample distance 2.5
				 * (the largest below): 6 */
				const int h = i ? 6 : 2;
				int z0, z1;
				cb_slab_bounds(fx->nz, count, k, &z0, &z1);
				cb_volume *v = make_volume(fx->nx, fx->ny,
							   fx->nz, fx->spacing);
				assert_int_equal(cb_volume_keep_slices(
						     v, z0 - h, z1 + h, &err),
						 CB_OK);
				fx->slab[i][count][k] = v;
			}
	assert_int_equal(cb_tf_parse("0:0,0,0,0;30:0.1,0.2,0.9,0;90:0.9,0.5,"
				     "0.1,0.15;200:1,1,0.8,0.4;255:1,1,1,0.9",
				     &fx->tf, &err),
			 CB_OK);
	fx->pool = cb_pool_create(1);
	assert_non_null(fx->pool);
	*state = fx;
	return 0;
}

static int teardown(void **state)
{
	fixture *fx = *state;
	cb_volume_free(fx->whole);
	for (int i = 0; i < 2; i++)
		for (int count = 1; count <= MAX_SLABS; count++)
			for (int k = 0; k < count; k++)
				cb_volume_free(fx->slab[i][count][k]);
	cb_pool_destroy(fx->pool);
	free(fx);
	return 0;
}

/* Slab pass s of params p over bands of rows (1: the whole image; more:
 * uneven bands, the last first), each with its part of the arrays. */
static void pass(cb_volume *vol, const cb_render_params *p,
		 const cb_parallel_for *pf, const cb_slab *s, int bands)
{
	const int w = p->camera.width, h = p->camera.height;
	cb_error err;
	for (int b = bands - 1; b >= 0; b--) {
		cb_slab band = *s;
		if (bands > 1) {
			band.row0 = b * h / bands;
			band.rows = (b + 1) * h / bands - band.row0;
		}
		const size_t at = (size_t)band.row0 * (size_t)w;
		if (band.state_in)
			band.state_in += at * 4;
		band.state_out += at * 4;
		if (band.carried_out)
			band.carried_out += at;
		if (band.rgb)
			band.rgb += at * 3;
		assert_int_equal(cb_render_slab(vol, p, pf, &band, NULL, &err),
				 CB_OK);
	}
}

/* The frame in count slabs, as cuboid-render-mpi runs it: the up sweep
 * (slabs 0..count-1), then the down sweep from the last slab back to the
 * first, which resolves the pixels; an empty slab at the top resolves them
 * after an up sweep alone. */
static void render_slabs(fixture *fx, const cb_render_params *p, int count,
			 int bands, uint8_t *rgb)
{
	const cb_parallel_for pf = {cb_pool_parallel_for, fx->pool};
	const size_t n = (size_t)p->camera.width * p->camera.height;
	float *state = malloc(n * 4 * sizeof *state);
	assert_non_null(state);
	const int dirs = cb_slab_directions(fx->whole, p);
	cb_volume **vols = fx->slab[cb_slab_halo(p) > 2][count];
	const int first = dirs & CB_SLAB_UP ? CB_SLAB_UP : CB_SLAB_DOWN;
	int carried = 0;
	for (int d = first; d <= CB_SLAB_DOWN; d++) {
		if (!(dirs & d))
			continue;
		for (int j = 0; j < count; j++) {
			const int k = d == CB_SLAB_UP ? j : count - 1 - j;
			cb_slab s = {.direction = d,
				     .state_in = carried ? state : NULL,
				     .state_out = state};
			cb_slab_bounds(fx->nz, count, k, &s.z0, &s.z1);
			if (d == CB_SLAB_DOWN && j == count - 1)
				s.rgb = rgb;
			pass(vols[k], p, &pf, &s, bands);
			carried = 1;
		}
	}
	if (!(dirs & CB_SLAB_DOWN)) {
		cb_slab s = {.z0 = fx->nz,
			     .z1 = fx->nz,
			     .direction = CB_SLAB_UP,
			     .state_in = state,
			     .state_out = state,
			     .rgb = rgb};
		pass(vols[0], p, &pf, &s, bands);
	}
	free(state);
}

/* Every state that mask does not mark made NaN: what a rank that
 * received only the marked ones holds. */
static void scrub(float *state, const uint8_t *mask, size_t n)
{
	for (size_t i = 0; i < n; i++)
		if (!mask[i])
			for (int k = 0; k < 4; k++)
				state[i * 4 + k] = NAN;
}

/* render_slabs as the sparse exchange of cuboid-render-mpi runs it: after
 * each slab only the states cb_slab.carried_out marks reach the next one
 * (the others NaN), and the up sweep's last marked states reach the last
 * slab of the down sweep on their own (or the resolution). Images equal
 * to cb_render's show that the next slab reads no other state. */
static void render_slabs_sparse(fixture *fx, const cb_render_params *p,
				int count, int bands, uint8_t *rgb)
{
	const cb_parallel_for pf = {cb_pool_parallel_for, fx->pool};
	const size_t n = (size_t)p->camera.width * p->camera.height;
	float *state = malloc(n * 4 * sizeof *state);
	float *final = malloc(n * 4 * sizeof *final);
	uint8_t *mask = malloc(n), *final_mask = calloc(n, 1);
	assert_true(state && final && mask && final_mask);
	const int dirs = cb_slab_directions(fx->whole, p);
	cb_volume **vols = fx->slab[cb_slab_halo(p) > 2][count];
	for (int d = CB_SLAB_UP; d <= CB_SLAB_DOWN; d++) {
		if (!(dirs & d))
			continue;
		for (int j = 0; j < count; j++) {
			const int k = d == CB_SLAB_UP ? j : count - 1 - j;
			const int last = d == CB_SLAB_DOWN && j == count - 1;
			cb_slab s = {.direction = d,
				     .state_in = j ? state : NULL,
				     .state_out = state,
				     .carried_out = mask,
				     .rgb = last ? rgb : NULL};
			cb_slab_bounds(fx->nz, count, k, &s.z0, &s.z1);
			if (last) { /* the up sweep's states, on their own */
				for (size_t i = 0; i < n; i++)
					if (final_mask[i])
						memcpy(state + i * 4,
						       final + i * 4,
						       4 * sizeof *state);
				s.state_in = state;
			}
			pass(vols[k], p, &pf, &s, bands);
			scrub(state, mask, n);
		}
		if (d == CB_SLAB_UP) {
			memcpy(final, state, n * 4 * sizeof *state);
			memcpy(final_mask, mask, n);
		}
	}
	if (!(dirs & CB_SLAB_DOWN)) {
		cb_slab s = {.z0 = fx->nz,
			     .z1 = fx->nz,
			     .direction = CB_SLAB_UP,
			     .state_in = final,
			     .state_out = state,
			     .rgb = rgb};
		pass(vols[0], p, &pf, &s, bands);
	}
	free(final_mask);
	free(mask);
	free(final);
	free(state);
}

typedef struct view {
	double az, el, dist;
	int ortho;
} view;

static void check_views(fixture *fx, cb_render_params *p, const char *what)
{
	/* +z, -z, edge-on (orthographic: every ray parallel to the planes),
	 * oblique, perspective outside and inside the volume */
	static const view views[] = {
	    {0, 90, 0, 1},  {0, -90, 0, 1},   {0, 0, 0, 1},
	    {90, 0, 0, 1},  {37, 23, 0, 1},   {200, -41, 0, 1},
	    {30, 20, 0, 0}, {0, 90, 0, 0},    {250, -60, 0, 0},
	    {0, 0, 0, 0},   {40, 10, 0.3, 0}, {0, 89, 0.2, 0},
	};
	const int w = p->camera.width, h = p->camera.height;
	uint8_t *want = malloc((size_t)w * h * 3),
		*got = malloc((size_t)w * h * 3);
	const cb_parallel_for pf = {cb_pool_parallel_for, fx->pool};
	cb_error err;
	for (size_t v = 0; v < sizeof views / sizeof views[0]; v++) {
		p->camera.azimuth_deg = views[v].az;
		p->camera.elevation_deg = views[v].el;
		p->camera.distance = views[v].dist;
		p->camera.orthographic = views[v].ortho;
		assert_int_equal(cb_render(fx->whole, p, &pf, want, NULL, &err),
				 CB_OK);
		for (int count = 1; count <= MAX_SLABS; count++)
			for (int run = 0; run < 3; run++) {
				/* one band, three; three, sparse */
				const int bands = run ? 3 : 1;
				memset(got, 0x55, (size_t)w * h * 3);
				if (run == 2)
					render_slabs_sparse(fx, p, count, bands,
							    got);
				else
					render_slabs(fx, p, count, bands, got);
				if (memcmp(want, got, (size_t)w * h * 3)) {
					print_error("%s: view %zu, %d slabs, "
						    "%d bands%s: differ\n",
						    what, v, count, bands,
						    run == 2 ? ", sparse" : "");
					fail();
				}
			}
	}
	free(want);
	free(got);
}

static void test_slabs_exact(void **state)
{
	fixture *fx = *state;
	static const cb_algo algos[] = {CB_ALGO_PIXEL, CB_ALGO_TILED,
					CB_ALGO_CUBOID};
	static const cb_blend blends[] = {CB_BLEND_COMPOSITE, CB_BLEND_MIP,
					  CB_BLEND_MINIP, CB_BLEND_AVERAGE,
					  CB_BLEND_ISO};
	cb_render_params p;
	for (int a = 0; a < 3; a++)
		for (int interp = 0; interp < 2; interp++)
			for (int b = 0; b < 5; b++) {
				cb_render_params_default(&p);
				p.camera.width = 37;
				p.camera.height = 29;
				p.tf = &fx->tf;
				p.algo = algos[a];
				p.interp = interp ? CB_INTERP_LINEAR
						  : CB_INTERP_NEAREST;
				p.blend = blends[b];
				p.iso = 120.5;
				p.isa =
				    (a + b) % 2 ? CB_ISA_SCALAR : CB_ISA_AUTO;
				/* shading and the other order in turns */
				p.shading.on = (a + interp + b) % 2;
				if (b == 0 && a == 1)
					p.compositing = CB_BACK_TO_FRONT;
				if (b == 4 && a == 2)
					p.sample_distance = 2.5;
				char what[96];
				snprintf(what, sizeof what,
					 "algo %d interp %d blend %s isa %d", a,
					 interp, cb_blend_name(p.blend),
					 (int)p.isa);
				check_views(fx, &p, what);
			}
}

static void test_slab_volume(void **state)
{
	fixture *fx = *state;
	/* a quarter of the slices plus the halo, of the whole's bytes */
	const size_t whole = fx->whole->storage_bytes_;
	const cb_volume *s = fx->slab[0][4][1];
	assert_int_equal(s->slab, 1);
	const double held = (double)(s->slice_hi - s->slice_lo);
	assert_true(s->storage_bytes_ < whole * (held + 1.0) / (fx->nz + 2.0));
	/* the same voxels */
	for (int z = s->slice_lo; z < s->slice_hi; z++)
		for (int y = -1; y <= fx->ny; y++)
			assert_memory_equal(
			    s->origin + (ptrdiff_t)z * (ptrdiff_t)s->pitch_z +
				(ptrdiff_t)y * (ptrdiff_t)s->pitch_y - 1,
			    fx->whole->origin +
				(ptrdiff_t)z * (ptrdiff_t)s->pitch_z +
				(ptrdiff_t)y * (ptrdiff_t)s->pitch_y - 1,
			    (size_t)fx->nx + 2);
	/* a slab volume is not a whole one */
	cb_render_params p;
	cb_render_params_default(&p);
	p.camera.width = p.camera.height = 8;
	uint8_t rgb[8 * 8 * 3];
	float st[8 * 8 * 4];
	cb_error err;
	assert_int_equal(cb_render(s, &p, NULL, rgb, NULL, &err), CB_E_INVALID);
	/* slabs it does not hold, bad slabs */
	cb_slab bad = {
	    .z0 = 0, .z1 = 3, .direction = CB_SLAB_UP, .state_out = st};
	assert_int_equal(cb_render_slab(s, &p, NULL, &bad, NULL, &err),
			 CB_E_INVALID);
	cb_slab_bounds(fx->nz, 4, 1, &bad.z0, &bad.z1);
	assert_int_equal(cb_render_slab(s, &p, NULL, &bad, NULL, &err), CB_OK);
	bad.row0 = 5; /* rows outside the image */
	bad.rows = 4;
	assert_int_equal(cb_render_slab(s, &p, NULL, &bad, NULL, &err),
			 CB_E_INVALID);
	bad.rows = 0;
	assert_int_equal(cb_render_slab(s, &p, NULL, &bad, NULL, &err),
			 CB_E_INVALID);
	bad.row0 = 0;
	bad.direction = 3;
	assert_int_equal(cb_render_slab(s, &p, NULL, &bad, NULL, &err),
			 CB_E_INVALID);
	bad.direction = CB_SLAB_DOWN;
	bad.state_out = NULL;
	assert_int_equal(cb_render_slab(s, &p, NULL, &bad, NULL, &err),
			 CB_E_INVALID);
	bad.state_out = st;
	bad.z1 = fx->nz + 1;
	assert_int_equal(cb_render_slab(s, &p, NULL, &bad, NULL, &err),
			 CB_E_INVALID);
}

/* Each slab's histogram over its own slices (not the halo) adds up to the
 * whole volume's, as cuboidd --mpi combines them; slices a slab does not
 * hold are refused. */
static void test_slab_histograms(void **state)
{
	fixture *fx = *state;
	for (int count = 1; count <= MAX_SLABS; count++) {
		uint64_t sum[256] = {0}, h[256];
		for (int k = 0; k < count; k++) {
			int z0, z1;
			cb_slab_bounds(fx->nz, count, k, &z0, &z1);
			assert_int_equal(
			    cb_volume_histogram_slices(fx->slab[0][count][k],
						       z0, z1, h, NULL),
			    CB_OK);
			for (int v = 0; v < 256; v++)
				sum[v] += h[v];
		}
		assert_memory_equal(sum, fx->whole->histogram, sizeof sum);
	}
	cb_error err;
	uint64_t h[256];
	const cb_volume *s = fx->slab[0][4][1];
	assert_int_equal(cb_volume_histogram_slices(s, 0, 3, h, &err),
			 CB_E_INVALID);
	assert_int_equal(cb_volume_histogram_slices(fx->whole, 2, 1, h, &err),
			 CB_E_INVALID);
}

/* A raw file read as a slab: only its slices, the same bytes as the whole
 * file's. */
static void test_raw_slab_load(void **state)
{
	fixture *fx = *state;
	char dir[] = "/tmp/test_slab_XXXXXX";
	assert_non_null(mkdtemp(dir));
	char path[96];
	snprintf(path, sizeof path, "%s/v_%dx%dx%d_uint8.raw", dir, fx->nx,
		 fx->ny, fx->nz);
	FILE *f = fopen(path, "wb");
	assert_non_null(f);
	for (int z = 0; z < fx->nz; z++)
		for (int y = 0; y < fx->ny; y++)
			fwrite(fx->whole->origin +
				   (ptrdiff_t)y *
				       (ptrdiff_t)fx->whole->pitch_y +
				   (ptrdiff_t)z * (ptrdiff_t)fx->whole->pitch_z,
			       1, (size_t)fx->nx, f);
	fclose(f);
	cb_load_options o;
	cb_load_options_default(&o);
	o.slices_set = 1;
	o.slice_lo = 9;
	o.slice_hi = 17;
	cb_volume *v = NULL, *w = NULL;
	cb_error err;
	assert_int_equal(cb_volume_load(path, &o, &v, &err), CB_OK);
	o.slices_set = 0;
	assert_int_equal(cb_volume_load(path, &o, &w, &err), CB_OK);
	assert_int_equal(v->slab, 1);
	assert_int_equal(v->slice_lo, 9);
	assert_int_equal(v->slice_hi, 17);
	for (int z = 9; z < 17; z++)
		for (int y = -1; y <= fx->ny; y++)
			assert_memory_equal(
			    v->origin + (ptrdiff_t)z * (ptrdiff_t)v->pitch_z +
				(ptrdiff_t)y * (ptrdiff_t)v->pitch_y - 1,
			    w->origin + (ptrdiff_t)z * (ptrdiff_t)w->pitch_z +
				(ptrdiff_t)y * (ptrdiff_t)w->pitch_y - 1,
			    (size_t)fx->nx + 2);
	/* the first slices, with the border below */
	cb_volume_free(v);
	o.slices_set = 1;
	o.slice_lo = -5;
	o.slice_hi = 3;
	assert_int_equal(cb_volume_load(path, &o, &v, &err), CB_OK);
	assert_int_equal(v->slice_lo, -1);
	for (int y = -1; y <= fx->ny; y++)
		assert_memory_equal(
		    v->origin - (ptrdiff_t)v->pitch_z +
			(ptrdiff_t)y * (ptrdiff_t)v->pitch_y - 1,
		    w->origin - (ptrdiff_t)w->pitch_z +
			(ptrdiff_t)y * (ptrdiff_t)w->pitch_y - 1,
		    (size_t)fx->nx + 2);
	assert_true(cb_volume_resident_bytes(v) <
		    cb_volume_resident_bytes(w) / 3);
	cb_volume_free(v);
	cb_volume_free(w);
	remove(path);
	rmdir(dir);
}

int main(void)
{
	const struct CMUnitTest tests[] = {
	    cmocka_unit_test(test_slab_volume),
	    cmocka_unit_test(test_raw_slab_load),
	    cmocka_unit_test(test_slab_histograms),
	    cmocka_unit_test(test_slabs_exact),
	};
	return cmocka_run_group_tests(tests, setup, teardown);
}
