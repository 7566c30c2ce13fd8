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
	int scalar;  /* scalar=1 was given: isa is CB_ISA_SCALAR */
} render_query;

/*
 * Parses the parameters of /render: volume, az, el, dist, fov, ortho,
 * w, h, tf, algo, interp, format, quality, step, compositing,
 * termination, skip, scalar, paper, cuboid, cuboid_budget, isa. Defaults:
 * 512 x 512, cuboid order, nearest, PNG, grey, fit distance, the
 * library's other defaults (cb_render_params_default); paper=1 starts
 * from cb_render_params_paper() instead, whatever its position. Returns 0, 400
 * (unknown or repeated parameter, bad or non-finite number, unknown value; err
 * names the parameter) or 413 (w * h above max_pixels).
 */
int render_query_parse(const query_list *q, long max_pixels, render_query *out,
		       char *err, size_t errlen);

/* Copies rq's render parameters into p with p->tf pointing at rq->tf. */
void render_query_params(const render_query *rq, cb_render_params *p);

/*
 * Writes the normalised parameter set (every field, defaults included,
 * numbers printed exactly) to buf, so that two requests that give the
 * same frame give the same string: "az=30" and "az=30.0&w=512" agree.
 * Returns the length, or -1 when buf is too small.
 */
int render_query_canonical(const render_query *rq, char *buf, size_t len);

#endif /* CUBOIDD_QUERY_H */
