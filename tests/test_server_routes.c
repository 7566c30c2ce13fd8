/*
 * test_server_routes.c - every route of one shared cuboidd, as a client
 * sees it (server_harness.h): /healthz, /readyz, /volumes, /tf, /render
 * (PNG decoded with libpng to the requested size, JPEG header, the same
 * bytes for every traversal and for the library's work parameters, ETag
 * and 304 without rendering, every error status), static files and
 * traversal attempts, /stats and /metrics, keep-alive, concurrent frames
 * and cancellation when a client hangs up.
 */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <cmocka.h>

#include "server_harness.h"

#include "cuboid.h"
#include "reference.h"

#include <math.h>
#include <signal.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <turbojpeg.h>
#include <unistd.h>

/* ---- helpers ------------------------------------------------------------- */

static double frames_total(void)
{
	resp r;
	get(g_srv.port, "/stats", &r);
	assert_int_equal(r.status, 200);
	cJSON *j = json_body(&r);
	double n = json_num(j, "frames.total");
	cJSON_Delete(j);
	resp_free(&r);
	return n;
}

/* target must fail with status and a JSON error containing needle. */
static void expect_error(const char *target, int status, const char *needle)
{
	resp r;
	get(g_srv.port, target, &r);
	if (r.status != status)
		fail_msg("%s: status %d, want %d: %.200s", target, r.status,
			 status, r.body ? (char *)r.body : "");
	cJSON *j = json_body(&r);
	cJSON *e = cJSON_GetObjectItem(j, "error");
	if (!cJSON_IsString(e) || !strstr(e->valuestring, needle))
		fail_msg("%s: error %.200s does not name '%s'", target, r.body,
			 needle);
	cJSON_Delete(j);
	resp_free(&r);
}

/* ---- routes -------------------------------------------------------------- */

static void test_health(void **state)
{
	(void)state;
	resp r;
	get(g_srv.port, "/healthz", &r);
	assert_int_equal(r.status, 200);
	assert_non_null(strstr((char *)r.body, "ok"));
	resp_free(&r);
	get(g_srv.port, "/readyz", &r);
	assert_int_equal(r.status, 200);
	cJSON *j = json_body(&r);
	assert_true(cJSON_IsTrue(cJSON_GetObjectItem(j, "ready")));
	assert_int_equal((int)json_num(j, "volumes_loaded"), 1);
	assert_int_equal((int)json_num(j, "volumes_failed"), 1);
	cJSON_Delete(j);
	resp_free(&r);
	get(g_srv.port, "/healthz?x=1", &r);
	assert_int_equal(r.status, 400);
	resp_free(&r);
}

static void test_volumes(void **state)
{
	(void)state;
	resp r;
	char ct[128];
	get(g_srv.port, "/volumes", &r);
	assert_int_equal(r.status, 200);
	assert_non_null(header(&r, "Content-Type", ct, sizeof ct));
	assert_string_equal(ct, "application/json");
	cJSON *j = json_body(&r);
	cJSON *arr = cJSON_GetObjectItem(j, "volumes");
	assert_int_equal(cJSON_GetArraySize(arr), 2); /* no .txt, no dotfile */
	assert_string_equal(cJSON_GetObjectItem(j, "default")->valuestring,
			    "ball");
	int seen_ball = 0, seen_broken = 0;
	cJSON *v;
	cJSON_ArrayForEach(v, arr)
	{
		const char *name = cJSON_GetObjectItem(v, "name")->valuestring;
		const char *st = cJSON_GetObjectItem(v, "status")->valuestring;
		if (strcmp(name, "ball") == 0) {
			seen_ball = 1;
			assert_string_equal(st, "loaded");
			cJSON *d = cJSON_GetObjectItem(v, "dims");
			assert_int_equal(cJSON_GetArraySize(d), 3);
			assert_int_equal(cJSON_GetArrayItem(d, 0)->valueint,
					 64);
			assert_int_equal(cJSON_GetArrayItem(d, 2)->valueint,
					 64);
			assert_string_equal(
			    cJSON_GetObjectItem(v, "source_type")->valuestring,
			    "uint8");
			assert_true(json_num(v, "resident_bytes") >=
				    64.0 * 64 * 64);
			assert_int_equal((int)json_num(v, "brick"), CB_BRICK);
			cJSON *nb = cJSON_GetObjectItem(v, "nbricks");
			assert_int_equal(cJSON_GetArraySize(nb), 3);
			assert_int_equal(cJSON_GetArrayItem(nb, 0)->valueint,
					 64 / CB_BRICK);
			assert_int_equal(cJSON_GetArraySize(
					     cJSON_GetObjectItem(v, "spacing")),
					 3);
			assert_int_equal(cJSON_GetArraySize(
					     cJSON_GetObjectItem(v, "window")),
					 2);
			/* a raw file: no orientation, LPS as stored */
			cJSON *af = cJSON_GetObjectItem(v, "affine");
			assert_int_equal(cJSON_GetArraySize(af), 4);
			const double lps[4] = {-1, -1, 1, 1};
			for (int row = 0; row < 4; row++)
				for (int col = 0; col < 4; col++)
					assert_true(
					    cJSON_GetArrayItem(
						cJSON_GetArrayItem(af, row),
						col)
						->valuedouble ==
					    (row == col ? lps[row] : 0));
			cJSON * or = cJSON_GetObjectItem(v, "orientation");
			assert_string_equal(
			    cJSON_GetObjectItem(or, "axes")->valuestring,
			    "LPS");
			assert_string_equal(
			    cJSON_GetObjectItem(or, "file_axes")->valuestring,
			    "LPS");
			assert_string_equal(
			    cJSON_GetObjectItem(or, "from")->valuestring,
			    "none");
			assert_non_null(strstr(
			    cJSON_GetObjectItem(v, "source")->valuestring,
			    "ball_64x64x64_uint8.raw"));
		} else if (strcmp(name, "broken") == 0) {
			seen_broken = 1;
			assert_string_equal(st, "failed");
			const char *e =
			    cJSON_GetObjectItem(v, "error")->valuestring;
			assert_true(strlen(e) > 0);
			assert_null(cJSON_GetObjectItem(v, "dims"));
		}
	}
	assert_true(seen_ball && seen_broken);
	cJSON_Delete(j);
	resp_free(&r);
}

static void test_tf(void **state)
{
	(void)state;
	resp r;
	get(g_srv.port, "/tf", &r);
	assert_int_equal(r.status, 200);
	cJSON *j = json_body(&r);
	cJSON *arr = cJSON_GetObjectItem(j, "presets");
	assert_true(cJSON_GetArraySize(arr) >= 1);
	int grey = 0;
	cJSON *p;
	cJSON_ArrayForEach(p, arr)
	{
		if (strcmp(cJSON_GetObjectItem(p, "name")->valuestring,
			   "grey") == 0) {
			grey = 1;
			cJSON *pts = cJSON_GetObjectItem(p, "points");
			assert_true(cJSON_GetArraySize(pts) >= 2);
			assert_int_equal(
			    cJSON_GetArraySize(cJSON_GetArrayItem(pts, 0)), 5);
		}
	}
	assert_true(grey);
	cJSON_Delete(j);
	resp_free(&r);
}

/* The 256 bins of a /volumes/NAME/histogram reply into out; asserts
 * the shape (an array of 256 whole counts) and returns the document. */
static cJSON *histogram_of(int port, const char *name, double out[256])
{
	char target[200];
	snprintf(target, sizeof target, "/volumes/%s/histogram", name);
	resp r;
	get(port, target, &r);
	if (r.status != 200)
		fail_msg("%s: status %d: %.200s", target, r.status,
			 r.body ? (char *)r.body : "");
	char ct[128];
	assert_non_null(header(&r, "Content-Type", ct, sizeof ct));
	assert_string_equal(ct, "application/json");
	cJSON *j = json_body(&r);
	resp_free(&r);
	const cJSON *bins = cJSON_GetObjectItem(j, "bins");
	assert_int_equal(cJSON_GetArraySize(bins), 256);
	for (int k = 0; k < 256; k++) {
		const cJSON *b = cJSON_GetArrayItem(bins, k);
		assert_true(cJSON_IsNumber(b));
		out[k] = b->valuedouble;
		assert_true(out[k] >= 0 && out[k] == floor(out[k]));
	}
	return j;
}

/* The ball's bins are its voxels counted here; a uint8 file maps 0..255
 * to itself; an unknown or failed name is a JSON 404, a bad path or a
 * query a clear error. */
static void test_histogram(void **state)
{
	(void)state;
	double bins[256], want[256] = {0}, sum = 0;
	cJSON *j = histogram_of(g_srv.port, "ball", bins);
	for (int z = 0; z < BALL_N; z++)
		for (int y = 0; y < BALL_N; y++)
			for (int x = 0; x < BALL_N; x++)
				want[ball_voxel(x, y, z)]++;
	for (int k = 0; k < 256; k++) {
		if (bins[k] != want[k])
			fail_msg("ball: bin %d holds %g, want %g", k, bins[k],
				 want[k]);
		sum += bins[k];
	}
	assert_true(sum == (double)BALL_N * BALL_N * BALL_N);
	assert_string_equal(cJSON_GetObjectItem(j, "volume")->valuestring,
			    "ball");
	const cJSON *src = cJSON_GetObjectItem(j, "source");
	assert_true(cJSON_IsObject(src));
	assert_string_equal(cJSON_GetObjectItem(src, "type")->valuestring,
			    "uint8");
	assert_true(json_num(src, "lo") == 0 && json_num(src, "hi") == 255);
	assert_true(cJSON_IsNull(cJSON_GetObjectItem(src, "units")));
	assert_true(cJSON_IsFalse(cJSON_GetObjectItem(src, "clamped")));
	cJSON_Delete(j);

	expect_error("/volumes/nope/histogram", 404, "no volume named 'nope'");
	expect_error("/volumes/broken/histogram", 404, "'broken'");
	expect_error("/volumes/ball/histogram?x=1", 400, "no parameters");
	expect_error("/volumes/ball/other", 404, "/volumes/NAME/histogram");
	expect_error("/volumes/ball", 404, "/volumes/NAME/histogram");
	expect_error("/volumes//histogram", 400, "name");
	expect_error("/volumes/b%zz/histogram", 400, "percent-encoded");
	/* and the server still serves */
	resp r;
	get(g_srv.port, "/healthz", &r);
	assert_int_equal(r.status, 200);
	resp_free(&r);
}

/* A uint16 file (and a server at --max-pixels 123456, which /volumes
 * reports): 64 values 0, 100, ..., 6300, whose percentile window
 * is 0..6300, so value i * 100 is 8-bit round(i * 255 / 63): one voxel
 * in each of those 64 bins, and the source says the window. A constant
 * file's source is null: its two bins have no linear meaning. */
static void test_histogram_window(void **state)
{
	(void)state;
	char dir[300];
	snprintf(dir, sizeof dir, "%s/hist16", g_tmp);
	assert_int_equal(mkdir(dir, 0755), 0);
	uint16_t vals[64];
	for (int i = 0; i < 64; i++)
		vals[i] = (uint16_t)(i * 100);
	write_file(dir, "ramp_4x4x4_uint16.raw", vals, sizeof vals);
	/* constant: its window is a threshold, not a linear map */
	const uint16_t flat[8] = {500, 500, 500, 500, 500, 500, 500, 500};
	write_file(dir, "flat_2x2x2_uint16.raw", flat, sizeof flat);
	srv s = {0};
	const char *extra[] = {"--quiet", "--max-pixels", "123456", NULL};
	srv_start_in(&s, dir, extra);
	/* /volumes says the server's frame limit (the viewer's download
	 * asks for at most that) */
	resp r;
	get(s.port, "/volumes", &r);
	assert_int_equal(r.status, 200);
	cJSON *vj = json_body(&r);
	assert_true(json_num(vj, "max_pixels") == 123456);
	cJSON_Delete(vj);
	resp_free(&r);
	double bins[256], want[256] = {0};
	for (int i = 0; i < 64; i++)
		want[(int)lround(i * 255.0 / 63)]++;
	cJSON *j = histogram_of(s.port, "ramp", bins);
	for (int k = 0; k < 256; k++)
		if (bins[k] != want[k])
			fail_msg("ramp: bin %d holds %g, want %g", k, bins[k],
				 want[k]);
	const cJSON *src = cJSON_GetObjectItem(j, "source");
	assert_true(cJSON_IsObject(src));
	assert_string_equal(cJSON_GetObjectItem(src, "type")->valuestring,
			    "uint16");
	assert_true(json_num(src, "lo") == 0 && json_num(src, "hi") == 6300);
	assert_true(cJSON_IsTrue(cJSON_GetObjectItem(src, "clamped")));
	cJSON_Delete(j);
	j = histogram_of(s.port, "flat", bins);
	assert_true(bins[0] == 8);
	assert_true(cJSON_IsNull(cJSON_GetObjectItem(j, "source")));
	cJSON_Delete(j);
	srv_stop(&s);
}

/* A frame cuboidd sent against the independent reference
 * (tests/reference.h) rendering the same file with the same parameters,
 * on every stride-th pixel of every stride-th row: the server's defaults,
 * its parameter parsing and its PNG path, checked for what the picture
 * should be (the tolerances are reference.h's). */
static void expect_like_reference(const unsigned char *px, int w, int h,
				  const char *tf_name,
				  const cb_render_params *view, int stride)
{
	char path[512];
	snprintf(path, sizeof path, "%s/ball_64x64x64_uint8.raw", g_vols);
	cb_volume *vol = NULL;
	cb_error err = {0};
	if (cb_volume_load(path, NULL, &vol, &err) != CB_OK)
		fail_msg("%s", err.message);
	cb_tf tf;
	assert_int_equal(cb_tf_parse(tf_name, &tf, &err), CB_OK);
	cb_render_params p = *view;
	p.tf = &tf;
	p.camera.width = w;
	p.camera.height = h;
	ref_pixel *ref = calloc((size_t)w * h, sizeof *ref);
	assert_non_null(ref);
	ref_render_strided(vol, &p, stride, ref);
	ref_diff d;
	memset(&d, 0, sizeof d);
	ref_diff_add(&d, px, ref, w, h, stride);
	free(ref);
	cb_volume_free(vol);
	const int linear = p.interp == CB_INTERP_LINEAR;
	const int tol = linear ? REF_TOL_MAX_LINEAR : REF_TOL_MAX_NEAREST;
	if (d.max_abs > tol || d.hits < d.pixels / 10 ||
	    d.ambiguous > REF_TOL_AMBIGUOUS_SHARE * (double)d.hits)
		fail_msg("%dx%d %s: %ld of %ld rays hit, %ld ambiguous, worst "
			 "error %d at (%d, %d), more than %d",
			 w, h, tf_name, d.hits, d.pixels, d.ambiguous,
			 d.max_abs, d.worst_x, d.worst_y, tol);
	/* A few thousand channels: the mean is looser than over the grid
	 * of test_reference, and still far from a lost rounding's -0.5. */
	for (int ch = 0; ch < 3; ch++)
		assert_true(fabs(ref_diff_mean(&d, ch)) < 0.1);
}

static void test_render_png(void **state)
{
	(void)state;
	resp r;
	unsigned char *px = get_png("/render?az=30&el=20", 512, 512, &r);
	/* The defaults: 512 x 512, grey, nearest, front to back, the fit
	 * distance at fov 30 (query.h, cb_render_params_default). */
	cb_render_params p;
	cb_render_params_default(&p);
	p.camera.azimuth_deg = 30;
	p.camera.elevation_deg = 20;
	expect_like_reference(px, 512, 512, "grey", &p, 8);
	free(px);
	char v[256];
	assert_non_null(header(&r, "ETag", v, sizeof v));
	assert_true(v[0] == '"' && v[strlen(v) - 1] == '"');
	assert_non_null(header(&r, "Cache-Control", v, sizeof v));
	assert_non_null(strstr(v, "max-age="));
	assert_non_null(header(&r, "Server-Timing", v, sizeof v));
	double q, rd, en;
	if (sscanf(v, "queue;dur=%lf, render;dur=%lf, encode;dur=%lf", &q, &rd,
		   &en) != 3)
		fail_msg("Server-Timing '%s'", v);
	assert_true(q >= 0 && rd > 0 && en > 0);
	resp_free(&r);

	px = get_png("/render?volume=ball&az=-45&el=60&w=320&h=200"
		     "&algo=pixel&interp=linear&tf=ct-bone&ortho=1&dist=1.5",
		     320, 200, &r);
	cb_render_params_default(&p);
	p.camera.azimuth_deg = -45;
	p.camera.elevation_deg = 60;
	p.camera.orthographic = 1;
	p.camera.distance = 1.5;
	p.interp = CB_INTERP_LINEAR;
	expect_like_reference(px, 320, 200, "ct-bone", &p, 4);
	free(px);
	assert_non_null(header(&r, "X-Cuboid-Frame", v, sizeof v));
	assert_non_null(strstr(v, "algo=pixel"));
	resp_free(&r);

	/* HEAD: the headers of the frame, no body. */
	request(g_srv.port, "HEAD", "/render?w=64&h=48", NULL, &r);
	assert_int_equal(r.status, 200);
	assert_int_equal(r.len, 0);
	assert_non_null(header(&r, "ETag", v, sizeof v));
	resp_free(&r);
}

static void test_render_same_bytes_any_algo(void **state)
{
	(void)state;
	resp r;
	const char *algos[] = {"pixel", "tiled", "cuboid"};
	unsigned char *first = NULL;
	for (int i = 0; i < 3; i++) {
		char t[128];
		snprintf(t, sizeof t,
			 "/render?az=75&el=-10&w=200&h=150&algo=%s", algos[i]);
		unsigned char *px = get_png(t, 200, 150, &r);
		resp_free(&r);
		if (!first) {
			first = px;
			continue;
		}
		assert_memory_equal(first, px, 200 * 150 * 3);
		free(px);
	}
	free(first);
}

static void test_render_jpeg(void **state)
{
	(void)state;
	resp r;
	get(g_srv.port, "/render?w=300&h=100&format=jpeg&quality=60", &r);
	assert_int_equal(r.status, 200);
	char v[128];
	assert_non_null(header(&r, "Content-Type", v, sizeof v));
	assert_string_equal(v, "image/jpeg");
	tjhandle tj = tjInitDecompress();
	int w = 0, h = 0, sub = 0, cs = 0;
	assert_int_equal(tjDecompressHeader3(tj, r.body, (unsigned long)r.len,
					     &w, &h, &sub, &cs),
			 0);
	tjDestroy(tj);
	assert_int_equal(w, 300);
	assert_int_equal(h, 100);
	resp_free(&r);
}

static void test_etag_304(void **state)
{
	(void)state;
	resp r;
	char etag[128], v[128], hdr[256];
	get(g_srv.port, "/render?az=12&w=96&h=96", &r);
	assert_int_equal(r.status, 200);
	assert_non_null(header(&r, "ETag", etag, sizeof etag));
	resp_free(&r);
	double before = frames_total();

	snprintf(hdr, sizeof hdr, "If-None-Match: %s\r\n", etag);
	request(g_srv.port, "GET", "/render?az=12&w=96&h=96", hdr, &r);
	assert_int_equal(r.status, 304);
	assert_int_equal(r.len, 0);
	assert_non_null(header(&r, "ETag", v, sizeof v));
	assert_string_equal(v, etag);
	resp_free(&r);
	/* The same frame spelled differently: still 304. */
	request(g_srv.port, "GET",
		"/render?h=96&w=96&az=12.000&algo=cuboid&volume=ball", hdr, &r);
	assert_int_equal(r.status, 304);
	resp_free(&r);
	snprintf(hdr, sizeof hdr, "If-None-Match: \"x\", W/%s\r\n", etag);
	request(g_srv.port, "GET", "/render?az=12&w=96&h=96", hdr, &r);
	assert_int_equal(r.status, 304);
	resp_free(&r);
	assert_true(frames_total() == before); /* 304s rendered nothing */

	/* A different frame: rendered, with another tag. */
	snprintf(hdr, sizeof hdr, "If-None-Match: %s\r\n", etag);
	request(g_srv.port, "GET", "/render?az=13&w=96&h=96", hdr, &r);
	assert_int_equal(r.status, 200);
	assert_non_null(header(&r, "ETag", v, sizeof v));
	assert_string_not_equal(v, etag);
	resp_free(&r);
	request(g_srv.port, "GET", "/render?az=12&w=96&h=96&format=jpeg", hdr,
		&r);
	assert_int_equal(r.status, 200);
	resp_free(&r);
	/* Every picture parameter is in the tag as the server computes it
	 * (test_etag walks them through the canonical form; here the hash
	 * over it, whose end holds the transfer function). */
	static const char *const others[] = {
	    "/render?az=12&w=96&h=96&el=5",
	    "/render?az=12&w=96&h=96&tf=ct-bone",
	    "/render?az=12&w=96&h=96&tf=0:0,0,0,0%3B255:1,1,1,0.31",
	    "/render?az=12&w=96&h=96&step=0.5",
	    "/render?az=12&w=96&h=96&interp=linear"};
	for (size_t i = 0; i < sizeof others / sizeof others[0]; i++) {
		request(g_srv.port, "HEAD", others[i], hdr, &r);
		assert_int_equal(r.status, 200);
		assert_non_null(header(&r, "ETag", v, sizeof v));
		if (strcmp(v, etag) == 0)
			fail_msg("%s has the tag of /render?az=12&w=96&h=96",
				 others[i]);
		resp_free(&r);
	}
}

static void test_render_errors(void **state)
{
	(void)state;
	expect_error("/render?az=abc", 400, "az");
	expect_error("/render?az=nan", 400, "az");
	expect_error("/render?el=inf", 400, "el");
	expect_error("/render?el=-Infinity", 400, "el");
	expect_error("/render?fov=1e999", 400, "fov");
	expect_error("/render?dist=-1", 400, "dist");
	expect_error("/render?fov=179", 400, "fov");
	expect_error("/render?w=0", 400, "w");
	expect_error("/render?h=-3", 400, "h");
	expect_error("/render?w=99999999999999999999", 400, "w");
	expect_error("/render?foo=1", 400, "foo");
	expect_error("/render?az=1&az=2", 400, "az");
	expect_error("/render?algo=fastest", 400, "algo");
	expect_error("/render?interp=cubic", 400, "interp");
	expect_error("/render?format=gif", 400, "format");
	expect_error("/render?quality=0&format=jpeg", 400, "quality");
	expect_error("/render?tf=nope", 400, "tf");
	expect_error("/render?tf=0:1,1,1,2", 400, "tf");
	expect_error("/render?az=%zz", 400, "malformed");
	expect_error("/render?az=1%00", 400, "az");
	expect_error("/render?volume=nosuch", 404, "nosuch");
	expect_error("/render?volume=broken", 404, "broken");
	expect_error("/render?w=5000&h=5000", 413, "pixels");
	expect_error("/nosuchfile.js", 404, "not found");
	resp r;
	request(g_srv.port, "POST", "/render", "Content-Length: 0\r\n", &r);
	assert_int_equal(r.status, 405);
	char v[64];
	assert_non_null(header(&r, "Allow", v, sizeof v));
	assert_non_null(strstr(v, "GET"));
	resp_free(&r);
	request(g_srv.port, "DELETE", "/volumes", NULL, &r);
	assert_int_equal(r.status, 405);
	resp_free(&r);
}

static void test_uri_too_long(void **state)
{
	(void)state;
	char *t = malloc(6000);
	strcpy(t, "/render?az=");
	memset(t + 11, '1', 5000);
	t[5011] = '\0';
	resp r;
	get(g_srv.port, t, &r);
	assert_int_equal(r.status, 414);
	resp_free(&r);
	free(t);
}

static void test_static(void **state)
{
	(void)state;
	resp r;
	char v[128];
	get(g_srv.port, "/", &r);
	assert_int_equal(r.status, 200);
	assert_non_null(header(&r, "Content-Type", v, sizeof v));
	assert_non_null(strstr(v, "text/html"));
	assert_non_null(strstr((char *)r.body, "viewer"));
	char etag[128], hdr[200];
	assert_non_null(header(&r, "ETag", etag, sizeof etag));
	resp_free(&r);
	snprintf(hdr, sizeof hdr, "If-None-Match: %s\r\n", etag);
	request(g_srv.port, "GET", "/index.html", hdr, &r);
	assert_int_equal(r.status, 304);
	resp_free(&r);
	get(g_srv.port, "/style.css", &r);
	assert_int_equal(r.status, 200);
	assert_non_null(header(&r, "Content-Type", v, sizeof v));
	assert_non_null(strstr(v, "text/css"));
	resp_free(&r);
	get(g_srv.port, "/sub/page.html", &r);
	assert_int_equal(r.status, 200);
	resp_free(&r);
}

static void test_static_traversal(void **state)
{
	(void)state;
	/* Sent raw: the client does not normalise these away. */
	const char *bad[] = {
	    "/../secret.txt",
	    "/%2e%2e/secret.txt",
	    "/%2E%2E/secret.txt",
	    "/..%2fsecret.txt",
	    "/%2e%2e%2fsecret.txt",
	    "/sub/../../secret.txt",
	    "/sub/%2e%2e/%2e%2e/secret.txt",
	    "/sub/..%2f..%2fsecret.txt",
	    "/..\\secret.txt",
	    "/%5c..%5csecret.txt",
	    "//secret.txt",
	    "/.env",
	    "/%2eenv",
	    "/link-out.txt",
	    "/sub/",
	    "/sub",
	    "/%252e%252e/secret.txt",
	    "/secret.txt%00.html",
	    /* Overlong UTF-8 and IIS-style %u dots, mixed case, dot
	     * segments that resolve inside, links out and not-files. */
	    "/%c0%ae%c0%ae/secret.txt",
	    "/%u002e%u002e/secret.txt",
	    "/%2E./secret.txt",
	    "/.%2e/secret.txt",
	    "/sub/.%2E/.%2e/secret.txt",
	    "/./index.html",
	    "/sub/./page.html",
	    "/sub//page.html",
	    "/index.html/",
	    "/index.html/..",
	    "/linkdir/secret.txt",
	    "/linkdir/",
	    "/pipe.txt",
	    "/%2fetc%2fpasswd",
	    "/..%00/secret.txt",
	    "/....//secret.txt",
	    "/sub%5c..%5c..%5csecret.txt",
	    "/%252e%252e%252fsecret.txt",
	};
	for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
		resp r;
		get(g_srv.port, bad[i], &r);
		if (r.status != 404 && r.status != 400)
			fail_msg("%s: status %d", bad[i], r.status);
		if (r.body && strstr((char *)r.body, SECRET))
			fail_msg("%s: served the secret", bad[i]);
		resp_free(&r);
	}
}

static void test_stats_metrics(void **state)
{
	(void)state;
	resp r;
	get(g_srv.port, "/render?az=200&w=64&h=64&algo=tiled", &r);
	assert_int_equal(r.status, 200);
	resp_free(&r);
	get(g_srv.port, "/stats", &r);
	assert_int_equal(r.status, 200);
	char v[128];
	assert_non_null(header(&r, "Cache-Control", v, sizeof v));
	assert_string_equal(v, "no-store");
	cJSON *j = json_body(&r);
	assert_true(json_num(j, "uptime_s") > 0);
	assert_true(json_num(j, "frames.tiled") >= 1);
	assert_true(json_num(j, "frames.cuboid") >= 1);
	assert_true(json_num(j, "responses_by_status.200") >= 3);
	assert_true(json_num(j, "errors_by_status.400") >= 1);
	assert_true(json_num(j, "latency_ms.tiled.render.p50") > 0);
	assert_true(json_num(j, "latency_ms.cuboid.total.p99") >=
		    json_num(j, "latency_ms.cuboid.total.p50"));
	assert_true(json_num(j, "queue.capacity") == 64);
	assert_true(json_num(j, "queue.depth") == 0);
	assert_true(json_num(j, "connections.open") >= 1);
	assert_true(json_num(j, "connections.refused") == 0);
	assert_true(json_num(j, "frames_deadline") == 0);
	cJSON_Delete(j);
	resp_free(&r);
	get(g_srv.port, "/metrics", &r);
	assert_int_equal(r.status, 200);
	assert_non_null(header(&r, "Content-Type", v, sizeof v));
	assert_non_null(strstr(v, "text/plain; version=0.0.4"));
	const char *b = (const char *)r.body;
	assert_non_null(
	    strstr(b, "# TYPE cuboid_frame_render_seconds histogram"));
	assert_non_null(strstr(b, "cuboid_frames_total{algo=\"tiled\"} "));
	assert_non_null(strstr(b, "cuboid_http_requests_total{code=\"200\"}"));
	assert_non_null(
	    strstr(b, "cuboid_frame_render_seconds_bucket{algo=\"tiled\","
		      "le=\"+Inf\"}"));
	assert_non_null(strstr(b, "cuboid_queue_depth 0"));
	assert_non_null(strstr(b, "cuboid_connections_open "));
	assert_non_null(strstr(b, "cuboid_frames_deadline_total 0"));
	resp_free(&r);
}

static void test_keep_alive(void **state)
{
	(void)state;
	int fd = connect_to(g_srv.port);
	assert_true(fd >= 0);
	for (int i = 0; i < 4; i++) {
		char req[256];
		int n = snprintf(req, sizeof req,
				 "GET /render?az=%d&w=40&h=30 HTTP/1.1\r\n"
				 "Host: x\r\n\r\n",
				 i * 10);
		send_all(fd, req, (size_t)n);
		resp r;
		read_resp(fd, &r, 0);
		assert_int_equal(r.status, 200);
		assert_false(r.closed_early);
		int w, h;
		unsigned char *px = png_decode(&r, &w, &h);
		assert_int_equal(w, 40);
		free(px);
		resp_free(&r);
	}
	close(fd);
}

static void test_concurrent_frames(void **state)
{
	(void)state;
	/* Many small frames at once: every suspension must be resumed
	 * (a lost resume would hang here until the client timeout). */
	burst b[48];
	run_burst(g_srv.port, "/render?az=%d&w=24&h=24", 48, b);
	for (int i = 0; i < 48; i++)
		if (b[i].status != 200)
			fail_msg("request %d: status %d", i, b[i].status);
}

static void test_client_disconnect_cancels(void **state)
{
	(void)state;
	double before = stats_num(g_srv.port, "frames_cancelled");
	/* A big, slow frame (tens of seconds if finished) whose client hangs
	 * up once it is rendering: the server must notice between tiles and
	 * drop it. Waiting for "running" first makes sure the request was
	 * read and queued before the close. */
	int fd = connect_to(g_srv.port);
	assert_true(fd >= 0);
	static const char req[] = "GET /render?w=4096&h=4096&interp=linear"
				  "&step=0.25 HTTP/1.1\r\nHost: x\r\n\r\n";
	send_all(fd, req, sizeof req - 1);
	int running = 0;
	for (int i = 0; i < 250 && !running; i++) {
		struct timespec ts = {0, 20000000};
		nanosleep(&ts, NULL);
		running = stats_num(g_srv.port, "queue.running") >= 1;
	}
	assert_true(running);
	close(fd);
	double after = before;
	for (int i = 0; i < 300 && after < before + 1; i++) {
		struct timespec ts = {0, 20000000};
		nanosleep(&ts, NULL);
		after = stats_num(g_srv.port, "frames_cancelled");
	}
	assert_true(after >= before + 1);
	for (int i = 0; i < 250; i++) {
		if (stats_num(g_srv.port, "queue.running") == 0)
			break;
		struct timespec ts = {0, 20000000};
		nanosleep(&ts, NULL);
	}
	assert_true(stats_num(g_srv.port, "queue.running") == 0);
	/* And the server still answers normally. */
	resp r;
	get(g_srv.port, "/render?w=32&h=32", &r);
	assert_int_equal(r.status, 200);
	resp_free(&r);
}

static void test_half_close_no_made_up_status(void **state)
{
	(void)state;
	/* A client that half-closes after its request looks exactly like
	 * one that went away (a FIN either way): its frame is dropped, and
	 * the connection closed without an answer. It used to get
	 * "499 Non-Standard Status", a status HTTP does not have. */
	for (int i = 0; i < 5; i++) {
		int fd = connect_to(g_srv.port);
		assert_true(fd >= 0);
		char req[128];
		int n = snprintf(req, sizeof req,
				 "GET /render?w=64&h=64&az=%d HTTP/1.1\r\n"
				 "Host: x\r\n\r\n",
				 i);
		send_all(fd, req, (size_t)n);
		shutdown(fd, SHUT_WR);
		resp r;
		read_resp(fd, &r, 0);
		close(fd);
		/* nothing at all, or a whole frame: never a 499 */
		if (r.status != 0 && r.status != 200)
			fail_msg("half-closed client %d: status %d", i,
				 r.status);
		if (r.status == 200)
			assert_false(r.closed_early);
		resp_free(&r);
	}
	resp r;
	get(g_srv.port, "/healthz", &r);
	assert_int_equal(r.status, 200);
	resp_free(&r);
}

static void test_render_library_params(void **state)
{
	(void)state;
	/* Skipping, the scalar loop and the cuboid shape change the work,
	 * never the image (the library's contract): same pixels, other
	 * tags. */
	const char *same[] = {
	    "/render?az=40&el=10&w=96&h=80",
	    "/render?az=40&el=10&w=96&h=80&skip=1",
	    "/render?az=40&el=10&w=96&h=80&scalar=1",
	    "/render?az=40&el=10&w=96&h=80&cuboid=32x8x8",
	    "/render?az=40&el=10&w=96&h=80&cuboid_budget=0",
	    "/render?az=40&el=10&w=96&h=80&cuboid=auto&cuboid_budget=4096",
	};
	unsigned char *first = NULL;
	char tags[6][64];
	for (size_t i = 0; i < 6; i++) {
		resp r;
		unsigned char *px = get_png(same[i], 96, 80, &r);
		assert_non_null(header(&r, "ETag", tags[i], sizeof tags[i]));
		for (size_t k = 0; k < i; k++)
			assert_string_not_equal(tags[i], tags[k]);
		resp_free(&r);
		if (!first) {
			first = px;
			continue;
		}
		if (memcmp(first, px, 96 * 80 * 3) != 0)
			fail_msg("%s: pixels differ from %s", same[i], same[0]);
		free(px);
	}
	free(first);
	/* The paper's loop, spelled both ways: one frame, one tag. */
	resp r1, r2;
	char t1[64], t2[64];
	unsigned char *p1 =
	    get_png("/render?az=40&w=64&h=64&paper=1", 64, 64, &r1);
	unsigned char *p2 = get_png("/render?az=40&w=64&h=64&compositing="
				    "back-to-front&termination=1&skip=0&"
				    "scalar=1&cuboid_budget=0",
				    64, 64, &r2);
	assert_non_null(header(&r1, "ETag", t1, sizeof t1));
	assert_non_null(header(&r2, "ETag", t2, sizeof t2));
	assert_string_equal(t1, t2);
	assert_memory_equal(p1, p2, 64 * 64 * 3);
	free(p1);
	free(p2);
	resp_free(&r1);
	resp_free(&r2);
	expect_error("/render?compositing=nope", 400, "compositing");
	expect_error("/render?cuboid=1x2", 400, "cuboid");
}

int main(void)
{
	const struct CMUnitTest routes[] = {
	    cmocka_unit_test(test_health),
	    cmocka_unit_test(test_volumes),
	    cmocka_unit_test(test_tf),
	    cmocka_unit_test(test_histogram),
	    cmocka_unit_test(test_histogram_window),
	    cmocka_unit_test(test_render_png),
	    cmocka_unit_test(test_render_same_bytes_any_algo),
	    cmocka_unit_test(test_render_jpeg),
	    cmocka_unit_test(test_etag_304),
	    cmocka_unit_test(test_render_errors),
	    cmocka_unit_test(test_uri_too_long),
	    cmocka_unit_test(test_static),
	    cmocka_unit_test(test_static_traversal),
	    cmocka_unit_test(test_stats_metrics),
	    cmocka_unit_test(test_keep_alive),
	    cmocka_unit_test(test_concurrent_frames),
	    cmocka_unit_test(test_client_disconnect_cancels),
	    cmocka_unit_test(test_half_close_no_made_up_status),
	    cmocka_unit_test(test_render_library_params),
	};
	signal(SIGPIPE, SIG_IGN);
	int fails = cmocka_run_group_tests_name("server routes", routes,
						setup_main, teardown_main);
	return fails ? 1 : 0;
}
