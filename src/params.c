/*
 * params.c - the render parameter table: every parameter that describes
 * the picture or its traversal, named once, and everything made from it
 * (the one parser, the range checks, the canonical form, the defaults and
 * the enum name lists). See "Render parameters" in docs/DESIGN.md.
 *
 * What is not here, on purpose: what picks the data or the bytes on the
 * wire rather than the picture (the server's volume, format and quality:
 * src/server/query.c, in rows of the same type) and what only a tool
 * has (--volume, -o, --threads, --repeat, --window; the benchmark's
 * sweeps). Those are not render parameters.
 */
#include "cuboid.h"
#include "params_internal.h"

#include <assert.h>
#include <ctype.h>
#include <errno.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* The rows read and write enum fields as int. */
_Static_assert(sizeof(cb_algo) == sizeof(int), "enum is not int-sized");
_Static_assert(sizeof(cb_interp) == sizeof(int), "enum is not int-sized");
_Static_assert(sizeof(cb_compositing) == sizeof(int), "enum is not int-sized");
_Static_assert(sizeof(cb_isa) == sizeof(int), "enum is not int-sized");
_Static_assert(sizeof(cb_blend) == sizeof(int), "enum is not int-sized");

/* Value text echoed in an error is cut to this many bytes, so that an
 * error reply cannot be inflated by the request. */
#define ECHO_MAX 40

#define STR_(x) #x
#define STR(x) STR_(x)

/* ---- the enum value lists: the only spelling of each name ------------- */

static const cb_param_value ALGO_VALUES[] = {{"pixel", CB_ALGO_PIXEL, 0},
					     {"tiled", CB_ALGO_TILED, 0},
					     {"cuboid", CB_ALGO_CUBOID, 0},
					     {NULL, 0, 0}};
static const cb_param_value INTERP_VALUES[] = {
    {"nearest", CB_INTERP_NEAREST, 0},
    {"linear", CB_INTERP_LINEAR, 0},
    {NULL, 0, 0}};
static const cb_param_value COMPOSITING_VALUES[] = {
    {"back-to-front", CB_BACK_TO_FRONT, 0},
    {"front-to-back", CB_FRONT_TO_BACK, 0},
    {NULL, 0, 0}};
static const cb_param_value BLEND_VALUES[] = {
    {"composite", CB_BLEND_COMPOSITE, 0},
    {"mip", CB_BLEND_MIP, 0},
    {"minip", CB_BLEND_MINIP, 0},
    {"average", CB_BLEND_AVERAGE, 0},
    {"iso", CB_BLEND_ISO, 0},
    {NULL, 0, 0}};
/* 0 and 1: how /render spelled skip before it had words (the viewer
 * still sends them). */
static const cb_param_value SKIP_VALUES[] = {{"auto", CB_SKIP_AUTO, 0},
					     {"off", 0, 0},
					     {"on", 1, 0},
					     {"0", 0, 1},
					     {"1", 1, 1},
					     {NULL, 0, 0}};
static const cb_param_value ISA_VALUES[] = {{"auto", CB_ISA_AUTO, 0},
					    {"scalar", CB_ISA_SCALAR, 0},
					    {"avx2", CB_ISA_AVX2, 0},
					    {"avx512", CB_ISA_AVX512, 0},
					    {NULL, 0, 0}};

/* How /render spelled ortho besides 0 and 1 before the table. */
static const cb_param_value ORTHO_SPELLINGS[] = {
    {"false", 0, 1}, {"true", 1, 1}, {NULL, 0, 0}};

#define FIELD(f) offsetof(cb_render_params, f)

/*
 * The table. Its order is the canonical order (the ETag's text, --help,
 * GET /params). Ranges are the library's: what the renderer accepts, not
 * what a server chooses to serve (its pixel limit is its own). Adding a
 * parameter: a field in cb_render_params, a row here, its use.
 */
static const cb_param PARAMS[] = {
    {.name = "az",
     .kind = CB_PARAM_NUMBER,
     .offset = FIELD(camera.azimuth_deg),
     /* far beyond any orbit, small enough that degrees -> radians stays
      * exact to the last few bits */
     .min = -1e6,
     .max = 1e6,
     .def = "0",
     .arg = "DEG",
     .help = "azimuth about the superior axis in degrees (0: the "
	     "anterior view, 90: the camera on the patient's left)"},
    {.name = "el",
     .kind = CB_PARAM_NUMBER,
     .offset = FIELD(camera.elevation_deg),
     .min = -1e6,
     .max = 1e6,
     .def = "0",
     .arg = "DEG",
     .help = "elevation toward superior in degrees (90: looking down "
	     "from above; beyond +-90 over the pole)"},
    {.name = "dist",
     .kind = CB_PARAM_NUMBER,
     .offset = FIELD(camera.distance),
     .min = 1e-3,
     .max = 1e4,
     .flags = CB_PARAM_ZERO_OK,
     .def = "0",
     .arg = "R",
     .help = "distance from the centre in bounding-sphere radii; 0: the "
	     "sphere just fills the shorter side; below 1 inside"},
    {.name = "fov",
     .kind = CB_PARAM_NUMBER,
     .offset = FIELD(camera.fov_deg),
     .min = 1,
     .max = 160,
     .def = "30",
     .arg = "DEG",
     .help = "perspective field of view across the shorter side, degrees"},
    {.name = "ortho",
     .kind = CB_PARAM_FLAG,
     .offset = FIELD(camera.orthographic),
     .values = ORTHO_SPELLINGS,
     .def = "0",
     .bare = "1",
     .arg = "0|1",
     .help = "orthographic projection"},
    {.name = "w",
     .kind = CB_PARAM_INTEGER,
     .offset = FIELD(camera.width),
     .min = 1,
     .max = CB_MAX_DIM,
     .def = "512",
     .arg = "W",
     .help = "image width in pixels"},
    {.name = "h",
     .kind = CB_PARAM_INTEGER,
     .offset = FIELD(camera.height),
     .min = 1,
     .max = CB_MAX_DIM,
     .def = "512",
     .arg = "H",
     .help = "image height in pixels"},
    {.name = "tf",
     .kind = CB_PARAM_TF,
     .offset = FIELD(tf),
     .def = "grey",
     .arg = "TF",
     .help = "transfer function"},
    {.name = "algo",
     .kind = CB_PARAM_ENUM,
     .offset = FIELD(algo),
     .values = ALGO_VALUES,
     .def = "cuboid",
     .arg = "ALGO",
     .help = "traversal (the same image in each)"},
    {.name = "interp",
     .kind = CB_PARAM_ENUM,
     .offset = FIELD(interp),
     .values = INTERP_VALUES,
     .def = "nearest",
     .arg = "I",
     .help = "sampling"},
    {.name = "compositing",
     .kind = CB_PARAM_ENUM,
     .offset = FIELD(compositing),
     .values = COMPOSITING_VALUES,
     .def = "front-to-back",
     .arg = "C",
     .help = "front-to-back (early ray termination) or back-to-front "
	     "(the paper's)"},
    {.name = "blend",
     .kind = CB_PARAM_ENUM,
     .offset = FIELD(blend),
     .values = BLEND_VALUES,
     .def = "composite",
     .arg = "B",
     .help = "composite (emission-absorption), or the TF's colour of the "
	     "ray's largest (mip), smallest (minip) or mean value (average), "
	     "or of its first crossing of the value iso, lit (iso)"},
    {.name = "iso",
     .kind = CB_PARAM_NUMBER,
     .offset = FIELD(iso),
     .min = 0,
     .max = 255,
     .def = "128",
     .arg = "V",
     .help = "blend=iso: the surface's value (the volume's 8-bit "
	     "values)"},
    {.name = "wl_level",
     .kind = CB_PARAM_NUMBER,
     .offset = FIELD(wl_level),
     .min = -255,
     .max = 510,
     .def = "127.5",
     .arg = "V",
     .help = "window/level: the window's centre (the volume's 8-bit "
	     "values; with wl_width)"},
    {.name = "wl_width",
     .kind = CB_PARAM_NUMBER,
     .offset = FIELD(wl_width),
     .min = 1,
     .max = 1020,
     .flags = CB_PARAM_ZERO_OK,
     .def = "0",
     .arg = "W",
     .help = "window/level: the window's width in 8-bit values, over "
	     "which the TF's value axis 0..255 is laid (its end colours "
	     "beyond); 0: none"},
    {.name = "crop",
     .kind = CB_PARAM_BOX,
     .offset = FIELD(crop),
     .count = 6,
     .min = 0,
     .max = CB_MAX_DIM,
     .def = "off",
     .arg = "X0,X1,Y0,Y1,Z0,Z1",
     .help = "samples only in the voxels [X0,X1) x [Y0,Y1) x [Z0,Z1) "
	     "(clamped to the volume)"},
    {.name = "clip",
     .kind = CB_PARAM_PLANES,
     .offset = FIELD(clip),
     .count = CB_MAX_CLIP_PLANES,
     .max = 1e6,
     .def = "off",
     .arg = "A,B,C,D;...",
     .help = "clip planes: samples only where A x + B y + C z + D >= 0 "
	     "for each (x, y, z in voxels)"},
    {.name = "shade",
     .kind = CB_PARAM_FLAG,
     .offset = FIELD(shading.on),
     .def = "0",
     .bare = "1",
     .arg = "0|1",
     .help = "gradient shading (Blinn-Phong, one white light) of "
	     "blend=composite"},
    {.name = "light_az",
     .kind = CB_PARAM_NUMBER,
     .offset = FIELD(shading.light_az),
     .min = -360,
     .max = 360,
     .def = "0",
     .arg = "DEG",
     .help = "shading: the light's direction from the view, degrees "
	     "toward the image's right (0, 0: a headlight)"},
    {.name = "light_el",
     .kind = CB_PARAM_NUMBER,
     .offset = FIELD(shading.light_el),
     .min = -90,
     .max = 90,
     .def = "0",
     .arg = "DEG",
     .help = "shading: the light's direction, degrees toward the image's "
	     "top"},
    {.name = "ambient",
     .kind = CB_PARAM_NUMBER,
     .offset = FIELD(shading.ambient),
     .min = 0,
     .max = 1,
     .def = "0.1",
     .arg = "K",
     .help = "shading: ambient coefficient"},
    {.name = "diffuse",
     .kind = CB_PARAM_NUMBER,
     .offset = FIELD(shading.diffuse),
     .min = 0,
     .max = 1,
     .def = "0.7",
     .arg = "K",
     .help = "shading: diffuse coefficient"},
    {.name = "specular",
     .kind = CB_PARAM_NUMBER,
     .offset = FIELD(shading.specular),
     .min = 0,
     .max = 1,
     .def = "0.2",
     .arg = "K",
     .help = "shading: specular coefficient (white light)"},
    {.name = "shininess",
     .kind = CB_PARAM_INTEGER,
     .offset = FIELD(shading.shininess),
     .min = 1,
     .max = 128,
     .def = "10",
     .arg = "N",
     .help = "shading: specular power"},
    {.name = "grad_opacity_lo",
     .kind = CB_PARAM_NUMBER,
     .offset = FIELD(grad_opacity_lo),
     .min = 0,
     .max = 10000,
     .def = "0",
     .arg = "G",
     .help = "gradient opacity: below this gradient length (8-bit "
	     "values per world unit) a composited sample is transparent "
	     "(with grad_opacity_hi)"},
    {.name = "grad_opacity_hi",
     .kind = CB_PARAM_NUMBER,
     .offset = FIELD(grad_opacity_hi),
     .min = 0,
     .max = 10000,
     .def = "0",
     .arg = "G",
     .help = "gradient opacity: from this gradient length up a sample "
	     "keeps its opacity, between the two a linear ramp; 0: off"},
    {.name = "termination",
     .kind = CB_PARAM_NUMBER,
     .offset = FIELD(termination),
     .min = 0,
     .max = 1,
     .flags = CB_PARAM_MIN_OPEN,
     .def = "0.99",
     .arg = "A",
     .help = "front to back: a ray stops at this opacity (1: never)"},
    {.name = "step",
     .kind = CB_PARAM_NUMBER,
     .offset = FIELD(sample_distance),
     .min = 0.05,
     .max = 64,
     .def = "1",
     .arg = "D",
     .help = "sample distance in voxels (opacity is corrected for it)"},
    {.name = "cuboid",
     .kind = CB_PARAM_LIST,
     .offset = FIELD(cuboid),
     .count = 3,
     .min = 1,
     .max = CB_MAX_DIM,
     .def = "auto",
     .arg = "XxYxZ",
     .help = "fixed cuboid size; auto: a shape per frame, long along the "
	     "view (cuboid_budget)"},
    {.name = "cuboid_budget",
     .kind = CB_PARAM_INTEGER,
     .offset = FIELD(cuboid_budget),
     .min = 512,
     .max = 1 << 24,
     .flags = CB_PARAM_ZERO_OK,
     .def = STR(CB_DEFAULT_CUBOID_BUDGET),
     .arg = "N",
     .help = "voxels per cuboid when its shape follows the view; 0: the "
	     "paper's fixed 128x8x8"},
    {.name = "tile",
     .kind = CB_PARAM_INTEGER,
     .offset = FIELD(tile),
     .min = 1,
     .max = 4096,
     .def = "8",
     .arg = "N",
     .help = "tile side of algo=tiled"},
    /* 64 tasks per 512 x 512 frame: cuboid order measured 0.95x the
     * frame time of 128 x 128 tiles on 2 threads (better balance) and
     * 0.97x on one (a tile's ray state, 192 KiB, stays in L2); pixel
     * and tiled order the same within noise (docs/BENCHMARKS.md). */
    {.name = "task_tile",
     .kind = CB_PARAM_INTEGER,
     .offset = FIELD(task_tile),
     .min = 1,
     .max = 4096,
     .def = "64",
     .arg = "N",
     .help = "side of the screen tiles handed to the threads"},
    /* auto, chosen per frame (cb__leap_pays): the lookups cost a little
     * (the vector loops leave most out in occupied space, the scalar
     * loop looks up every step), the jumps save many where space is
     * empty. */
    {.name = "skip",
     .kind = CB_PARAM_ENUM,
     .offset = FIELD(skip),
     .values = SKIP_VALUES,
     .def = "auto",
     .bare = "on",
     .arg = "S",
     .help = "empty-space skipping; auto: where it pays (5 % or more of "
	     "the bricks empty); the image is the same"},
    {.name = "isa",
     .kind = CB_PARAM_ENUM,
     .offset = FIELD(isa),
     .values = ISA_VALUES,
     .def = "auto",
     .arg = "ISA",
     .help = "sample loop (the same image; one the CPU lacks is an error)"},
    {.name = "paper",
     .kind = CB_PARAM_PRESET,
     .def = "0",
     .bare = "1",
     .preset = "compositing=back-to-front&termination=1&cuboid=auto&"
	       "cuboid_budget=0&skip=off&isa=scalar",
     .arg = "0|1",
     .help = "the published algorithm, under the other parameters"},
    {.name = "mip",
     .kind = CB_PARAM_PRESET,
     .def = "0",
     .bare = "1",
     .preset = "blend=mip&tf=xray&interp=linear",
     .arg = "0|1",
     .help = "maximum intensity projection: the xray TF, trilinear, under "
	     "the other parameters"},
    {.name = "ct_bone",
     .kind = CB_PARAM_PRESET,
     .def = "0",
     .bare = "1",
     .preset = "tf=ct-bone&shade=1&interp=linear",
     .arg = "0|1",
     .help = "bone from CT: the ct-bone TF, shaded, trilinear, under the "
	     "other parameters"},
};

#define NPARAMS ((int)(sizeof PARAMS / sizeof PARAMS[0]))

/* The spellings the tools and /render had before the table. An alias
 * sets a row; the table's names are the ones to use. */
static const cb_param_alias ALIASES[] = {
    {"size", "w", "h", NULL, "WxH"},
    {"cuboid-budget", "cuboid_budget", NULL, NULL, "N"},
    {"task-tile", "task_tile", NULL, NULL, "N"},
    {"no-skip", "skip", NULL, "off", NULL},
    {"scalar", "isa", NULL, "scalar", NULL},
    {"light", "light_az", "light_el", NULL, "AZ,EL"},
    {"grad_opacity", "grad_opacity_lo", "grad_opacity_hi", NULL, "LO,HI"},
};

#define NALIASES ((int)(sizeof ALIASES / sizeof ALIASES[0]))

int cb_param_count(void)
{
	return NPARAMS;
}

const cb_param *cb_param_at(int i)
{
	return i >= 0 && i < NPARAMS ? &PARAMS[i] : NULL;
}

const char *cb__param_name(size_t offset)
{
	for (int i = 0; i < NPARAMS; i++)
		if (PARAMS[i].kind != CB_PARAM_PRESET &&
		    PARAMS[i].offset == offset)
			return PARAMS[i].name;
	return "?";
}

const cb_param *cb_param_find(const char *name)
{
	for (int i = 0; name && i < NPARAMS; i++)
		if (strcmp(PARAMS[i].name, name) == 0)
			return &PARAMS[i];
	return NULL;
}

int cb_param_alias_count(void)
{
	return NALIASES;
}

const cb_param_alias *cb_param_alias_at(int i)
{
	return i >= 0 && i < NALIASES ? &ALIASES[i] : NULL;
}

const cb_param_alias *cb_param_alias_find(const char *name)
{
	for (int i = 0; name && i < NALIASES; i++)
		if (strcmp(ALIASES[i].name, name) == 0)
			return &ALIASES[i];
	return NULL;
}

int cb_param_alias_describe(const cb_param_alias *a, char *buf, size_t len)
{
	int n;
	if (a->target2)
		n = snprintf(buf, len, "the same as %s and %s at once",
			     a->target, a->target2);
	else if (a->on)
		n = snprintf(buf, len, "the same as %s=%s", a->target, a->on);
	else
		n = snprintf(buf, len, "the same as %s", a->target);
	if (n < 0 || len == 0)
		return 0;
	return (size_t)n < len ? n : (int)len - 1;
}

/* ---- enum names ------------------------------------------------------ */

static const char *name_or_unknown(const cb_param_value *values, int v)
{
	const char *s = cb__param_value_name(values, v);
	return s ? s : "?";
}

const char *cb_algo_name(cb_algo a)
{
	return name_or_unknown(ALGO_VALUES, (int)a);
}

int cb_algo_parse(const char *s, cb_algo *out)
{
	const cb_param_value *e = cb__param_value_find(ALGO_VALUES, s);
	if (!e)
		return CB_E_INVALID;
	*out = (cb_algo)e->value;
	return CB_OK;
}

const char *cb_interp_name(cb_interp i)
{
	return name_or_unknown(INTERP_VALUES, (int)i);
}

int cb_interp_parse(const char *s, cb_interp *out)
{
	const cb_param_value *e = cb__param_value_find(INTERP_VALUES, s);
	if (!e)
		return CB_E_INVALID;
	*out = (cb_interp)e->value;
	return CB_OK;
}

const char *cb_compositing_name(cb_compositing c)
{
	return name_or_unknown(COMPOSITING_VALUES, (int)c);
}

int cb_compositing_parse(const char *s, cb_compositing *out)
{
	const cb_param_value *e = cb__param_value_find(COMPOSITING_VALUES, s);
	if (!e)
		return CB_E_INVALID;
	*out = (cb_compositing)e->value;
	return CB_OK;
}

const char *cb_blend_name(cb_blend b)
{
	return name_or_unknown(BLEND_VALUES, (int)b);
}

const char *cb_isa_name(cb_isa i)
{
	return name_or_unknown(ISA_VALUES, (int)i);
}

int cb_isa_parse(const char *s, cb_isa *out)
{
	const cb_param_value *e = cb__param_value_find(ISA_VALUES, s);
	if (!e)
		return CB_E_INVALID;
	*out = (cb_isa)e->value;
	return CB_OK;
}

int cb_render_params_format(const cb_render_params *p, char *buf, size_t len)
{
	size_t used = 0;
	for (int i = 0; i < NPARAMS; i++) {
		const cb_param *row = &PARAMS[i];
		/* a preset is not a setting of its own: what it set is in
		 * the other rows */
		if (row->kind == CB_PARAM_PRESET)
			continue;
		int n = cb__param_fitted(snprintf(buf + used, len - used,
						  "%s%s=", used ? "&" : "",
						  row->name),
					 len - used);
		if (n < 0)
			return -1;
		used += (size_t)n;
		n = cb_param_format(row, p, buf + used, len - used);
		if (n < 0)
			return -1;
		used += (size_t)n;
	}
	return (int)used;
}

/* ---- setting --------------------------------------------------------- */

static void apply_preset(const cb_param *row, cb_render_params *p, cb_tf *tf);

/* Sets row from v, with name (the row's or an alias's) in messages. */
static int set_row(cb_render_params *p, cb_tf *tf, const cb_param *row,
		   const char *name, const char *v, cb_error *err)
{
	if (!v)
		return cb_error_set(err, CB_E_INVALID, "%s: has no value",
				    name);
	if (row->kind == CB_PARAM_TF) {
		if (!tf)
			return cb_error_set(err, CB_E_INVALID,
					    "%s: no storage for a transfer "
					    "function",
					    name);
		cb_error e = {0};
		if (cb_tf_parse(v, tf, &e) != CB_OK) {
			/* cb_tf_parse's messages start with "tf:" */
			if (strcmp(name, "tf") == 0)
				return cb_error_set(err, CB_E_INVALID, "%s",
						    e.message);
			return cb_error_set(err, CB_E_INVALID, "%s: %s", name,
					    e.message);
		}
		p->tf = tf;
		return CB_OK;
	}
	if (row->kind == CB_PARAM_PRESET) {
		int on;
		int rc = cb__param_parse_flag(row, name, v, &on, err);
		if (rc == CB_OK && on)
			apply_preset(row, p, tf);
		return rc;
	}
	return cb__param_parse_as(row, name, p, v, err);
}

/* The rows name sets: 1 or 2 (an alias of two), 0 when unknown. */
static int resolve(const char *name, const cb_param *rows[2],
		   const cb_param_alias **alias)
{
	*alias = NULL;
	rows[0] = cb_param_find(name);
	if (rows[0])
		return 1;
	const cb_param_alias *a = cb_param_alias_find(name);
	if (!a)
		return 0;
	*alias = a;
	rows[0] = cb_param_find(a->target);
	rows[1] = a->target2 ? cb_param_find(a->target2) : NULL;
	assert(rows[0] && (!a->target2 || rows[1])); /* test_params */
	return rows[1] ? 2 : 1;
}

int cb_render_params_set(cb_render_params *p, cb_tf *tf, const char *name,
			 const char *value, cb_error *err)
{
	const cb_param *rows[2];
	const cb_param_alias *a;
	const int n = resolve(name, rows, &a);
	if (n == 0)
		return cb_error_set(err, CB_E_INVALID,
				    "unknown parameter '%.*s'", ECHO_MAX,
				    name ? name : "(null)");
	if (!value)
		return cb_error_set(err, CB_E_INVALID, "%s: has no value",
				    name);
	/* Set a copy, so that p is unchanged on error (a two-row alias
	 * could fail half way). */
	cb_render_params q = *p;
	int rc;
	if (a && a->target2) {
		/* AxB, or A,B (light's spelling) */
		const char *x = strpbrk(value, "x,");
		char first[32];
		if (!x || (size_t)(x - value) >= sizeof first)
			return cb_error_set(
			    err, CB_E_INVALID, "%s: '%.*s' is not %s", name,
			    ECHO_MAX, value, a->arg ? a->arg : "AxB");
		memcpy(first, value, (size_t)(x - value));
		first[x - value] = '\0';
		rc = set_row(&q, tf, rows[0], name, first, err);
		if (rc == CB_OK)
			rc = set_row(&q, tf, rows[1], name, x + 1, err);
	} else if (a && a->on) {
		int on;
		rc = cb__param_parse_flag(NULL, name, value, &on, err);
		if (rc == CB_OK)
			rc = set_row(&q, tf, rows[0], name,
				     on ? a->on : rows[0]->def, err);
	} else {
		rc = set_row(&q, tf, rows[0], name, value, err);
	}
	if (rc == CB_OK)
		*p = q;
	return rc;
}

int cb_render_params_set_list(cb_render_params *p, cb_tf *tf, int n,
			      const char *const *names,
			      const char *const *values, cb_error *err)
{
	/* which pair set each row first, to name both in a repeat */
	int by[NPARAMS];
	for (int r = 0; r < NPARAMS; r++)
		by[r] = -1;
	for (int i = 0; i < n; i++) {
		const cb_param *rows[2];
		const cb_param_alias *a;
		const int k = resolve(names[i], rows, &a);
		if (k == 0)
			return cb_error_set(
			    err, CB_E_INVALID, "unknown parameter '%.*s'",
			    ECHO_MAX, names[i] ? names[i] : "(null)");
		if (!values[i])
			return cb_error_set(err, CB_E_INVALID,
					    "%s: has no value", names[i]);
		for (int j = 0; j < k; j++) {
			const int r = (int)(rows[j] - PARAMS);
			if (by[r] < 0) {
				by[r] = i;
				continue;
			}
			if (strcmp(names[by[r]], names[i]) == 0)
				return cb_error_set(err, CB_E_INVALID,
						    "%s: given more than once",
						    names[i]);
			return cb_error_set(err, CB_E_INVALID,
					    "%s: sets %s, given already as %s",
					    names[i], rows[j]->name,
					    names[by[r]]);
		}
	}
	for (int pass = 0; pass < 2; pass++)
		for (int i = 0; i < n; i++) {
			const cb_param *row = cb_param_find(names[i]);
			const int preset = row && row->kind == CB_PARAM_PRESET;
			if (preset != (pass == 0))
				continue;
			int rc = cb_render_params_set(p, tf, names[i],
						      values[i], err);
			if (rc)
				return rc;
		}
	return CB_OK;
}

/* ---- defaults -------------------------------------------------------- */

void cb_render_params_default(cb_render_params *p)
{
	memset(p, 0, sizeof *p);
	for (int i = 0; i < NPARAMS; i++) {
		const cb_param *row = &PARAMS[i];
		/* tf: NULL is the default preset; a preset is off */
		if (row->kind == CB_PARAM_TF || row->kind == CB_PARAM_PRESET)
			continue;
		int rc = cb_param_parse(row, p, row->def, NULL);
		assert(rc == CB_OK); /* test_params parses every default */
		(void)rc;
	}
}

void cb_render_params_paper(cb_render_params *p)
{
	apply_preset(cb_param_find("paper"), p, NULL);
}

/* Sets the rows a preset row names (tf: the storage a preset's TF is
 * parsed into; NULL for a preset that sets none). */
static void apply_preset(const cb_param *row, cb_render_params *p, cb_tf *tf)
{
	assert(row && row->preset);
	char buf[256];
	snprintf(buf, sizeof buf, "%s", row->preset);
	/* The preset's own rows: none is a preset, so this cannot recurse. */
	for (char *save = NULL, *pair = strtok_r(buf, "&", &save); pair;
	     pair = strtok_r(NULL, "&", &save)) {
		char *eq = strchr(pair, '=');
		assert(eq);
		if (!eq)
			continue;
		*eq = '\0';
		int rc = cb_render_params_set(p, tf, pair, eq + 1, NULL);
		assert(rc == CB_OK); /* test_params applies every preset */
		(void)rc;
	}
}
