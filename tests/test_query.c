/*
 * test_query.c - the pure request-parsing code of cuboidd: query
 * splitting and decoding, /render parameter validation and
 * normalisation, entity-tag matching and static path mapping.
 */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <cmocka.h>

#include "server/http.h"
#include "server/query.h"
#include "server/webfiles.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define MAXPIX (4096L * 4096L)

/* Parses raw into *rq; returns the status (0, 400, 413), err filled. */
static int parse(const char *raw, render_query *rq, char *err, size_t n)
{
	query_list *q = malloc(sizeof *q);
	assert_non_null(q);
	int rc = query_split(raw, q, err, n);
	if (!rc)
		rc = render_query_parse(q, MAXPIX, rq, err, n);
	free(q);
	return rc;
}

/* Asserts that raw fails with status and that the message starts with
 * (or, for "unknown", contains) the parameter's name. */
static void expect_error(const char *raw, int status, const char *name)
{
	render_query rq;
	char err[600] = "";
	int rc = parse(raw, &rq, err, sizeof err);
	if (rc != status || !strstr(err, name))
		fail_msg("'%s': got %d '%s', want %d naming '%s'", raw, rc, err,
			 status, name);
}

static void test_split_basic(void **state)
{
	(void)state;
	query_list q;
	char err[200];
	assert_int_equal(
	    query_split("a=1&b=x+y&c=%41%2f&&d", &q, err, sizeof err), 0);
	assert_int_equal(q.n, 4);
	assert_string_equal(q.items[0].key, "a");
	assert_string_equal(q.items[0].value, "1");
	assert_string_equal(q.items[1].value, "x y");
	assert_string_equal(q.items[2].value, "A/");
	assert_string_equal(q.items[3].key, "d");
	assert_null(q.items[3].value);
	assert_int_equal(query_split("", &q, err, sizeof err), 0);
	assert_int_equal(q.n, 0);
}

static void test_split_malformed(void **state)
{
	(void)state;
	query_list q;
	char err[200];
	assert_int_equal(query_split("a=%zz", &q, err, sizeof err), 400);
	assert_int_equal(query_split("a=%4", &q, err, sizeof err), 400);
	assert_int_equal(query_split("a=1%", &q, err, sizeof err), 400);
	assert_int_equal(query_split("a=x%00y", &q, err, sizeof err), 400);
	assert_int_equal(query_split("=5", &q, err, sizeof err), 400);
	assert_int_equal(query_split("%00=5", &q, err, sizeof err), 400);
	char many[400] = "";
	for (int i = 0; i <= QUERY_MAX_PARAMS; i++)
		strcat(many, "a=1&");
	assert_int_equal(query_split(many, &q, err, sizeof err), 400);
	assert_non_null(strstr(err, "more than"));
	char *big = malloc(QUERY_MAX_LEN + 10);
	memset(big, 'a', QUERY_MAX_LEN + 5);
	big[QUERY_MAX_LEN + 5] = '\0';
	assert_int_equal(query_split(big, &q, err, sizeof err), 400);
	free(big);
}

static void test_defaults(void **state)
{
	(void)state;
	render_query rq;
	char err[600];
	assert_int_equal(parse("", &rq, err, sizeof err), 0);
	assert_int_equal(rq.params.camera.width, 512);
	assert_int_equal(rq.params.camera.height, 512);
	assert_int_equal(rq.params.algo, CB_ALGO_CUBOID);
	assert_int_equal(rq.params.interp, CB_INTERP_NEAREST);
	assert_int_equal(rq.format, QUERY_PNG);
	assert_string_equal(rq.tf.name, "grey");
	assert_string_equal(rq.volume, "");
	assert_true(rq.params.camera.distance == 0);
	assert_null(rq.params.tf);
	cb_render_params p;
	render_query_params(&rq, &p);
	assert_ptr_equal(p.tf, &rq.tf);
}

static void test_all_params(void **state)
{
	(void)state;
	render_query rq;
	char err[600];
	int rc = parse("volume=skull&az=-30.5&el=20&dist=2.5&fov=45&ortho=1"
		       "&w=320&h=200&tf=ct-bone&algo=pixel&interp=linear"
		       "&format=jpeg&quality=70&step=0.5",
		       &rq, err, sizeof err);
	if (rc)
		fail_msg("%s", err);
	const cb_camera *c = &rq.params.camera;
	assert_string_equal(rq.volume, "skull");
	assert_true(c->azimuth_deg == -30.5);
	assert_true(c->elevation_deg == 20);
	assert_true(c->distance == 2.5);
	assert_true(c->fov_deg == 45);
	assert_int_equal(c->orthographic, 1);
	assert_int_equal(c->width, 320);
	assert_int_equal(c->height, 200);
	assert_string_equal(rq.tf.name, "ct-bone");
	assert_int_equal(rq.params.algo, CB_ALGO_PIXEL);
	assert_int_equal(rq.params.interp, CB_INTERP_LINEAR);
	assert_int_equal(rq.format, QUERY_JPEG);
	assert_int_equal(rq.quality, 70);
	assert_true(rq.params.sample_distance == 0.5);
	assert_int_equal(parse("format=jpeg", &rq, err, sizeof err), 0);
	assert_int_equal(rq.quality, 85);
	assert_int_equal(parse("algo=tiled&ortho=false", &rq, err, sizeof err),
			 0);
	assert_int_equal(rq.params.algo, CB_ALGO_TILED);
	assert_int_equal(rq.params.camera.orthographic, 0);
}

static void test_bad_numbers(void **state)
{
	(void)state;
	expect_error("az=abc", 400, "az");
	expect_error("az=", 400, "az");
	expect_error("az", 400, "az");
	expect_error("az=nan", 400, "az");
	expect_error("el=NaN", 400, "el");
	expect_error("el=inf", 400, "el");
	expect_error("dist=-infinity", 400, "dist");
	expect_error("fov=1e999", 400, "fov");
	expect_error("az=1e-400", 400, "az");
	expect_error("az=%201", 400, "az");
	expect_error("az=1x", 400, "az");
	expect_error("az=30&az=40", 400, "az");
	expect_error("step=0x", 400, "step");
	expect_error("w=0", 400, "w");
	expect_error("w=-5", 400, "w");
	expect_error("w=+5", 400, "w");
	expect_error("w=5.5", 400, "w");
	expect_error("h=16385", 400, "h");
	expect_error("h=99999999999999999999", 400, "h");
	expect_error("w=", 400, "w");
	expect_error("quality=0&format=jpeg", 400, "quality");
	expect_error("quality=101", 400, "quality");
	expect_error("ortho=2", 400, "ortho");
}

static void test_bad_values(void **state)
{
	(void)state;
	expect_error("foo=1", 400, "'foo'");
	expect_error("Az=1", 400, "'Az'");
	expect_error("algo=fast", 400, "algo");
	expect_error("algo=", 400, "algo");
	expect_error("interp=cubic", 400, "interp");
	expect_error("format=gif", 400, "format");
	expect_error("tf=nosuchpreset", 400, "tf");
	expect_error("tf=0:1,1,1,1;0:1,1,1,1", 400, "tf");
	expect_error("tf=0:2,0,0,1", 400, "tf");
	expect_error("volume=", 400, "volume");
	expect_error("w=4097&h=4097", 413, "w, h");
	expect_error("w=16384&h=16384", 413, "w, h");
}

static void test_custom_tf(void **state)
{
	(void)state;
	render_query rq;
	char err[600];
	int rc = parse("tf=0:0,0,0,0;128:1,0.5,0,0.2;255:1,1,1,1", &rq, err,
		       sizeof err);
	if (rc)
		fail_msg("%s", err);
	assert_int_equal(rq.tf.count, 3);
	assert_true(rq.tf.points[1].value == 128);
}

static void canon(const char *raw, char *out, size_t n)
{
	render_query rq;
	char err[600];
	if (parse(raw, &rq, err, sizeof err))
		fail_msg("%s: %s", raw, err);
	assert_true(render_query_canonical(&rq, out, n) > 0);
}

static void test_canonical(void **state)
{
	(void)state;
	char a[8192], b[8192];
	canon("az=30", a, sizeof a);
	canon("az=30.0&w=512&h=512&algo=cuboid", b, sizeof b);
	assert_string_equal(a, b);
	canon("az=30.000001", b, sizeof b);
	assert_string_not_equal(a, b);
	canon("az=-0", a, sizeof a);
	canon("az=0", b, sizeof b);
	assert_string_equal(a, b);
	canon("quality=20", a, sizeof a); /* PNG: quality is irrelevant */
	canon("", b, sizeof b);
	assert_string_equal(a, b);
	canon("format=jpeg&quality=20", a, sizeof a);
	canon("format=jpeg&quality=21", b, sizeof b);
	assert_string_not_equal(a, b);
	canon("w=100", a, sizeof a);
	canon("h=100", b, sizeof b);
	assert_string_not_equal(a, b);
	/* A preset and the same points spelled out are one frame. */
	render_query rq;
	char err[600];
	assert_int_equal(parse("tf=grey", &rq, err, sizeof err), 0);
	char spec[1024] = "tf=";
	for (int i = 0; i < rq.tf.count; i++) {
		const cb_tf_point *p = &rq.tf.points[i];
		char pt[128];
		snprintf(pt, sizeof pt, "%s%.9g:%.9g,%.9g,%.9g,%.9g",
			 i ? "%3B" : "", (double)p->value, (double)p->r,
			 (double)p->g, (double)p->b, (double)p->a);
		strcat(spec, pt);
	}
	canon("tf=grey", a, sizeof a);
	canon(spec, b, sizeof b);
	assert_string_equal(a, b);
	char tiny[8];
	assert_int_equal(parse("", &rq, err, sizeof err), 0);
	assert_int_equal(render_query_canonical(&rq, tiny, sizeof tiny), -1);
}

/* isa: the sample loop; every value is its own ETag (the image is the
 * same, but a timing comparison must render each), a bad one is 400. */
static void test_isa(void **state)
{
	(void)state;
	render_query rq;
	char err[600];
	assert_int_equal(parse("", &rq, err, sizeof err), 0);
	assert_int_equal(rq.params.isa, CB_ISA_AUTO);
	static const char *const names[] = {"auto", "scalar", "avx2", "avx512"};
	char canons[4][8192];
	for (int i = 0; i < 4; i++) {
		char raw[32];
		snprintf(raw, sizeof raw, "isa=%s", names[i]);
		assert_int_equal(parse(raw, &rq, err, sizeof err), 0);
		assert_int_equal(rq.params.isa, (cb_isa)i);
		canon(raw, canons[i], sizeof canons[i]);
		for (int j = 0; j < i; j++)
			assert_string_not_equal(canons[i], canons[j]);
	}
	char def[8192];
	canon("", def, sizeof def);
	assert_string_equal(def, canons[0]);
	expect_error("isa=sse2", 400, "isa");
	expect_error("isa=", 400, "isa");
	expect_error("isa=AVX2", 400, "isa");
	expect_error("isa=avx2&isa=avx512", 400, "isa");
}

/* /render takes the library's table (src/params.c) whole: every row
 * (tile and task_tile too, once only the tools'), its aliases and value
 * spellings, one repeat rule across aliases; the request's own rows
 * besides; the canonical form holds every row. */
static void test_table_params(void **state)
{
	(void)state;
	render_query rq;
	char err[600];
	assert_int_equal(
	    parse("tile=5&task_tile=16&skip=on", &rq, err, sizeof err), 0);
	assert_int_equal(rq.params.tile, 5);
	assert_int_equal(rq.params.task_tile, 16);
	assert_int_equal(rq.params.skip, 1);
	assert_int_equal(parse("skip=off&size=320x200&cuboid-budget=4096", &rq,
			       err, sizeof err),
			 0);
	assert_int_equal(rq.params.skip, 0);
	assert_int_equal(rq.params.camera.width, 320);
	assert_int_equal(rq.params.camera.height, 200);
	assert_int_equal(rq.params.cuboid_budget, 4096);
	assert_int_equal(parse("scalar=1", &rq, err, sizeof err), 0);
	assert_int_equal(rq.params.isa, CB_ISA_SCALAR);
	assert_int_equal(parse("format=jpg", &rq, err, sizeof err), 0);
	assert_int_equal(rq.format, QUERY_JPEG);
	assert_null(rq.params.tf); /* bound by render_query_params only */
	expect_error("w=100&size=2x2", 400, "size");
	expect_error("isa=avx2&scalar=1", 400, "scalar");
	expect_error("tile=0", 400, "tile");
	expect_error("task_tile=4097", 400, "task_tile");
	expect_error("volume=a&volume=b", 400, "volume");
	expect_error("format", 400, "format");
	expect_error("size=12", 400, "size");
	expect_error("fov=200", 400, "1..160"); /* the range, from the table */
	expect_error("foo=1", 400, "/params");

	/* every row of the table is in the tag's text, then the request's
	 * format and quality; not the volume (hashed by identity) */
	char a[8192], b[8192];
	canon("", a, sizeof a);
	for (int i = 0; i < cb_param_count(); i++) {
		const cb_param *row = cb_param_at(i);
		char pair[64];
		snprintf(pair, sizeof pair, "%s=", row->name);
		if (row->kind != CB_PARAM_PRESET && !strstr(a, pair))
			fail_msg("canonical form '%s' lacks %s", a, pair);
	}
	assert_non_null(strstr(a, "&format=png&quality=0"));
	assert_null(strstr(a, "volume="));
	canon("volume=x", b, sizeof b);
	assert_string_equal(a, b);
	canon("tile=5", b, sizeof b);
	assert_string_not_equal(a, b);
	canon("task_tile=32", b, sizeof b);
	assert_string_not_equal(a, b);
	canon("format=jpeg", a, sizeof a);
	canon("format=jpg&quality=85", b, sizeof b);
	assert_string_equal(a, b);
	canon("skip=1", a, sizeof a);
	canon("skip=on", b, sizeof b);
	assert_string_equal(a, b);
}

static void test_unescape(void **state)
{
	(void)state;
	char out[16];
	assert_int_equal(http_unescape("a%20b+c", 7, 1, out, sizeof out), 5);
	assert_string_equal(out, "a b c");
	assert_int_equal(http_unescape("a+b", 3, 0, out, sizeof out), 3);
	assert_string_equal(out, "a+b");
	assert_int_equal(http_unescape("%2E%2e", 6, 0, out, sizeof out), 2);
	assert_string_equal(out, "..");
	assert_int_equal(http_unescape("%g0", 3, 0, out, sizeof out), -1);
	assert_int_equal(http_unescape("%0", 2, 0, out, sizeof out), -1);
	assert_int_equal(http_unescape("%00", 3, 0, out, sizeof out), -1);
	assert_int_equal(
	    http_unescape("0123456789abcdef", 16, 0, out, sizeof out), -1);
}

static void test_etag_match(void **state)
{
	(void)state;
	const char *t = "\"f123\"";
	assert_true(http_etag_match("\"f123\"", t));
	assert_true(http_etag_match("W/\"f123\"", t));
	assert_true(http_etag_match("\"a\", \"f123\"", t));
	assert_true(http_etag_match("\"a\",W/\"f123\" ", t));
	assert_true(http_etag_match("*", t));
	assert_true(http_etag_match(" * ", t));
	assert_false(http_etag_match("\"f1234\"", t));
	assert_false(http_etag_match("\"f12\"", t));
	assert_false(http_etag_match("f123", t));
	assert_false(http_etag_match("\"f123", t));
	assert_false(http_etag_match("", t));
	assert_false(http_etag_match(NULL, t));
	assert_false(http_etag_match("*, \"x\"", t));
}

static void expect_map(const char *raw, int status, const char *rel)
{
	char out[256] = "";
	int rc = webfiles_map(raw, out, sizeof out);
	if (rc != status || (rel && strcmp(out, rel) != 0))
		fail_msg("'%s': got %d '%s', want %d '%s'", raw, rc, out,
			 status, rel ? rel : "");
}

static void test_static_paths(void **state)
{
	(void)state;
	expect_map("/", 0, "index.html");
	expect_map("/viewer.js", 0, "viewer.js");
	expect_map("/img/a.png", 0, "img/a.png");
	expect_map("/a%20b.css", 0, "a b.css");
	expect_map("/../etc/passwd", 404, NULL);
	expect_map("/..", 404, NULL);
	expect_map("/%2e%2e/etc/passwd", 404, NULL);
	expect_map("/%2E%2E%2Fetc%2Fpasswd", 404, NULL);
	expect_map("/a/../../b", 404, NULL);
	expect_map("/a/%2e%2e/b", 404, NULL);
	expect_map("/.git/config", 404, NULL);
	expect_map("/.htaccess", 404, NULL);
	expect_map("/a//b", 404, NULL);
	expect_map("//etc/passwd", 404, NULL);
	expect_map("/a\\..\\b", 404, NULL);
	expect_map("/a%5c..%5cb", 404, NULL);
	expect_map("/dir/", 404, NULL);
	expect_map("/a%00.html", 400, NULL);
	expect_map("/a%zz", 400, NULL);
	expect_map("relative", 404, NULL);
	assert_string_equal(webfiles_content_type("x.js"),
			    "text/javascript; charset=utf-8");
	assert_string_equal(webfiles_content_type("x.bin"),
			    "application/octet-stream");
}

int main(void)
{
	const struct CMUnitTest tests[] = {
	    cmocka_unit_test(test_split_basic),
	    cmocka_unit_test(test_split_malformed),
	    cmocka_unit_test(test_defaults),
	    cmocka_unit_test(test_all_params),
	    cmocka_unit_test(test_bad_numbers),
	    cmocka_unit_test(test_bad_values),
	    cmocka_unit_test(test_custom_tf),
	    cmocka_unit_test(test_canonical),
	    cmocka_unit_test(test_isa),
	    cmocka_unit_test(test_table_params),
	    cmocka_unit_test(test_unescape),
	    cmocka_unit_test(test_etag_match),
	    cmocka_unit_test(test_static_paths),
	};
	return cmocka_run_group_tests(tests, NULL, NULL);
}
