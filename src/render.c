/*
 * render.c - cb_render: validates parameters, builds the frame (camera and
 * classification table) and hands it to a traversal.
 */
#include "camera.h"
#include "frame.h"
#include "kernel.h"
#include "skip.h"

#include <math.h>
#include <string.h>

static const char *const ALGO_NAMES[] = {"pixel", "tiled", "cuboid"};
static const char *const INTERP_NAMES[] = {"nearest", "linear"};
static const char *const COMPOSITING_NAMES[] = {"back-to-front",
						"front-to-back"};
static const char *const ISA_NAMES[] = {"auto", "scalar", "avx2", "avx512"};

/* The index of s in names[0..n), or -1. */
static int name_index(const char *const *names, int n, const char *s)
{
	for (int i = 0; s && i < n; i++)
		if (strcmp(s, names[i]) == 0)
			return i;
	return -1;
}

/* Auto prefers the AVX-512 loop where the CPU has it: measured on the
 * Zen 5 of docs/DESIGN.md, it takes 0.6-0.97x the AVX2 loop's median
 * frame time in every mode and size (a few single views are slower:
 * docs/BENCHMARKS.md, section 3). */
#define AUTO_PREFERS_AVX512 1

const char *cb_isa_name(cb_isa i)
{
	return (unsigned)i < 4 ? ISA_NAMES[i] : "?";
}

int cb_isa_parse(const char *s, cb_isa *out)
{
	const int i = name_index(ISA_NAMES, 4, s);
	if (i < 0)
		return CB_E_INVALID;
	*out = (cb_isa)i;
	return CB_OK;
}

int cb_isa_available(cb_isa isa)
{
	switch (isa) {
	case CB_ISA_AUTO:
	case CB_ISA_SCALAR:
		return 1;
	case CB_ISA_AVX2:
		return cb__kernel_avx2_usable(NULL);
	case CB_ISA_AVX512:
		return cb__kernel_avx512_usable(NULL);
	}
	return 0;
}

/* The loop a frame of vol runs with p (checked by cb_render_params_check:
 * an explicit vector loop is usable). */
static cb_isa frame_isa(const cb_volume *vol, const cb_render_params *p)
{
	if (p->isa == CB_ISA_SCALAR)
		return CB_ISA_SCALAR;
	if (p->isa != CB_ISA_AUTO)
		return p->isa;
	if (AUTO_PREFERS_AVX512 && cb__kernel_avx512_usable(vol))
		return CB_ISA_AVX512;
	return cb__kernel_avx2_usable(vol) ? CB_ISA_AVX2 : CB_ISA_SCALAR;
}

const char *cb_compositing_name(cb_compositing c)
{
	return (unsigned)c < 2 ? COMPOSITING_NAMES[c] : "?";
}

int cb_compositing_parse(const char *s, cb_compositing *out)
{
	const int i = name_index(COMPOSITING_NAMES, 2, s);
	if (i < 0)
		return CB_E_INVALID;
	*out = (cb_compositing)i;
	return CB_OK;
}

const char *cb_algo_name(cb_algo a)
{
	return (unsigned)a < 3 ? ALGO_NAMES[a] : "?";
}

int cb_algo_parse(const char *s, cb_algo *out)
{
	const int i = name_index(ALGO_NAMES, 3, s);
	if (i < 0)
		return CB_E_INVALID;
	*out = (cb_algo)i;
	return CB_OK;
}

const char *cb_interp_name(cb_interp i)
{
	return (unsigned)i < 2 ? INTERP_NAMES[i] : "?";
}

int cb_interp_parse(const char *s, cb_interp *out)
{
	const int i = name_index(INTERP_NAMES, 2, s);
	if (i < 0)
		return CB_E_INVALID;
	*out = (cb_interp)i;
	return CB_OK;
}

void cb_render_params_default(cb_render_params *p)
{
	memset(p, 0, sizeof *p);
	p->camera.azimuth_deg = 0.0;
	p->camera.elevation_deg = 0.0;
	p->camera.distance = 0.0;
	p->camera.fov_deg = 30.0;
	p->camera.orthographic = 0;
	p->camera.width = 512;
	p->camera.height = 512;
	p->tf = NULL;
	p->algo = CB_ALGO_CUBOID;
	p->interp = CB_INTERP_NEAREST;
	p->compositing = CB_FRONT_TO_BACK;
	p->termination = 0.99;
	p->sample_distance = 1.0;
	p->tile = 8;
	p->cuboid_budget = CB_DEFAULT_CUBOID_BUDGET;
	/* Chosen per frame (cb__leap_pays): the lookups cost a little (the
	 * vector loops leave most out in occupied space, the scalar loop
	 * looks up every step), the jumps save many where space is empty. */
	p->skip = CB_SKIP_AUTO;
	/* 64 tasks per 512 x 512 frame: cuboid order measured 0.95x the
	 * frame time of 128 x 128 tiles on 2 threads (better balance) and
	 * 0.97x on one (a tile's ray state, 192 KiB, stays in L2); pixel
	 * and tiled order the same within noise (docs/BENCHMARKS.md). */
	p->task_tile = 64;
}

void cb_render_params_paper(cb_render_params *p)
{
	p->compositing = CB_BACK_TO_FRONT;
	p->termination = 1.0;
	p->cuboid[0] = p->cuboid[1] = p->cuboid[2] = 0;
	p->cuboid_budget = 0;
	p->skip = 0;
	p->isa = CB_ISA_SCALAR;
}

/* Largest camera angle magnitude accepted: far beyond any orbit, small
 * enough that degrees -> radians stays exact to the last few bits. */
#define MAX_ANGLE 1e6

int cb_render_params_check(const cb_volume *vol, const cb_render_params *p,
			   cb_error *err)
{
	const cb_camera *c = &p->camera;
	if (!vol)
		return cb_error_set(err, CB_E_INVALID, "volume: none given");
	if (!isfinite(c->azimuth_deg) || fabs(c->azimuth_deg) > MAX_ANGLE)
		return cb_error_set(err, CB_E_INVALID,
				    "az: %g is not a finite angle within "
				    "+-%g degrees",
				    c->azimuth_deg, MAX_ANGLE);
	if (!isfinite(c->elevation_deg) || fabs(c->elevation_deg) > MAX_ANGLE)
		return cb_error_set(err, CB_E_INVALID,
				    "el: %g is not a finite angle within "
				    "+-%g degrees",
				    c->elevation_deg, MAX_ANGLE);
	if (!isfinite(c->distance) || c->distance < 0 || c->distance > 1e4 ||
	    (c->distance > 0 && c->distance < 1e-3))
		return cb_error_set(err, CB_E_INVALID,
				    "dist: %g is not 0 (fit) or within "
				    "0.001..10000 radii",
				    c->distance);
	if (!isfinite(c->fov_deg) || c->fov_deg < 1.0 || c->fov_deg > 160.0)
		return cb_error_set(err, CB_E_INVALID,
				    "fov: %g is not within 1..160 degrees",
				    c->fov_deg);
	if (c->width < 1 || c->height < 1 || c->width > 16384 ||
	    c->height > 16384)
		return cb_error_set(err, CB_E_INVALID,
				    "size: %dx%d is not within 1..16384 on "
				    "each side",
				    c->width, c->height);
	if ((long)c->width * (long)c->height > CB_MAX_PIXELS)
		return cb_error_set(err, CB_E_TOO_LARGE,
				    "size: %dx%d has more than %ld pixels",
				    c->width, c->height, CB_MAX_PIXELS);
	if ((unsigned)p->algo > CB_ALGO_CUBOID)
		return cb_error_set(err, CB_E_INVALID, "algo: unknown (%d)",
				    (int)p->algo);
	if ((unsigned)p->interp > CB_INTERP_LINEAR)
		return cb_error_set(err, CB_E_INVALID, "interp: unknown (%d)",
				    (int)p->interp);
	if ((unsigned)p->compositing > CB_FRONT_TO_BACK)
		return cb_error_set(err, CB_E_INVALID,
				    "compositing: unknown (%d)",
				    (int)p->compositing);
	if (!(p->termination > 0.0 && p->termination <= 1.0))
		return cb_error_set(err, CB_E_INVALID,
				    "termination: %g is not an opacity in "
				    "(0, 1] (1 = never)",
				    p->termination);
	if (!isfinite(p->sample_distance) || p->sample_distance < 0.05 ||
	    p->sample_distance > 64.0)
		return cb_error_set(err, CB_E_INVALID,
				    "step: %g is not within 0.05..64 voxels",
				    p->sample_distance);
	for (int a = 0; a < 3; a++)
		if (p->cuboid[a] < 0 || p->cuboid[a] > CB_MAX_DIM)
			return cb_error_set(err, CB_E_INVALID,
					    "cuboid: %c side %d is not within "
					    "1..%d (0 = default)",
					    "xyz"[a], p -> cuboid[a],
					    CB_MAX_DIM);
	if (p->cuboid_budget != 0 &&
	    (p->cuboid_budget < 512 || p->cuboid_budget > (1 << 24)))
		return cb_error_set(err, CB_E_INVALID,
				    "cuboid budget: %d voxels is not 0 (the "
				    "paper's fixed shape) or within 512..%d",
				    p->cuboid_budget, 1 << 24);
	if (p->tile < 1 || p->tile > 4096)
		return cb_error_set(err, CB_E_INVALID,
				    "tile: %d is not within 1..4096", p->tile);
	if (p->task_tile < 1 || p->task_tile > 4096)
		return cb_error_set(err, CB_E_INVALID,
				    "task tile: %d is not within 1..4096",
				    p->task_tile);
	if ((unsigned)p->isa > CB_ISA_AVX512)
		return cb_error_set(err, CB_E_INVALID, "isa: unknown (%d)",
				    (int)p->isa);
	if (p->isa == CB_ISA_AVX2 || p->isa == CB_ISA_AVX512) {
		if (!cb_isa_available(p->isa))
			return cb_error_set(
			    err, CB_E_INVALID, "isa: this CPU has no %s",
			    p->isa == CB_ISA_AVX2 ? "AVX2"
						  : "AVX-512F/BW/DQ/VL");
		if (!cb__kernel_offsets_fit(vol))
			return cb_error_set(err, CB_E_INVALID,
					    "isa: %s needs volume storage "
					    "under 2 GiB (32-bit offsets)",
					    cb_isa_name(p->isa));
	}
	if (p->tf && (p->tf->count < 1 || p->tf->count > CB_TF_MAX_POINTS))
		return cb_error_set(err, CB_E_INVALID,
				    "tf: %d control points (1..%d allowed)",
				    p->tf->count, CB_TF_MAX_POINTS);
	return CB_OK;
}

/*
 * Classification table: the TF at each table value, opacity corrected for
 * the sample distance d (in units of the smallest spacing), so that a
 * user's change of d keeps the look: a' = 1 - (1 - a)^d.
 */
static void build_table(const cb_tf *tf, cb_interp interp,
			double sample_distance, cb__rgbt *table)
{
	const int size =
	    interp == CB_INTERP_LINEAR ? CB__LINEAR_TABLE_SIZE : 256;
	const float scale =
	    interp == CB_INTERP_LINEAR ? CB__LINEAR_TABLE_SCALE : 1.0f;
	for (int i = 0; i < size; i++) {
		float rgba[4];
		cb_tf_eval(tf, (float)i / scale, rgba);
		double a = rgba[3] < 0 ? 0 : (rgba[3] > 1 ? 1 : rgba[3]);
		if (sample_distance != 1.0)
			a = 1.0 - pow(1.0 - a, sample_distance);
		table[i].r = (float)(a * rgba[0]);
		table[i].g = (float)(a * rgba[1]);
		table[i].b = (float)(a * rgba[2]);
		table[i].t = (float)(1.0 - a);
	}
	/* The identity entries the AVX2 loop gives finished lanes: one
	 * after the linear table, 256 after the nearest one (kernel_avx2.c). */
	const int identities = interp == CB_INTERP_LINEAR ? 1 : 256;
	for (int i = size; i < size + identities; i++) {
		table[i].r = table[i].g = table[i].b = 0.0f;
		table[i].t = 1.0f;
	}
}

void cb__parallel_run(const cb_parallel_for *pf, int n, cb_task_fn fn,
		      void *ctx)
{
	if (pf && pf->run) {
		pf->run(pf->self, n, fn, ctx);
		return;
	}
	for (int i = 0; i < n; i++)
		fn(ctx, i);
}

int cb_render(const cb_volume *vol, const cb_render_params *params,
	      const cb_parallel_for *pf, uint8_t *rgb, cb_render_stats *stats,
	      cb_error *err)
{
	if (stats)
		memset(stats, 0, sizeof *stats);
	if (!params)
		return cb_error_set(err, CB_E_INVALID, "params: none given");
	int rc = cb_render_params_check(vol, params, err);
	if (rc)
		return rc;
	if (!rgb)
		return cb_error_set(err, CB_E_INVALID, "image: no buffer");

	cb_tf grey;
	const cb_tf *tf = params->tf;
	if (!tf) {
		rc = cb_tf_parse("grey", &grey, err);
		if (rc)
			return rc;
		tf = &grey;
	}
	cb__frame f;
	memset(&f, 0, sizeof f);
	cb__camera_setup(&params->camera, vol, params->sample_distance, &f);
	f.interp = params->interp;
	f.isa = frame_isa(vol, params);
	f.vol = vol;
	f.mode = params->compositing == CB_FRONT_TO_BACK ? CB__MODE_FTB
							 : CB__MODE_BTF;
	f.t_min =
	    f.mode == CB__MODE_FTB ? (float)(1.0 - params->termination) : 0.0f;
	cb__rgbt *table =
	    cb_alloc(params->alloc, CB__TABLE_ENTRIES * sizeof *table, 64);
	if (!table)
		return cb_error_set(err, CB_E_NOMEM,
				    "out of memory for the colour table");
	build_table(tf, params->interp, params->sample_distance, table);
	f.table = table;

	/* Empty-space skipping, shared by every traversal and loop: the
	 * bricks whose samples are all the identity for this frame. */
	uint8_t *leap_mem = NULL;
	if (params->skip != 0) {
		leap_mem = cb_alloc(params->alloc, cb__leap_bytes(vol), 64);
		if (!leap_mem) {
			cb_free(params->alloc, table);
			return cb_error_set(
			    err, CB_E_NOMEM,
			    "out of memory for the skip bricks");
		}
		const size_t empty = cb__leap_build(leap_mem, vol, &f, pf);
		if (params->skip == CB_SKIP_AUTO && !cb__leap_pays(vol, empty))
			f.leap_shift = NULL;
	}

	cb__task_stats total;
	memset(&total, 0, sizeof total);
	if (params->algo == CB_ALGO_CUBOID)
		rc = cb__render_cuboid_order(&f, params, pf, rgb, &total);
	else
		rc = cb__render_pixel_order(&f, params, pf, rgb, &total);
	cb_free(params->alloc, leap_mem);
	cb_free(params->alloc, table);
	if (rc)
		return cb_error_set(err, rc, "out of memory for frame scratch");
	if (stats) {
		stats->rays = total.rays;
		stats->samples = total.samples;
		stats->samples_skipped = total.skipped;
		stats->skipping = f.leap_shift != NULL;
		stats->cuboids = total.cuboids;
		stats->ray_resumes = total.resumes;
		stats->late_rays = total.late_rays;
		stats->isa = f.isa;
	}
	return CB_OK;
}
