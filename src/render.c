/*
 * render.c - cb_render: validates parameters, builds the frame (camera and
 * classification table) and hands it to a traversal.
 */
#include "camera.h"
#include "frame.h"
#include "params_internal.h"
#include "kernel.h"
#include "skip.h"
#include "slab.h"

#include <math.h>
#include <string.h>

/* Auto prefers the AVX-512 loop where the CPU has it: measured on the
 * Zen 5 of docs/DESIGN.md, it takes 0.6-0.97x the AVX2 loop's median
 * frame time in every mode and size (a few single views are slower:
 * docs/BENCHMARKS.md, section 3). */
#define AUTO_PREFERS_AVX512 1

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

/* Whether p's frames of vol take cuboid order's AVX-512 visits with
 * voxel offsets from each cuboid's corner: the volume is too large for
 * 32-bit offsets from its origin (or a test asks for it). */
static int relative_offsets(const cb_volume *vol, const cb_render_params *p)
{
	return p->algo == CB_ALGO_CUBOID &&
	       (p->offset_window > 0 || !cb__kernel_offsets_fit(vol));
}

/* Whether p's frames are shaded (composite frames with shade=1; iso's
 * surfaces always are). */
static int shaded(const cb_render_params *p)
{
	return (p->shading.on && p->blend == CB_BLEND_COMPOSITE) ||
	       p->blend == CB_BLEND_ISO;
}

/* Whether p's frames have gradient opacity (composite frames with a
 * ramp; cb_render_params). */
static int grad_opacity(const cb_render_params *p)
{
	return p->grad_opacity_hi > 0 && p->blend == CB_BLEND_COMPOSITE;
}

/* Whether p's samples read gradients: shaded, or with gradient opacity. */
static int gradients(const cb_render_params *p)
{
	return shaded(p) || grad_opacity(p);
}

/* The light and half vectors of a shaded frame, in world units, from the
 * camera's axes (cb_shading). */
static void setup_shading(const cb_render_params *p, cb__frame *f)
{
	const cb_shading *sh = &p->shading;
	const double deg = 3.14159265358979323846 / 180.0;
	const double az = sh->light_az * deg, el = sh->light_el * deg;
	double l[3], h[3], hn = 0.0;
	for (int a = 0; a < 3; a++) {
		const double view = -f->fwd[a]; /* toward the eye */
		l[a] = cos(el) * (cos(az) * view + sin(az) * f->right[a]) +
		       sin(el) * f->up[a];
		h[a] = l[a] + view;
		hn += h[a] * h[a];
	}
	hn = sqrt(hn);
	for (int a = 0; a < 3; a++) {
		f->light[a] = (float)l[a];
		/* a light straight behind the volume: no half vector, the
		 * light's own direction */
		f->half[a] = (float)(hn > 1e-9 ? h[a] / hn : l[a]);
	}
	f->ambient = (float)sh->ambient;
	f->diffuse = (float)sh->diffuse;
	f->specular = (float)sh->specular;
	f->shininess = sh->shininess;
	f->shade = 1;
}

/* The loop a frame of vol runs with p (checked by cb_render_params_check:
 * an explicit vector loop is usable). */
static cb_isa frame_isa(const cb_volume *vol, const cb_render_params *p)
{
	if (p->isa == CB_ISA_SCALAR)
		return CB_ISA_SCALAR;
	if (p->isa != CB_ISA_AUTO)
		return p->isa;
	if (AUTO_PREFERS_AVX512 &&
	    cb__kernel_avx512_usable(relative_offsets(vol, p) ? NULL : vol))
		return CB_ISA_AVX512;
	return cb__kernel_avx2_usable(vol) ? CB_ISA_AVX2 : CB_ISA_SCALAR;
}

/* Slices either side of a cuboid's corner within which voxel offsets from
 * it fit 32 bits, with room for the trilinear neighbours and a gather's
 * dword, and for lit frames the gradient's rows, up to two slices beyond
 * the corners, which the vector loops add to the offsets. */
static int offset_window(const cb_volume *vol, const cb_render_params *p)
{
	const double room = 2147483648.0 - 4096.0 - (vol->dims[0] + 2.0) -
			    (vol->dims[1] + 2.0) * (double)vol->pitch_y;
	double slices =
	    room / (double)vol->pitch_z - (gradients(p) ? 4.0 : 2.0);
	slices = slices < (double)vol->dims[2] + 2.0
		     ? slices
		     : (double)vol->dims[2] + 2.0;
	const int most = slices < 1.0 ? 1 : (int)slices;
	/* a narrower window is a test's; a wider one would overflow */
	return p->offset_window > 0 && p->offset_window < most
		   ? p->offset_window
		   : most;
}

int cb_render_params_check(const cb_volume *vol, const cb_render_params *p,
			   cb_error *err)
{
	const cb_camera *c = &p->camera;
	if (!vol)
		return cb_error_set(err, CB_E_INVALID, "volume: none given");
	/* Each field against its row: the ranges live in the table only. */
	for (int i = 0; i < cb_param_count(); i++) {
		int rc = cb_param_check(cb_param_at(i), p, err);
		if (rc)
			return rc;
	}
	if (p->grad_opacity_hi > 0 && p->grad_opacity_hi <= p->grad_opacity_lo)
		return cb_error_set(
		    err, CB_E_INVALID,
		    "%s: %g must exceed %s (%g), or be 0 (off)",
		    CB__PARAM_NAME(grad_opacity_hi), p->grad_opacity_hi,
		    CB__PARAM_NAME(grad_opacity_lo), p->grad_opacity_lo);
	if ((long)c->width * (long)c->height > CB_MAX_PIXELS)
		return cb_error_set(err, CB_E_TOO_LARGE,
				    "%s, %s: %dx%d has more than %ld pixels",
				    CB__PARAM_NAME(camera.width),
				    CB__PARAM_NAME(camera.height), c->width,
				    c->height, CB_MAX_PIXELS);
	const long tasks =
	    (long)((c->width + p->task_tile - 1) / p->task_tile) *
	    (long)((c->height + p->task_tile - 1) / p->task_tile);
	if (tasks > CB_MAX_TASKS)
		return cb_error_set(err, CB_E_TOO_LARGE,
				    "%s: %d cuts a %dx%d frame into %ld "
				    "tiles, more than %ld",
				    CB__PARAM_NAME(task_tile), p->task_tile,
				    c->width, c->height, tasks, CB_MAX_TASKS);
	if (p->algo == CB_ALGO_CUBOID) {
		/* a fixed cuboid's count exactly; a per-frame shape's about
		 * the volume over the budget */
		const int fixed = p->cuboid[0] || p->cuboid[1] || p->cuboid[2];
		double count = 1.0;
		for (int a = 0; a < 3; a++) {
			static const int paper[3] = {CB_DEFAULT_CUBOID_X,
						     CB_DEFAULT_CUBOID_Y,
						     CB_DEFAULT_CUBOID_Z};
			const int side =
			    fixed ? p->cuboid[a]
				  : (p->cuboid_budget == 0 ? paper[a] : 1);
			count *= (double)((vol->dims[a] + side - 1) / side);
		}
		if (!fixed && p->cuboid_budget > 0)
			count /= (double)p->cuboid_budget;
		if (count > (double)CB_MAX_CUBOIDS)
			return cb_error_set(
			    err, CB_E_TOO_LARGE,
			    "%s: cuts this %dx%dx%d volume into about %.0f "
			    "cuboids, more than %ld",
			    fixed ? CB__PARAM_NAME(cuboid)
				  : CB__PARAM_NAME(cuboid_budget),
			    vol->dims[0], vol->dims[1], vol->dims[2], count,
			    CB_MAX_CUBOIDS);
	}
	if (p->isa == CB_ISA_AVX2 || p->isa == CB_ISA_AVX512) {
		if (!cb_isa_available(p->isa))
			return cb_error_set(
			    err, CB_E_INVALID, "%s: this CPU has no %s",
			    CB__PARAM_NAME(isa),
			    p->isa == CB_ISA_AVX2 ? "AVX2"
						  : "AVX-512F/BW/DQ/VL");
		if (!cb__kernel_offsets_fit(vol) &&
		    !(p->isa == CB_ISA_AVX512 && relative_offsets(vol, p)))
			return cb_error_set(
			    err, CB_E_INVALID,
			    "%s: %s needs volume storage "
			    "under 2 GiB (32-bit offsets)%s",
			    CB__PARAM_NAME(isa), cb_isa_name(p->isa),
			    p->isa == CB_ISA_AVX512 ? " except in cuboid order"
						    : "");
	}
	return CB_OK;
}

/* The identity entries the AVX2 loop gives finished lanes, from the
 * table's end on: one after the linear table, 256 after the nearest one
 * (kernel_avx2.c); they add nothing in every mode. */
static void identity_entries(cb__rgbt *table, int size)
{
	for (int i = size; i < CB__TABLE_ENTRIES; i++) {
		table[i].r = table[i].g = table[i].b = 0.0f;
		table[i].t = 1.0f;
	}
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
	identity_entries(table, size);
}

/*
 * The tables of a blend mode other than composite (frame.h, cb__frame's
 * blend): per index the value entry the kernels reduce (MinIP's reversed,
 * so that it too takes the largest) and the colour it resolves to, the
 * TF's colour times its opacity, not corrected for the sample distance
 * (a ray shows one value, not a sum of samples). A sample may be skipped
 * (t = 1) where that cannot change the pixel: MIP's and MinIP's indices
 * in the run of black colours at the end the mode moves away from (a ray
 * whose value stays there is black either way), and average's index 0,
 * which adds nothing. Returns the largest value entry vol can give.
 */
static float build_blend_tables(const cb_tf *tf, cb_interp interp,
				cb_blend blend, const cb_volume *vol,
				cb__rgbt *table, float (*colour)[3])
{
	const int size =
	    interp == CB_INTERP_LINEAR ? CB__LINEAR_TABLE_SIZE : 256;
	const float scale =
	    interp == CB_INTERP_LINEAR ? CB__LINEAR_TABLE_SCALE : 1.0f;
	for (int i = 0; i < size; i++) {
		const float value = (float)i / scale;
		float rgba[4];
		cb_tf_eval(tf, value, rgba);
		const double a = rgba[3] < 0 ? 0 : (rgba[3] > 1 ? 1 : rgba[3]);
		for (int k = 0; k < 3; k++)
			colour[i][k] = (float)(a * rgba[k]);
	}
	const int minip = blend == CB_BLEND_MINIP;
	/* the black run: indices [0, black) for MIP, (size-1-black, size)
	 * for MinIP, walked from the end the mode moves away from */
	int black = 0;
	while (black < size) {
		const float *c = colour[minip ? size - 1 - black : black];
		if (c[0] != 0.0f || c[1] != 0.0f || c[2] != 0.0f)
			break;
		black++;
	}
	for (int i = 0; i < size; i++) {
		const int v = minip ? size - 1 - i : i;
		table[i].r = (float)v;
		table[i].g = table[i].b = 0.0f;
		table[i].t = blend == CB_BLEND_AVERAGE ? (i == 0) : v < black;
	}
	identity_entries(table, size);
	/* the volume's value range, found at load */
	const int top = (int)scale * (minip ? vol->value_lo : vol->value_hi);
	return (float)(minip ? size - 1 - top : top);
}

/* Iso mode: the loop reads values, not entries; the table only tells
 * empty-space skipping which values cannot be the surface (t = 1 below
 * iso: a brick whose values all lie there holds no crossing). And the
 * surface's colour: the TF's at iso, at full opacity. */
static void build_iso_table(const cb_tf *tf, cb_interp interp, double iso,
			    cb__frame *f, cb__rgbt *table)
{
	const int size =
	    interp == CB_INTERP_LINEAR ? CB__LINEAR_TABLE_SIZE : 256;
	const float scale =
	    interp == CB_INTERP_LINEAR ? CB__LINEAR_TABLE_SCALE : 1.0f;
	f->iso = (float)iso;
	for (int i = 0; i < size; i++) {
		table[i].r = table[i].g = table[i].b = 0.0f;
		/* an index's values: within half a step of i / scale */
		table[i].t = ((float)i + 0.5f) / scale < f->iso ? 1.0f : 0.0f;
	}
	identity_entries(table, size);
	float rgba[4];
	cb_tf_eval(tf, f->iso, rgba);
	for (int k = 0; k < 3; k++)
		f->iso_rgb[k] = rgba[k] < 0.0f	 ? 0.0f
				: rgba[k] > 1.0f ? 1.0f
						 : rgba[k];
}

/* Max mode (MIP, MinIP): per brick, the largest value entry a sample in
 * it can give (its value range, with the halo for trilinear; MinIP's
 * entries reversed), and two entries of slack (frame.h). */
static uint16_t *brick_tops(const cb_volume *vol, const cb__frame *f,
			    const cb_allocator *alloc)
{
	const size_t bricks =
	    (size_t)vol->nbricks[0] * vol->nbricks[1] * (size_t)vol->nbricks[2];
	uint16_t *top = cb_alloc(alloc, (bricks + 2) * sizeof *top, 64);
	if (!top)
		return NULL;
	const int linear = f->interp == CB_INTERP_LINEAR;
	const int scale = linear ? (int)CB__LINEAR_TABLE_SCALE : 1;
	for (size_t b = 0; b < bricks; b++) {
		const cb_range *r = &vol->brick_ranges[b];
		const int hi = linear ? r->hi_halo : r->hi;
		const int lo = linear ? r->lo_halo : r->lo;
		top[b] = (uint16_t)(f->blend == CB_BLEND_MINIP
					? f->entries - 1 - scale * lo
					: scale * hi);
	}
	top[bricks] = top[bricks + 1] = 0;
	return top;
}

int cb__render_begin(const cb_volume *vol, const cb_render_params *params,
		     cb_render_stats *stats, cb_error *err)
{
	if (stats)
		memset(stats, 0, sizeof *stats);
	if (!params)
		return cb_error_set(err, CB_E_INVALID, "params: none given");
	return cb_render_params_check(vol, params, err);
}

int cb_render(const cb_volume *vol, const cb_render_params *params,
	      const cb_parallel_for *pf, uint8_t *rgb, cb_render_stats *stats,
	      cb_error *err)
{
	int rc = cb__render_begin(vol, params, stats, err);
	if (rc)
		return rc;
	if (!rgb)
		return cb_error_set(err, CB_E_INVALID, "image: no buffer");
	if (vol->slab)
		return cb_error_set(err, CB_E_INVALID,
				    "volume: holds slices %d..%d of %d only "
				    "(a slab: cb_render_slab)",
				    vol->slice_lo, vol->slice_hi, vol->dims[2]);
	return cb__render_frame(vol, params, pf, NULL, rgb, stats, err);
}

int cb__render_frame(const cb_volume *vol, const cb_render_params *params,
		     const cb_parallel_for *pf, const cb_slab *slab,
		     uint8_t *rgb, cb_render_stats *stats, cb_error *err)
{
	int rc;

	cb_tf grey;
	const cb_tf *tf = params->tf;
	if (!tf) {
		rc = cb_tf_parse("grey", &grey, err);
		if (rc)
			return rc;
		tf = &grey;
	}
	/* window/level: the table is made from the windowed TF, so every
	 * traversal and loop sees the same entries */
	cb_tf windowed;
	if (params->wl_width > 0) {
		cb_tf_window(tf, params->wl_level, params->wl_width, &windowed);
		tf = &windowed;
	}
	cb__frame f;
	memset(&f, 0, sizeof f);
	cb__camera_setup(&params->camera, vol, params->sample_distance, &f);
	f.interp = params->interp;
	/* where samples lie: the volume (cb__camera_setup), or its crop
	 * clamped to it */
	const int *crop = params->crop;
	if (crop[0] | crop[1] | crop[2] | crop[3] | crop[4] | crop[5])
		for (int a = 0; a < 3; a++) {
			const int d = vol->dims[a];
			f.box_lo[a] =
			    (float)(crop[2 * a] < d ? crop[2 * a] : d);
			f.box_hi[a] =
			    (float)(crop[2 * a + 1] < d ? crop[2 * a + 1] : d);
		}
	f.nclip = params->clip.count;
	memcpy(f.clip, params->clip.plane, sizeof f.clip);
	f.isa = frame_isa(vol, params);
	f.rel_window = f.isa == CB_ISA_AVX512 && relative_offsets(vol, params)
			   ? offset_window(vol, params)
			   : 0;
	f.vol = vol;
	f.count_lanes = params->count_lanes;
	f.mode = params->compositing == CB_FRONT_TO_BACK ? CB__MODE_FTB
							 : CB__MODE_BTF;
	f.t_min =
	    f.mode == CB__MODE_FTB ? (float)(1.0 - params->termination) : 0.0f;
	f.blend = params->blend;
	f.entries =
	    params->interp == CB_INTERP_LINEAR ? CB__LINEAR_TABLE_SIZE : 256;
	if (f.blend == CB_BLEND_ISO)
		f.mode = CB__MODE_ISO;
	else if (f.blend == CB_BLEND_MIP || f.blend == CB_BLEND_MINIP)
		f.mode = CB__MODE_MAX;
	else if (f.blend == CB_BLEND_AVERAGE)
		f.mode = CB__MODE_SUM;
	/* the table, then (blend modes) the colour of each index */
	cb__rgbt *table = cb_alloc(params->alloc,
				   CB__TABLE_ENTRIES * sizeof *table +
				       CB__TABLE_ENTRIES * sizeof(float[3]),
				   64);
	if (!table)
		return cb_error_set(err, CB_E_NOMEM,
				    "out of memory for the colour table");
	if (f.blend == CB_BLEND_COMPOSITE) {
		build_table(tf, params->interp, params->sample_distance, table);
	} else if (f.blend == CB_BLEND_ISO) {
		build_iso_table(tf, params->interp, params->iso, &f, table);
	} else {
		float(*colour)[3] =
		    (float(*)[3])(void *)(table + CB__TABLE_ENTRIES);
		f.stop_at = build_blend_tables(tf, params->interp, f.blend, vol,
					       table, colour);
		f.value_base = f.blend == CB_BLEND_MINIP ? f.entries - 1 : 0;
		f.value_step = f.blend == CB_BLEND_MINIP ? -1 : 1;
		f.colour = (const float(*)[3])colour;
	}
	f.table = table;
	for (int a = 0; a < 3; a++) /* the gradient in world units */
		f.grad_scale[a] = (float)(1.0 / f.spacing[a]);
	if (shaded(params))
		setup_shading(params, &f);
	if (grad_opacity(params)) {
		f.grad_opacity = 1;
		f.grad_lo = (float)params->grad_opacity_lo;
		f.grad_inv = (float)(1.0 / (params->grad_opacity_hi -
					    params->grad_opacity_lo));
	}
	f.gradients = f.shade || f.grad_opacity;
	f.slab = slab;
	if (slab && slab->rows) { /* a band of the image's rows */
		f.row0 = slab->row0;
		f.height = slab->rows;
	}

	/* Empty-space skipping, shared by every traversal and loop: the
	 * bricks whose samples are all the identity for this frame. */
	uint8_t *leap_mem = NULL;
	if (params->skip != 0 && !slab) { /* a slab's volume has no bricks */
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
	uint16_t *top = NULL;
	if (f.leap_shift && f.mode == CB__MODE_MAX) {
		top = brick_tops(vol, &f, params->alloc);
		if (!top) {
			cb_free(params->alloc, leap_mem);
			cb_free(params->alloc, table);
			return cb_error_set(err, CB_E_NOMEM,
					    "out of memory for the brick tops");
		}
		f.brick_top = top;
	}

	cb__task_stats total;
	memset(&total, 0, sizeof total);
	if (params->algo == CB_ALGO_CUBOID)
		rc = cb__render_cuboid_order(&f, params, pf, rgb, &total);
	else
		rc = cb__render_pixel_order(&f, params, pf, rgb, &total);
	cb_free(params->alloc, top);
	cb_free(params->alloc, leap_mem);
	cb_free(params->alloc, table);
	if (rc == CB_E_TOO_LARGE)
		return cb_error_set(
		    err, rc, "%s: this view's cuboids are more than %ld",
		    CB__PARAM_NAME(cuboid_budget), CB_MAX_CUBOIDS);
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
		stats->packet_visits = total.packet_visits;
		stats->cuboids_idle = total.cuboids_idle;
		stats->lane_steps = total.lane_steps;
		stats->lane_samples = total.lane_samples;
		stats->isa = f.isa;
	}
	return CB_OK;
}
