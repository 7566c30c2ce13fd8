/*
 * query.c - /render query parsing and validation (see query.h).
 *
 * Strictness is deliberate: a parameter the server does not know is far
 * more likely a typo ("azz=30") than something to ignore, and a frame
 * silently rendered with the default instead is a bug report waiting to
 * happen. Hence 400 for unknown, repeated and malformed parameters.
 */
#include "server/query.h"

#include "server/http.h"

#include <assert.h>
#include <ctype.h>
#include <errno.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* Client-supplied text is echoed in error messages, cut to this many
 * bytes so an error reply cannot be inflated by the request. */
#define ECHO_MAX 40

static int fail(char *err, size_t errlen, int status, const char *fmt, ...)
    __attribute__((format(printf, 4, 5)));

static int fail(char *err, size_t errlen, int status, const char *fmt, ...)
{
	va_list ap;
	va_start(ap, fmt);
	vsnprintf(err, errlen, fmt, ap);
	va_end(ap);
	return status;
}

int query_split(const char *raw, query_list *out, char *err, size_t errlen)
{
	assert(raw && out);
	out->n = 0;
	size_t rawlen = strlen(raw);
	if (rawlen > QUERY_MAX_LEN)
		return fail(err, errlen, 400, "query: longer than %d bytes",
			    QUERY_MAX_LEN);
	char *o = out->buf;
	size_t room = sizeof out->buf;
	const char *s = raw;
	while (*s) {
		const char *amp = strchr(s, '&');
		size_t seglen = amp ? (size_t)(amp - s) : strlen(s);
		if (seglen > 0) {
			if (out->n >= QUERY_MAX_PARAMS)
				return fail(err, errlen, 400,
					    "query: more than %d parameters",
					    QUERY_MAX_PARAMS);
			const char *eq = memchr(s, '=', seglen);
			size_t klen = eq ? (size_t)(eq - s) : seglen;
			long kn = http_unescape(s, klen, 1, o, room);
			if (kn < 0)
				return fail(err, errlen, 400,
					    "query: malformed escape or NUL "
					    "byte in a parameter name");
			if (kn == 0)
				return fail(err, errlen, 400,
					    "query: a parameter has an empty "
					    "name");
			out->items[out->n].key = o;
			o += kn + 1;
			room -= (size_t)kn + 1;
			out->items[out->n].value = NULL;
			if (eq) {
				long vn = http_unescape(
				    eq + 1, seglen - klen - 1, 1, o, room);
				if (vn < 0)
					return fail(err, errlen, 400,
						    "%.*s: malformed escape or "
						    "NUL byte in the value",
						    ECHO_MAX,
						    out->items[out->n].key);
				out->items[out->n].value = o;
				o += vn + 1;
				room -= (size_t)vn + 1;
			}
			out->n++;
		}
		if (!amp)
			break;
		s = amp + 1;
	}
	return 0;
}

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

/* Strict finite double: the whole string in plain decimal, no NaN/inf,
 * no overflow or underflow to a denormal. */
static int parse_double(const char *name, const char *v, double *out, char *err,
			size_t errlen)
{
	if (!*v || isspace((unsigned char)*v))
		return fail(err, errlen, 400, "%s: empty or not a number",
			    name);
	errno = 0;
	char *end;
	double d = strtod(v, &end);
	if (*end == '\0' && !isfinite(d))
		return fail(err, errlen, 400,
			    "%s: '%.*s' is not a finite number", name, ECHO_MAX,
			    v);
	if (*end != '\0' || !is_decimal(v))
		return fail(err, errlen, 400,
			    "%s: '%.*s' is not a decimal number", name,
			    ECHO_MAX, v);
	if (errno == ERANGE)
		return fail(err, errlen, 400, "%s: '%.*s' is out of range",
			    name, ECHO_MAX, v);
	*out = d == 0 ? 0.0 : d; /* -0 and 0 are one frame: one ETag */
	return 0;
}

/* Strict decimal integer in lo..hi: digits only (no sign, no space). */
static int parse_int(const char *name, const char *v, long lo, long hi,
		     long *out, char *err, size_t errlen)
{
	size_t n = strlen(v);
	if (n == 0)
		return fail(err, errlen, 400, "%s: empty", name);
	for (size_t i = 0; i < n; i++)
		if (!isdigit((unsigned char)v[i]))
			return fail(err, errlen, 400,
				    "%s: '%.*s' is not a whole number", name,
				    ECHO_MAX, v);
	/* More digits than any long in range could have: overflow. */
	if (n > 9)
		return fail(err, errlen, 400,
			    "%s: '%.*s' is out of range %ld..%ld", name,
			    ECHO_MAX, v, lo, hi);
	long x = strtol(v, NULL, 10);
	if (x < lo || x > hi)
		return fail(err, errlen, 400,
			    "%s: %ld is out of range %ld..%ld", name, x, lo,
			    hi);
	*out = x;
	return 0;
}

/* 0 or 1, nothing else: a flag spelled "yes" is more likely a mistake
 * than a wish. */
static int parse_flag(const char *name, const char *v, int *out, char *err,
		      size_t errlen)
{
	if (strcmp(v, "0") == 0 || strcmp(v, "1") == 0) {
		*out = v[0] == '1';
		return 0;
	}
	return fail(err, errlen, 400, "%s: '%.*s' is not 0 or 1", name,
		    ECHO_MAX, v);
}

/* "XxYxZ" with every side 1..CB_MAX_DIM, or "auto" (0x0x0: the shape is
 * chosen per frame from the view direction). A partly zero shape has no
 * meaning in the library, so it is refused here. */
static int parse_cuboid(const char *v, int out[3], char *err, size_t errlen)
{
	if (strcmp(v, "auto") == 0) {
		out[0] = out[1] = out[2] = 0;
		return 0;
	}
	const char *s = v;
	for (int a = 0; a < 3; a++) {
		long x = 0;
		int digits = 0;
		while (isdigit((unsigned char)*s) && digits < 6) {
			x = x * 10 + (*s - '0');
			s++;
			digits++;
		}
		if (!digits || x < 1 || x > CB_MAX_DIM ||
		    *s != (a < 2 ? 'x' : '\0'))
			return fail(err, errlen, 400,
				    "cuboid: '%.*s' is not XxYxZ with sides "
				    "1..%d, or auto",
				    ECHO_MAX, v, CB_MAX_DIM);
		out[a] = (int)x;
		if (a < 2)
			s++;
	}
	return 0;
}

enum {
	P_VOLUME,
	P_AZ,
	P_EL,
	P_DIST,
	P_FOV,
	P_ORTHO,
	P_W,
	P_H,
	P_TF,
	P_ALGO,
	P_INTERP,
	P_FORMAT,
	P_QUALITY,
	P_STEP,
	P_COMPOSITING,
	P_TERMINATION,
	P_SKIP,
	P_SCALAR,
	P_PAPER,
	P_CUBOID,
	P_CUBOID_BUDGET,
	P_ISA,
	P_COUNT
};

static const char *const PARAM_NAMES[P_COUNT] = {
    "volume",	     "az",     "el",	  "dist",  "fov",
    "ortho",	     "w",      "h",	  "tf",	   "algo",
    "interp",	     "format", "quality", "step",  "compositing",
    "termination",   "skip",   "scalar",  "paper", "cuboid",
    "cuboid_budget", "isa",
};

static int param_index(const char *key)
{
	for (int i = 0; i < P_COUNT; i++)
		if (strcmp(key, PARAM_NAMES[i]) == 0)
			return i;
	return -1;
}

/* Applies one known parameter; returns 0 or 400. */
static int apply(int which, const char *v, render_query *rq, char *err,
		 size_t errlen)
{
	const char *name = PARAM_NAMES[which];
	cb_camera *c = &rq->params.camera;
	long n;
	int rc = 0;
	switch (which) {
	case P_VOLUME:
		if (!*v || strlen(v) >= sizeof rq->volume)
			return fail(err, errlen, 400,
				    "volume: empty or longer than %zu bytes",
				    sizeof rq->volume - 1);
		memcpy(rq->volume, v, strlen(v) + 1);
		return 0;
	case P_AZ:
		return parse_double(name, v, &c->azimuth_deg, err, errlen);
	case P_EL:
		return parse_double(name, v, &c->elevation_deg, err, errlen);
	case P_DIST:
		return parse_double(name, v, &c->distance, err, errlen);
	case P_FOV:
		return parse_double(name, v, &c->fov_deg, err, errlen);
	case P_STEP:
		return parse_double(name, v, &rq->params.sample_distance, err,
				    errlen);
	case P_ORTHO:
		if (strcmp(v, "1") == 0 || strcmp(v, "true") == 0)
			c->orthographic = 1;
		else if (strcmp(v, "0") == 0 || strcmp(v, "false") == 0)
			c->orthographic = 0;
		else
			return fail(err, errlen, 400,
				    "ortho: '%.*s' is not 0, 1, true or false",
				    ECHO_MAX, v);
		return 0;
	case P_W:
	case P_H:
		rc = parse_int(name, v, 1, CB_MAX_DIM, &n, err, errlen);
		if (rc == 0 && which == P_W)
			c->width = (int)n;
		else if (rc == 0)
			c->height = (int)n;
		return rc;
	case P_QUALITY:
		rc = parse_int(name, v, 1, 100, &n, err, errlen);
		if (rc == 0)
			rq->quality = (int)n;
		return rc;
	case P_TF: {
		cb_error e = {0};
		if (cb_tf_parse(v, &rq->tf, &e) != CB_OK) {
			/* The library's messages start with "tf:" already. */
			if (strncmp(e.message, "tf:", 3) == 0)
				return fail(err, errlen, 400, "%s", e.message);
			return fail(err, errlen, 400, "tf: %s", e.message);
		}
		return 0;
	}
	case P_ALGO:
		if (cb_algo_parse(v, &rq->params.algo) != CB_OK)
			return fail(err, errlen, 400,
				    "algo: '%.*s' is not pixel, tiled or "
				    "cuboid",
				    ECHO_MAX, v);
		return 0;
	case P_INTERP:
		if (cb_interp_parse(v, &rq->params.interp) != CB_OK)
			return fail(err, errlen, 400,
				    "interp: '%.*s' is not nearest or linear",
				    ECHO_MAX, v);
		return 0;
	case P_FORMAT:
		if (strcmp(v, "png") == 0)
			rq->format = QUERY_PNG;
		else if (strcmp(v, "jpeg") == 0 || strcmp(v, "jpg") == 0)
			rq->format = QUERY_JPEG;
		else
			return fail(err, errlen, 400,
				    "format: '%.*s' is not png or jpeg",
				    ECHO_MAX, v);
		return 0;
	case P_COMPOSITING:
		if (cb_compositing_parse(v, &rq->params.compositing) != CB_OK)
			return fail(err, errlen, 400,
				    "compositing: '%.*s' is not front-to-back "
				    "or back-to-front",
				    ECHO_MAX, v);
		return 0;
	case P_TERMINATION: {
		double t;
		rc = parse_double(name, v, &t, err, errlen);
		if (rc)
			return rc;
		if (!(t > 0.0 && t <= 1.0))
			return fail(err, errlen, 400,
				    "termination: %g is not an opacity in "
				    "(0, 1] (1 = never stop early)",
				    t);
		rq->params.termination = t;
		return 0;
	}
	case P_SKIP:
		/* auto: per frame where it pays (the default) */
		if (strcmp(v, "auto") == 0) {
			rq->params.skip = CB_SKIP_AUTO;
			return 0;
		}
		return parse_flag(name, v, &rq->params.skip, err, errlen);
	case P_SCALAR: {
		/* 1: the same as isa=scalar, and it wins over isa whatever
		 * their order, as when it was a field of its own */
		int on;
		rc = parse_flag(name, v, &on, err, errlen);
		if (rc == 0 && on)
			rq->scalar = 1;
		return rc;
	}
	case P_ISA:
		/* One the CPU lacks is refused later, by the library's check
		 * (400 naming isa). */
		if (cb_isa_parse(v, &rq->params.isa) != CB_OK)
			return fail(err, errlen, 400,
				    "isa: '%.*s' is not auto, scalar, avx2 or "
				    "avx512",
				    ECHO_MAX, v);
		return 0;
	case P_PAPER: {
		/* Applied before the loop (see render_query_parse); here
		 * only validated. */
		int flag;
		return parse_flag(name, v, &flag, err, errlen);
	}
	case P_CUBOID:
		return parse_cuboid(v, rq->params.cuboid, err, errlen);
	case P_CUBOID_BUDGET:
		/* 0 = the paper's fixed 128 x 8 x 8; else voxels per cuboid
		 * whose shape follows the view. */
		rc = parse_int(name, v, 0, 1 << 24, &n, err, errlen);
		if (rc == 0 && n != 0 && n < 512)
			return fail(err, errlen, 400,
				    "cuboid_budget: %ld is not 0 (the paper's "
				    "fixed shape) or within 512..%d",
				    n, 1 << 24);
		if (rc == 0)
			rq->params.cuboid_budget = (int)n;
		return rc;
	default:
		assert(0 && "parameter without a rule");
		return 400;
	}
}

int render_query_parse(const query_list *q, long max_pixels, render_query *out,
		       char *err, size_t errlen)
{
	memset(out, 0, sizeof *out);
	cb_render_params_default(&out->params);
	out->params.camera.width = 512;
	out->params.camera.height = 512;
	out->params.algo = CB_ALGO_CUBOID;
	out->params.interp = CB_INTERP_NEAREST;
	out->params.tf = NULL;
	out->format = QUERY_PNG;
	out->quality = 0;
	cb_error e = {0};
	if (cb_tf_parse("grey", &out->tf, &e) != CB_OK)
		return fail(err, errlen, 500, "tf: default preset: %s",
			    e.message);

	/* paper=1 is a preset under the other parameters: the published
	 * loop first, then whatever else the query says, in any order
	 * ("paper=1&compositing=front-to-back" = the paper's loop composited
	 * front to back). */
	for (int i = 0; i < q->n; i++)
		if (strcmp(q->items[i].key, "paper") == 0 &&
		    q->items[i].value && strcmp(q->items[i].value, "1") == 0) {
			cb_render_params_paper(&out->params);
			break;
		}

	int seen[P_COUNT] = {0};
	for (int i = 0; i < q->n; i++) {
		const char *key = q->items[i].key;
		int which = param_index(key);
		if (which < 0)
			return fail(err, errlen, 400,
				    "unknown parameter '%.*s' (known: volume, "
				    "az, el, dist, fov, ortho, w, h, tf, algo, "
				    "interp, format, quality, step, "
				    "compositing, termination, skip, scalar, "
				    "paper, cuboid, cuboid_budget, isa)",
				    ECHO_MAX, key);
		if (seen[which]++)
			return fail(err, errlen, 400,
				    "%s: given more than once", key);
		if (!q->items[i].value)
			return fail(err, errlen, 400, "%s: has no value", key);
		int rc = apply(which, q->items[i].value, out, err, errlen);
		if (rc)
			return rc;
	}
	if (out->scalar)
		out->params.isa = CB_ISA_SCALAR;
	if (out->format == QUERY_JPEG && !out->quality)
		out->quality = 85;
	if (out->format == QUERY_PNG)
		out->quality = 0; /* not part of a PNG frame's identity */
	long pixels =
	    (long)out->params.camera.width * (long)out->params.camera.height;
	if (pixels > max_pixels)
		return fail(err, errlen, 413,
			    "w, h: %dx%d is %ld pixels, more than the %ld "
			    "this server renders",
			    out->params.camera.width, out->params.camera.height,
			    pixels, max_pixels);
	return 0;
}

void render_query_params(const render_query *rq, cb_render_params *p)
{
	*p = rq->params;
	p->tf = &rq->tf;
}

int render_query_canonical(const render_query *rq, char *buf, size_t len)
{
	const cb_render_params *p = &rq->params;
	const cb_camera *c = &p->camera;
	/* %.17g round-trips a double exactly; %.9g a float. compositing and
	 * termination change the image; skip, isa and the cuboid
	 * shape do not (by design every traversal and loop gives the same
	 * bytes), but they are in the tag anyway: a timing comparison between
	 * them must render each frame, not be answered 304 from a cache. */
	int n = snprintf(
	    buf, len,
	    "az=%.17g&el=%.17g&dist=%.17g&fov=%.17g&ortho=%d&w=%d&h=%d"
	    "&algo=%s&interp=%s&step=%.17g&compositing=%s&termination=%.17g"
	    "&skip=%d&isa=%s&cuboid=%d,%d,%d&cuboid_budget=%d"
	    "&tile=%d,%d&format=%s&quality=%d&tf=",
	    c->azimuth_deg, c->elevation_deg, c->distance, c->fov_deg,
	    c->orthographic, c->width, c->height, cb_algo_name(p->algo),
	    cb_interp_name(p->interp), p->sample_distance,
	    cb_compositing_name(p->compositing), p->termination, p->skip,
	    cb_isa_name(p->isa), p->cuboid[0], p->cuboid[1], p->cuboid[2],
	    p->cuboid_budget, p->tile, p->task_tile,
	    rq->format == QUERY_PNG ? "png" : "jpeg", rq->quality);
	if (n < 0 || (size_t)n >= len)
		return -1;
	size_t used = (size_t)n;
	/* The points, not the name: "grey" and its spelled-out spec are the
	 * same frame. */
	for (int i = 0; i < rq->tf.count; i++) {
		const cb_tf_point *t = &rq->tf.points[i];
		n = snprintf(buf + used, len - used,
			     "%.9g:%.9g,%.9g,%.9g,%.9g;", (double)t->value,
			     (double)t->r, (double)t->g, (double)t->b,
			     (double)t->a);
		if (n < 0 || (size_t)n >= len - used)
			return -1;
		used += (size_t)n;
	}
	return (int)used;
}
