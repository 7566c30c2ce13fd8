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
#include <stdarg.h>
#include <stddef.h>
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

/*
 * The parameters of /render that are not render parameters: which volume,
 * and how the frame is encoded. They pick the data and the bytes on the
 * wire, not the picture, so they stay out of the library's table; they
 * are rows of its type all the same, read by its parser (the same
 * numbers, errors and GET /params entry as every other parameter).
 */
static const cb_param_value FORMAT_VALUES[] = {{"png", QUERY_PNG, 0},
					       {"jpeg", QUERY_JPEG, 0},
					       {"jpg", QUERY_JPEG, 1},
					       {NULL, 0, 0}};

static const cb_param REQUEST_PARAMS[] = {
    {.name = "volume",
     .kind = CB_PARAM_STRING,
     .offset = offsetof(render_query, volume),
     .max = sizeof((render_query *)0)->volume - 1,
     .def = "",
     .arg = "NAME",
     .help = "a name from /volumes; none: the first loaded"},
    {.name = "format",
     .kind = CB_PARAM_ENUM,
     .offset = offsetof(render_query, format),
     .values = FORMAT_VALUES,
     .def = "png",
     .arg = "F",
     .help = "image encoding"},
    {.name = "quality",
     .kind = CB_PARAM_INTEGER,
     .offset = offsetof(render_query, quality),
     .min = 1,
     .max = 100,
     .def = "85",
     .arg = "Q",
     .help = "JPEG quality (ignored for PNG)"},
};

#define NREQUEST ((int)(sizeof REQUEST_PARAMS / sizeof REQUEST_PARAMS[0]))

int render_query_param_count(void)
{
	return NREQUEST;
}

const cb_param *render_query_param_at(int i)
{
	return i >= 0 && i < NREQUEST ? &REQUEST_PARAMS[i] : NULL;
}

static int request_param(const char *key)
{
	for (int i = 0; i < NREQUEST; i++)
		if (strcmp(key, REQUEST_PARAMS[i].name) == 0)
			return i;
	return -1;
}

int render_query_parse(const query_list *q, long max_pixels, render_query *out,
		       char *err, size_t errlen)
{
	memset(out, 0, sizeof *out);
	cb_render_params_default(&out->params);
	out->format = QUERY_PNG;
	out->quality = 0;
	cb_error e = {0};
	if (cb_tf_parse("grey", &out->tf, &e) != CB_OK)
		return fail(err, errlen, 500, "tf: default preset: %s",
			    e.message);

	/* The request's own parameters here; the render parameters all
	 * at once below, so that the library applies its preset first and
	 * finds repeats across aliases. */
	const char *names[QUERY_MAX_PARAMS], *values[QUERY_MAX_PARAMS];
	int n = 0, seen[NREQUEST] = {0};
	for (int i = 0; i < q->n; i++) {
		const char *key = q->items[i].key;
		const char *v = q->items[i].value;
		const int r = request_param(key);
		if (r < 0) {
			if (!cb_param_find(key) && !cb_param_alias_find(key))
				return fail(err, errlen, 400,
					    "unknown parameter '%.*s' (GET "
					    "/params lists them)",
					    ECHO_MAX, key);
			names[n] = key;
			values[n++] = v;
			continue;
		}
		if (seen[r]++)
			return fail(err, errlen, 400,
				    "%s: given more than once", key);
		if (cb_param_parse(&REQUEST_PARAMS[r], out, v, &e) != CB_OK)
			return fail(err, errlen, 400, "%s", e.message);
	}
	if (cb_render_params_set_list(&out->params, &out->tf, n, names, values,
				      &e) != CB_OK)
		return fail(err, errlen, 400, "%s", e.message);
	out->params.tf = NULL; /* bound by render_query_params: rq moves */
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
	cb_render_params p;
	render_query_params(rq, &p);
	/* Every render parameter, those that do not change the image too
	 * (skip, isa, the cuboid shape, tiles: by design every traversal
	 * and loop gives the same bytes): a timing comparison between them
	 * must render each frame, not be answered 304 from a cache. */
	int n = cb_render_params_format(&p, buf, len);
	if (n < 0)
		return -1;
	size_t used = (size_t)n;
	for (int i = 0; i < NREQUEST; i++) {
		const cb_param *row = &REQUEST_PARAMS[i];
		if (row->kind == CB_PARAM_STRING)
			continue; /* the volume: hashed by its identity */
		n = snprintf(buf + used, len - used, "&%s=", row->name);
		if (n < 0 || (size_t)n >= len - used)
			return -1;
		used += (size_t)n;
		n = cb_param_format(row, rq, buf + used, len - used);
		if (n < 0)
			return -1;
		used += (size_t)n;
	}
	return (int)used;
}
