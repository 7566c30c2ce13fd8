/*
 * test_server_reload.c - volumes changed while cuboidd serves (issue 14):
 * POST /admin/reload and SIGHUP add, replace and remove volumes (and the
 * frames' ETags follow), PUT /volumes/NAME uploads behind the bearer
 * token (too large, broken and unauthorised uploads change nothing), the
 * memory budget refuses a replacement that does not fit beside the one in
 * use, and a volume replaced again and again under concurrent /render
 * requests fails none of them and switches at one instant.
 */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <cmocka.h>

#include "server_harness.h"

#include <dirent.h>
#include <errno.h>
#include <poll.h>
#include <pthread.h>
#include <signal.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <unistd.h>

#define TOKEN "reload-test-token-0123456789"
#define AUTH "Authorization: Bearer " TOKEN "\r\n"
#define BALL_FILE "a_64x64x64_uint8.raw"
#define NVOX ((size_t)BALL_N * BALL_N * BALL_N)

static char g_token_file[300];

/* ---- helpers ------------------------------------------------------------- */

/* A fresh, empty volume directory under the fixture's root. */
static void fresh_dir(char *out, size_t cap, const char *name)
{
	snprintf(out, cap, "%s/%s", g_tmp, name);
	assert_int_equal(mkdir(out, 0755), 0);
}

/* Writes version k of a 64^3 volume to dir/file the way an operator
 * should: a dotfile first, then renamed into place (a rescan never sees
 * half a file). Versions differ in their voxels. */
static void put_version(const char *dir, const char *file, int k)
{
	unsigned char *v = malloc(NVOX);
	assert_non_null(v);
	for (int z = 0; z < BALL_N; z++)
		for (int y = 0; y < BALL_N; y++)
			for (int x = 0; x < BALL_N; x++) {
				size_t i = (size_t)x +
					   BALL_N * ((size_t)y + BALL_N * z);
				v[i] = k % 2 ? (x < 16 + 8 * (k % 4) ? 220 : 0)
					     : ball_voxel(x, y, z);
			}
	write_file(dir, ".staging", v, NVOX);
	free(v);
	char a[600], b[600];
	snprintf(a, sizeof a, "%s/.staging", dir);
	snprintf(b, sizeof b, "%s/%s", dir, file);
	assert_int_equal(rename(a, b), 0);
}

/* The /volumes document. */
static cJSON *volumes(int port)
{
	resp r;
	get(port, "/volumes", &r);
	assert_int_equal(r.status, 200);
	cJSON *j = json_body(&r);
	resp_free(&r);
	return j;
}

/* The status string of volume name in /volumes, into out ("" if none). */
static const char *volume_status(int port, const char *name, char *out,
				 size_t cap)
{
	cJSON *j = volumes(port);
	const cJSON *v = find_volume(j, name);
	const cJSON *st = v ? cJSON_GetObjectItem(v, "status") : NULL;
	snprintf(out, cap, "%s", cJSON_IsString(st) ? st->valuestring : "");
	cJSON_Delete(j);
	return out;
}

/* Waits until /volumes says scan n is over and nothing is loading. */
static void wait_scan(int port, double n)
{
	double t0 = now_ms();
	for (;;) {
		cJSON *j = volumes(port);
		double done = json_num(j, "reload.done");
		double loading = json_num(j, "reload.loading");
		cJSON_Delete(j);
		if (done >= n && loading == 0)
			return;
		if (now_ms() - t0 > 20000 * slack())
			fail_msg("scan %.0f not over (done %.0f)", n, done);
		sleep_ms(10);
	}
}

/* POST /admin/reload; returns its scan number after waiting for it. */
static double reload(int port)
{
	resp r;
	request(port, "POST", "/admin/reload", AUTH "Content-Length: 0\r\n",
		&r);
	assert_int_equal(r.status, 202);
	cJSON *j = json_body(&r);
	double n = json_num(j, "scan");
	cJSON_Delete(j);
	resp_free(&r);
	assert_true(n >= 1);
	wait_scan(port, n);
	return n;
}

/* GET target: its status, and its ETag into etag (cap bytes, "" if
 * none); the body stays in r. */
static int get_tagged(int port, const char *target, resp *r, char *etag,
		      size_t cap)
{
	get(port, target, r);
	if (!header(r, "ETag", etag, cap))
		etag[0] = '\0';
	return r->status;
}

/* One request with a body: method, target, extra header lines, body. */
static void send_body(int port, const char *method, const char *target,
		      const char *extra, const void *body, size_t len, resp *r)
{
	int fd = connect_to(port);
	assert_true(fd >= 0);
	char head[1024];
	int n = snprintf(head, sizeof head,
			 "%s %s HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: "
			 "close\r\nContent-Length: %zu\r\n%s\r\n",
			 method, target, len, extra ? extra : "");
	assert_true(n > 0 && (size_t)n < sizeof head);
	send_all(fd, head, (size_t)n);
	send_all(fd, body, len);
	read_resp(fd, r, 0);
	close(fd);
}

/* 1 when dir holds anything named .upload-* (a staged upload). */
static int staged_left(const char *dir)
{
	DIR *d = opendir(dir);
	assert_non_null(d);
	struct dirent *de;
	int left = 0;
	while ((de = readdir(d)) != NULL)
		left |= strncmp(de->d_name, ".upload-", 8) == 0;
	closedir(d);
	return left;
}

static void no_staged_left(const char *dir)
{
	if (staged_left(dir))
		fail_msg("a staged upload is left in %s", dir);
}

/* A fresh volume directory dir (named name) holding version 0 of a, and
 * a server on it with the admin token and the flags of more. */
static void start_admin(srv *s, char *dir, size_t cap, const char *name,
			const char *const *more)
{
	if (name) {
		fresh_dir(dir, cap, name);
		put_version(dir, BALL_FILE, 0);
	}
	const char *extra[16] = {"--admin-token-file", g_token_file,
				 "--threads", "2", "--quiet"};
	int n = 5;
	for (int i = 0; more && more[i] && n < 15; i++)
		extra[n++] = more[i];
	extra[n] = NULL;
	srv_start_in(s, dir, extra);
}

#define FRAME "/render?w=64&h=64&volume="

/* ---- tests ----------------------------------------------------------------
 */

/* POST /admin/reload: a new file is served, a changed one replaced (new
 * pixels, new ETag; the old ETag no longer revalidates), a removed one
 * gone. */
static void test_reload_add_replace_remove(void **state)
{
	(void)state;
	char dir[300];
	srv s = {0};
	start_admin(&s, dir, sizeof dir, "v-reload", NULL);
	char st[32], tag0[128], tag1[128];
	assert_string_equal(volume_status(s.port, "a", st, sizeof st),
			    "loaded");
	resp r0, r1, r;
	assert_int_equal(get_tagged(s.port, FRAME "a", &r0, tag0, sizeof tag0),
			 200);
	assert_true(tag0[0]);

	/* added */
	put_version(dir, "b_64x64x64_uint8.raw", 0);
	get(s.port, FRAME "b", &r);
	assert_int_equal(r.status, 404);
	resp_free(&r);
	reload(s.port);
	assert_string_equal(volume_status(s.port, "b", st, sizeof st),
			    "loaded");
	get(s.port, FRAME "b", &r);
	assert_int_equal(r.status, 200);
	resp_free(&r);

	/* replaced: other voxels, another ETag */
	put_version(dir, BALL_FILE, 1);
	reload(s.port);
	assert_int_equal(get_tagged(s.port, FRAME "a", &r1, tag1, sizeof tag1),
			 200);
	assert_string_not_equal(tag0, tag1);
	assert_false(r0.len == r1.len && memcmp(r0.body, r1.body, r0.len) == 0);
	char inm[200];
	snprintf(inm, sizeof inm, "If-None-Match: %s\r\n", tag0);
	request(s.port, "GET", FRAME "a", inm, &r);
	assert_int_equal(r.status, 200); /* the old tag is stale */
	resp_free(&r);
	resp_free(&r0);
	resp_free(&r1);

	/* removed */
	char path[600];
	snprintf(path, sizeof path, "%s/b_64x64x64_uint8.raw", dir);
	assert_int_equal(unlink(path), 0);
	reload(s.port);
	assert_string_equal(volume_status(s.port, "b", st, sizeof st), "");
	get(s.port, FRAME "b", &r);
	assert_int_equal(r.status, 404);
	resp_free(&r);

	/* a file that stops loading keeps its last good version serving */
	write_file(dir, BALL_FILE, "short", 5);
	reload(s.port);
	cJSON *j = volumes(s.port);
	const cJSON *a = find_volume(j, "a");
	assert_non_null(a);
	assert_string_equal(cJSON_GetObjectItem(a, "status")->valuestring,
			    "failed");
	assert_true(cJSON_IsTrue(cJSON_GetObjectItem(a, "serving")));
	assert_non_null(cJSON_GetObjectItem(a, "error"));
	cJSON_Delete(j);
	assert_int_equal(get_tagged(s.port, FRAME "a", &r, tag0, sizeof tag0),
			 200);
	assert_string_equal(tag0, tag1);
	resp_free(&r);
	srv_stop(&s);
}

/* SIGHUP rescans as POST /admin/reload does, and works without the admin
 * token (the admin routes are then 404). */
static void test_sighup_reloads(void **state)
{
	(void)state;
	char dir[300];
	fresh_dir(dir, sizeof dir, "v-sighup");
	put_version(dir, BALL_FILE, 0);
	srv s = {0};
	const char *extra[] = {"--quiet", NULL};
	srv_start_in(&s, dir, extra);
	resp r;
	request(s.port, "POST", "/admin/reload", AUTH "Content-Length: 0\r\n",
		&r);
	assert_int_equal(r.status, 404);
	resp_free(&r);
	send_body(s.port, "PUT", "/volumes/" BALL_FILE, AUTH, "x", 1, &r);
	assert_int_equal(r.status, 404);
	resp_free(&r);
	char tag0[128], tag1[128], st[32];
	assert_int_equal(get_tagged(s.port, FRAME "a", &r, tag0, sizeof tag0),
			 200);
	resp_free(&r);
	put_version(dir, "c_64x64x64_uint8.raw", 0);
	put_version(dir, BALL_FILE, 1);
	assert_int_equal(kill(s.pid, SIGHUP), 0);
	wait_scan(s.port, 1);
	assert_string_equal(volume_status(s.port, "c", st, sizeof st),
			    "loaded");
	assert_int_equal(get_tagged(s.port, FRAME "a", &r, tag1, sizeof tag1),
			 200);
	resp_free(&r);
	assert_string_not_equal(tag0, tag1);
	srv_stop(&s); /* still exits 0 */
}

/* PUT /volumes/NAME: the token is needed; too large, broken and badly
 * named uploads are refused and change nothing; a good one is added, and
 * a second one replaces it. */
static void test_upload(void **state)
{
	(void)state;
	char dir[300];
	srv s = {0};
	const char *more[] = {"--max-upload-bytes", "300000", NULL};
	start_admin(&s, dir, sizeof dir, "v-upload", more);
	unsigned char *v = malloc(NVOX);
	assert_non_null(v);
	memset(v, 150, NVOX);
	resp r;
	char val[200];
	/* no token, a wrong one, a wrong scheme: 401, nothing stored */
	const char *bad[] = {"", "Authorization: Bearer wrong-token-000000\r\n",
			     "Authorization: Bearer " TOKEN "x\r\n",
			     "Authorization: Basic " TOKEN "\r\n"};
	for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
		send_body(s.port, "PUT", "/volumes/n_64x64x64_uint8.raw",
			  bad[i], v, 100, &r);
		assert_int_equal(r.status, 401);
		assert_non_null(
		    header(&r, "WWW-Authenticate", val, sizeof val));
		assert_non_null(strstr(val, "Bearer"));
		resp_free(&r);
	}
	request(s.port, "POST", "/admin/reload", "Content-Length: 0\r\n", &r);
	assert_int_equal(r.status, 401);
	resp_free(&r);
	/* too large: 413 from the header alone, before any body byte */
	request(s.port, "PUT", "/volumes/n_64x64x64_uint8.raw",
		AUTH "Content-Length: 300001\r\n", &r);
	assert_int_equal(r.status, 413);
	assert_non_null(strstr((const char *)r.body, "--max-upload-bytes"));
	resp_free(&r);
	/* no length (chunked): 411 */
	request(s.port, "PUT", "/volumes/n_64x64x64_uint8.raw",
		AUTH "Transfer-Encoding: chunked\r\n", &r);
	assert_int_equal(r.status, 411);
	resp_free(&r);
	/* names that are not volume files */
	const char *names[] = {"/volumes/.hidden", "/volumes/x.json",
			       "/volumes/a%2Fb.raw", "/volumes/"};
	for (size_t i = 0; i < sizeof names / sizeof names[0]; i++) {
		send_body(s.port, "PUT", names[i], AUTH, v, 10, &r);
		assert_int_equal(r.status, 400);
		resp_free(&r);
	}
	/* broken: the loader's message, nothing else changes */
	char tag0[128], tag1[128], st[32];
	assert_int_equal(get_tagged(s.port, FRAME "a", &r, tag0, sizeof tag0),
			 200);
	resp_free(&r);
	send_body(s.port, "PUT", "/volumes/n_64x64x64_uint8.raw", AUTH, v, 1000,
		  &r);
	assert_int_equal(r.status, 422);
	assert_non_null(strstr((const char *)r.body, "n_64x64x64_uint8.raw"));
	resp_free(&r);
	send_body(s.port, "PUT", "/volumes/" BALL_FILE, AUTH, v, 1000, &r);
	assert_int_equal(r.status, 422);
	resp_free(&r);
	assert_string_equal(volume_status(s.port, "n", st, sizeof st), "");
	assert_string_equal(volume_status(s.port, "a", st, sizeof st),
			    "loaded");
	assert_int_equal(get_tagged(s.port, FRAME "a", &r, tag1, sizeof tag1),
			 200);
	resp_free(&r);
	assert_string_equal(tag0, tag1);
	char path[600];
	snprintf(path, sizeof path, "%s/n_64x64x64_uint8.raw", dir);
	assert_int_not_equal(access(path, F_OK), 0);
	struct stat sb;
	snprintf(path, sizeof path, "%s/" BALL_FILE, dir);
	assert_int_equal(stat(path, &sb), 0);
	assert_int_equal(sb.st_size, (off_t)NVOX); /* the old file */
	/* good: added (201), then replaced (200) with a new ETag */
	send_body(s.port, "PUT", "/volumes/n_64x64x64_uint8.raw", AUTH, v, NVOX,
		  &r);
	assert_int_equal(r.status, 201);
	resp_free(&r);
	assert_string_equal(volume_status(s.port, "n", st, sizeof st),
			    "loaded");
	get(s.port, FRAME "n", &r);
	assert_int_equal(r.status, 200);
	resp_free(&r);
	memset(v, 90, NVOX);
	send_body(s.port, "PUT", "/volumes/" BALL_FILE, AUTH, v, NVOX, &r);
	assert_int_equal(r.status, 200);
	assert_non_null(strstr((const char *)r.body, "replaced"));
	resp_free(&r);
	assert_int_equal(get_tagged(s.port, FRAME "a", &r, tag1, sizeof tag1),
			 200);
	resp_free(&r);
	assert_string_not_equal(tag0, tag1);
	/* the upload is what a rescan finds: no change, no reload */
	reload(s.port);
	assert_int_equal(get_tagged(s.port, FRAME "a", &r, tag0, sizeof tag0),
			 200);
	resp_free(&r);
	assert_string_equal(tag0, tag1);
	no_staged_left(dir);
	free(v);
	srv_stop(&s);
}

/* --max-volume-bytes: a volume that does not fit is refused with the
 * reason, and a replacement that does not fit beside the version in use
 * leaves that version serving (nothing in use is evicted). */
static void test_budget(void **state)
{
	(void)state;
	char dir[300];
	/* what one ball holds, from a server without a budget */
	srv s = {0};
	start_admin(&s, dir, sizeof dir, "v-budget", NULL);
	cJSON *j = volumes(s.port);
	double one = json_num(j, "resident_bytes");
	cJSON_Delete(j);
	srv_stop(&s);
	char budget[32];
	snprintf(budget, sizeof budget, "%.0f", one * 1.5);
	const char *more[] = {"--max-volume-bytes", budget, NULL};
	start_admin(&s, dir, sizeof dir, NULL, more);
	char tag0[128], tag1[128];
	resp r;
	assert_int_equal(get_tagged(s.port, FRAME "a", &r, tag0, sizeof tag0),
			 200);
	resp_free(&r);
	put_version(dir, "b_64x64x64_uint8.raw", 0);
	reload(s.port);
	j = volumes(s.port);
	const cJSON *b = find_volume(j, "b");
	assert_non_null(b);
	assert_string_equal(cJSON_GetObjectItem(b, "status")->valuestring,
			    "failed");
	assert_non_null(strstr(cJSON_GetObjectItem(b, "error")->valuestring,
			       "--max-volume-bytes"));
	cJSON_Delete(j);
	/* a replaced a needs room beside the a in use: refused */
	put_version(dir, BALL_FILE, 1);
	reload(s.port);
	j = volumes(s.port);
	const cJSON *a = find_volume(j, "a");
	assert_string_equal(cJSON_GetObjectItem(a, "status")->valuestring,
			    "failed");
	assert_true(cJSON_IsTrue(cJSON_GetObjectItem(a, "serving")));
	cJSON_Delete(j);
	assert_int_equal(get_tagged(s.port, FRAME "a", &r, tag1, sizeof tag1),
			 200);
	resp_free(&r);
	assert_string_equal(tag0, tag1);
	/* and an upload that does not fit: 413 with the reason */
	unsigned char *v = calloc(1, NVOX);
	assert_non_null(v);
	send_body(s.port, "PUT", "/volumes/u_64x64x64_uint8.raw", AUTH, v, NVOX,
		  &r);
	free(v);
	assert_int_equal(r.status, 413);
	assert_non_null(strstr((const char *)r.body, "--max-volume-bytes"));
	resp_free(&r);
	no_staged_left(dir);
	srv_stop(&s);
}

/* An upload body trickled a byte every 200 ms is cut at the request
 * timeout (--timeout 2, plus its length at --min-send-rate: a few ms
 * here) with a 408, its staged file removed, and the server serves on. */
static void test_upload_trickle_timed_out(void **state)
{
	(void)state;
	char dir[300];
	srv s = {0};
	const char *more[] = {"--timeout", "2", NULL};
	start_admin(&s, dir, sizeof dir, "v-trickle", more);
	int fd = connect_to(s.port);
	assert_true(fd >= 0);
	const char head[] = "PUT /volumes/t_64x64x64_uint8.raw HTTP/1.1\r\n"
			    "Host: x\r\n" AUTH "Content-Length: 1000\r\n\r\n";
	send_all(fd, head, sizeof head - 1);
	double t0 = now_ms(), end = 0;
	char got[256] = "";
	size_t ngot = 0;
	while (!end && now_ms() - t0 < 8000 * slack()) {
		send(fd, "X", 1, MSG_NOSIGNAL | MSG_DONTWAIT);
		struct pollfd p = {.fd = fd, .events = POLLIN};
		poll(&p, 1, 200);
		if (!p.revents)
			continue;
		char b[256];
		ssize_t n = recv(fd, b, sizeof b, MSG_DONTWAIT);
		if (n > 0) {
			size_t k = (size_t)n < sizeof got - 1 - ngot
				       ? (size_t)n
				       : sizeof got - 1 - ngot;
			memcpy(got + ngot, b, k);
			ngot += k;
		} else if (n == 0 || errno != EAGAIN) {
			end = now_ms() - t0;
		}
	}
	close(fd);
	got[ngot] = '\0';
	if (!end || end < 1800 || end > 3500 * slack())
		fail_msg("trickled upload ended after %.0f ms, want ~2000",
			 end ? end : now_ms() - t0);
	if (strncmp(got, "HTTP/1.1 408", 12) != 0)
		fail_msg("trickled upload got '%.60s', want a 408", got);
	resp r;
	get(s.port, FRAME "a", &r);
	assert_int_equal(r.status, 200);
	resp_free(&r);
	/* the abort removed the staged file (MHD reports the close a little
	 * after the reaper's shutdown) */
	double t1 = now_ms();
	while (staged_left(dir) && now_ms() - t1 < 5000 * slack())
		sleep_ms(20);
	no_staged_left(dir);
	srv_stop(&s);
}

/* A large new file loads in the background: /volumes shows it loading,
 * with its size and a byte count that only grows, while the volume there
 * already is rendered (no HTTP thread waits for the load). */
static void test_loading_progress(void **state)
{
	(void)state;
	char dir[300];
	srv s = {0};
	start_admin(&s, dir, sizeof dir, "v-progress", NULL);
	enum { NX = 512, NY = 256, NZ = 256 };
	const size_t big = (size_t)NX * NY * NZ;
	unsigned char *v = malloc(big);
	assert_non_null(v);
	for (size_t i = 0; i < big; i++)
		v[i] = (unsigned char)(i * 2654435761u >> 24);
	write_file(dir, ".big", v, big);
	free(v);
	char a[600], b[600];
	snprintf(a, sizeof a, "%s/.big", dir);
	snprintf(b, sizeof b, "%s/big_512x256x256_uint8.raw", dir);
	assert_int_equal(rename(a, b), 0);
	resp r;
	request(s.port, "POST", "/admin/reload", AUTH "Content-Length: 0\r\n",
		&r);
	assert_int_equal(r.status, 202);
	resp_free(&r);
	int seen = 0, rendered = 0;
	double last = -1, t0 = now_ms();
	for (;;) {
		cJSON *j = volumes(s.port);
		const cJSON *e = find_volume(j, "big");
		const char *st =
		    e ? cJSON_GetObjectItem(e, "status")->valuestring : "";
		if (strcmp(st, "loading") == 0) {
			seen++;
			assert_int_equal(json_num(e, "progress.bytes_total"),
					 (double)big);
			double got = json_num(e, "progress.bytes_read");
			assert_true(got >= last && got <= (double)big);
			last = got;
			if (!rendered) {
				/* served meanwhile */
				get(s.port, FRAME "a", &r);
				assert_int_equal(r.status, 200);
				resp_free(&r);
				rendered = 1;
			}
		}
		int done = strcmp(st, "loaded") == 0;
		double load_ms = done ? json_num(e, "load_ms") : 0;
		cJSON_Delete(j);
		if (done) {
			/* a load too quick to see is no failure */
			if (!seen && load_ms > 50)
				fail_msg("a %.0f ms load never shown loading",
					 load_ms);
			break;
		}
		if (now_ms() - t0 > 30000 * slack())
			fail_msg("big never loaded (status '%s')", st);
		sleep_ms(2);
	}
	print_message("      a %zu-byte file shown loading %d times, last at "
		      "%.0f bytes\n",
		      big, seen, last);
	srv_stop(&s);
}

/* ---- under load ---------------------------------------------------------- */

enum { NCLIENTS = 4, NVERSIONS = 8, MAXSEEN = 4096 };

typedef struct client {
	int port;
	atomic_int *stop;
	int n, failed;
	char why[200];
	char tags[MAXSEEN][24]; /* the ETag of each answer, in order */
} client;

static void *client_main(void *arg)
{
	client *c = arg;
	while (!atomic_load(c->stop) && c->n < MAXSEEN) {
		resp r;
		char tag[128] = "", len[32] = "";
		get(c->port, FRAME "a", &r);
		header(&r, "ETag", tag, sizeof tag);
		header(&r, "Content-Length", len, sizeof len);
		/* every answer a whole 200 frame */
		if (r.status != 200 || r.closed_early || !r.len ||
		    (size_t)atol(len) != r.len) {
			if (!c->failed)
				snprintf(c->why, sizeof c->why,
					 "status %d, %zu bytes of %s, closed "
					 "early %d",
					 r.status, r.len, len, r.closed_early);
			c->failed++;
		}
		snprintf(c->tags[c->n++], sizeof c->tags[0], "%.23s", tag);
		resp_free(&r);
	}
	return NULL;
}

/* A volume replaced NVERSIONS times while NCLIENTS threads render it
 * without pause: every request a 200 with its whole body, and each
 * client sees the versions in order (once it has seen version k, never an
 * older one: the swap is one instant for everyone). The server then exits
 * clean (srv_stop: no leak under ASan, no report under TSan). */
static void test_reload_under_load(void **state)
{
	(void)state;
	char dir[300];
	srv s = {0};
	start_admin(&s, dir, sizeof dir, "v-load", NULL);
	char tags[NVERSIONS + 1][24];
	resp r;
	char tag[128];
	assert_int_equal(get_tagged(s.port, FRAME "a", &r, tag, sizeof tag),
			 200);
	resp_free(&r);
	snprintf(tags[0], sizeof tags[0], "%.23s", tag);
	atomic_int stop;
	atomic_init(&stop, 0);
	static client cl[NCLIENTS];
	pthread_t th[NCLIENTS];
	for (int i = 0; i < NCLIENTS; i++) {
		memset(&cl[i], 0, sizeof cl[i]);
		cl[i].port = s.port;
		cl[i].stop = &stop;
		assert_int_equal(
		    pthread_create(&th[i], NULL, client_main, &cl[i]), 0);
	}
	for (int k = 1; k <= NVERSIONS; k++) {
		sleep_ms(30);
		put_version(dir, BALL_FILE, k);
		if (k % 2)
			reload(s.port);
		else {
			/* SIGHUP does the same; wait for its scan */
			cJSON *j = volumes(s.port);
			double n = json_num(j, "reload.requested") + 1;
			cJSON_Delete(j);
			assert_int_equal(kill(s.pid, SIGHUP), 0);
			wait_scan(s.port, n);
		}
		assert_int_equal(
		    get_tagged(s.port, FRAME "a", &r, tag, sizeof tag), 200);
		resp_free(&r);
		snprintf(tags[k], sizeof tags[k], "%.23s", tag);
		assert_string_not_equal(tags[k], tags[k - 1]);
	}
	sleep_ms(30);
	atomic_store(&stop, 1);
	int total = 0;
	for (int i = 0; i < NCLIENTS; i++) {
		pthread_join(th[i], NULL);
		if (cl[i].failed)
			fail_msg("client %d: %d of %d requests failed (%s)", i,
				 cl[i].failed, cl[i].n, cl[i].why);
		int last = 0;
		for (int m = 0; m < cl[i].n; m++) {
			int ver = -1;
			for (int k = 0; k <= NVERSIONS && ver < 0; k++)
				if (strcmp(cl[i].tags[m], tags[k]) == 0)
					ver = k;
			if (ver < 0)
				fail_msg("client %d: ETag %s of no version", i,
					 cl[i].tags[m]);
			if (ver < last)
				fail_msg("client %d: version %d after %d", i,
					 ver, last);
			last = ver;
		}
		total += cl[i].n;
	}
	print_message("      %d frames by %d clients over %d versions, "
		      "none failed\n",
		      total, NCLIENTS, NVERSIONS + 1);
	srv_stop(&s); /* exit 0: every version freed, nothing leaked */
}

static int setup(void **state)
{
	if (setup_files(state) != 0)
		return -1;
	snprintf(g_token_file, sizeof g_token_file, "%s/token", g_tmp);
	write_file(g_tmp, "token", TOKEN "\n", strlen(TOKEN) + 1);
	return 0;
}

int main(void)
{
	const struct CMUnitTest tests[] = {
	    cmocka_unit_test(test_reload_add_replace_remove),
	    cmocka_unit_test(test_sighup_reloads),
	    cmocka_unit_test(test_upload),
	    cmocka_unit_test(test_budget),
	    cmocka_unit_test(test_upload_trickle_timed_out),
	    cmocka_unit_test(test_loading_progress),
	    cmocka_unit_test(test_reload_under_load),
	};
	signal(SIGPIPE, SIG_IGN);
	int fails = cmocka_run_group_tests_name("server reload", tests, setup,
						teardown_files);
	return fails ? 1 : 0;
}
