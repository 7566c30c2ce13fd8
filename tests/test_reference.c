/*
 * test_reference.c - cb_render against the independent double-precision
 * reference (tests/reference.h) over a grid of every picture parameter
 * (sample distance, field of view, distance below and above the fit,
 * both projections, both interpolations, both compositing orders with and
 * without termination, isotropic and anisotropic spacing), by tolerance:
 * the largest absolute error and the mean signed error of each channel,
 * both asserted (docs/DESIGN.md, "The independent reference and its
 * tolerances", gives each bound its reason). Then the small cases whose
 * answer is known by hand: one voxel, a constant slab, a one-point
 * transfer function, checked on the product and on the reference itself.
 *
 * The bit-exact sweeps (test_render) compare traversals and loops with
 * one another, which a bug in code they share passes; here every image is
 * also rendered with pixel order's scalar loop, cuboid order's vector loop
 * with skipping, tiled order with the defaults and tiled order with the
 * AVX2 loop, which must agree byte for byte, so one comparison with the
 * reference covers them all.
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

#include "cuboid.h"
#include "reference.h"

/* The tolerances, with their reasons, are reference.h's REF_TOL_*. */
#define W 48
#define H 40

/* ---- volumes and transfer functions --------------------------------- */

/* Structure at several scales: a shell, blobs, smooth waves and
 * deterministic noise in a sphere, in coordinates normalised to the box
 * so that an anisotropic volume holds the same shapes, and one brick of
 * faint smoke in a corner, where it meets three faces of the box. */
static cb_volume *make_volume(int nx, int ny, int nz, const double *spacing,
			      unsigned seed)
{
	const int dims[3] = {nx, ny, nz};
	cb_volume *v = NULL;
	cb_error err;
	assert_int_equal(cb_volume_create(&v, dims, spacing, 0, NULL, &err),
			 CB_OK);
	unsigned s = seed * 2654435761u + 1u;
	for (int z = 0; z < nz; z++)
		for (int y = 0; y < ny; y++) {
			uint8_t *row = cb_volume_row(v, y, z);
			for (int x = 0; x < nx; x++) {
				const double u = (x + 0.5) / nx - 0.5,
					     w = (y + 0.5) / ny - 0.5,
					     t = (z + 0.5) / nz - 0.5;
				const double r = sqrt(u * u + w * w + t * t);
				double val = 0;
				if (r < 0.44)
					val = 70 + 120 * fabs(sin(8 * r)) +
					      50 * sin(9 * u) * cos(6 * w);
				if (fabs(r - 0.28) < 0.04)
					val = 240;
				s ^= s << 13;
				s ^= s >> 17;
				s ^= s << 5;
				/* Black smoke (tf[1]) filling the brick at
				 * the origin, outside the sphere. */
				if (x < CB_BRICK && y < CB_BRICK &&
				    z < CB_BRICK)
					val = 50;
				if (val > 0)
					val += (double)(s % 17) - 8;
				row[x] = (uint8_t)(val < 0     ? 0
						   : val > 255 ? 255
							       : val);
			}
		}
	assert_int_equal(cb_volume_finish(v, &err), CB_OK);
	return v;
}

typedef struct fixture {
	cb_volume *vol[3]; /* isotropic; spacing 1 x 1.5 x 3; the first
			      inverted (255 - v: MinIP's, whose rays would
			      all find the empty space's 0 otherwise) */
	cb_tf tf[3];	   /* a monotone ramp; one with black smoke; a
			      linear ramp at full opacity (blend modes;
			      its colour at 255 is off the byte rounding
			      ties that x.5 levels would be) */
} fixture;

/* vol with every voxel v replaced by 255 - v. */
static cb_volume *inverted(const cb_volume *vol)
{
	cb_volume *v = NULL;
	cb_error err;
	assert_int_equal(
	    cb_volume_create(&v, vol->dims, vol->spacing, 0, NULL, &err),
	    CB_OK);
	for (int z = 0; z < vol->dims[2]; z++)
		for (int y = 0; y < vol->dims[1]; y++) {
			uint8_t *row = cb_volume_row(v, y, z);
			for (int x = 0; x < vol->dims[0]; x++)
				row[x] = (uint8_t)(255 - cb_volume_voxel(vol, x,
									 y, z));
		}
	assert_int_equal(cb_volume_finish(v, &err), CB_OK);
	return v;
}

static int setup(void **state)
{
	fixture *fx = calloc(1, sizeof *fx);
	assert_non_null(fx);
	static const double aniso[3] = {1.0, 1.5, 3.0};
	fx->vol[0] = make_volume(32, 28, 24, NULL, 7);
	fx->vol[1] = make_volume(30, 20, 12, aniso, 8);
	fx->vol[2] = inverted(fx->vol[0]);
	cb_error err;
	/* Every component rises with the value: a value that comes out low
	 * (a truncated table index) darkens the picture, which the mean
	 * signed error sees. */
	assert_int_equal(cb_tf_parse("0:0,0,0,0;30:0,0,0,0;60:0.25,0.15,0.05,"
				     "0.04;160:0.75,0.55,0.35,0.25;255:1,0.9,"
				     "0.8,0.6",
				     &fx->tf[0], &err),
			 CB_OK);
	/* Opaque black below coloured glow: a sample can darken without
	 * adding colour, which empty-space skipping must not take for
	 * empty. */
	assert_int_equal(cb_tf_parse("0:0,0,0,0;40:0,0,0,0;70:0,0,0,0.12;110:"
				     "0.9,0.3,0.1,0.05;170:0.2,0.8,0.9,0.3;"
				     "255:1,1,1,0.7",
				     &fx->tf[1], &err),
			 CB_OK);
	assert_int_equal(
	    cb_tf_parse("0:0,0,0,0;10:0.04,0.06,0.08,1;255:1,0.86,0.72,1",
			&fx->tf[2], &err),
	    CB_OK);
	*state = fx;
	return 0;
}

static int teardown(void **state)
{
	fixture *fx = *state;
	for (int i = 0; i < 3; i++)
		cb_volume_free(fx->vol[i]);
	free(fx);
	return 0;
}

static uint8_t *render(const cb_volume *v, const cb_render_params *p,
		       cb_render_stats *st)
{
	const size_t bytes = (size_t)p->camera.width * p->camera.height * 3;
	uint8_t *rgb = malloc(bytes);
	assert_non_null(rgb);
	memset(rgb, 0xAB, bytes);
	cb_error err = {0};
	if (cb_render(v, p, NULL, rgb, st, &err) != CB_OK)
		fail_msg("cb_render: %s", err.message);
	return rgb;
}

/* ---- the grid -------------------------------------------------------- */

typedef struct grid_case {
	int vol, tf;
	double az, el, dist, fov, step, termination;
	int ortho;
	cb_interp interp;
	cb_compositing compositing;
	cb_blend blend;
	int cut;    /* bit 0: a crop, bit 1: two clip planes */
	int shade;  /* 1: shaded with the defaults; 2: with a light off the
		       view and other coefficients */
	double iso; /* blend=iso's value */
	int gop;    /* gradient opacity: 1 a ramp from 2 to 30, unshaded; 2
		       from 0 to 12, shaded */
} grid_case;

static const double views[][2] = {
    {30, 20}, {-115, 35}, {200, -25}, {75, -60}, {-20, 70}};
#define NVIEWS ((int)(sizeof views / sizeof views[0]))

/* The fit distance for fov, in radii (include/cuboid.h: the bounding
 * sphere fills the shorter side). */
static double fit_of(double fov)
{
	return 1.0 / sin(fov * 3.14159265358979323846 / 360.0);
}

/* Sampling (every step with every projection, interpolation and order
 * at fov 30 and the fit distance), then the camera (every fov with a
 * distance at, below, inside and above the fit, both projections and
 * interpolations, the step cycling). */
static int make_grid(grid_case *out, int max)
{
	static const double steps[] = {0.25, 0.5, 1, 2};
	static const double terminations[] = {1.0, 0.99, 0.9};
	int n = 0;
	for (int ortho = 0; ortho < 2; ortho++)
		for (int interp = 0; interp < 2; interp++)
			for (int comp = 0; comp < 2; comp++)
				for (int s = 0; s < 4; s++) {
					const int i = n;
					assert_true(n < max);
					out[n++] = (grid_case){
					    .vol = ((i >> 1) ^ (i >> 2) ^
						    (i >> 4)) &
						   1,
					    .tf = (i ^ (i >> 3)) & 1,
					    .az = views[i % NVIEWS][0],
					    .el = views[i % NVIEWS][1],
					    .dist = 0,
					    .fov = 30,
					    .step = steps[s],
					    .termination = terminations[i % 3],
					    .ortho = ortho,
					    .interp = (cb_interp)interp,
					    .compositing =
						(cb_compositing)comp};
				}
	static const double fovs[] = {10, 30, 90};
	for (int ortho = 0; ortho < 2; ortho++)
		for (int f = 0; f < 3; f++)
			for (int d = 0; d < 4; d++)
				for (int interp = 0; interp < 2; interp++) {
					const int i = n;
					/* 0: the fit; 0.7 radii: inside the
					 * bounding sphere (for a box, at its
					 * face or inside); 1.6 radii: below
					 * the fit of fov <= 60, above that of
					 * 90; 1.5 x the fit: above it */
					const double dist[] = {
					    0, 0.7, 1.6, 1.5 * fit_of(fovs[f])};
					assert_true(n < max);
					out[n++] = (grid_case){
					    .vol = ((i >> 2) ^ (i >> 3) ^
						    (i >> 5)) &
						   1,
					    .tf = ((i >> 4) ^ (i >> 1)) & 1,
					    .az = views[(i / 3) % NVIEWS][0],
					    .el = views[(i / 3) % NVIEWS][1],
					    .dist = dist[d],
					    .fov = fovs[f],
					    .step = steps[(i >> 1) & 3],
					    .termination = terminations[i % 3],
					    .ortho = ortho,
					    .interp = (cb_interp)interp,
					    .compositing =
						(cb_compositing)((i >> 3) & 1)};
				}
	/* The blend modes: both projections and interpolations, two steps
	 * and a view each; MinIP on the inverted volume, MIP with either
	 * TF, average with the opaque ramp (its means are low). */
	for (int b = CB_BLEND_MIP; b <= CB_BLEND_AVERAGE; b++)
		for (int ortho = 0; ortho < 2; ortho++)
			for (int interp = 0; interp < 2; interp++)
				for (int s = 1; s < 3; s++) {
					const int i = n;
					assert_true(n < max);
					out[n++] = (grid_case){
					    .vol = b == CB_BLEND_MINIP
						       ? 2
						       : (i ^ (i >> 2)) & 1,
					    .tf = b == CB_BLEND_MIP ? i & 1 : 2,
					    .az = views[i % NVIEWS][0],
					    .el = views[i % NVIEWS][1],
					    .dist = 0,
					    .fov = 30,
					    .step = steps[s],
					    .termination = 1.0,
					    .ortho = ortho,
					    .interp = (cb_interp)interp,
					    .compositing = CB_FRONT_TO_BACK,
					    .blend = (cb_blend)b};
				}
	/* Cropping and clipping: a crop, two planes, both; composite in
	 * either order and MIP, both interpolations. */
	for (int cut = 1; cut < 4; cut++)
		for (int interp = 0; interp < 2; interp++)
			for (int m = 0; m < 2; m++) {
				const int i = n;
				assert_true(n < max);
				out[n++] = (grid_case){
				    .vol = (i >> 1) & 1,
				    .tf = m ? 2 : i & 1,
				    .az = views[i % NVIEWS][0],
				    .el = views[i % NVIEWS][1],
				    .dist = 0,
				    .fov = 30,
				    .step = 0.5,
				    .termination = m ? 1.0 : 0.99,
				    .ortho = i & 1,
				    .interp = (cb_interp)interp,
				    .compositing = (cb_compositing)(cut & 1),
				    .blend =
					m ? CB_BLEND_MIP : CB_BLEND_COMPOSITE,
				    .cut = cut};
			}
	/* Isosurfaces: both projections and interpolations, two steps, a
	 * low and a high value (the shell and the blobs), either volume,
	 * the headlight or the light off the view. */
	for (int ortho = 0; ortho < 2; ortho++)
		for (int interp = 0; interp < 2; interp++)
			for (int s = 1; s < 3; s++)
				for (int level = 0; level < 2; level++) {
					const int i = n;
					assert_true(n < max);
					out[n++] = (grid_case){
					    .vol = (i ^ (i >> 2)) & 1,
					    .tf = i & 1,
					    .az = views[i % NVIEWS][0],
					    .el = views[i % NVIEWS][1],
					    .dist = 0,
					    .fov = 30,
					    .step = steps[s],
					    .termination = 1.0,
					    .ortho = ortho,
					    .interp = (cb_interp)interp,
					    .compositing = CB_FRONT_TO_BACK,
					    .blend = CB_BLEND_ISO,
					    .iso = level ? 200.5 : 96,
					    .shade = (i >> 1) & 1 ? 2 : 0};
				}
	/* Shading: both projections, interpolations and orders, two steps,
	 * the headlight and defaults or a light off the view with other
	 * coefficients, on either volume (the anisotropic one turns the
	 * gradients) and with either TF; then gradient opacity the same
	 * way, alone and under shading. */
	for (int ortho = 0; ortho < 2; ortho++)
		for (int interp = 0; interp < 2; interp++)
			for (int comp = 0; comp < 2; comp++)
				for (int k = 0; k < 4; k++) {
					const int i = n;
					assert_true(n < max);
					out[n++] = (grid_case){
					    .vol = (i ^ (i >> 1)) & 1,
					    .tf = (i >> 2) & 1,
					    .az = views[i % NVIEWS][0],
					    .el = views[i % NVIEWS][1],
					    .dist = 0,
					    .fov = 30,
					    .step = steps[1 + (k & 1)],
					    .termination = terminations[i % 3],
					    .ortho = ortho,
					    .interp = (cb_interp)interp,
					    .compositing = (cb_compositing)comp,
					    .shade = k < 2 ? 1 + k : k - 2,
					    .gop = k < 2 ? 0 : k - 1};
				}
	return n;
}

static void case_params(const fixture *fx, const grid_case *c,
			cb_render_params *p)
{
	cb_render_params_default(p);
	p->tf = &fx->tf[c->tf];
	p->camera.azimuth_deg = c->az;
	p->camera.elevation_deg = c->el;
	p->camera.distance = c->dist;
	p->camera.fov_deg = c->fov;
	p->camera.orthographic = c->ortho;
	p->camera.width = W;
	p->camera.height = H;
	p->sample_distance = c->step;
	p->interp = c->interp;
	p->compositing = c->compositing;
	p->blend = c->blend;
	const int *d = fx->vol[c->vol]->dims;
	if (c->cut & 1) { /* a box off every face but one, past it on z */
		const int crop[6] = {d[0] / 5,	   d[0] - 3, 2,
				     d[1] / 2 + 3, 0,	     d[2] + 5};
		memcpy(p->crop, crop, sizeof crop);
	}
	if (c->cut & 2) { /* two oblique planes through the middle */
		const double planes[2][4] = {{1, -0.5, 0.3, -0.45 * d[0]},
					     {-0.2, 0.4, -1, 0.55 * d[2]}};
		p->clip.count = 2;
		memcpy(p->clip.plane, planes, sizeof planes);
	}
	p->termination =
	    c->compositing == CB_FRONT_TO_BACK ? c->termination : 1.0;
	p->shading.on = c->shade != 0;
	p->iso = c->iso;
	if (c->gop) {
		p->grad_opacity_lo = c->gop == 1 ? 2 : 0;
		p->grad_opacity_hi = c->gop == 1 ? 30 : 12;
	}
	if (c->shade == 2) {
		p->shading.light_az = 40;
		p->shading.light_el = -25;
		p->shading.ambient = 0.25;
		p->shading.diffuse = 0.5;
		p->shading.specular = 0.6;
		p->shading.shininess = 23;
	}
}

static void describe(const grid_case *c, char *buf, size_t n)
{
	snprintf(buf, n,
		 "vol %d tf %d az %g el %g dist %g fov %g step %g %s %s %s "
		 "%s term %g cut %d shade %d iso %g gop %d",
		 c->vol, c->tf, c->az, c->el, c->dist, c->fov, c->step,
		 c->ortho ? "ortho" : "persp", cb_interp_name(c->interp),
		 cb_blend_name(c->blend), cb_compositing_name(c->compositing),
		 c->termination, c->cut, c->shade, c->iso, c->gop);
}

/* One grid image: the three traversals byte for byte, then the scalar
 * pixel-order image against the reference; the comparison is added to
 * *mode. */
static void check_case(const fixture *fx, const grid_case *c, ref_diff *mode)
{
	char what[256];
	describe(c, what, sizeof what);
	const cb_volume *v = fx->vol[c->vol];
	cb_render_params p;
	case_params(fx, c, &p);

	p.algo = CB_ALGO_PIXEL;
	p.isa = CB_ISA_SCALAR;
	p.skip = 0;
	cb_render_stats st;
	uint8_t *img = render(v, &p, &st);
	const size_t bytes = (size_t)W * H * 3;
	/* Cuboid order with its default loop and skipping, tiled order with
	 * every default: the same bytes. */
	p.algo = CB_ALGO_CUBOID;
	p.isa = CB_ISA_AUTO;
	p.skip = 1;
	cb_render_stats cst;
	uint8_t *other = render(v, &p, &cst);
	if (memcmp(img, other, bytes) != 0)
		fail_msg("%s: cuboid order != scalar pixel order", what);
	assert_int_equal(cst.samples, st.samples);
	free(other);
	p.algo = CB_ALGO_TILED;
	p.skip = CB_SKIP_AUTO;
	other = render(v, &p, NULL);
	if (memcmp(img, other, bytes) != 0)
		fail_msg("%s: tiled order != scalar pixel order", what);
	free(other);
	/* and the AVX2 loop, which auto does not pick where AVX-512 is */
	if (cb_isa_available(CB_ISA_AVX2)) {
		p.isa = CB_ISA_AVX2;
		other = render(v, &p, NULL);
		if (memcmp(img, other, bytes) != 0)
			fail_msg("%s: tiled order's AVX2 loop != scalar pixel "
				 "order",
				 what);
		free(other);
		p.isa = CB_ISA_AUTO;
	}

	ref_pixel *ref = malloc(sizeof *ref * W * H);
	assert_non_null(ref);
	ref_render(v, &p, ref);
	ref_diff d;
	memset(&d, 0, sizeof d);
	ref_diff_add(&d, img, ref, W, H, 1);
	ref_diff_add(mode, img, ref, W, H, 1);
	free(ref);
	free(img);

	const int tol = c->interp == CB_INTERP_LINEAR ? REF_TOL_MAX_LINEAR
						      : REF_TOL_MAX_NEAREST;
	if (d.hits < W * H / 20)
		fail_msg("%s: only %ld of %d rays meet the volume", what,
			 d.hits, W * H);
	if (d.channels < d.hits / 2)
		fail_msg("%s: only %ld lit channels (%ld ambiguous of %ld)",
			 what, d.channels, d.ambiguous, d.hits);
	if (d.max_abs > tol)
		fail_msg("%s: error %d levels at (%d, %d), more than %d", what,
			 d.max_abs, d.worst_x, d.worst_y, tol);
	if (d.ambiguous > REF_TOL_AMBIGUOUS_SHARE * (double)d.hits)
		fail_msg("%s: %ld of %ld rays ambiguous", what, d.ambiguous,
			 d.hits);
	/* The samples: the reference's count, give or take the ones float
	 * rounding may put on either side of a face. */
	if (llabs(st.samples - d.samples) > d.samples_doubtful)
		fail_msg("%s: %lld samples, the reference %lld (+-%lld)", what,
			 st.samples, d.samples, d.samples_doubtful);
	if (labs((long)st.rays - d.hits) > d.samples_doubtful)
		fail_msg("%s: %lld rays, the reference %ld", what, st.rays,
			 d.hits);
}

static void test_reference_grid(void **state)
{
	fixture *fx = *state;
	grid_case grid[192];
	const int n = make_grid(grid, 192);
	/* Per interpolation and mode: composite in each order, then the
	 * other blend modes, then shaded composite, then gradient opacity
	 * (with or without shading). */
	enum { NMODES = 4 + CB_BLEND_ISO };
	ref_diff mode[2][NMODES];
	memset(mode, 0, sizeof mode);
	for (int i = 0; i < n; i++) {
		const int m = grid[i].blend != CB_BLEND_COMPOSITE
				  ? 1 + (int)grid[i].blend
			      : grid[i].gop   ? NMODES - 1
			      : grid[i].shade ? NMODES - 2
					      : (int)grid[i].compositing;
		check_case(fx, &grid[i], &mode[grid[i].interp][m]);
	}
	for (int interp = 0; interp < 2; interp++)
		for (int comp = 0; comp < NMODES; comp++) {
			const ref_diff *d = &mode[interp][comp];
			const char *name =
			    comp == NMODES - 1	 ? "grad-opacity"
			    : comp == NMODES - 2 ? "shaded"
			    : comp < 2
				? cb_compositing_name((cb_compositing)comp)
				: cb_blend_name((cb_blend)(comp - 1));
			const double tol = interp == CB_INTERP_LINEAR
					       ? REF_TOL_MEAN_LINEAR
					       : REF_TOL_MEAN_NEAREST;
			double mean[3];
			for (int ch = 0; ch < 3; ch++)
				mean[ch] = ref_diff_mean(d, ch);
			print_message(
			    "%-7s %-13s max %d, mean signed %+.4f %+.4f "
			    "%+.4f levels; %ld of %ld lit channels differ, "
			    "%ld of %ld rays ambiguous\n",
			    cb_interp_name((cb_interp)interp), name, d->max_abs,
			    mean[0], mean[1], mean[2], d->differ, d->channels,
			    d->ambiguous, d->hits);
			/* the blend modes have 4 frames each, not 16+ (iso:
			 * 8, with many rays that find no surface) */
			assert_true(d->channels > (comp < 2 ? 10000 : 2000));
			for (int ch = 0; ch < 3; ch++)
				if (fabs(mean[ch]) > tol)
					fail_msg(
					    "%s %s: mean signed error of "
					    "channel %d is %+.4f levels, "
					    "over %g",
					    cb_interp_name((cb_interp)interp),
					    name, ch, mean[ch], tol);
		}
}

/* ---- cases known by hand --------------------------------------------- */

/* A volume of dims voxels, every one of value val. */
static cb_volume *constant_volume(const int dims[3], const double *spacing,
				  uint8_t val)
{
	cb_volume *v = NULL;
	cb_error err;
	assert_int_equal(cb_volume_create(&v, dims, spacing, 0, NULL, &err),
			 CB_OK);
	for (int z = 0; z < dims[2]; z++)
		for (int y = 0; y < dims[1]; y++)
			memset(cb_volume_row(v, y, z), val, (size_t)dims[0]);
	assert_int_equal(cb_volume_finish(v, &err), CB_OK);
	return v;
}

/* A 1 x 1 image looking along +y (az 0, el 0) through the centre of the
 * box: one ray, perpendicular to two faces. */
static void one_ray(cb_render_params *p, const cb_tf *tf, double step,
		    int ortho)
{
	cb_render_params_default(p);
	p->tf = tf;
	p->camera.width = p->camera.height = 1;
	p->camera.orthographic = ortho;
	p->sample_distance = step;
	p->termination = 1.0;
}

/* The product's pixel and sample count of one_ray, with each traversal
 * and both orders (all must agree), and the reference's. */
static void one_ray_pixel(const cb_volume *v, cb_render_params *p,
			  uint8_t px[3], long long *samples)
{
	uint8_t first[3];
	for (int algo = 0; algo < 3; algo++)
		for (int comp = 0; comp < 2; comp++) {
			p->algo = (cb_algo)algo;
			p->compositing = (cb_compositing)comp;
			cb_render_stats st;
			uint8_t *img = render(v, p, &st);
			assert_int_equal(st.rays, 1);
			if (algo == 0 && comp == 0) {
				memcpy(first, img, 3);
				*samples = st.samples;
			}
			/* front to back without termination may round the
			 * other way on a last bit */
			for (int ch = 0; ch < 3; ch++)
				assert_in_range(img[ch], first[ch] - 1,
						first[ch] + 1);
			assert_int_equal(st.samples, *samples);
			free(img);
			ref_pixel r;
			ref_frame f;
			ref_frame_init(&f, v, p);
			ref_trace(&f, 0, 0, &r);
			assert_false(r.ambiguous);
			assert_int_equal(r.samples, *samples);
			for (int ch = 0; ch < 3; ch++)
				assert_int_equal(ref_byte(r.rgb[ch]),
						 first[ch]);
		}
	memcpy(px, first, 3);
}

/* One voxel, a one-point TF (every value is colour c = (0.2, 0.6, 1) at
 * opacity a = 0.4). The box is 1 deep along the ray; at step d a ray has
 * k = 1 / d samples, each of opacity a' = 1 - (1 - a)^d, so
 *     colour = c (1 - (1 - a')^k) = c (1 - (1 - a)^(d k)) = c a
 *            = (0.08, 0.24, 0.4) -> 255 x: (20.4, 61.2, 102) -> (20, 61, 102)
 * whatever the step: the opacity correction keeps the look. */
static void test_one_voxel(void **state)
{
	(void)state;
	const int dims[3] = {1, 1, 1};
	cb_tf tf;
	cb_error err;
	assert_int_equal(cb_tf_parse("100:0.2,0.6,1,0.4", &tf, &err), CB_OK);
	static const double steps[] = {1, 0.5, 0.25};
	for (int val = 0; val < 256; val += 85) {
		cb_volume *v = constant_volume(dims, NULL, (uint8_t)val);
		for (int s = 0; s < 3; s++)
			for (int ortho = 0; ortho < 2; ortho++)
				for (int interp = 0; interp < 2; interp++) {
					cb_render_params p;
					one_ray(&p, &tf, steps[s], ortho);
					p.interp = (cb_interp)interp;
					uint8_t px[3];
					long long k;
					one_ray_pixel(v, &p, px, &k);
					assert_int_equal(k,
							 (int)(1 / steps[s]));
					assert_int_equal(px[0], 20);
					assert_int_equal(px[1], 61);
					assert_int_equal(px[2], 102);
				}
		cb_volume_free(v);
	}
}

/* A constant slab: 16 x 12 x 8 voxels of value 200, spacing 1 x 1.5 x 3,
 * seen along +y: 12 x 1.5 = 18 world units deep, in units of the
 * smallest spacing (1). The TF at 200 is c = (1, 0.5, 0.25), a = 0.1
 * (between points 100 and 255: linear, checked by hand below). At step d
 * there are k = 18 / d samples of opacity a' = 1 - (1 - a)^d:
 *     colour = c (1 - (1 - a)^18) = c (1 - 0.9^18) = 0.849905 c
 *            -> 255 x: (216.73, 108.36, 54.18) -> (217, 108, 54).
 * Front to back with termination at 0.9 (stop after the first sample
 * leaving T < 0.1), step 1, on a slab of value 250 (c = (1, 0.9, 0.8),
 * a = 0.3): T after j samples is 0.7^j, 0.7^6 = 0.118, 0.7^7 = 0.082,
 * so the ray stops after 7 of its 18 samples:
 *     colour = c (1 - 0.7^7) = 0.917646 c, c = (1, 0.9, 0.8)
 *            -> (234.0, 210.6, 187.2) -> (234, 211, 187).
 * Without termination: c (1 - 0.7^18) = 0.999837 c -> (255, 229, 204). */
static void test_constant_slab(void **state)
{
	(void)state;
	const int dims[3] = {16, 12, 8};
	static const double spacing[3] = {1.0, 1.5, 3.0};
	cb_tf tf;
	cb_error err;
	assert_int_equal(cb_tf_parse("0:1,0.5,0.25,0.1;100:1,0.5,0.25,0.1;"
				     "225:1,0.5,0.25,0.1;250:1,0.9,0.8,0.3",
				     &tf, &err),
			 CB_OK);
	double rgba[4];
	ref_tf_eval(&tf, 200, rgba);
	assert_float_equal(rgba[3], 0.1, 1e-7);
	cb_volume *v = constant_volume(dims, spacing, 200);
	static const double steps[] = {2, 1, 0.5, 0.25};
	for (int s = 0; s < 4; s++)
		for (int ortho = 0; ortho < 2; ortho++) {
			cb_render_params p;
			one_ray(&p, &tf, steps[s], ortho);
			uint8_t px[3];
			long long k;
			one_ray_pixel(v, &p, px, &k);
			assert_int_equal(k, (int)(18 / steps[s]));
			const double hand = 1.0 - pow(0.9, 18);
			assert_int_equal(px[0], 217);
			assert_int_equal(px[1], 108);
			assert_int_equal(px[2], 54);
			assert_int_equal(px[0], ref_byte(hand * 1.0));
			assert_int_equal(px[2], ref_byte(hand * 0.25));
		}
	cb_volume_free(v);

	v = constant_volume(dims, spacing, 250);
	for (int ortho = 0; ortho < 2; ortho++) {
		cb_render_params p;
		one_ray(&p, &tf, 1, ortho);
		p.compositing = CB_FRONT_TO_BACK;
		const uint8_t want[2][3] = {{234, 211, 187}, {255, 229, 204}};
		for (int term = 0; term < 2; term++) {
			p.termination = term ? 1.0 : 0.9;
			for (int algo = 0; algo < 3; algo++) {
				p.algo = (cb_algo)algo;
				cb_render_stats st;
				uint8_t *img = render(v, &p, &st);
				assert_int_equal(st.samples, 18);
				assert_memory_equal(img, want[term], 3);
				free(img);
			}
			ref_frame f;
			ref_pixel r;
			ref_frame_init(&f, v, &p);
			ref_trace(&f, 0, 0, &r);
			for (int ch = 0; ch < 3; ch++)
				assert_int_equal(ref_byte(r.rgb[ch]),
						 want[term][ch]);
		}
	}
	cb_volume_free(v);
}

/* A one-point TF on a volume of structure: every sample is the same, so
 * a ray's colour depends only on its number k of samples:
 *     colour = c (1 - (1 - a')^k),  a' = 1 - (1 - a)^d,
 * with c = (0.9, 0.5, 0.1), a = 0.05, d = 0.5 here; k is the product's
 * own count for a 1 x 1 image, which must be the reference's. */
static void test_one_point_tf(void **state)
{
	fixture *fx = *state;
	cb_tf tf;
	cb_error err;
	assert_int_equal(cb_tf_parse("7:0.9,0.5,0.1,0.05", &tf, &err), CB_OK);
	for (int vi = 0; vi < 2; vi++)
		for (int vw = 0; vw < NVIEWS; vw++) {
			cb_render_params p;
			one_ray(&p, &tf, 0.5, vw % 2);
			p.interp = (cb_interp)(vw % 2);
			p.camera.azimuth_deg = views[vw][0];
			p.camera.elevation_deg = views[vw][1];
			uint8_t px[3];
			long long k;
			one_ray_pixel(fx->vol[vi], &p, px, &k);
			assert_true(k > 10);
			const double ap = 1.0 - pow(1.0 - 0.05, 0.5);
			const double f = 1.0 - pow(1.0 - ap, (double)k);
			assert_int_equal(px[0], ref_byte(0.9 * f));
			assert_int_equal(px[1], ref_byte(0.5 * f));
			assert_int_equal(px[2], ref_byte(0.1 * f));
		}
}

/* The reference's own TF against values worked out by hand, so that the
 * comparison above rests on something checked independently. */
static void test_reference_tf(void **state)
{
	(void)state;
	cb_tf tf;
	cb_error err;
	assert_int_equal(
	    cb_tf_parse("10:0,0.5,1,0;20:1,0.5,0,1;30.5:0.25,0.25,0.25,0.5",
			&tf, &err),
	    CB_OK);
	static const struct {
		double v, rgba[4];
	} cases[] = {
	    {-3, {0, 0.5, 1, 0}},
	    {10, {0, 0.5, 1, 0}},
	    {12.5, {0.25, 0.5, 0.75, 0.25}},
	    {15, {0.5, 0.5, 0.5, 0.5}},
	    {20, {1, 0.5, 0, 1}},
	    {25.25, {0.625, 0.375, 0.125, 0.75}},
	    {30.5, {0.25, 0.25, 0.25, 0.5}},
	    {255, {0.25, 0.25, 0.25, 0.5}},
	};
	for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
		double rgba[4];
		ref_tf_eval(&tf, cases[i].v, rgba);
		for (int k = 0; k < 4; k++)
			assert_float_equal(rgba[k], cases[i].rgba[k], 1e-7);
	}
	assert_int_equal(ref_byte(-0.1), 0);
	assert_int_equal(ref_byte(0.5 / 255), 1);
	assert_int_equal(ref_byte(0.49 / 255), 0);
	assert_int_equal(ref_byte(1.5), 255);
}

int main(void)
{
	const struct CMUnitTest tests[] = {
	    cmocka_unit_test(test_reference_tf),
	    cmocka_unit_test(test_one_voxel),
	    cmocka_unit_test(test_constant_slab),
	    cmocka_unit_test(test_one_point_tf),
	    cmocka_unit_test(test_reference_grid),
	};
	return cmocka_run_group_tests(tests, setup, teardown);
}
