/*
 * test_render.c - the project's strongest test: pixel order, tiled pixel
 * order and cuboid order give bit-identical images over a sweep of
 * viewpoints, projections, sampling modes, cuboid sizes, tile sizes and
 * thread counts, on cubic, non-cubic and anisotropic volumes, with every
 * sample loop the CPU runs (scalar, AVX2, AVX-512) against the scalar
 * pixel-order image. What the images should be, rather than that they
 * agree, is tests/test_reference.c's: the independent double-precision
 * reference (tests/reference.h), which replaced the one here (that one
 * evaluated the TF with cb_tf_eval, the code under test, and allowed
 * differences of 12 levels).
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
#include "blobs.h"
#include "cuboid_pool.h"
#include "failing_alloc.h"

/* The shared test volume (tests/blobs.h). */
static cb_volume *make_volume(int nx, int ny, int nz, const double *spacing,
			      unsigned seed)
{
	cb_volume *v = test_blobs_volume(nx, ny, nz, spacing, seed);
	assert_non_null(v);
	return v;
}

typedef struct fixture {
	cb_volume *vol[3];
	cb_tf tf;
	cb_tf tf_opaque_zero; /* nothing transparent: value 0 shows too */
	cb_pool *pool;
	cb_isa isas[2]; /* the vector loops this CPU runs (none: auto) */
	int nisa;
} fixture;

static int setup(void **state)
{
	fixture *fx = calloc(1, sizeof *fx);
	static const double aniso[3] = {1.0, 1.5, 2.5};
	fx->vol[0] = make_volume(48, 48, 48, NULL, 1);
	fx->vol[1] = make_volume(71, 37, 29, NULL, 2);
	fx->vol[2] = make_volume(40, 33, 21, aniso, 3);
	cb_error err;
	assert_int_equal(cb_tf_parse("0:0,0,0,0;30:0.1,0.2,0.9,0;90:0.9,0.5,"
				     "0.1,0.15;200:1,1,0.8,0.4;255:1,1,1,0.9",
				     &fx->tf, &err),
			 CB_OK);
	assert_int_equal(cb_tf_parse("0:0.3,0.1,0,0.02;128:0.1,0.9,0.2,0.05;"
				     "255:1,1,1,0.6",
				     &fx->tf_opaque_zero, &err),
			 CB_OK);
	fx->pool = cb_pool_create(2);
	assert_non_null(fx->pool);
	if (cb_isa_available(CB_ISA_AVX2))
		fx->isas[fx->nisa++] = CB_ISA_AVX2;
	else
		print_message("[  SKIPPED ] AVX2 loop: this CPU has no AVX2; "
			      "the sweep checks the scalar loop only\n");
	if (cb_isa_available(CB_ISA_AVX512))
		fx->isas[fx->nisa++] = CB_ISA_AVX512;
	else
		print_message("[  SKIPPED ] AVX-512 loop: this CPU has no "
			      "AVX-512F/BW/DQ/VL; the sweep does not check "
			      "it\n");
	if (!fx->nisa)
		fx->isas[fx->nisa++] = CB_ISA_AUTO;
	*state = fx;
	return 0;
}

static int teardown(void **state)
{
	fixture *fx = *state;
	for (int i = 0; i < 3; i++)
		cb_volume_free(fx->vol[i]);
	cb_pool_destroy(fx->pool);
	free(fx);
	return 0;
}

/* A parallel-for that runs tasks serially in reverse order: the image must
 * not depend on the order in which tiles run. */
static void reverse_run(void *self, int n, cb_task_fn fn, void *ctx)
{
	(void)self;
	for (int i = n - 1; i >= 0; i--)
		fn(ctx, i);
}

typedef struct view {
	double az, el, dist;
} view;

/* >= 100 viewpoints: 6 axis, 12 edge and 8 corner diagonals, poles and
 * beyond, azimuths outside 0..360, eyes inside the volume, random ones. */
static int make_views(view *out, int max)
{
	int n = 0;
	static const double axis[6][2] = {{0, 0},   {90, 0}, {180, 0},
					  {270, 0}, {0, 90}, {0, -90}};
	for (int i = 0; i < 6; i++)
		out[n++] = (view){axis[i][0], axis[i][1], 0};
	for (int i = 0; i < 4; i++) /* horizontal edge diagonals */
		out[n++] = (view){45 + 90 * i, 0, 0};
	for (int i = 0; i < 4; i++) { /* vertical edge diagonals */
		out[n++] = (view){90 * i, 45, 0};
		out[n++] = (view){90 * i, -45, 0};
	}
	const double corner_el = atan(1 / sqrt(2.0)) * 180 / M_PI;
	for (int i = 0; i < 4; i++) {
		out[n++] = (view){45 + 90 * i, corner_el, 0};
		out[n++] = (view){45 + 90 * i, -corner_el, 0};
	}
	out[n++] = (view){30, 120, 0};
	out[n++] = (view){-30, -135, 0};
	out[n++] = (view){725, 20, 0};
	out[n++] = (view){-400, 10, 1.5};
	out[n++] = (view){10, 89.9, 0};
	/* Eye inside the volume (bounding sphere radii < 1). */
	static const double inside[][3] = {
	    {0, 0, 0.3},      {33, 12, 0.5},  {90, 0, 0.2},   {200, -30, 0.6},
	    {45, 35.26, 0.4}, {0, 0, 0.01},   {123, 77, 0.7}, {300, -5, 0.9},
	    {0, 90, 0.35},    {17, -89, 0.25}};
	for (size_t i = 0; i < sizeof inside / sizeof inside[0]; i++)
		out[n++] = (view){inside[i][0], inside[i][1], inside[i][2]};
	unsigned s = 12345;
	while (n < max) {
		s = s * 1103515245u + 12345u;
		double az = (s >> 8) % 36000 / 100.0;
		s = s * 1103515245u + 12345u;
		double el = (double)((s >> 8) % 18000) / 100.0 - 90.0;
		s = s * 1103515245u + 12345u;
		double dist =
		    (s >> 8) % 4 == 0 ? 0.3 + (s >> 12) % 60 / 100.0 : 0;
		out[n++] = (view){az, el, dist};
	}
	return n;
}

static uint8_t *render(const cb_volume *v, const cb_render_params *p,
		       const cb_parallel_for *pf, cb_render_stats *st)
{
	size_t bytes = (size_t)p->camera.width * p->camera.height * 3;
	uint8_t *rgb = malloc(bytes);
	memset(rgb, 0xAB, bytes);
	cb_error err = {0};
	int rc = cb_render(v, p, pf, rgb, st, &err);
	if (rc)
		fail_msg("cb_render: %s", err.message);
	return rgb;
}

static int count_nonblack(const uint8_t *rgb, size_t pixels)
{
	int n = 0;
	for (size_t i = 0; i < pixels; i++)
		n += rgb[3 * i] | rgb[3 * i + 1] | rgb[3 * i + 2] ? 1 : 0;
	return n;
}

/* One cuboid-order image of the sweep (k: which of three, 2 = the scalar
 * loop) against the scalar pixel-order reference. */
static void check_cuboid(const cb_volume *v, cb_render_params *p,
			 const view *vw, int variant, int k, const uint8_t *ref,
			 const cb_render_stats *ref_st,
			 const cb_render_stats *scalar_skip_st,
			 const char *name)
{
	static const int cuboids[][3] = {{0, 0, 0}, {16, 4, 4},	 {7, 5, 3},
					 {1, 1, 1}, {64, 16, 2}, {5, 9, 13}};
	const int *c = cuboids[(variant + k * 3) % 6];
	memcpy(p->cuboid, c, sizeof p->cuboid);
	/* all-zero sizes: the view-dependent shape, with the default budget,
	 * a small one, or the paper's fixed shape (budget 0) */
	p->cuboid_budget = variant % 3 == 0   ? 0
			   : variant % 3 == 1 ? 1000
					      : CB_DEFAULT_CUBOID_BUDGET;
	p->task_tile = k ? 16 : 64;
	const cb_isa isa = p->isa;
	if (k == 2) {
		p->isa = CB_ISA_SCALAR;
		name = "scalar";
	}
	p->skip = k != 1;
	/* AVX-512 visits with voxel offsets from each cuboid's corner (what
	 * volumes of 2 GiB or more get), with windows so narrow that lanes
	 * leave them and wait */
	p->offset_window = p->isa == CB_ISA_AVX512 && k < 2 && variant % 3 == 2
			       ? 1 + (variant / 3) % 6
			       : 0;
	cb_parallel_for rev = {reverse_run, NULL};
	cb_render_stats st;
	uint8_t *img = render(v, p, k ? &rev : NULL, &st);
	if (memcmp(ref, img, (size_t)p->camera.width * p->camera.height * 3))
		fail_msg("%s cuboid %dx%dx%d != pixel at az %g el %g dist %g "
			 "interp %d blend %s variant %d",
			 name, c[0], c[1], c[2], vw->az, vw->el, vw->dist,
			 (int)p->interp, cb_blend_name(p->blend), variant);
	if (p->isa != CB_ISA_AUTO)
		assert_int_equal(st.isa, p->isa);
	assert_int_equal(st.samples, ref_st->samples);
	assert_int_equal(st.rays, ref_st->rays);
	/* Skipping (include/cuboid.h, cb_render_stats): on exactly when
	 * asked for, then never more samples jumped than there are; off,
	 * none. How many depends on the loop (a vector loop walks some past
	 * termination with its lanes and composites some identity samples
	 * the scalar loop jumps) and on the traversal's vector path (cuboid
	 * order never visits empty cuboids), but the scalar loop skips
	 * every sample that lies in an empty block, before termination: a
	 * function of the ray alone, so its cuboid-order count is its
	 * pixel-order count. */
	assert_int_equal(st.skipping, p->skip);
	if (p->skip) {
		assert_true(st.samples_skipped <= st.samples);
	} else {
		assert_int_equal(st.samples_skipped, 0);
	}
	if (p->isa == CB_ISA_SCALAR && scalar_skip_st &&
	    st.samples_skipped != scalar_skip_st->samples_skipped)
		fail_msg("scalar cuboid %dx%dx%d skipped %lld samples, scalar "
			 "pixel order %lld, at az %g el %g dist %g interp %d",
			 c[0], c[1], c[2], st.samples_skipped,
			 scalar_skip_st->samples_skipped, vw->az, vw->el,
			 vw->dist, (int)p->interp);
	if (st.late_rays != 0)
		fail_msg("%s cuboid %dx%dx%d left %lld rays to the final sweep "
			 "at az %g el %g dist %g",
			 name, c[0], c[1], c[2], st.late_rays, vw->az, vw->el,
			 vw->dist);
	free(img);
	p->isa = isa;
	p->offset_window = 0;
}

/* Renders one viewpoint with every traversal and compares bytes. */
static void check_view(const fixture *fx, const cb_volume *v, const view *vw,
		       int variant, long *nonblack, long long *skipped)
{
	cb_render_params p;
	cb_render_params_default(&p);
	p.tf = variant % 4 == 2 ? &fx->tf_opaque_zero : &fx->tf;
	p.camera.azimuth_deg = vw->az;
	p.camera.elevation_deg = vw->el;
	p.camera.distance = vw->dist;
	p.camera.orthographic = variant % 3 == 1;
	p.camera.width = variant % 2 ? 37 : 48;
	p.camera.height = variant % 2 ? 29 : 40;
	p.camera.fov_deg = variant % 5 == 4 ? 60 : 30;
	/* Both compositing orders; front to back with early termination at
	 * several opacities (1 = never). */
	static const double terminations[] = {0.99, 1.0, 0.5, 0.9};
	p.compositing = (variant / 3) % 2 ? CB_BACK_TO_FRONT : CB_FRONT_TO_BACK;
	p.termination = terminations[(variant / 2) % 4];
	/* Every blend mode, composite in three views of seven (7 is prime to
	 * the other periods, so each mode meets each of their values). */
	static const cb_blend blends[7] = {CB_BLEND_COMPOSITE, CB_BLEND_MIP,
					   CB_BLEND_COMPOSITE, CB_BLEND_MINIP,
					   CB_BLEND_COMPOSITE, CB_BLEND_AVERAGE,
					   CB_BLEND_ISO};
	p.blend = blends[variant % 7];
	p.iso = variant % 2 ? 90 : 150.25;
	/* A window/level in two views of eleven, one narrow (points merge)
	 * and one wider than the values (11 is prime to the other periods):
	 * it changes the TF, so every traversal must still agree. */
	if (variant % 11 == 4) {
		p.wl_level = 120.5;
		p.wl_width = 3;
	} else if (variant % 11 == 9) {
		p.wl_level = 80;
		p.wl_width = 400;
	}
	/* Shading in one view of four (composite frames only are lit); a
	 * light off the view and a high power in every other one. */
	p.shading.on = variant % 4 == 1;
	if (variant % 8 == 5) {
		p.shading.light_az = -35;
		p.shading.light_el = 50;
		p.shading.shininess = 77;
		p.shading.specular = 0.7;
	}
	/* Gradient opacity in two views of thirteen (prime to the other
	 * periods: it meets shading on and off), a ramp the test volumes'
	 * gradients cross. */
	if (variant % 13 == 2 || variant % 13 == 9) {
		p.grad_opacity_lo = variant % 2 ? 0 : 3;
		p.grad_opacity_hi = variant % 2 ? 9 : 40;
	}
	/* A crop in one view of five (a box that cuts every axis, one past
	 * the volume on x, one of a single slab of voxels), clip planes in
	 * one of three (1 to 3 of them, oblique, through the volume). */
	const int *d = v->dims;
	if (variant % 5 == 3) {
		const int slab = variant % 2;
		const int crop[6] = {d[0] / 4,
				     slab ? d[0] / 4 + 1 : d[0] + 9,
				     d[1] / 5,
				     d[1] - d[1] / 3,
				     slab ? 0 : d[2] / 3,
				     d[2]};
		memcpy(p.crop, crop, sizeof crop);
	}
	if (variant % 3 == 2) {
		const double planes[3][4] = {
		    {1, 0.5, -0.25, -0.45 * d[0]},
		    {-0.3, 1, 0.2, -0.2 * d[1]},
		    {0, -0.7, -1, 0.8 * (d[1] + d[2])}};
		p.clip.count = 1 + (variant / 3) % 3;
		memcpy(p.clip.plane, planes, sizeof planes);
	}
	for (int interp = 0; interp < 2; interp++) {
		p.interp = (cb_interp)interp;
		p.algo = CB_ALGO_PIXEL;
		/* The reference: the paper's scalar loop, one ray at a time,
		 * no empty-space skipping. */
		p.isa = CB_ISA_SCALAR;
		p.skip = 0;
		cb_render_stats ref_st;
		uint8_t *ref = render(v, &p, NULL, &ref_st);
		*nonblack += count_nonblack(ref, (size_t)p.camera.width *
						     p.camera.height);
		const size_t bytes =
		    (size_t)p.camera.width * p.camera.height * 3;
		/* The scalar loop's jumps over empty space, every other
		 * viewpoint (the scalar loop is the slowest). */
		cb_render_stats sst;
		const cb_render_stats *scalar_skip_st = NULL;
		if (variant % 2 == 0) {
			p.skip = 1;
			uint8_t *img = render(v, &p, NULL, &sst);
			scalar_skip_st = &sst;
			if (memcmp(ref, img, bytes) != 0)
				fail_msg("scalar pixel with skipping != "
					 "without at az %g el %g dist %g "
					 "interp %d variant %d",
					 vw->az, vw->el, vw->dist, interp,
					 variant);
			assert_int_equal(sst.samples, ref_st.samples);
			*skipped += sst.samples_skipped;
			free(img);
			p.skip = 0;
		}
		/* Every other image, with each vector loop the CPU runs:
		 * skipping on except in one cuboid-order image; one scalar
		 * cuboid-order image per viewpoint. */
		cb_render_stats skip_st;
		for (int li = 0; li < fx->nisa; li++) {
			const cb_isa isa = fx->isas[li];
			const char *name = cb_isa_name(isa);
			p.isa = isa;
			p.algo = CB_ALGO_PIXEL;
			p.skip = 1;
			uint8_t *img = render(v, &p, NULL, &skip_st);
			if (memcmp(ref, img, bytes) != 0)
				fail_msg("%s pixel with skipping != scalar "
					 "pixel without at az %g el %g dist %g "
					 "interp %d variant %d",
					 name, vw->az, vw->el, vw->dist, interp,
					 variant);
			if (isa != CB_ISA_AUTO)
				assert_int_equal(skip_st.isa, isa);
			free(img);
			assert_int_equal(skip_st.samples, ref_st.samples);
			assert_true(skip_st.samples_skipped <= skip_st.samples);
			if (li == 0)
				*skipped += skip_st.samples_skipped;

			cb_render_stats st;
			p.algo = CB_ALGO_TILED;
			p.tile = variant % 4 == 3 ? 5 : 8;
			img = render(v, &p, NULL, &st);
			if (memcmp(ref, img, bytes) != 0)
				fail_msg("%s tiled != pixel at az %g el %g "
					 "dist %g interp %d variant %d",
					 name, vw->az, vw->el, vw->dist, interp,
					 variant);
			assert_int_equal(st.samples, skip_st.samples);
			free(img);

			p.algo = CB_ALGO_CUBOID;
			for (int k = 0; k < 3; k++) {
				if (k == 2 && li > 0)
					break; /* the scalar image, once */
				check_cuboid(v, &p, vw, variant, k, ref,
					     &ref_st, scalar_skip_st, name);
			}
		}
		memset(p.cuboid, 0, sizeof p.cuboid);
		p.task_tile = 64;
		p.isa = CB_ISA_AUTO;
		free(ref);
	}
}

static void sweep_volume(void **state, int which)
{
	fixture *fx = *state;
	view views[110];
	int n = make_views(views, 110);
	assert_true(n >= 100);
	long nonblack = 0;
	long long skipped = 0;
	for (int i = 0; i < n; i++)
		check_view(fx, fx->vol[which], &views[i], i, &nonblack,
			   &skipped);
	/* The sweep must have looked at something, and skipping must have
	 * skipped samples (the volumes are empty outside a sphere). */
	assert_true(nonblack > 100L * n);
	assert_true(skipped > 0);
}

static void test_bit_exact_cubic(void **state)
{
	sweep_volume(state, 0);
}

static void test_bit_exact_noncubic(void **state)
{
	sweep_volume(state, 1);
}

static void test_bit_exact_anisotropic(void **state)
{
	sweep_volume(state, 2);
}

/* Same image for 1, 2 and 3 threads and for any task tile size. */
static void test_thread_count_independence(void **state)
{
	fixture *fx = *state;
	cb_pool *pools[3] = {cb_pool_create(0), fx->pool, cb_pool_create(3)};
	cb_render_params p;
	cb_render_params_default(&p);
	p.tf = &fx->tf;
	p.camera.width = 80;
	p.camera.height = 60;
	const double views[][3] = {{30, 20, 0}, {200, -40, 0}, {77, 5, 0.4}};
	for (int algo = 0; algo < 3; algo++)
		for (int vi = 0; vi < 3; vi++) {
			p.algo = (cb_algo)algo;
			p.camera.azimuth_deg = views[vi][0];
			p.camera.elevation_deg = views[vi][1];
			p.camera.distance = views[vi][2];
			p.task_tile = 64;
			uint8_t *ref = render(fx->vol[1], &p, NULL, NULL);
			for (int t = 0; t < 3; t++) {
				cb_parallel_for pf = {cb_pool_parallel_for,
						      pools[t]};
				p.task_tile = 8 + 13 * t;
				uint8_t *img =
				    render(fx->vol[1], &p, &pf, NULL);
				assert_memory_equal(ref, img, 80 * 60 * 3);
				free(img);
			}
			free(ref);
		}
	cb_pool_destroy(pools[0]);
	cb_pool_destroy(pools[2]);
}

/* The sample loop: each explicit one runs (stats name it) and gives the
 * scalar image; one the CPU lacks is refused naming isa; auto is a vector
 * loop where the CPU has one. */
static void test_isa_selection(void **state)
{
	fixture *fx = *state;
	for (int i = 0; i < 4; i++) {
		cb_isa back;
		assert_int_equal(cb_isa_parse(cb_isa_name((cb_isa)i), &back),
				 CB_OK);
		assert_int_equal(back, (cb_isa)i);
	}
	cb_isa none;
	assert_int_equal(cb_isa_parse("sse2", &none), CB_E_INVALID);
	assert_int_equal(cb_isa_parse(NULL, &none), CB_E_INVALID);
	assert_true(cb_isa_available(CB_ISA_AUTO));
	assert_true(cb_isa_available(CB_ISA_SCALAR));

	cb_render_params p;
	cb_render_params_default(&p);
	p.tf = &fx->tf;
	p.camera.width = 61;
	p.camera.height = 43;
	p.camera.azimuth_deg = 31;
	p.camera.elevation_deg = -23;
	const size_t bytes = 61 * 43 * 3;
	cb_render_stats st;
	p.isa = CB_ISA_SCALAR;
	uint8_t *ref = render(fx->vol[1], &p, NULL, &st);
	assert_int_equal(st.isa, CB_ISA_SCALAR);
	static const cb_isa vec[] = {CB_ISA_AVX2, CB_ISA_AVX512};
	int vectors = 0;
	for (int i = 0; i < 2; i++) {
		p.isa = vec[i];
		if (!cb_isa_available(vec[i])) {
			print_message("[  SKIPPED ] %s: not on this CPU (only "
				      "its refusal is tested)\n",
				      cb_isa_name(vec[i]));
			cb_error err = {0};
			uint8_t *img = malloc(bytes);
			assert_int_equal(
			    cb_render(fx->vol[1], &p, NULL, img, NULL, &err),
			    CB_E_INVALID);
			assert_non_null(strstr(err.message, "isa"));
			free(img);
			continue;
		}
		vectors++;
		for (int algo = 0; algo < 3; algo++) {
			p.algo = (cb_algo)algo;
			uint8_t *img = render(fx->vol[1], &p, NULL, &st);
			assert_int_equal(st.isa, vec[i]);
			assert_memory_equal(ref, img, bytes);
			free(img);
		}
	}
	p.isa = CB_ISA_AUTO;
	uint8_t *img = render(fx->vol[1], &p, NULL, &st);
	assert_memory_equal(ref, img, bytes);
	assert_int_not_equal(st.isa, CB_ISA_AUTO);
	if (vectors)
		assert_int_not_equal(st.isa, CB_ISA_SCALAR);
	free(img);
	free(ref);
}

/* Front to back without termination composites the same samples as back
 * to front (rounding apart); termination changes the image, more so the
 * lower its threshold. */
static void test_compositing_orders(void **state)
{
	fixture *fx = *state;
	cb_render_params p;
	cb_render_params_default(&p);
	p.tf = &fx->tf_opaque_zero;
	p.camera.width = 64;
	p.camera.height = 64;
	p.camera.azimuth_deg = 37;
	p.camera.elevation_deg = 21;
	p.compositing = CB_BACK_TO_FRONT;
	uint8_t *btf = render(fx->vol[0], &p, NULL, NULL);
	p.compositing = CB_FRONT_TO_BACK;
	p.termination = 1.0;
	uint8_t *ftb = render(fx->vol[0], &p, NULL, NULL);
	p.termination = 0.9;
	uint8_t *t90 = render(fx->vol[0], &p, NULL, NULL);
	p.termination = 0.3;
	uint8_t *t30 = render(fx->vol[0], &p, NULL, NULL);
	int worst = 0;
	long d90 = 0, d30 = 0;
	for (int i = 0; i < 64 * 64 * 3; i++) {
		int d = abs((int)btf[i] - (int)ftb[i]);
		worst = d > worst ? d : worst;
		d90 += abs((int)t90[i] - (int)ftb[i]);
		d30 += abs((int)t30[i] - (int)ftb[i]);
	}
	assert_true(worst <= 1);
	assert_true(d90 > 0);
	assert_true(d30 > d90);
	free(btf);
	free(ftb);
	free(t90);
	free(t30);
}

/* Orientation: az 90 sees the +x side, az 270 the -x side, el 90 the top. */
static void test_camera_orientation(void **state)
{
	(void)state;
	int dims[3] = {32, 32, 32};
	cb_volume *v;
	cb_error err;
	assert_int_equal(cb_volume_create(&v, dims, NULL, 0, NULL, &err), 0);
	for (int z = 0; z < 32; z++)
		for (int y = 0; y < 32; y++)
			for (int x = 0; x < 32; x++) {
				uint8_t val = 10;
				if (x >= 28)
					val = 100; /* +x slab: red */
				else if (x < 4)
					val = 150; /* -x slab: green */
				else if (z >= 28)
					val = 200; /* top: blue */
				cb_volume_row(v, y, z)[x] = val;
			}
	assert_int_equal(cb_volume_finish(v, &err), 0);
	cb_tf tf;
	assert_int_equal(cb_tf_parse("0:0,0,0,0;20:0,0,0,0;99:0,0,0,0;100:1,0,"
				     "0,1;101:0,0,0,0;149:0,0,0,0;150:0,1,0,1;"
				     "151:0,0,0,0;199:0,0,0,0;200:0,0,1,1;"
				     "255:0,0,1,1",
				     &tf, &err),
			 0);
	cb_render_params p;
	cb_render_params_default(&p);
	p.tf = &tf;
	p.camera.width = p.camera.height = 16;
	p.camera.orthographic = 1;
	const struct {
		double az, el;
		int channel;
	} cases[] = {{90, 0, 0}, {270, 0, 1}, {-90, 0, 1}, {0, 90, 2}};
	for (size_t i = 0; i < 4; i++) {
		p.camera.azimuth_deg = cases[i].az;
		p.camera.elevation_deg = cases[i].el;
		uint8_t *img = render(v, &p, NULL, NULL);
		const uint8_t *centre = img + (8 * 16 + 8) * 3;
		for (int ch = 0; ch < 3; ch++)
			if (ch == cases[i].channel)
				assert_true(centre[ch] > 200);
			else
				assert_true(centre[ch] < 30);
		free(img);
	}
	/* Fit: the bounding sphere fills the shorter side, so the cube seen
	 * face-on in orthographic spans 1/sqrt(3) of it. */
	p.camera.azimuth_deg = 90;
	p.camera.elevation_deg = 0;
	p.camera.width = 300;
	p.camera.height = 200;
	uint8_t *img = render(v, &p, NULL, NULL);
	int lit = 0;
	for (int x = 0; x < 300; x++)
		lit += img[(100 * 300 + x) * 3] > 100;
	assert_in_range(lit, (int)(200 / sqrt(3.0)) - 2,
			(int)(200 / sqrt(3.0)) + 2);
	free(img);
	cb_volume_free(v);
}

static void test_params_rejected(void **state)
{
	fixture *fx = *state;
	cb_render_params p;
	cb_error err;
	uint8_t px[3];
#define REJECT(field_assign, word)                                             \
	do {                                                                   \
		cb_render_params_default(&p);                                  \
		p.camera.width = p.camera.height = 1;                          \
		field_assign;                                                  \
		memset(&err, 0, sizeof err);                                   \
		assert_int_not_equal(                                          \
		    cb_render(fx->vol[0], &p, NULL, px, NULL, &err), CB_OK);   \
		if (!strstr(err.message, word))                                \
			fail_msg("error '%s' does not name '%s'", err.message, \
				 word);                                        \
	} while (0)
	REJECT(p.camera.azimuth_deg = NAN, "az");
	REJECT(p.camera.elevation_deg = INFINITY, "el");
	REJECT(p.camera.distance = -1, "dist");
	REJECT(p.camera.fov_deg = 0, "fov");
	REJECT(p.camera.fov_deg = 200, "fov");
	REJECT(p.camera.width = 0, "w");
	REJECT(p.camera.height = 100000, "h");
	REJECT(p.sample_distance = 0, "step");
	REJECT(p.sample_distance = NAN, "step");
	REJECT(p.cuboid[1] = -3, "cuboid");
	REJECT(p.tile = 0, "tile");
	REJECT(p.algo = (cb_algo)7, "algo");
	REJECT(p.interp = (cb_interp)9, "interp");
	REJECT(p.isa = (cb_isa)9, "isa");
	/* frame scratch bounded before anything is allocated (review of
	 * this stop: task_tile=1 over HTTP; issue 16: a wrapped cuboid
	 * count) */
	REJECT((p.camera.width = p.camera.height = 512, p.task_tile = 1),
	       "task_tile");
#undef REJECT
	{
		/* 256 x 128 x 129 voxels: more than 2^22 cuboids of 1^3, and
		 * about as many with a budget of 1 voxel's worth each */
		cb_volume *big = NULL;
		const int dims[3] = {256, 128, 129};
		assert_int_equal(
		    cb_volume_create(&big, dims, NULL, 0, NULL, &err), CB_OK);
		assert_int_equal(cb_volume_finish(big, &err), CB_OK);
		cb_render_params_default(&p);
		p.camera.width = p.camera.height = 8;
		p.cuboid[0] = p.cuboid[1] = p.cuboid[2] = 1;
		memset(&err, 0, sizeof err);
		uint8_t img[8 * 8 * 3];
		assert_int_equal(cb_render(big, &p, NULL, img, NULL, &err),
				 CB_E_TOO_LARGE);
		assert_non_null(strstr(err.message, "cuboid"));
		p.cuboid[2] = 2; /* half as many: accepted */
		assert_int_equal(cb_render(big, &p, NULL, img, NULL, &err),
				 CB_OK);
		cb_volume_free(big);
	}
	cb_render_params_default(&p);
	assert_int_equal(cb_render(fx->vol[0], &p, NULL, NULL, NULL, &err),
			 CB_E_INVALID);
}

/* Every allocation of a frame can fail; each failure is a clean error. */
static void test_render_allocation_failure(void **state)
{
	fixture *fx = *state;
	for (int algo = 0; algo < 3; algo++) {
		cb_render_params p;
		cb_render_params_default(&p);
		p.tf = &fx->tf;
		p.algo = (cb_algo)algo;
		p.camera.width = 70;
		p.camera.height = 50;
		p.task_tile = 32;
		uint8_t rgb[70 * 50 * 3];
		failing_allocator fa;
		failing_allocator_init(&fa, -1);
		p.alloc = &fa.base;
		assert_int_equal(
		    cb_render(fx->vol[0], &p, NULL, rgb, NULL, NULL), CB_OK);
		const long total = fa.count;
		assert_true(total >= 2);
		for (long k = 0; k < total; k++) {
			failing_allocator_init(&fa, k);
			cb_error err = {0};
			int rc =
			    cb_render(fx->vol[0], &p, NULL, rgb, NULL, &err);
			assert_int_equal(rc, CB_E_NOMEM);
			assert_non_null(strstr(err.message, "memory"));
			assert_int_equal(fa.live, 0);
		}
	}
}

/* skip = auto decides per frame: on where the transfer function leaves
 * enough bricks empty, off where it leaves none; 1 and 0 force it. The
 * image is the same every way. */
static void test_skip_auto(void **state)
{
	fixture *fx = *state;
	cb_render_params p;
	cb_render_params_default(&p);
	assert_int_equal(p.skip, CB_SKIP_AUTO);
	p.camera.width = 48;
	p.camera.height = 40;
	p.camera.azimuth_deg = 30;
	p.camera.elevation_deg = 20;
	/* the share of empty bricks decides, whatever the sampling */
	const cb_interp L = CB_INTERP_LINEAR, N = CB_INTERP_NEAREST;
	struct {
		const cb_tf *tf;
		cb_interp interp;
		int skip, skipping;
	} cases[] = {{&fx->tf, L, CB_SKIP_AUTO, 1},
		     {&fx->tf_opaque_zero, L, CB_SKIP_AUTO, 0},
		     {&fx->tf, L, 0, 0},
		     {&fx->tf_opaque_zero, L, 1, 1},
		     {&fx->tf, L, 1, 1},
		     {&fx->tf, N, CB_SKIP_AUTO, 1},
		     {&fx->tf_opaque_zero, N, CB_SKIP_AUTO, 0},
		     {&fx->tf, N, 1, 1}};
	uint8_t *ref[4] = {NULL, NULL, NULL, NULL};
	for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
		p.tf = cases[i].tf;
		p.interp = cases[i].interp;
		p.skip = cases[i].skip;
		cb_render_stats st;
		uint8_t *img = render(fx->vol[0], &p, NULL, &st);
		assert_int_equal(st.skipping, cases[i].skipping);
		/* the sphere's outside is empty with tf, nothing with the
		 * other; skipping jumps over samples only where it is on */
		if (st.skipping && p.tf == &fx->tf)
			assert_true(st.samples_skipped > st.samples / 10);
		else
			assert_int_equal(st.samples_skipped, 0);
		const int which = (p.tf == &fx->tf) + 2 * (p.interp == N);
		if (!ref[which])
			ref[which] = img;
		else {
			assert_memory_equal(ref[which], img,
					    (size_t)48 * 40 * 3);
			free(img);
		}
	}
	for (int i = 0; i < 4; i++)
		free(ref[i]);
}

/* An allocator whose memory starts as junk (0xA5 bytes), counting live
 * blocks: uninitialised state then shows as wrong indices at once. */
typedef struct junk_alloc {
	cb_allocator base;
	long live;
} junk_alloc;

static void *junk_malloc(void *ctx, size_t size, size_t align)
{
	junk_alloc *ja = ctx;
	size_t rounded = (size + align - 1) / align * align;
	void *p = aligned_alloc(align, rounded ? rounded : align);
	if (p) {
		memset(p, 0xA5, rounded);
		ja->live++;
	}
	return p;
}

static void junk_free(void *ctx, void *ptr)
{
	junk_alloc *ja = ctx;
	if (ptr)
		ja->live--;
	free(ptr);
}

/* A parallel-for that cancels: runs only the tasks i with i % 2 == keep
 * (keep = 2: none), as the server does for a frame past its deadline. */
static void skipping_run(void *self, int n, cb_task_fn fn, void *ctx)
{
	const int keep = *(const int *)self;
	for (int i = 0; i < n; i++)
		if (i % 2 == keep)
			fn(ctx, i);
}

/* Finding F11: a frame whose tasks are skipped must still return safely
 * (cuboid order's binning read projection boxes that no task wrote). */
static void test_skipped_tasks(void **state)
{
	fixture *fx = *state;
	static const double views[][2] = {{30, 20}, {0, 90}, {135, -35}};
	for (int keep = 0; keep <= 2; keep++)
		for (int algo = 0; algo < 3; algo++)
			for (size_t v = 0; v < sizeof views / sizeof views[0];
			     v++) {
				cb_render_params p;
				cb_render_params_default(&p);
				p.tf = &fx->tf;
				p.algo = (cb_algo)algo;
				p.camera.azimuth_deg = views[v][0];
				p.camera.elevation_deg = views[v][1];
				p.camera.width = 96;
				p.camera.height = 80;
				p.task_tile = 32;
				junk_alloc ja = {{junk_malloc, junk_free, NULL},
						 0};
				ja.base.ctx = &ja;
				p.alloc = &ja.base;
				/* skipping too, with its pyramid built over
				 * the cancelling parallel-for, in the scalar
				 * loop (which shifts by the pyramid's bytes)
				 * and the vector one */
				p.skip = (int)(v & 1) || keep == 2;
				p.interp = keep == 2 ? CB_INTERP_LINEAR
						     : CB_INTERP_NEAREST;
				p.isa = v == 2 ? CB_ISA_SCALAR : CB_ISA_AUTO;
				int k = keep;
				cb_parallel_for pf = {skipping_run, &k};
				uint8_t rgb[96 * 80 * 3];
				assert_int_equal(cb_render(fx->vol[0], &p, &pf,
							   rgb, NULL, NULL),
						 CB_OK);
				assert_int_equal(ja.live, 0);
			}
}

/* Ray state is per tile, not per frame: the bytes a frame allocates do
 * not grow with the image (beyond the tile bins). */
/*
 * A degenerate exit estimate (review of a00d0dd..): at an elevation of
 * 1e-40 degrees the rays' z step is denormal, its approximate reciprocal
 * infinite, and a ray on a box's z plane has distance 0 to it: 0 * inf
 * is NaN. The estimate must still step, or the visit never ends (a hung
 * frame). The middle row of an odd height (row 16 of 33, the top row of
 * its packet) is where the rays sit on the plane z = 24 of 1-slice
 * cuboids. alarm() turns a hang into a failure.
 */
static void test_degenerate_exit_estimate(void **state)
{
	fixture *fx = *state;
	cb_render_params p;
	cb_render_params_default(&p);
	p.tf = &fx->tf_opaque_zero;
	p.camera.elevation_deg = 1e-40;
	p.camera.orthographic = 1;
	p.camera.width = 40;
	p.camera.height = 33;
	p.algo = CB_ALGO_PIXEL;
	p.isa = CB_ISA_SCALAR;
	uint8_t *ref = render(fx->vol[0], &p, NULL, NULL);
	alarm(60);
	p.algo = CB_ALGO_CUBOID;
	p.cuboid[0] = p.cuboid[1] = 64;
	p.cuboid[2] = 1;
	for (int i = 0; i < fx->nisa; i++) {
		p.isa = fx->isas[i];
		cb_render_stats st;
		uint8_t *img = render(fx->vol[0], &p, NULL, &st);
		assert_memory_equal(ref, img, 40 * 33 * 3);
		assert_int_equal(st.late_rays, 0);
		free(img);
	}
	alarm(0);
	free(ref);
}

static void test_stats_and_state_size(void **state)
{
	fixture *fx = *state;
	cb_render_params p;
	cb_render_params_default(&p);
	p.tf = &fx->tf;
	p.camera.width = 64;
	p.camera.height = 64;
	p.skip = 0;
	p.cuboid_budget = 1000; /* cuboids small enough to be empty */
	cb_render_stats st;
	uint8_t *img = render(fx->vol[0], &p, NULL, &st);
	assert_true(st.rays > 64 * 64 / 3);
	assert_true(st.samples > st.rays * 10);
	assert_true(st.cuboids > 0);
	assert_true(st.ray_resumes >= st.rays);
	assert_int_equal(st.late_rays, 0);
	free(img);
	/* Skipping: empty cuboids are not visited, and the rays that cross
	 * only empty space are never resumed, yet none is left over. */
	p.skip = 1;
	cb_render_stats sk;
	img = render(fx->vol[0], &p, NULL, &sk);
	assert_int_equal(sk.rays, st.rays);
	assert_true(sk.cuboids < st.cuboids);
	assert_true(sk.ray_resumes < st.ray_resumes);
	assert_int_equal(sk.late_rays, 0);
	free(img);
}

/* MIP and MinIP skip the bricks whose values all lie in the black run at
 * the end the mode moves away from: a brick whose largest (smallest)
 * value is the first one past the run must still be sampled. A cube of
 * value V in an empty volume, a TF black up to V - 1 and white from V:
 * MIP shows white with skipping as without; MinIP of the inverse too. */
static void test_blend_skip_edge(void **state)
{
	(void)state;
	for (int minip = 0; minip < 2; minip++) {
		const int dims[3] = {24, 24, 24};
		cb_volume *v = NULL;
		cb_error err;
		assert_int_equal(
		    cb_volume_create(&v, dims, NULL, 0, NULL, &err), CB_OK);
		for (int z = 0; z < dims[2]; z++)
			for (int y = 0; y < dims[1]; y++) {
				uint8_t *row = cb_volume_row(v, y, z);
				for (int x = 0; x < dims[0]; x++) {
					const int in = x >= 4 && x < 20 &&
						       y >= 4 && y < 20 &&
						       z >= 4 && z < 20;
					row[x] =
					    (uint8_t)(minip ? (in ? 155 : 255)
							    : (in ? 100 : 0));
				}
			}
		assert_int_equal(cb_volume_finish(v, &err), CB_OK);
		cb_tf tf;
		assert_int_equal(
		    cb_tf_parse(minip ? "0:1,1,1,1;155:1,1,1,1;156:0,0,0,0"
				      : "0:0,0,0,0;99:0,0,0,0;100:1,1,1,1",
				&tf, &err),
		    CB_OK);
		cb_render_params p;
		cb_render_params_default(&p);
		p.tf = &tf;
		p.blend = minip ? CB_BLEND_MINIP : CB_BLEND_MIP;
		p.camera.width = p.camera.height = 8;
		p.isa = CB_ISA_SCALAR;
		p.skip = 0;
		uint8_t *plain = render(v, &p, NULL, NULL);
		/* the centre ray crosses the cube */
		assert_int_equal(plain[(4 * 8 + 4) * 3], 255);
		for (int algo = 0; algo < 3; algo++) {
			p.algo = (cb_algo)algo;
			p.isa = CB_ISA_AUTO;
			p.skip = 1;
			cb_render_stats st;
			uint8_t *img = render(v, &p, NULL, &st);
			assert_true(st.skipping);
			if (memcmp(img, plain, 8 * 8 * 3) != 0)
				fail_msg("%s, %s: skipping changed the image",
					 cb_blend_name(p.blend),
					 cb_algo_name(p.algo));
			free(img);
		}
		free(plain);
		cb_volume_free(v);
	}
}

int main(void)
{
	const struct CMUnitTest tests[] = {
	    cmocka_unit_test(test_blend_skip_edge),
	    cmocka_unit_test(test_bit_exact_cubic),
	    cmocka_unit_test(test_bit_exact_noncubic),
	    cmocka_unit_test(test_bit_exact_anisotropic),
	    cmocka_unit_test(test_thread_count_independence),
	    cmocka_unit_test(test_isa_selection),
	    cmocka_unit_test(test_compositing_orders),
	    cmocka_unit_test(test_camera_orientation),
	    cmocka_unit_test(test_params_rejected),
	    cmocka_unit_test(test_render_allocation_failure),
	    cmocka_unit_test(test_skipped_tasks),
	    cmocka_unit_test(test_skip_auto),
	    cmocka_unit_test(test_stats_and_state_size),
	    cmocka_unit_test(test_degenerate_exit_estimate),
	};
	return cmocka_run_group_tests(tests, setup, teardown);
}
