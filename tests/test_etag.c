/*
 * test_etag.c - a /render frame's entity tag hashes its canonical
 * parameter string (src/server/query.h, render_query_canonical; the
 * server adds its build and the volume's identity). Two requests whose
 * pictures differ must never share a tag, or a cache serves one for the
 * other (issue 19: dropping tf or writing el as 0 passed every test).
 *
 * For every parameter /render accepts (the rows of the library's table in
 * src/params.c and the request's own rows of query.c, walked, so a
 * parameter added there without a row here fails the test): a second
 * value must change the
 * canonical form, and where the parameter is a picture parameter it must
 * also change the rendered image (so the row's claim is checked, not
 * assumed); another spelling of the same value must not change it.
 * Work parameters (traversal, loop, skipping, cuboid shape) give the same
 * image by design and still change the tag, so that a timing comparison
 * renders each (query.c says why); the test checks both halves.
 */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <cmocka.h>

#include "server/query.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define MAXPIX (4096L * 4096L)
/* Small frames: every row renders two. */
#define BASE "w=40&h=32&az=30&el=20"

typedef enum effect {
	PICTURE,   /* changes the rendered image */
	ENCODING,  /* same image, other bytes on the wire (format, quality) */
	WORK,	   /* same image by design (traversal, loop, skipping) */
	NOT_HASHED /* outside the canonical form: hashed by the server */
} effect;

typedef struct row {
	const char *name;
	const char *a, *b; /* two values (query fragments, after BASE) */
	effect effect;
	/* another spelling of a's value: the same canonical form */
	const char *a_alias;
} row;

/* "tf=grey" spelled out point by point (tf.c's preset). */
#define GREY_SPELLED "tf=0:0,0,0,0%3B40:0.157,0.157,0.157,0%3B255:1,1,1,0.3"

static const row rows[] = {
    {"az", "az=30", "az=31", PICTURE, "az=30.000"},
    {"el", "el=20", "el=-20", PICTURE, "el=20.0"},
    {"dist", "dist=0", "dist=2", PICTURE, "dist=0.0"},
    {"fov", "fov=30", "fov=45", PICTURE, "fov=30.0"},
    {"ortho", "ortho=0", "ortho=1", PICTURE, "ortho=false"},
    {"w", "w=40", "w=41", PICTURE, NULL},
    {"h", "h=32", "h=33", PICTURE, NULL},
    {"tf", "tf=grey", "tf=ct-bone", PICTURE, GREY_SPELLED},
    {"interp", "interp=nearest", "interp=linear", PICTURE, NULL},
    {"step", "step=1", "step=0.5", PICTURE, "step=1.00"},
    /* at termination 0.5, where the orders differ beyond rounding */
    {"compositing", "compositing=front-to-back&termination=0.5",
     "compositing=back-to-front&termination=0.5", PICTURE, NULL},
    {"termination", "termination=0.99", "termination=0.5", PICTURE,
     "termination=0.990"},
    {"blend", "blend=composite", "blend=mip", PICTURE, NULL},
    {"mip", "mip=0", "mip=1", PICTURE, NULL},
    {"iso", "blend=iso&iso=100", "blend=iso&iso=140", PICTURE,
     "blend=iso&iso=100.0"},
    /* the level only with a window (without one it changes the tag
     * only) */
    {"wl_width", "wl_width=0", "wl_width=100", PICTURE, "wl_width=0.0"},
    {"wl_level", "wl_width=100&wl_level=100", "wl_width=100&wl_level=140",
     PICTURE, "wl_width=100&wl_level=100.00"},
    {"shade", "shade=0", "shade=1", PICTURE, NULL},
    /* the shading rows with shade=1 (without it they change the tag
     * only); a light off the view, so that its azimuth and elevation
     * turn the picture */
    {"light_az", "shade=1&light_el=20&light_az=0",
     "shade=1&light_el=20&light_az=45", PICTURE, "shade=1&light=0,20"},
    {"light_el", "shade=1&light_el=20", "shade=1&light_el=-30", PICTURE,
     "shade=1&light_el=20.0"},
    {"ambient", "shade=1&ambient=0.1", "shade=1&ambient=0.3", PICTURE,
     "shade=1&ambient=0.10"},
    {"diffuse", "shade=1&diffuse=0.7", "shade=1&diffuse=0.4", PICTURE, NULL},
    {"specular", "shade=1&specular=0.2", "shade=1&specular=0.6", PICTURE, NULL},
    {"shininess", "shade=1&shininess=10", "shade=1&shininess=3", PICTURE, NULL},
    /* the ramp's start with a ramp on (without one it changes the tag
     * only) */
    {"grad_opacity_lo", "grad_opacity_hi=40&grad_opacity_lo=0",
     "grad_opacity_hi=40&grad_opacity_lo=20", PICTURE, "grad_opacity=0,40"},
    {"grad_opacity_hi", "grad_opacity_hi=0", "grad_opacity_hi=20", PICTURE,
     "grad_opacity_hi=0.0"},
    {"ct_bone", "ct_bone=0", "ct_bone=1", PICTURE, NULL},
    {"crop", "crop=off", "crop=0,40,0,40,0,20", PICTURE, NULL},
    {"clip", "clip=off", "clip=1,0,0,-20", PICTURE, NULL},
    /* the paper's loop composites back to front, without termination */
    {"paper", "termination=0.5&paper=0", "termination=0.5&paper=1", PICTURE,
     NULL},
    {"format", "format=png", "format=jpeg", ENCODING, NULL},
    {"quality", "format=jpeg&quality=80", "format=jpeg&quality=81", ENCODING,
     "format=jpg&quality=80"},
    {"algo", "algo=cuboid", "algo=pixel", WORK, NULL},
    {"skip", "skip=auto", "skip=0", WORK, NULL},
    {"isa", "isa=auto", "isa=scalar", WORK, NULL},
    {"cuboid", "cuboid=auto", "cuboid=16x8x4", WORK, NULL},
    {"cuboid_budget", "cuboid_budget=8388608", "cuboid_budget=0", WORK,
     "cuboid-budget=8388608"},
    {"tile", "tile=8", "tile=4", WORK, NULL},
    {"task_tile", "task_tile=64", "task_tile=16", WORK, "task-tile=64"},
    {"volume", "volume=a", "volume=b", NOT_HASHED, NULL},
};
#define NROWS (sizeof rows / sizeof rows[0])

/* Parses BASE & extra into *rq (failing the test on an error). Later
 * values of BASE's parameters are replaced, not repeated. */
static void parse(const char *extra, render_query *rq)
{
	char raw[1024];
	/* drop BASE's w, h, az or el when extra gives it */
	char base[128] = "";
	const char *keys[] = {"w=", "h=", "az=", "el="};
	const char *vals[] = {"w=40", "h=32", "az=30", "el=20"};
	for (int i = 0; i < 4; i++) {
		const char *at = strstr(extra, keys[i]);
		const int given = at && (at == extra || at[-1] == '&');
		if (!given) {
			strcat(base, base[0] ? "&" : "");
			strcat(base, vals[i]);
		}
	}
	snprintf(raw, sizeof raw, "%s%s%s", base, *extra ? "&" : "", extra);
	query_list *q = malloc(sizeof *q);
	assert_non_null(q);
	char err[600] = "";
	int rc = query_split(raw, q, err, sizeof err);
	if (!rc)
		rc = render_query_parse(q, MAXPIX, rq, err, sizeof err);
	free(q);
	if (rc)
		fail_msg("'%s': %d %s", raw, rc, err);
}

static void canonical(const char *extra, char *out, size_t n)
{
	render_query rq;
	parse(extra, &rq);
	assert_true(render_query_canonical(&rq, out, n) > 0);
}

/* The frame extra asks for, rendered from vol. */
static uint8_t *render(const cb_volume *vol, const char *extra, size_t *bytes)
{
	render_query rq;
	parse(extra, &rq);
	cb_render_params p;
	render_query_params(&rq, &p);
	*bytes = (size_t)p.camera.width * p.camera.height * 3;
	uint8_t *rgb = malloc(*bytes);
	assert_non_null(rgb);
	cb_error err = {0};
	if (cb_render(vol, &p, NULL, rgb, NULL, &err) != CB_OK)
		fail_msg("'%s': %s", extra, err.message);
	return rgb;
}

static const row *find_row(const char *name)
{
	for (size_t i = 0; i < NROWS; i++)
		if (strcmp(rows[i].name, name) == 0)
			return &rows[i];
	return NULL;
}

/* Every parameter /render takes (the library's table and the request's
 * own rows) has a row here, and every row here is such a parameter: a
 * new parameter cannot be forgotten. */
static void test_every_parameter_has_a_row(void **state)
{
	(void)state;
	int listed = 0;
	for (int t = 0; t < 2; t++) {
		const int count =
		    t ? render_query_param_count() : cb_param_count();
		for (int i = 0; i < count; i++) {
			const cb_param *p =
			    t ? render_query_param_at(i) : cb_param_at(i);
			assert_non_null(p);
			if (!find_row(p->name))
				fail_msg(
				    "/render parameter '%s' has no row in "
				    "test_etag.c: say whether it changes "
				    "the picture and check that it changes "
				    "the tag",
				    p->name);
			listed++;
		}
	}
	assert_int_equal(listed, (int)NROWS);
}

/* Each row: the second value changes the tag, and the image when it is a
 * picture parameter; the alias does not change the tag. */
static void test_parameter_changes_tag(void **state)
{
	(void)state;
	cb_volume *vol = NULL;
	cb_error err;
	assert_int_equal(cb_phantom_create("shells", 32, NULL, &vol, &err),
			 CB_OK);
	for (size_t i = 0; i < NROWS; i++) {
		const row *r = &rows[i];
		char ca[4096], cb[4096];
		if (r->effect == NOT_HASHED) {
			/* the server hashes the volume's name and identity
			 * beside the canonical form (handlers.c) */
			canonical(r->a, ca, sizeof ca);
			canonical(r->b, cb, sizeof cb);
			assert_string_equal(ca, cb);
			continue;
		}
		canonical(r->a, ca, sizeof ca);
		canonical(r->b, cb, sizeof cb);
		if (strcmp(ca, cb) == 0)
			fail_msg("%s: '%s' and '%s' have one canonical form "
				 "(one ETag): %s",
				 r->name, r->a, r->b, ca);
		if (r->a_alias) {
			char cc[4096];
			canonical(r->a_alias, cc, sizeof cc);
			if (strcmp(ca, cc) != 0)
				fail_msg("%s: '%s' and '%s' are one frame but "
					 "differ:\n%s\n%s",
					 r->name, r->a, r->a_alias, ca, cc);
		}
		size_t na, nb;
		uint8_t *ia = render(vol, r->a, &na);
		uint8_t *ib = render(vol, r->b, &nb);
		const int same = na == nb && memcmp(ia, ib, na) == 0;
		if (r->effect == PICTURE && same)
			fail_msg("%s: '%s' and '%s' render the same image: "
				 "not a picture parameter, or a broken one",
				 r->name, r->a, r->b);
		if (r->effect != PICTURE && !same)
			fail_msg("%s: '%s' and '%s' render different images",
				 r->name, r->a, r->b);
		free(ia);
		free(ib);
	}
	cb_volume_free(vol);
}

/* The same frame spelled differently: one canonical form. */
static void test_spellings_share_a_tag(void **state)
{
	(void)state;
	static const char *const same[][2] = {
	    {"", "algo=cuboid&interp=nearest&format=png&tf=grey"},
	    {"az=-0", "az=0"},
	    {"quality=7", ""}, /* PNG: quality is not part of the frame */
	    {"dist=0&step=1", "step=1.0&dist=0.000"},
	    {"cuboid=auto", "cuboid_budget=8388608"},
	};
	for (size_t i = 0; i < sizeof same / sizeof same[0]; i++) {
		char a[4096], b[4096];
		canonical(same[i][0], a, sizeof a);
		canonical(same[i][1], b, sizeof b);
		if (strcmp(a, b) != 0)
			fail_msg("'%s' and '%s' differ:\n%s\n%s", same[i][0],
				 same[i][1], a, b);
	}
}

int main(void)
{
	const struct CMUnitTest tests[] = {
	    cmocka_unit_test(test_every_parameter_has_a_row),
	    cmocka_unit_test(test_parameter_changes_tag),
	    cmocka_unit_test(test_spellings_share_a_tag),
	};
	return cmocka_run_group_tests(tests, NULL, NULL);
}
