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
     .help = "azimuth about z in degrees (0: camera on -y, 90: on +x)"},
    {.name = "el",
     .kind = CB_PARAM_NUMBER,
     .offset = FIELD(camera.elevation_deg),
     .min = -1e6,
     .max = 1e6,
     .def = "0",
     .arg = "DEG",
     .help = "elevation toward +z in degrees (90: looking down; beyond "
	     "+-90 over the pole)"},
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
	     "ray's largest (mip), smallest (minip) or mean value (average)"},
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

const char *cb_param_kind_name(cb_param_kind k)
{
	static const char *const names[] = {"number", "integer", "enum",
					    "flag",   "list",	 "tf",
					    "string", "preset"};
	return (unsigned)k < sizeof names / sizeof names[0] ? names[k] : "?";
}

/* ---- enum names ------------------------------------------------------ */

/* The first (canonical) name of value v in values, or NULL. */
static const char *value_name(const cb_param_value *values, int v)
{
	for (const cb_param_value *e = values; e->name; e++)
		if (!e->alias && e->value == v)
			return e->name;
	return NULL;
}

/* The entry spelled s (an alias too), or NULL. */
static const cb_param_value *value_find(const cb_param_value *values,
					const char *s)
{
	for (const cb_param_value *e = values; s && e->name; e++)
		if (strcmp(e->name, s) == 0)
			return e;
	return NULL;
}

static const char *name_or_unknown(const cb_param_value *values, int v)
{
	const char *s = value_name(values, v);
	return s ? s : "?";
}

const char *cb_algo_name(cb_algo a)
{
	return name_or_unknown(ALGO_VALUES, (int)a);
}

int cb_algo_parse(const char *s, cb_algo *out)
{
	const cb_param_value *e = value_find(ALGO_VALUES, s);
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
	const cb_param_value *e = value_find(INTERP_VALUES, s);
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
	const cb_param_value *e = value_find(COMPOSITING_VALUES, s);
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
	const cb_param_value *e = value_find(ISA_VALUES, s);
	if (!e)
		return CB_E_INVALID;
	*out = (cb_isa)e->value;
	return CB_OK;
}

/* ---- ranges ---------------------------------------------------------- */

/* Appends printf output to buf at *used, never past len (truncates). */
static void append(char *buf, size_t len, size_t *used, const char *fmt, ...)
    __attribute__((format(printf, 4, 5)));

static void append(char *buf, size_t len, size_t *used, const char *fmt, ...)
{
	if (*used >= len)
		return;
	va_list ap;
	va_start(ap, fmt);
	int n = vsnprintf(buf + *used, len - *used, fmt, ap);
	va_end(ap);
	if (n > 0)
		*used += (size_t)n < len - *used ? (size_t)n : len - *used - 1;
}

int cb_param_range(const cb_param *row, char *buf, size_t len)
{
	size_t used = 0;
	if (len)
		buf[0] = '\0';
	/* %.15g: the table's bounds as written (1000000, not 1e+06). */
	switch (row->kind) {
	case CB_PARAM_NUMBER:
	case CB_PARAM_INTEGER:
		if (row->flags & CB_PARAM_ZERO_OK)
			append(buf, len, &used, "0 or ");
		if (row->flags & CB_PARAM_MIN_OPEN)
			append(buf, len, &used, "(%.15g, %.15g]", row->min,
			       row->max);
		else
			append(buf, len, &used, "%.15g..%.15g", row->min,
			       row->max);
		break;
	case CB_PARAM_ENUM:
		for (const cb_param_value *e = row->values; e->name; e++)
			if (!e->alias)
				append(buf, len, &used, "%s%s",
				       e == row->values ? "" : ", ", e->name);
		break;
	case CB_PARAM_FLAG:
	case CB_PARAM_PRESET:
		append(buf, len, &used, "0 or 1");
		break;
	case CB_PARAM_LIST:
		append(buf, len, &used, "%s with sides %.15g..%.15g, or auto",
		       row->arg, row->min, row->max);
		break;
	case CB_PARAM_TF:
		append(buf, len, &used, "a preset (");
		for (int i = 0; i < cb_tf_preset_count(); i++)
			append(buf, len, &used, "%s%s", i ? ", " : "",
			       cb_tf_preset_name(i));
		append(buf, len, &used,
		       ") or V:R,G,B,A;... with V 0..255 "
		       "increasing, R,G,B,A 0..1");
		break;
	case CB_PARAM_STRING:
		append(buf, len, &used, "1..%.15g bytes", row->max);
		break;
	}
	return (int)used;
}

/* Whether x is allowed by row's number range. */
static int in_range(const cb_param *row, double x)
{
	if (x == 0 && (row->flags & CB_PARAM_ZERO_OK))
		return 1;
	if (row->flags & CB_PARAM_MIN_OPEN)
		return x > row->min && x <= row->max;
	return x >= row->min && x <= row->max;
}

/* CB_E_INVALID with "NAME: 'VALUE' <what> <row's range>". */
static int bad_value(cb_error *err, const cb_param *row, const char *name,
		     const char *value, const char *what)
{
	char range[400];
	cb_param_range(row, range, sizeof range);
	return cb_error_set(err, CB_E_INVALID, "%s: '%.*s' %s %s", name,
			    ECHO_MAX, value, what, range);
}

/* ---- parsing --------------------------------------------------------- */

/* 1 when v is a plain decimal number: [+-] digits [. digits] [e [+-]
 * digits], at least one digit before the exponent. strtod alone would
 * also take hex floats ("0x1p4" = 16), "infinity" and "nan(...)": a
 * client that sends those has a bug to hear about, not a frame. */
static int is_decimal(const char *v)
{
	const char *s = v;
	if (*s == '+' || *s == '-')
		s++;
	int digits = 0;
	while (isdigit((unsigned char)*s))
		s++, digits++;
	if (*s == '.') {
		s++;
		while (isdigit((unsigned char)*s))
			s++, digits++;
	}
	if (!digits)
		return 0;
	if (*s == 'e' || *s == 'E') {
		s++;
		if (*s == '+' || *s == '-')
			s++;
		if (!isdigit((unsigned char)*s))
			return 0;
		while (isdigit((unsigned char)*s))
			s++;
	}
	return *s == '\0';
}

/* A strict finite double (no overflow, no underflow to a denormal). */
static int parse_number(const cb_param *row, const char *name, const char *v,
			double *out, cb_error *err)
{
	if (!is_decimal(v))
		return bad_value(err, row, name, v,
				 "is not a decimal number in");
	errno = 0;
	char *end;
	double d = strtod(v, &end);
	if (*end != '\0' || errno == ERANGE || !isfinite(d))
		return bad_value(err, row, name, v, "is out of range");
	if (!in_range(row, d))
		return bad_value(err, row, name, v, "is out of range");
	*out = d == 0 ? 0.0 : d; /* -0 and 0 are one frame: one ETag */
	return CB_OK;
}

/* A whole decimal number: digits only ('-' first where min < 0), at most
 * 9 of them, so no int overflows. */
static int parse_whole(const char *v, int allow_minus, long *out)
{
	const char *s = v;
	int neg = allow_minus && *s == '-';
	s += neg;
	size_t n = strlen(s);
	if (n == 0 || n > 9)
		return -1;
	for (size_t i = 0; i < n; i++)
		if (!isdigit((unsigned char)s[i]))
			return -1;
	long x = strtol(s, NULL, 10);
	*out = neg ? -x : x;
	return 0;
}

static int parse_integer(const cb_param *row, const char *name, const char *v,
			 int *out, cb_error *err)
{
	long x;
	if (parse_whole(v, row->min < 0, &x) != 0)
		return bad_value(err, row, name, v,
				 strlen(v) > 9 ? "is out of range"
					       : "is not a whole number in");
	if (!in_range(row, (double)x))
		return bad_value(err, row, name, v, "is out of range");
	*out = (int)x;
	return CB_OK;
}

/* 0 or 1, or another spelling that the row lists (values, all aliases:
 * ortho's true and false), nothing else: a flag spelled "yes" is more
 * likely a mistake than a wish. row may be NULL (no other spellings). */
static int parse_flag(const cb_param *row, const char *name, const char *v,
		      int *out, cb_error *err)
{
	const cb_param_value *e =
	    row && row->values ? value_find(row->values, v) : NULL;
	if (strcmp(v, "0") == 0 || strcmp(v, "1") == 0)
		*out = v[0] == '1';
	else if (e)
		*out = e->value;
	else
		return cb_error_set(err, CB_E_INVALID,
				    "%s: '%.*s' is not 0 or 1", name, ECHO_MAX,
				    v);
	return CB_OK;
}

/* count sides joined by 'x' (each in the row's range), or "auto" (all
 * 0). A partly zero list is refused: cb_render_params.cuboid is all 0
 * or a size. */
static int parse_list(const cb_param *row, const char *name, const char *v,
		      int *out, cb_error *err)
{
	int tmp[8];
	assert(row->count >= 1 && row->count <= 8);
	if (strcmp(v, "auto") == 0) {
		memset(out, 0, (size_t)row->count * sizeof *out);
		return CB_OK;
	}
	const char *s = v;
	for (int a = 0; a < row->count; a++) {
		long x = 0;
		int digits = 0;
		while (isdigit((unsigned char)*s) && digits < 9) {
			x = x * 10 + (*s - '0');
			s++;
			digits++;
		}
		if (!digits || x < row->min || x > row->max ||
		    *s != (a + 1 < row->count ? 'x' : '\0'))
			return bad_value(err, row, name, v, "is not");
		tmp[a] = (int)x;
		s += a + 1 < row->count;
	}
	memcpy(out, tmp, (size_t)row->count * sizeof *out);
	return CB_OK;
}

/* cb_param_parse with the name to put in messages (an alias's). */
static int parse_as(const cb_param *row, const char *name, void *base,
		    const char *v, cb_error *err)
{
	char *field = (char *)base + row->offset;
	if (!v)
		return cb_error_set(err, CB_E_INVALID, "%s: has no value",
				    name);
	switch (row->kind) {
	case CB_PARAM_NUMBER:
		return parse_number(row, name, v, (double *)(void *)field, err);
	case CB_PARAM_INTEGER:
		return parse_integer(row, name, v, (int *)(void *)field, err);
	case CB_PARAM_ENUM: {
		const cb_param_value *e = value_find(row->values, v);
		if (!e)
			return bad_value(err, row, name, v, "is not one of");
		*(int *)(void *)field = e->value;
		return CB_OK;
	}
	case CB_PARAM_FLAG:
		return parse_flag(row, name, v, (int *)(void *)field, err);
	case CB_PARAM_LIST:
		return parse_list(row, name, v, (int *)(void *)field, err);
	case CB_PARAM_STRING: {
		const size_t n = strlen(v);
		if (n == 0 || n > (size_t)row->max)
			return bad_value(err, row, name, v, "is not");
		memcpy(field, v, n + 1);
		return CB_OK;
	}
	case CB_PARAM_TF:
	case CB_PARAM_PRESET:
		break;
	}
	return cb_error_set(err, CB_E_INVALID,
			    "%s: a %s parameter is set by "
			    "cb_render_params_set",
			    name, cb_param_kind_name(row->kind));
}

int cb_param_parse(const cb_param *row, void *base, const char *value,
		   cb_error *err)
{
	return parse_as(row, row->name, base, value, err);
}

/* ---- checking -------------------------------------------------------- */

/* Whether the field holds a value row allows (the parser's rule for a
 * value set in code); the value as text in val for the message. */
static int field_ok(const cb_param *row, const char *field, char *val,
		    size_t len)
{
	const int *ip = (const int *)(const void *)field;
	switch (row->kind) {
	case CB_PARAM_NUMBER: {
		const double x = *(const double *)(const void *)field;
		snprintf(val, len, "%.17g", x);
		return in_range(row, x); /* NaN: no */
	}
	case CB_PARAM_INTEGER:
		snprintf(val, len, "%d", *ip);
		return in_range(row, *ip);
	case CB_PARAM_ENUM:
		snprintf(val, len, "%d", *ip);
		return value_name(row->values, *ip) != NULL;
	case CB_PARAM_FLAG:
		snprintf(val, len, "%d", *ip);
		return *ip == 0 || *ip == 1;
	case CB_PARAM_LIST: {
		const int *x = ip;
		int zeros = 0, bad = 0;
		size_t used = 0;
		for (int a = 0; a < row->count; a++) {
			zeros += x[a] == 0;
			bad +=
			    x[a] != 0 && (x[a] < row->min || x[a] > row->max);
			append(val, len, &used, "%s%d", a ? "x" : "", x[a]);
		}
		/* all 0 (auto) or a size: never partly zero */
		return !bad && (zeros == 0 || zeros == row->count);
	}
	case CB_PARAM_STRING: {
		const size_t n = strnlen(field, (size_t)row->max + 1);
		snprintf(val, len, "%zu bytes", n);
		return n >= 1 && n <= (size_t)row->max;
	}
	case CB_PARAM_TF:
	case CB_PARAM_PRESET:
		break;
	}
	return 1;
}

int cb_param_check(const cb_param *row, const void *base, cb_error *err)
{
	const char *field = (const char *)base + row->offset;
	if (row->kind == CB_PARAM_TF) {
		const cb_tf *tf = *(const cb_tf *const *)(const void *)field;
		if (tf && (tf->count < 1 || tf->count > CB_TF_MAX_POINTS))
			return cb_error_set(err, CB_E_INVALID,
					    "%s: %d control points (1..%d "
					    "allowed)",
					    row->name, tf->count,
					    CB_TF_MAX_POINTS);
		return CB_OK;
	}
	char val[64];
	if (field_ok(row, field, val, sizeof val))
		return CB_OK;
	/* the range text only now: cb_render checks every frame */
	char range[400];
	cb_param_range(row, range, sizeof range);
	const char *what = "not";
	if (row->kind == CB_PARAM_NUMBER || row->kind == CB_PARAM_INTEGER)
		what = "out of range";
	else if (row->kind == CB_PARAM_ENUM)
		what = "not one of";
	return cb_error_set(err, CB_E_INVALID, "%s: %s is %s %s", row->name,
			    val, what, range);
}

/* ---- formatting ------------------------------------------------------ */

/* snprintf's length, or -1 when it did not fit. */
static int fitted(int n, size_t len)
{
	return n < 0 || (size_t)n >= len ? -1 : n;
}

int cb_param_format(const cb_param *row, const void *base, char *buf,
		    size_t len)
{
	const char *field = (const char *)base + row->offset;
	switch (row->kind) {
	case CB_PARAM_NUMBER:
		/* %.17g round-trips a double exactly */
		return fitted(snprintf(buf, len, "%.17g",
				       *(const double *)(const void *)field),
			      len);
	case CB_PARAM_INTEGER:
	case CB_PARAM_FLAG:
		return fitted(
		    snprintf(buf, len, "%d", *(const int *)(const void *)field),
		    len);
	case CB_PARAM_ENUM: {
		const int x = *(const int *)(const void *)field;
		const char *s = value_name(row->values, x);
		return fitted(s ? snprintf(buf, len, "%s", s)
				: snprintf(buf, len, "%d", x),
			      len);
	}
	case CB_PARAM_LIST: {
		const int *x = (const int *)(const void *)field;
		int zeros = 0;
		for (int a = 0; a < row->count; a++)
			zeros += x[a] == 0;
		if (zeros == row->count)
			return fitted(snprintf(buf, len, "auto"), len);
		size_t used = 0;
		for (int a = 0; a < row->count; a++) {
			int n = fitted(snprintf(buf + used, len - used, "%s%d",
						a ? "x" : "", x[a]),
				       len - used);
			if (n < 0)
				return -1;
			used += (size_t)n;
		}
		return (int)used;
	}
	case CB_PARAM_TF: {
		/* The points, not the name: "grey" and its spelled-out
		 * spec are the same frame. */
		const cb_tf *tf = *(const cb_tf *const *)(const void *)field;
		cb_tf grey;
		if (!tf) {
			if (cb_tf_parse("grey", &grey, NULL) != CB_OK)
				return -1;
			tf = &grey;
		}
		return cb_tf_format(tf, buf, len);
	}
	case CB_PARAM_STRING:
		return fitted(snprintf(buf, len, "%s", field), len);
	case CB_PARAM_PRESET:
		return fitted(snprintf(buf, len, "0"), len);
	}
	return -1;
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
		int n = fitted(snprintf(buf + used, len - used,
					"%s%s=", used ? "&" : "", row->name),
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
		int rc = parse_flag(row, name, v, &on, err);
		if (rc == CB_OK && on)
			apply_preset(row, p, tf);
		return rc;
	}
	return parse_as(row, name, p, v, err);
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
		const char *x = strchr(value, 'x');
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
		rc = parse_flag(NULL, name, value, &on, err);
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
