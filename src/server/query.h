/*
 * query.h - the query string of /render: split, decode, validate and
 * normalise into cb_render_params. Pure functions: no I/O, no HTTP
 * library, so every rule here has a unit test (tests/test_query.c).
 *
 * Every error message starts with the name of the offending parameter
 * ("az: ...", "unknown parameter 'foo'"), because that is what a client
 * needs to fix its request.
 */
#ifndef CUBOIDD_QUERY_H
#define CUBOIDD_QUERY_H

#include "cuboid.h"

#include <stddef.h>

#define QUERY_MAX_PARAMS 32
#define QUERY_MAX_LEN 8192

/* A decoded query string: keys and values point into buf. A key given
 * without '=' has value NULL. */
typedef struct query_list {
	int n;
	struct {
		const char *key;
		const char *value;
	} items[QUERY_MAX_PARAMS];
	char buf[QUERY_MAX_LEN + QUERY_MAX_PARAMS * 2];
} query_list;

/*
 * Splits raw (the part after '?', percent-encoded, '+' = space) into
 * key/value pairs in order. Empty segments ("a=1&&b=2") are skipped.
 * Returns 0, or 400 with err set for a malformed escape, a NUL byte,
 * an empty key, more than QUERY_MAX_PARAMS pairs or more than
 * QUERY_MAX_LEN bytes.
 */
int query_split(const char *raw, query_list *out, char *err, size_t errlen);

typedef enum query_format { QUERY_PNG, QUERY_JPEG } query_format;

/* A validated /render request. params.tf is NULL here: use
 * render_query_params() to get parameters bound to this struct's tf. */
typedef struct render_query {
	char volume[128]; /* "" = the default volume */
	cb_render_params params;
	cb_tf tf;
	query_format format;
	int quality; /* JPEG quality 1..100 (85 by default; 0 for PNG) */
} render_query;

/*
 * Parses the parameters of /render: every render parameter of the
 * library's table (src/params.c, cb_render_params_set_list: the same names
 * and rules as the tools' options, the preset paper=1 first whatever its
 * position, aliases included) and the request's own: volume, format and
 * quality (render_query_param_at). Defaults: cb_render_params_default(),
 * PNG, the first volume. Returns 0, 400 (unknown or repeated parameter,
 * one without a value, a bad value; err names the parameter) or 413 (w * h
 * above max_pixels).
 */
int render_query_parse(const query_list *q, long max_pixels, render_query *out,
		       char *err, size_t errlen);

/* The rows of the parameters a /render request has besides the render
 * parameters (volume, format, quality: they pick the data and the
 * encoding, not the picture), in the library's row type; fields of
 * render_query. i in 0..count-1, NULL out of range. */
int render_query_param_count(void);
const cb_param *render_query_param_at(int i);

/* Copies rq's render parameters into p with p->tf pointing at rq->tf. */
void render_query_params(const render_query *rq, cb_render_params *p);

/*
 * Writes the normalised parameter set to buf: the library's canonical
 * form of every render parameter (cb_render_params_format: defaults
 * included, numbers exact, the TF as its points), then format and
 * quality. Two requests that give the same frame give the same string
 * ("az=30" and "az=30.0&w=512" agree); the volume is not in it (the ETag
 * hashes the volume's identity). Returns the length, or -1 when buf is
 * too small.
 */
int render_query_canonical(const render_query *rq, char *buf, size_t len);

#endif /* CUBOIDD_QUERY_H */
