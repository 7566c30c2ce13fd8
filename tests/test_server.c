/*
 * test_server.c - cuboidd tested from outside: a real server process on
 * an ephemeral loopback port, a tiny HTTP client on plain sockets, and
 * the answers checked byte by byte (status, headers, PNG decoded with
 * libpng to the requested size, ETag/304, 503 under a full queue, static
 * traversal attempts, clean exit on SIGTERM). Also unit tests of the
 * pieces with no sockets: option parsing, the job queue and the stats.
 *
 * The server binary is $CUBOIDD, else $BUILD/cuboidd, else ../cuboidd
 * next to this test binary. Every server is started with
 * PR_SET_PDEATHSIG, so none outlives a crashed test.
 */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <cmocka.h>

#include "server/catalog.h"
#include "server/jobs.h"
#include "server/query.h"
#include "server/server.h"
#include "server/stats.h"

#include <cjson/cJSON.h>
#include <png.h>
#include <turbojpeg.h>

#include <arpa/inet.h>
#include <ctype.h>
#include <dirent.h>
#include <errno.h>
#include <fcntl.h>
#include <libgen.h>
#include <limits.h>
#include <netinet/in.h>
#include <poll.h>
#include <pthread.h>
#include <signal.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <sys/prctl.h>
#include <sys/resource.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/time.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

/* ---- fixture: files ----------------------------------------------------- */

/* Sizes keep every path built from them provably short (-Werror). */
static char g_tmp[128];	 /* temp root */
static char g_vols[256]; /* volume directory */
static char g_web[256];	 /* web root */
static char g_bin[1024]; /* cuboidd */

static const char SECRET[] = "TOP-SECRET-DO-NOT-SERVE";

static void write_file(const char *dir, const char *name, const void *data,
		       size_t len)
{
	char path[PATH_MAX];
	snprintf(path, sizeof path, "%s/%s", dir, name);
	FILE *f = fopen(path, "wb");
	assert_non_null(f);
	assert_int_equal(fwrite(data, 1, len, f), len);
	fclose(f);
}

/* A 64^3 ball with a soft edge: nearly every ray of a fitted view hits.
 * Written to dir as name_64x64x64_uint8.raw. */
static void make_ball_in(const char *dir, const char *name)
{
	const int n = 64;
	unsigned char *b = malloc((size_t)n * n * n);
	assert_non_null(b);
	for (int z = 0; z < n; z++)
		for (int y = 0; y < n; y++)
			for (int x = 0; x < n; x++) {
				double dx = x - 31.5, dy = y - 31.5,
				       dz = z - 31.5;
				double r2 = dx * dx + dy * dy + dz * dz;
				int v = r2 < 28 * 28 ? 255 - (int)(r2 / 4) : 0;
				b[x + n * (y + n * z)] =
				    (unsigned char)(v < 0 ? 0 : v);
			}
	char file[160];
	snprintf(file, sizeof file, "%s_64x64x64_uint8.raw", name);
	write_file(dir, file, b, (size_t)n * n * n);
	free(b);
}

static void make_ball(void)
{
	make_ball_in(g_vols, "ball");
}

static void find_binary(void)
{
	const char *env = getenv("CUBOIDD");
	if (env) {
		snprintf(g_bin, sizeof g_bin, "%s", env);
		return;
	}
	env = getenv("BUILD");
	if (env) {
		snprintf(g_bin, sizeof g_bin, "%s/cuboidd", env);
		if (access(g_bin, X_OK) == 0)
			return;
	}
	char self[900];
	ssize_t n = readlink("/proc/self/exe", self, sizeof self - 1);
	assert_true(n > 0);
	self[n] = '\0';
	snprintf(g_bin, sizeof g_bin, "%s/../cuboidd", dirname(self));
}

static int setup_files(void **state)
{
	(void)state;
	find_binary();
	if (access(g_bin, X_OK) != 0) {
		fprintf(stderr, "test_server: %s not found\n", g_bin);
		return -1;
	}
	snprintf(g_tmp, sizeof g_tmp, "/tmp/cuboid-test-server.XXXXXX");
	if (!mkdtemp(g_tmp))
		return -1;
	snprintf(g_vols, sizeof g_vols, "%s/vols", g_tmp);
	snprintf(g_web, sizeof g_web, "%s/web", g_tmp);
	char sub[PATH_MAX];
	snprintf(sub, sizeof sub, "%s/sub", g_web);
	if (mkdir(g_vols, 0755) || mkdir(g_web, 0755) || mkdir(sub, 0755))
		return -1;
	make_ball();
	write_file(g_vols, "broken_16x16x16_uint8.raw", "short", 5);
	write_file(g_vols, "notes.txt", "not a volume", 12);
	write_file(g_vols, ".hidden_8x8x8_uint8.raw", "x", 1);
	static const char html[] = "<!doctype html><html><body>viewer"
				   "</body></html>";
	write_file(g_web, "index.html", html, sizeof html - 1);
	write_file(g_web, "style.css", "body{}", 6);
	write_file(sub, "page.html", "<p>sub</p>", 10);
	write_file(g_web, ".env", SECRET, sizeof SECRET - 1);
	write_file(g_tmp, "secret.txt", SECRET, sizeof SECRET - 1);
	char target[PATH_MAX], link[PATH_MAX];
	snprintf(target, sizeof target, "%s/secret.txt", g_tmp);
	snprintf(link, sizeof link, "%s/link-out.txt", g_web);
	if (symlink(target, link) != 0)
		return -1;
	/* A directory link out of the root, and a FIFO: opening a FIFO for
	 * reading blocks until a writer comes, which must not stall a
	 * polling thread. */
	snprintf(link, sizeof link, "%s/linkdir", g_web);
	if (symlink(g_tmp, link) != 0)
		return -1;
	snprintf(link, sizeof link, "%s/pipe.txt", g_web);
	if (mkfifo(link, 0644) != 0)
		return -1;
	return 0;
}

static int teardown_files(void **state)
{
	(void)state;
	char cmd[256];
	if (g_tmp[0] && strncmp(g_tmp, "/tmp/cuboid-test-server.", 24) == 0) {
		snprintf(cmd, sizeof cmd, "rm -rf '%s'", g_tmp);
		int rc = system(cmd);
		(void)rc;
	}
	return 0;
}

/* ---- fixture: server processes ------------------------------------------ */

typedef struct srv {
	pid_t pid;
	int port;
	char log[256];
} srv;

/* Starts cuboidd on volume directory vols with the test web root plus
 * extra args (NULL-terminated; a later flag overrides an earlier one);
 * waits for its "listening on" line. */
static void srv_start_in(srv *s, const char *vols, const char *const *extra)
{
	static int seq;
	snprintf(s->log, sizeof s->log, "%s/server-%d.log", g_tmp, seq++);
	int out[2];
	assert_int_equal(pipe(out), 0);
	const char *argv[40] = {g_bin,	     "--port",	  "0",
				"--volumes", vols,	  "--web",
				g_web,	     "--timeout", "5"};
	int argc = 9;
	for (int i = 0; extra && extra[i]; i++)
		argv[argc++] = extra[i];
	argv[argc] = NULL;
	pid_t pid = fork();
	assert_true(pid >= 0);
	if (pid == 0) {
		prctl(PR_SET_PDEATHSIG, SIGKILL);
		dup2(out[1], STDOUT_FILENO);
		int fd = open(s->log, O_WRONLY | O_CREAT | O_TRUNC, 0644);
		if (fd >= 0)
			dup2(fd, STDERR_FILENO);
		close(out[0]);
		close(out[1]);
		execv(g_bin, (char *const *)argv);
		_exit(127);
	}
	close(out[1]);
	s->pid = pid;
	s->port = 0;
	char line[256];
	size_t n = 0;
	struct pollfd pfd = {.fd = out[0], .events = POLLIN};
	while (n < sizeof line - 1 && poll(&pfd, 1, 10000) > 0) {
		ssize_t r = read(out[0], line + n, 1);
		if (r <= 0)
			break;
		if (line[n] == '\n')
			break;
		n++;
	}
	line[n] = '\0';
	close(out[0]);
	const char *colon = strrchr(line, ':');
	if (strstr(line, "listening on") && colon)
		s->port = atoi(colon + 1);
	if (s->port <= 0) {
		kill(pid, SIGKILL);
		waitpid(pid, NULL, 0);
		fail_msg("cuboidd did not start: '%s' (log %s)", line, s->log);
	}
}

static void srv_start(srv *s, const char *const *extra)
{
	srv_start_in(s, g_vols, extra);
}

/* Waits up to ms for pid; returns its wait status or -1 on timeout. */
static int wait_exit(pid_t pid, int ms)
{
	for (int i = 0; i < ms / 10; i++) {
		int st;
		pid_t r = waitpid(pid, &st, WNOHANG);
		if (r == pid)
			return st;
		struct timespec ts = {0, 10000000};
		nanosleep(&ts, NULL);
	}
	return -1;
}

/* How much slower the server runs under the sanitizer the tests were
 * built with (mk/check.mk exports CUBOID_SANITIZER): TSan slows a frame
 * 5-10x, so fixed waits scale with it. A wait that still runs out is a
 * hang, not slowness. */
static int slow_factor(void)
{
	const char *san = getenv("CUBOID_SANITIZER");
	if (san && strcmp(san, "thread") == 0)
		return 5;
	if (san && *san)
		return 2;
	return 1;
}

/* SIGTERM, then asserts a clean exit 0 within 10 s (times slow_factor). */
static void srv_stop(srv *s)
{
	if (s->pid <= 0)
		return;
	kill(s->pid, SIGTERM);
	int limit_s = 10 * slow_factor();
	int st = wait_exit(s->pid, limit_s * 1000);
	if (st == -1) {
		kill(s->pid, SIGKILL);
		waitpid(s->pid, NULL, 0);
	}
	s->pid = 0;
	if (st == -1)
		fail_msg("cuboidd did not exit within %d s of SIGTERM",
			 limit_s);
	if (!WIFEXITED(st) || WEXITSTATUS(st) != 0)
		fail_msg("cuboidd exited with status 0x%x (log %s)", st,
			 s->log);
}

/* ---- a tiny HTTP client ------------------------------------------------- */

typedef struct resp {
	int status;
	char head[16384]; /* status line and headers */
	unsigned char *body;
	size_t len;
	int closed_early; /* connection ended before a full response */
} resp;

/* Connects from source address src (NULL: any) to dst:port. Every
 * 127.x.y.z is this host, so 127.0.0.2, .3, ... act as distinct clients
 * for the per-address limit. */
static int connect_between(const char *src, const char *dst, int port)
{
	int fd = socket(AF_INET, SOCK_STREAM | SOCK_CLOEXEC, 0);
	assert_true(fd >= 0);
	struct timeval tv = {30, 0};
	setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof tv);
	if (src) {
		struct sockaddr_in b = {.sin_family = AF_INET};
		inet_pton(AF_INET, src, &b.sin_addr);
		if (bind(fd, (struct sockaddr *)&b, sizeof b) != 0) {
			close(fd);
			return -1;
		}
	}
	struct sockaddr_in a = {.sin_family = AF_INET,
				.sin_port = htons((uint16_t)port)};
	inet_pton(AF_INET, dst, &a.sin_addr);
	if (connect(fd, (struct sockaddr *)&a, sizeof a) != 0) {
		close(fd);
		return -1;
	}
	return fd;
}

static int connect_to(int port)
{
	return connect_between(NULL, "127.0.0.1", port);
}

static void send_all(int fd, const char *data, size_t len)
{
	while (len) {
		ssize_t w = send(fd, data, len, MSG_NOSIGNAL);
		if (w <= 0)
			return;
		data += w;
		len -= (size_t)w;
	}
}

/* Value of header name in r (case-insensitive), copied to out; NULL when
 * absent. */
static const char *header(const resp *r, const char *name, char *out,
			  size_t cap)
{
	size_t nl = strlen(name);
	const char *p = strstr(r->head, "\r\n");
	while (p && p[2]) {
		p += 2;
		if (strncasecmp(p, name, nl) == 0 && p[nl] == ':') {
			const char *v = p + nl + 1;
			while (*v == ' ')
				v++;
			const char *e = strstr(v, "\r\n");
			size_t n = e ? (size_t)(e - v) : strlen(v);
			if (n >= cap)
				n = cap - 1;
			memcpy(out, v, n);
			out[n] = '\0';
			return out;
		}
		p = strstr(p, "\r\n");
	}
	return NULL;
}

/* Reads one response from fd (Content-Length framed, or to EOF). */
static void read_resp(int fd, resp *r, int head_only)
{
	memset(r, 0, sizeof *r);
	size_t cap = 1 << 16, n = 0;
	unsigned char *buf = malloc(cap);
	assert_non_null(buf);
	size_t hend = 0, want = (size_t)-1;
	for (;;) {
		if (hend && n >= want)
			break;
		if (n == cap) {
			cap *= 2;
			unsigned char *nb = realloc(buf, cap);
			if (!nb)
				free(buf);
			assert_non_null(nb);
			buf = nb;
		}
		ssize_t got = recv(fd, buf + n, cap - n, 0);
		if (got <= 0) {
			if (!hend || (want != (size_t)-1 && n < want))
				r->closed_early = 1;
			break;
		}
		n += (size_t)got;
		if (!hend) {
			unsigned char *e = memmem(buf, n, "\r\n\r\n", 4);
			if (e) {
				hend = (size_t)(e - buf) + 4;
				size_t hl = hend < sizeof r->head
						? hend
						: sizeof r->head - 1;
				memcpy(r->head, buf, hl);
				r->head[hl] = '\0';
				char cl[32];
				r->status = atoi(r->head + 9);
				if (head_only || r->status == 304)
					want = hend;
				else if (header(r, "Content-Length", cl,
						sizeof cl))
					want = hend + strtoul(cl, NULL, 10);
			}
		}
	}
	if (hend) {
		r->len = n - hend;
		if (want != (size_t)-1 && r->len > want - hend)
			r->len = want - hend;
		r->body = malloc(r->len + 1);
		assert_non_null(r->body);
		memcpy(r->body, buf + hend, r->len);
		r->body[r->len] = '\0';
	}
	free(buf);
}

static void resp_free(resp *r)
{
	free(r->body);
	r->body = NULL;
}

/* One request on a fresh connection: method, raw target (sent exactly as
 * given, no normalisation), extra header lines ("Name: v\r\n..."). */
static void request_from(const char *src, int port, const char *method,
			 const char *target, const char *extra, resp *r)
{
	int fd = connect_between(src, "127.0.0.1", port);
	assert_true(fd >= 0);
	size_t cap =
	    strlen(method) + strlen(target) + (extra ? strlen(extra) : 0) + 128;
	char *req = malloc(cap);
	assert_non_null(req);
	int n = snprintf(req, cap,
			 "%s %s HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: "
			 "close\r\n%s\r\n",
			 method, target, extra ? extra : "");
	assert_true(n > 0 && (size_t)n < cap);
	send_all(fd, req, (size_t)n);
	free(req);
	read_resp(fd, r, strcmp(method, "HEAD") == 0);
	close(fd);
}

static void request(int port, const char *method, const char *target,
		    const char *extra, resp *r)
{
	request_from(NULL, port, method, target, extra, r);
}

static void get(int port, const char *target, resp *r)
{
	request(port, "GET", target, NULL, r);
}

static cJSON *json_body(const resp *r)
{
	cJSON *j = cJSON_ParseWithLength((const char *)r->body, r->len);
	if (!j)
		fail_msg("not JSON: '%.200s'", r->body ? (char *)r->body : "");
	return j;
}

static double json_num(const cJSON *o, const char *path)
{
	char buf[256];
	snprintf(buf, sizeof buf, "%s", path);
	const cJSON *cur = o;
	for (char *tok = strtok(buf, "."); tok; tok = strtok(NULL, "."))
		cur = cJSON_GetObjectItemCaseSensitive(cur, tok);
	if (!cJSON_IsNumber(cur))
		fail_msg("%s is not a number", path);
	return cur->valuedouble;
}

/* Decodes a PNG; returns its RGB pixels (malloc'd) and size. */
static unsigned char *png_decode(const resp *r, int *w, int *h)
{
	png_image im;
	memset(&im, 0, sizeof im);
	im.version = PNG_IMAGE_VERSION;
	if (!png_image_begin_read_from_memory(&im, r->body, r->len))
		fail_msg("not a PNG: %s", im.message);
	im.format = PNG_FORMAT_RGB;
	unsigned char *px = malloc(PNG_IMAGE_SIZE(im));
	assert_non_null(px);
	if (!png_image_finish_read(&im, NULL, px, 0, NULL))
		fail_msg("PNG decode failed: %s", im.message);
	*w = (int)im.width;
	*h = (int)im.height;
	return px;
}

/* ---- the shared server of the route tests ------------------------------- */

static srv g_srv;

static int setup_main(void **state)
{
	if (setup_files(state))
		return -1;
	const char *extra[] = {"--threads", "2", NULL};
	srv_start(&g_srv, extra);
	return 0;
}

static int teardown_main(void **state)
{
	if (g_srv.pid > 0) {
		kill(g_srv.pid, SIGTERM);
		if (wait_exit(g_srv.pid, 10000) == -1) {
			kill(g_srv.pid, SIGKILL);
			waitpid(g_srv.pid, NULL, 0);
		}
	}
	return teardown_files(state);
}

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

/* Fetches a PNG frame and checks its headers and size; returns pixels. */
static unsigned char *get_png(const char *target, int want_w, int want_h,
			      resp *r)
{
	get(g_srv.port, target, r);
	if (r->status != 200)
		fail_msg("%s: status %d: %.300s", target, r->status,
			 r->body ? (char *)r->body : "");
	char v[256];
	assert_non_null(header(r, "Content-Type", v, sizeof v));
	assert_string_equal(v, "image/png");
	assert_non_null(header(r, "Content-Length", v, sizeof v));
	assert_int_equal(strtoul(v, NULL, 10), r->len);
	int w, h;
	unsigned char *px = png_decode(r, &w, &h);
	assert_int_equal(w, want_w);
	assert_int_equal(h, want_h);
	return px;
}

static void test_render_png(void **state)
{
	(void)state;
	resp r;
	unsigned char *px = get_png("/render?az=30&el=20", 512, 512, &r);
	/* The ball fills the middle: the centre pixel is lit, a corner is
	 * background. */
	size_t c = ((size_t)256 * 512 + 256) * 3;
	assert_true(px[c] + px[c + 1] + px[c + 2] > 0);
	assert_int_equal(px[0] + px[1] + px[2], 0);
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

typedef struct burst {
	int port;
	const char *target;
	int status;
	int retry_after;
	int closed_early;
	int idx;
} burst;

static void *burst_main(void *arg)
{
	burst *b = arg;
	char t[256];
	snprintf(t, sizeof t, b->target, b->idx);
	int fd = connect_to(b->port);
	if (fd < 0) {
		b->status = -1;
		return NULL;
	}
	char req[512];
	int n = snprintf(req, sizeof req,
			 "GET %s HTTP/1.1\r\nHost: x\r\nConnection: "
			 "close\r\n\r\n",
			 t);
	send_all(fd, req, (size_t)n);
	resp r;
	read_resp(fd, &r, 0);
	close(fd);
	b->status = r.status;
	b->closed_early = r.closed_early;
	char v[32];
	b->retry_after = header(&r, "Retry-After", v, sizeof v) != NULL;
	resp_free(&r);
	return NULL;
}

/* Runs n concurrent requests of target (a printf format with %d = the
 * request index); fills out[0..n). */
static void run_burst(int port, const char *target, int n, burst *out)
{
	pthread_t th[64];
	assert_true(n <= 64);
	for (int i = 0; i < n; i++) {
		out[i] = (burst){.port = port, .target = target, .idx = i};
		assert_int_equal(
		    pthread_create(&th[i], NULL, burst_main, &out[i]), 0);
	}
	for (int i = 0; i < n; i++)
		pthread_join(th[i], NULL);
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

/* The number at path in r's JSON body (r must be a 200); frees r. */
static double take_json_num(resp *r, const char *path)
{
	assert_int_equal(r->status, 200);
	cJSON *j = json_body(r);
	double n = json_num(j, path);
	cJSON_Delete(j);
	resp_free(r);
	return n;
}

static double stats_num(int port, const char *path)
{
	resp r;
	get(port, "/stats", &r);
	return take_json_num(&r, path);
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

/* ---- tests with their own server ---------------------------------------- */

static void test_queue_full_503(void **state)
{
	(void)state;
	srv s = {0};
	/* No deadline: under a sanitizer these frames take longer than the
	 * default 10 s, and this test is about the queue. */
	const char *extra[] = {"--threads", "1", "--workers", "1",
			       "--queue",   "1", "--quiet",   "--deadline-ms",
			       "0",	    NULL};
	srv_start(&s, extra);
	/* Slow frames: 1 renders, 1 waits, the rest must get 503 at once. */
	burst b[10];
	run_burst(s.port, "/render?w=1024&h=1024&interp=linear&step=0.5&az=%d",
		  10, b);
	int ok = 0, busy = 0;
	for (int i = 0; i < 10; i++) {
		if (b[i].status == 200)
			ok++;
		else if (b[i].status == 503) {
			busy++;
			assert_true(b[i].retry_after);
		} else {
			fail_msg("request %d: status %d", i, b[i].status);
		}
	}
	if (ok < 1 || busy < 1)
		fail_msg("%d ok, %d busy: want both", ok, busy);
	assert_true(stats_num(s.port, "errors_by_status.503") == busy);
	assert_true(stats_num(s.port, "queue.capacity") == 1);
	srv_stop(&s);
}

static void test_max_pixels_flag(void **state)
{
	(void)state;
	srv s = {0};
	const char *extra[] = {"--max-pixels", "10000", "--quiet", NULL};
	srv_start(&s, extra);
	resp r;
	get(s.port, "/render?w=100&h=100", &r);
	assert_int_equal(r.status, 200);
	resp_free(&r);
	get(s.port, "/render?w=101&h=100", &r);
	assert_int_equal(r.status, 413);
	resp_free(&r);
	srv_stop(&s);
}

static void test_process_flags(void **state)
{
	(void)state;
	struct {
		const char *args;
		int want;
	} cases[] = {
	    {"--bogus", 2},
	    {"--port 99999", 2},
	    {"--port", 2},
	    {"--threads 0", 2},
	    {"--queue -1", 2},
	    {"--help", 0},
	    {"--volumes /nonexistent/dir --port 0", 1},
	    {"--listen not-an-address --port 0", 1},
	    {"--deadline-ms -1", 2},
	    {"--deadline-ms 1e3", 2},
	    {"--max-header-bytes 10", 2},
	    {"--max-volume-bytes lots", 2},
	    {"--max-conns 0", 2},
	    {"--timeout 0", 2},
	};
	for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
		char cmd[2048];
		snprintf(cmd, sizeof cmd,
			 "'%s' %s --web '%s' >/dev/null 2>'%s/flags.err'",
			 g_bin, cases[i].args, g_web, g_tmp);
		int st = system(cmd);
		assert_true(WIFEXITED(st));
		if (WEXITSTATUS(st) != cases[i].want)
			fail_msg("cuboidd %s: exit %d, want %d", cases[i].args,
				 WEXITSTATUS(st), cases[i].want);
		if (cases[i].want == 2) {
			/* One line on stderr. */
			char path[256];
			snprintf(path, sizeof path, "%s/flags.err", g_tmp);
			FILE *f = fopen(path, "r");
			assert_non_null(f);
			int lines = 0, c;
			while ((c = fgetc(f)) != EOF)
				lines += c == '\n';
			fclose(f);
			assert_int_equal(lines, 1);
		}
	}
}

/* ---- helpers of the limit tests ----------------------------------------- */

static double now_ms(void)
{
	struct timespec t;
	clock_gettime(CLOCK_MONOTONIC, &t);
	return (double)t.tv_sec * 1e3 + (double)t.tv_nsec / 1e6;
}

static void sleep_ms(int ms)
{
	struct timespec ts = {ms / 1000, (long)(ms % 1000) * 1000000L};
	nanosleep(&ts, NULL);
}

/* Time bounds are for the production build; sanitizers and valgrind
 * (mk/check.mk runs this suite under all three) slow both ends down. */
static double slack(void)
{
	const char *pre = getenv("LD_PRELOAD");
	if (getenv("ASAN_OPTIONS") || getenv("TSAN_OPTIONS") ||
	    (pre && strstr(pre, "vgpreload")))
		return 5.0;
	return 1.0;
}

/* Raises this process's descriptor limit to at least n; 0 when it
 * cannot (the caller skips). The server inherits it. */
static int want_fds(rlim_t n)
{
	struct rlimit rl;
	if (getrlimit(RLIMIT_NOFILE, &rl) != 0)
		return 0;
	if (rl.rlim_cur != RLIM_INFINITY && rl.rlim_cur < n) {
		if (rl.rlim_max != RLIM_INFINITY && rl.rlim_max < n)
			return 0;
		rl.rlim_cur = n;
		if (setrlimit(RLIMIT_NOFILE, &rl) != 0)
			return 0;
	}
	return 1;
}

/* Sends one keep-alive GET on fd and reads the reply into r. */
static void get_on(int fd, const char *target, resp *r)
{
	char req[512];
	int n = snprintf(req, sizeof req,
			 "GET %s HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n", target);
	send_all(fd, req, (size_t)n);
	read_resp(fd, r, 0);
}

/* A number from /stats asked from source address src of a server at its
 * connection limit: a 503 (over the limit until the server has seen other
 * connections close) is retried for up to 2 s, any other status fails. */
static double stats_num_when_room(const char *src, int port, const char *path)
{
	for (int i = 0; i < 100; i++) {
		resp r;
		request_from(src, port, "GET", "/stats", NULL, &r);
		if (r.status != 503)
			return take_json_num(&r, path);
		resp_free(&r);
		sleep_ms(20);
	}
	fail_msg("/stats from %s: 503 for 2 s", src);
	return -1;
}

/* A keep-alive connection from src that got a 200. A connection the
 * server has answered and closed still counts until the server has
 * cleaned it up, so a request just under a limit may see 503 for a
 * moment: retry for up to 2 s. */
static int open_served(const char *src, int port)
{
	for (int i = 0; i < 100; i++) {
		int fd = connect_between(src, "127.0.0.1", port);
		assert_true(fd >= 0);
		resp r;
		get_on(fd, "/healthz", &r);
		int st = r.status;
		resp_free(&r);
		if (st == 200)
			return fd;
		close(fd);
		sleep_ms(20);
	}
	fail_msg("no 200 from %s within 2 s", src);
	return -1;
}

/* ---- unit tests: the new /render parameters ----------------------------- */

static int qparse(const char *raw, render_query *rq, char *err, size_t n)
{
	query_list *q = malloc(sizeof *q);
	assert_non_null(q);
	int rc = query_split(raw, q, err, n);
	if (!rc)
		rc = render_query_parse(q, 4096L * 4096L, rq, err, n);
	free(q);
	return rc;
}

static void qcanon(const char *raw, char *out, size_t n)
{
	render_query rq;
	char err[600];
	if (qparse(raw, &rq, err, sizeof err))
		fail_msg("%s: %s", raw, err);
	assert_true(render_query_canonical(&rq, out, n) > 0);
}

static void test_query_library_params(void **state)
{
	(void)state;
	render_query rq;
	char err[600];
	assert_int_equal(qparse("", &rq, err, sizeof err), 0);
	cb_render_params d;
	cb_render_params_default(&d);
	assert_int_equal(rq.params.compositing, d.compositing);
	assert_true(rq.params.termination == d.termination);
	assert_int_equal(rq.params.skip, d.skip);
	assert_int_equal(rq.params.scalar, d.scalar);
	assert_int_equal(rq.params.cuboid_budget, d.cuboid_budget);

	assert_int_equal(qparse("compositing=back-to-front&termination=0.5&"
				"skip=1&scalar=1&cuboid=64x16x8&cuboid_budget="
				"4096",
				&rq, err, sizeof err),
			 0);
	assert_int_equal(rq.params.compositing, CB_BACK_TO_FRONT);
	assert_true(rq.params.termination == 0.5);
	assert_int_equal(rq.params.skip, 1);
	assert_int_equal(rq.params.scalar, 1);
	assert_int_equal(rq.params.cuboid[0], 64);
	assert_int_equal(rq.params.cuboid[1], 16);
	assert_int_equal(rq.params.cuboid[2], 8);
	assert_int_equal(rq.params.cuboid_budget, 4096);
	assert_int_equal(qparse("cuboid=auto", &rq, err, sizeof err), 0);
	assert_int_equal(
	    rq.params.cuboid[0] + rq.params.cuboid[1] + rq.params.cuboid[2], 0);

	/* paper=1 is the published loop; explicit parameters win whatever
	 * their position. */
	assert_int_equal(qparse("paper=1", &rq, err, sizeof err), 0);
	cb_render_params p = d;
	cb_render_params_paper(&p);
	assert_int_equal(rq.params.compositing, p.compositing);
	assert_true(rq.params.termination == p.termination);
	assert_int_equal(rq.params.skip, p.skip);
	assert_int_equal(rq.params.scalar, p.scalar);
	assert_int_equal(rq.params.cuboid_budget, p.cuboid_budget);
	assert_int_equal(
	    qparse("compositing=front-to-back&paper=1", &rq, err, sizeof err),
	    0);
	assert_int_equal(rq.params.compositing, CB_FRONT_TO_BACK);
	assert_int_equal(rq.params.scalar, 1);
	assert_int_equal(qparse("paper=0", &rq, err, sizeof err), 0);
	assert_int_equal(rq.params.compositing, d.compositing);

	/* Each of them is its own frame in the ETag, even those that do
	 * not change the image, so timing comparisons are rendered. */
	char a[4096], b[4096];
	const char *differ[] = {
	    "compositing=back-to-front",
	    "termination=0.5",
	    "skip=1",
	    "scalar=1",
	    "cuboid=32x8x8",
	    "cuboid_budget=0",
	    "paper=1",
	};
	qcanon("", a, sizeof a);
	for (size_t i = 0; i < sizeof differ / sizeof differ[0]; i++) {
		qcanon(differ[i], b, sizeof b);
		if (strcmp(a, b) == 0)
			fail_msg("%s: same canonical form as the default",
				 differ[i]);
	}
	qcanon("paper=1", a, sizeof a);
	qcanon("compositing=back-to-front&termination=1&cuboid_budget=0&"
	       "skip=0&scalar=1",
	       b, sizeof b);
	assert_string_equal(a, b);
	qcanon("termination=0.99&compositing=front-to-back&skip=auto", a,
	       sizeof a);
	qcanon("", b, sizeof b);
	assert_string_equal(a, b);

	struct {
		const char *raw, *name;
	} bad[] = {
	    {"compositing=sideways", "compositing"},
	    {"compositing=", "compositing"},
	    {"termination=0", "termination"},
	    {"termination=1.01", "termination"},
	    {"termination=-0.5", "termination"},
	    {"termination=nan", "termination"},
	    {"skip=2", "skip"},
	    {"skip=true", "skip"},
	    {"scalar=", "scalar"},
	    {"paper=yes", "paper"},
	    {"paper", "paper"},
	    {"paper=1&paper=1", "paper"},
	    {"cuboid=0x8x8", "cuboid"},
	    {"cuboid=128x8", "cuboid"},
	    {"cuboid=128x8x8x8", "cuboid"},
	    {"cuboid=16385x8x8", "cuboid"},
	    {"cuboid=-1x8x8", "cuboid"},
	    {"cuboid=8X8X8", "cuboid"},
	    {"cuboid=9999999999x1x1", "cuboid"},
	    {"cuboid_budget=511", "cuboid_budget"},
	    {"cuboid_budget=16777217", "cuboid_budget"},
	    {"cuboid_budget=-1", "cuboid_budget"},
	    /* Plain decimal numbers only. */
	    {"az=0x10", "az"},
	    {"az=0x1p4", "az"},
	    {"az=infinity", "az"},
	    {"az=nan(1)", "az"},
	    {"az=1e", "az"},
	    {"az=.", "az"},
	    {"az=1e-320", "az"},
	};
	for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
		int rc = qparse(bad[i].raw, &rq, err, sizeof err);
		if (rc != 400 ||
		    strncmp(err, bad[i].name, strlen(bad[i].name)) != 0)
			fail_msg("'%s': got %d '%s', want 400 naming '%s'",
				 bad[i].raw, rc, err, bad[i].name);
	}
	const char *good[] = {
	    "az=.5",  "az=5.",	       "az=%2B1",	   "az=-1.5e2",
	    "az=1E3", "termination=1", "cuboid_budget=512"};
	for (size_t i = 0; i < sizeof good / sizeof good[0]; i++)
		if (qparse(good[i], &rq, err, sizeof err) != 0)
			fail_msg("'%s': %s", good[i], err);
}

/* ---- route tests: limits on the shared server --------------------------- */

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

static void test_default_listen_loopback(void **state)
{
	(void)state;
	/* srv_start gives no --listen: the default must be 127.0.0.1
	 * itself, not a wildcard, so another local address (as a LAN
	 * address would be) finds nothing listening. */
	int fd = connect_between(NULL, "127.0.0.2", g_srv.port);
	if (fd >= 0) {
		close(fd);
		fail_msg("cuboidd answers on 127.0.0.2: not bound to "
			 "127.0.0.1 only");
	}
	assert_int_equal(errno, ECONNREFUSED);
	fd = connect_to(g_srv.port);
	assert_true(fd >= 0);
	close(fd);
}

static void test_header_limits(void **state)
{
	(void)state;
	char *h = malloc(50000);
	assert_non_null(h);
	/* Under --max-header-bytes (8192): served. */
	strcpy(h, "X-Pad: ");
	memset(h + 7, 'a', 6000);
	strcpy(h + 6007, "\r\n");
	resp r;
	request(g_srv.port, "GET", "/healthz", h, &r);
	assert_int_equal(r.status, 200);
	resp_free(&r);
	/* Over it, in one header or in many: 431 with a JSON error. */
	memset(h + 7, 'a', 9000);
	strcpy(h + 9007, "\r\n");
	request(g_srv.port, "GET", "/render?w=8&h=8", h, &r);
	assert_int_equal(r.status, 431);
	assert_non_null(strstr((char *)r.body, "header"));
	resp_free(&r);
	h[0] = '\0';
	for (int i = 0; i < 700; i++)
		strcat(h, "X-Many: 0123456\r\n");
	request(g_srv.port, "GET", "/healthz", h, &r);
	assert_int_equal(r.status, 431);
	resp_free(&r);
	/* Far over (beyond libmicrohttpd's per-connection pool): still
	 * 431, from the library. */
	strcpy(h, "X-Pad: ");
	memset(h + 7, 'a', 45000);
	strcpy(h + 45007, "\r\n");
	request(g_srv.port, "GET", "/healthz", h, &r);
	assert_int_equal(r.status, 431);
	resp_free(&r);
	free(h);
	/* And a URI far beyond the pool: 414 from the library too. */
	char *t = malloc(70000);
	assert_non_null(t);
	strcpy(t, "/render?tf=");
	memset(t + 11, '0', 65000);
	t[65011] = '\0';
	get(g_srv.port, t, &r);
	assert_int_equal(r.status, 414);
	resp_free(&r);
	free(t);
}

static void test_many_idle_connections(void **state)
{
	(void)state;
	enum { N = 500 };
	if (!want_fds(N + 200))
		skip();
	/* 500 clients that connect and then say nothing (half of them
	 * after half a request): a new client must still get its frame at
	 * once; the polling threads wait on epoll, not on clients. */
	int fds[N];
	for (int i = 0; i < N; i++) {
		fds[i] = connect_to(g_srv.port);
		assert_true(fds[i] >= 0);
		if (i & 1)
			send_all(fds[i], "GET /render?w=8 HTTP/1.1\r\nHo", 29);
	}
	double open = 0;
	for (int i = 0; i < 300 && open < N + 1; i++) {
		open = stats_num(g_srv.port, "connections.open");
		if (open < N + 1)
			sleep_ms(10);
	}
	assert_true(open >= N + 1);
	double t0 = now_ms();
	resp r;
	unsigned char *px = get_png("/render?az=77&w=128&h=128", 128, 128, &r);
	double dt = now_ms() - t0;
	free(px);
	resp_free(&r);
	for (int i = 0; i < N; i++)
		close(fds[i]);
	if (dt > 1000 * slack())
		fail_msg("frame took %.0f ms with %d idle connections", dt, N);
	print_message("      frame in %.1f ms beside %d idle connections\n", dt,
		      N);
}

/* Requests the server holds or has answered, from one /stats: frames
 * rendering and queued, frames done, and 503s sent. */
typedef struct held {
	double running, depth, done, n503;
} held;

static held stats_held(int port)
{
	resp r;
	get(port, "/stats", &r);
	assert_int_equal(r.status, 200);
	cJSON *j = json_body(&r);
	held h = {json_num(j, "queue.running"), json_num(j, "queue.depth"),
		  json_num(j, "frames.total"), 0};
	const cJSON *e = cJSON_GetObjectItem(
	    cJSON_GetObjectItem(j, "errors_by_status"), "503");
	if (cJSON_IsNumber(e))
		h.n503 = e->valuedouble;
	cJSON_Delete(j);
	resp_free(&r);
	return h;
}

static void test_shutdown_under_load(void **state)
{
	(void)state;
	srv s = {0};
	const char *extra[] = {"--threads", "2", "--queue", "8", NULL};
	srv_start(&s, extra);
	enum { N = 12 };
	burst b[N];
	pthread_t th[N];
	for (int i = 0; i < N; i++) {
		b[i] = (burst){.port = s.port,
			       .target = "/render?w=1024&h=1024&interp=linear"
					 "&az=%d",
			       .idx = i};
		pthread_create(&th[i], NULL, burst_main, &b[i]);
	}
	/* SIGTERM only once every request has reached the server (2 workers
	 * + 8 queued hold 10, the rest got 503 at once) and frames are both
	 * rendering and queued: nothing may be lost from there on. */
	held h = {0};
	double t0 = now_ms();
	for (;;) {
		h = stats_held(s.port);
		if (h.running >= 1 && h.depth >= 1 &&
		    h.running + h.depth + h.done + h.n503 >= N)
			break;
		if (now_ms() - t0 > 10000 * slack())
			fail_msg("never saw all %d frames held: running %.0f, "
				 "queued %.0f, done %.0f, 503 %.0f",
				 N, h.running, h.depth, h.done, h.n503);
		sleep_ms(5);
	}
	srv_stop(&s); /* asserts exit 0 within 10 s */
	for (int i = 0; i < N; i++)
		pthread_join(th[i], NULL);
	/* Every client got a whole answer: the frames in flight finish (200;
	 * 504 when a slow sanitizer build runs into the deadline), the
	 * queued ones and those over the queue get 503 with Retry-After. No
	 * connection closed without one, none refused. */
	int finished = 0, refused = 0;
	for (int i = 0; i < N; i++) {
		if (b[i].status == -1 || b[i].closed_early)
			fail_msg("client %d: no answer (status %d, closed "
				 "early %d)",
				 i, b[i].status, b[i].closed_early);
		if (b[i].status == 200 || b[i].status == 504) {
			finished++;
		} else if (b[i].status == 503) {
			refused++;
			if (!b[i].retry_after)
				fail_msg("client %d: 503 without Retry-After",
					 i);
		} else {
			fail_msg("client %d: status %d", i, b[i].status);
		}
	}
	if (finished < 1 || refused < 1)
		fail_msg("%d finished, %d refused: want both", finished,
			 refused);
	/* And the server did not give up on a suspended connection. */
	FILE *f = fopen(s.log, "r");
	assert_non_null(f);
	char line[1024];
	while (fgets(line, sizeof line, f))
		if (strstr(line, "suspended"))
			fail_msg("cuboidd: %s", line);
	fclose(f);
	print_message("      SIGTERM with %.0f rendering, %.0f queued: %d "
		      "finished, %d got 503\n",
		      h.running, h.depth, finished, refused);
}

/* ---- tests with their own server: limits -------------------------------- */

static void test_listen_any(void **state)
{
	(void)state;
	/* --listen 0.0.0.0: the documented way to serve other hosts. Every
	 * local address then reaches it (127.0.0.2 stands for a LAN one),
	 * where the default (test_default_listen_loopback) refuses. */
	srv s = {0};
	const char *extra[] = {"--listen", "0.0.0.0", "--quiet", NULL};
	srv_start(&s, extra);
	const char *dst[] = {"127.0.0.1", "127.0.0.2"};
	for (int i = 0; i < 2; i++) {
		int fd = connect_between(NULL, dst[i], s.port);
		if (fd < 0)
			fail_msg("--listen 0.0.0.0: no answer on %s", dst[i]);
		resp r;
		get_on(fd, "/render?w=16&h=16", &r);
		close(fd);
		assert_int_equal(r.status, 200);
		resp_free(&r);
	}
	srv_stop(&s);
}

static void test_slowloris(void **state)
{
	(void)state;
	srv s = {0};
	const char *extra[] = {"--timeout", "2", "--quiet", NULL};
	srv_start(&s, extra);
	/* One client trickles its header a byte every 300 ms (never idle,
	 * so an idle timeout alone keeps it forever); one connects and
	 * sends nothing. Both must be gone within the timeout plus the
	 * reaper's 200 ms round, the trickler with a 408. */
	int slow = connect_to(s.port), mute = connect_to(s.port);
	assert_true(slow >= 0 && mute >= 0);
	send_all(slow, "GET /render?w=16&h=16 HTTP/1.1\r\nHost: x\r\n", 42);
	double t0 = now_ms(), slow_end = 0, mute_end = 0;
	char got[256] = "";
	size_t ngot = 0;
	int served_meanwhile = 0;
	while ((!slow_end || !mute_end) && now_ms() - t0 < 8000 * slack()) {
		if (!slow_end)
			send(slow, "X", 1, MSG_NOSIGNAL | MSG_DONTWAIT);
		struct pollfd p[2] = {{.fd = slow, .events = POLLIN},
				      {.fd = mute, .events = POLLIN}};
		poll(p, 2, 300);
		if (!slow_end && p[0].revents) {
			ssize_t n = recv(slow, got + ngot,
					 sizeof got - 1 - ngot, MSG_DONTWAIT);
			if (n > 0)
				ngot += (size_t)n;
			else if (n == 0 || errno != EAGAIN)
				slow_end = now_ms() - t0;
		}
		if (!mute_end && p[1].revents) {
			char b[64];
			ssize_t n = recv(mute, b, sizeof b, MSG_DONTWAIT);
			if (n > 0)
				fail_msg("a silent connection got an answer");
			if (n == 0 || errno != EAGAIN)
				mute_end = now_ms() - t0;
		}
		if (!served_meanwhile && now_ms() - t0 > 1000) {
			resp r;
			get(s.port, "/render?w=16&h=16", &r);
			assert_int_equal(r.status, 200);
			resp_free(&r);
			served_meanwhile = 1;
		}
	}
	got[ngot] = '\0';
	close(slow);
	close(mute);
	if (!slow_end || !mute_end)
		fail_msg("connections still open after %.0f ms", now_ms() - t0);
	if (slow_end < 1800 || slow_end > 3500 * slack())
		fail_msg("trickling client dropped after %.0f ms, want ~2000",
			 slow_end);
	if (mute_end > 3500 * slack())
		fail_msg("silent client dropped after %.0f ms", mute_end);
	if (strncmp(got, "HTTP/1.1 408", 12) != 0)
		fail_msg("trickling client got '%.60s', want a 408", got);
	assert_true(stats_num(s.port, "connections.timed_out") >= 2);
	print_message("      --timeout 2: trickler got 408 at %.0f ms, silent "
		      "client dropped at %.0f ms\n",
		      slow_end, mute_end);
	srv_stop(&s);
}

static void test_connection_limits(void **state)
{
	(void)state;
	srv s = {0};
	const char *extra[] = {"--max-conns", "6",	 "--max-conns-per-ip",
			       "4",	      "--quiet", NULL};
	srv_start(&s, extra);
	/* 4 idle connections from 127.0.0.1: its share is full. */
	int a[4];
	for (int i = 0; i < 4; i++) {
		a[i] = connect_between("127.0.0.1", "127.0.0.1", s.port);
		assert_true(a[i] >= 0);
	}
	/* Counted only once accepted: wait for the server to see them
	 * (asking from another address, which is the 5th of 6). */
	double open = 0;
	for (int i = 0; i < 200 && open < 5; i++) {
		open = stats_num_when_room("127.0.0.9", s.port,
					   "connections.open");
		if (open < 5)
			sleep_ms(10);
	}
	assert_true(open >= 5);
	resp r;
	char v[64];
	/* A 5th from the same address: 503, told to come back, closed. */
	request_from("127.0.0.1", s.port, "GET", "/healthz", NULL, &r);
	assert_int_equal(r.status, 503);
	assert_non_null(header(&r, "Retry-After", v, sizeof v));
	assert_non_null(strstr((char *)r.body, "too many connections"));
	resp_free(&r);
	/* Other addresses still fit the total of 6: keep two open. */
	int b = open_served("127.0.0.2", s.port);
	int c = open_served("127.0.0.3", s.port);
	get_on(c, "/render?w=16&h=16", &r);
	assert_int_equal(r.status, 200);
	resp_free(&r);
	/* The 7th connection, from a fresh address: over the total. */
	request_from("127.0.0.4", s.port, "GET", "/healthz", NULL, &r);
	assert_int_equal(r.status, 503);
	resp_free(&r);
	/* One leaves: there is room again (once the server saw it go). */
	close(a[0]);
	int status = 0;
	for (int i = 0; i < 100 && status != 200; i++) {
		request_from("127.0.0.4", s.port, "GET", "/healthz", NULL, &r);
		status = r.status;
		resp_free(&r);
		if (status != 200)
			sleep_ms(20);
	}
	assert_int_equal(status, 200);
	close(b);
	close(c);
	for (int i = 1; i < 4; i++)
		close(a[i]);
	for (int i = 0; i < 200; i++) {
		if (stats_num_when_room("127.0.0.9", s.port,
					"connections.open") <= 1)
			break;
		sleep_ms(10);
	}
	assert_true(stats_num_when_room("127.0.0.9", s.port,
					"connections.refused") >= 2);
	srv_stop(&s);
}

static void test_deadline(void **state)
{
	(void)state;
	srv s = {0};
	const char *extra[] = {"--deadline-ms", "400", "--threads", "2",
			       "--workers",	"1",   "--queue",   "4",
			       "--quiet",	NULL};
	srv_start(&s, extra);
	/* Two frames of minutes each (4096^2, trilinear, step 0.05): the
	 * one rendering is stopped at 400 ms (504), the one behind it is
	 * past its deadline when its turn comes (503) or soon after. */
	double t0 = now_ms();
	burst b[2];
	run_burst(s.port, "/render?w=4096&h=4096&interp=linear&step=0.05&az=%d",
		  2, b);
	double dt = now_ms() - t0;
	int n504 = 0;
	for (int i = 0; i < 2; i++) {
		if (b[i].status == 504) {
			/* Too expensive for the deadline: asking again will
			 * not help, so no Retry-After. */
			assert_false(b[i].retry_after);
			n504++;
		} else if (b[i].status != 503)
			fail_msg("frame %d: status %d, want 503 or 504", i,
				 b[i].status);
		else
			assert_true(b[i].retry_after);
	}
	assert_true(n504 >= 1);
	if (dt > 4000 * slack())
		fail_msg("deadline frames answered after %.0f ms", dt);
	print_message("      --deadline-ms 400: %d x 504, %d x 503 within %.0f "
		      "ms\n",
		      n504, 2 - n504, dt);
	/* The worker is free again (it answers just before it leaves the
	 * frame, so give it a moment). */
	double running = 1;
	for (int i = 0; i < 100 && running > 0; i++) {
		running = stats_num(s.port, "queue.running");
		if (running > 0)
			sleep_ms(10);
	}
	assert_true(running == 0);
	assert_true(stats_num(s.port, "frames_deadline") >= 2);
	resp r;
	get(s.port, "/render?w=64&h=64", &r);
	assert_int_equal(r.status, 200);
	resp_free(&r);
	srv_stop(&s);
}

/* The repository root, for the corpora under tests/bad: $CUBOID_ROOT,
 * else the working directory (make test runs from the root), else two
 * levels above this binary's directory (BUILD/tests/). */
static void repo_path(const char *rel, char *out, size_t cap)
{
	const char *root = getenv("CUBOID_ROOT");
	if (root) {
		snprintf(out, cap, "%s/%s", root, rel);
		return;
	}
	snprintf(out, cap, "%s", rel);
	if (access(out, R_OK) == 0)
		return;
	char self[900];
	ssize_t n = readlink("/proc/self/exe", self, sizeof self - 1);
	assert_true(n > 0);
	self[n] = '\0';
	snprintf(out, cap, "%s/../../%s", dirname(self), rel);
}

/* Copies file src to directory dir. */
static void copy_file(const char *src, const char *dir, const char *name)
{
	FILE *f = fopen(src, "rb");
	assert_non_null(f);
	unsigned char buf[1 << 16];
	char path[PATH_MAX];
	snprintf(path, sizeof path, "%s/%s", dir, name);
	FILE *o = fopen(path, "wb");
	assert_non_null(o);
	size_t n;
	while ((n = fread(buf, 1, sizeof buf, f)) > 0)
		assert_int_equal(fwrite(buf, 1, n, o), n);
	fclose(f);
	fclose(o);
}

/* Status and error of volume name in a /volumes document. */
static const cJSON *find_volume(const cJSON *doc, const char *name)
{
	const cJSON *v;
	cJSON_ArrayForEach(v, cJSON_GetObjectItem(doc, "volumes"))
	{
		const cJSON *n = cJSON_GetObjectItem(v, "name");
		if (cJSON_IsString(n) && strcmp(n->valuestring, name) == 0)
			return v;
	}
	return NULL;
}

static void test_bad_volume_directory(void **state)
{
	(void)state;
	char dir[300], bad[PATH_MAX];
	snprintf(dir, sizeof dir, "%s/badvols", g_tmp);
	assert_int_equal(mkdir(dir, 0755), 0);
	repo_path("tests/bad/volumes", bad, sizeof bad);
	DIR *d = opendir(bad);
	if (!d)
		fail_msg("%s: cannot open the malformed volume corpus", bad);
	/* The files the server must try and report: all but the notes
	 * (.md, .txt), the JSON sidecars and the data file of a detached
	 * NRRD header (the rules of docs/SERVER.md, "Volumes"). */
	static char want[128][256];
	int copied = 0, nwant = 0;
	struct dirent *de;
	while ((de = readdir(d)) != NULL) {
		const char *nm = de->d_name;
		if (nm[0] == '.')
			continue;
		char src[PATH_MAX + 300];
		snprintf(src, sizeof src, "%s/%s", bad, nm);
		copy_file(src, dir, nm);
		copied++;
		size_t len = strlen(nm);
		int skip = len > 5 && (strcmp(nm + len - 5, ".json") == 0);
		skip |= len > 3 && strcmp(nm + len - 3, ".md") == 0;
		skip |= len > 4 && strcmp(nm + len - 4, ".txt") == 0;
		if (len > 4 && strcmp(nm + len - 4, ".raw") == 0) {
			char hdr[PATH_MAX + 300];
			snprintf(hdr, sizeof hdr, "%s/%.*s.nhdr", bad,
				 (int)(len - 4), nm);
			skip |= access(hdr, F_OK) == 0;
		}
		if (!skip && nwant < 128 && len < sizeof want[0])
			memcpy(want[nwant++], nm, len + 1);
	}
	closedir(d);
	assert_true(copied >= 20);
	assert_true(nwant >= 20);
	/* Two good volumes among them, and a header that claims 4 TB: it
	 * must be refused before anything is allocated, not end in the
	 * OOM killer. */
	make_ball_in(dir, "good");
	unsigned char small[16 * 16 * 16];
	memset(small, 200, sizeof small);
	write_file(dir, "zgood_16x16x16_uint8.raw", small, sizeof small);
	static const char huge[] = "NRRD0004\ntype: uint8\ndimension: 3\n"
				   "sizes: 16000 16000 16000\nencoding: raw\n"
				   "\n";
	write_file(dir, "huge.nrrd", huge, sizeof huge - 1);

	srv s = {0};
	const char *extra[] = {"--quiet", NULL};
	srv_start_in(&s, dir, extra);
	resp r;
	get(s.port, "/volumes", &r);
	assert_int_equal(r.status, 200);
	cJSON *vols = json_body(&r);
	resp_free(&r);
	int loaded = 0, failed = 0;
	const cJSON *v;
	cJSON_ArrayForEach(v, cJSON_GetObjectItem(vols, "volumes"))
	{
		const char *st = cJSON_GetObjectItem(v, "status")->valuestring;
		if (strcmp(st, "loaded") == 0) {
			loaded++;
			continue;
		}
		failed++;
		const cJSON *e = cJSON_GetObjectItem(v, "error");
		assert_true(cJSON_IsString(e) && strlen(e->valuestring) > 0);
	}
	assert_int_equal(loaded, 2);
	/* Every bad file is listed by its file name, failed, with an error
	 * that names it; and nothing else failed. */
	assert_int_equal(failed, nwant + 1);
	for (int i = 0; i < nwant; i++) {
		const cJSON *e = NULL, *it;
		cJSON_ArrayForEach(it, cJSON_GetObjectItem(vols, "volumes"))
		{
			const cJSON *fl = cJSON_GetObjectItem(it, "file");
			if (cJSON_IsString(fl) &&
			    strcmp(fl->valuestring, want[i]) == 0)
				e = it;
		}
		if (!e)
			fail_msg("/volumes does not list %s", want[i]);
		const char *st = cJSON_GetObjectItem(e, "status")->valuestring;
		const cJSON *msg = cJSON_GetObjectItem(e, "error");
		if (strcmp(st, "failed") != 0 || !cJSON_IsString(msg) ||
		    !strstr(msg->valuestring, want[i]))
			fail_msg("%s: status %s, error %s", want[i], st,
				 cJSON_IsString(msg) ? msg->valuestring : "-");
	}
	const cJSON *h = find_volume(vols, "huge");
	assert_non_null(h);
	assert_string_equal(cJSON_GetObjectItem(h, "status")->valuestring,
			    "failed");
	assert_non_null(
	    strstr(cJSON_GetObjectItem(h, "error")->valuestring, "allowed"));
	/* /readyz: ready (it serves what it has), and says what failed. */
	get(s.port, "/readyz", &r);
	assert_int_equal(r.status, 200);
	cJSON *rz = json_body(&r);
	resp_free(&r);
	assert_int_equal((int)json_num(rz, "volumes_loaded"), 2);
	assert_int_equal((int)json_num(rz, "volumes_failed"), failed);
	assert_int_equal(cJSON_GetArraySize(cJSON_GetObjectItem(rz, "failed")),
			 failed);
	for (int i = 0; i < nwant; i++) {
		int seen = 0;
		const cJSON *it;
		cJSON_ArrayForEach(it, cJSON_GetObjectItem(rz, "failed"))
		{
			const cJSON *fl = cJSON_GetObjectItem(it, "file");
			seen += cJSON_IsString(fl) &&
				strcmp(fl->valuestring, want[i]) == 0;
		}
		if (seen != 1)
			fail_msg("/readyz lists %s %d times", want[i], seen);
	}
	cJSON_Delete(rz);
	cJSON_Delete(vols);
	print_message("      %d bad files (%d of the corpus, huge.nrrd) listed "
		      "failed; %d good served\n",
		      failed, nwant, loaded);
	unsigned char *px;
	get(s.port, "/render?volume=good&w=48&h=48", &r);
	assert_int_equal(r.status, 200);
	int w, hh;
	px = png_decode(&r, &w, &hh);
	free(px);
	resp_free(&r);
	get(s.port, "/render?volume=zgood&w=48&h=48&algo=pixel", &r);
	assert_int_equal(r.status, 200);
	resp_free(&r);
	get(s.port, "/render?volume=huge", &r);
	assert_int_equal(r.status, 404);
	resp_free(&r);
	get(s.port, "/render?volume=truncated", &r);
	assert_int_equal(r.status, 404);
	resp_free(&r);
	srv_stop(&s);
}

static void test_volume_memory_budget(void **state)
{
	(void)state;
	char dir[300];
	snprintf(dir, sizeof dir, "%s/budget", g_tmp);
	assert_int_equal(mkdir(dir, 0755), 0);
	make_ball_in(dir, "a");
	make_ball_in(dir, "b");
	/* Room for one 64^3 volume (about 0.8 MB resident), not two. */
	srv s = {0};
	const char *extra[] = {"--max-volume-bytes", "1200000", "--quiet",
			       NULL};
	srv_start_in(&s, dir, extra);
	resp r;
	get(s.port, "/volumes", &r);
	cJSON *vols = json_body(&r);
	resp_free(&r);
	const cJSON *a = find_volume(vols, "a"), *b = find_volume(vols, "b");
	assert_non_null(a);
	assert_non_null(b);
	assert_string_equal(cJSON_GetObjectItem(a, "status")->valuestring,
			    "loaded");
	assert_string_equal(cJSON_GetObjectItem(b, "status")->valuestring,
			    "failed");
	assert_non_null(strstr(cJSON_GetObjectItem(b, "error")->valuestring,
			       "--max-volume-bytes"));
	assert_true(json_num(vols, "resident_bytes") <= 1200000);
	assert_true(json_num(vols, "budget_bytes") == 1200000);
	cJSON_Delete(vols);
	get(s.port, "/render?volume=a&w=32&h=32", &r);
	assert_int_equal(r.status, 200);
	resp_free(&r);
	srv_stop(&s);
}

/* ---- the malformed request corpus --------------------------------------- */

/* Expands the corpus escapes of src into out (see
 * tests/bad/requests/README.md): \xHH, \r, \n, \t, \s (space), \\, \|
 * and {N*text} (text N times). Returns the length, or -1 when malformed
 * or out of room. */
static long corpus_unescape(const char *src, char *out, size_t cap)
{
	size_t o = 0;
	for (const char *s = src; *s;) {
		if (*s == '{') {
			char *end;
			long n = strtol(s + 1, &end, 10);
			const char *close = strchr(s, '}');
			if (*end != '*' || !close || n < 1)
				return -1;
			size_t tl = (size_t)(close - end - 1);
			char text[256];
			if (tl >= sizeof text)
				return -1;
			memcpy(text, end + 1, tl);
			text[tl] = '\0';
			char exp[512];
			long el = corpus_unescape(text, exp, sizeof exp);
			if (el < 0)
				return -1;
			for (long i = 0; i < n; i++) {
				if (o + (size_t)el >= cap)
					return -1;
				memcpy(out + o, exp, (size_t)el);
				o += (size_t)el;
			}
			s = close + 1;
			continue;
		}
		char c = *s++;
		if (c == '\\') {
			char e = *s++;
			if (e == 'x' && isxdigit((unsigned char)s[0]) &&
			    isxdigit((unsigned char)s[1])) {
				char hex[3] = {s[0], s[1], 0};
				c = (char)strtol(hex, NULL, 16);
				s += 2;
			} else if (e == 'r')
				c = '\r';
			else if (e == 'n')
				c = '\n';
			else if (e == 't')
				c = '\t';
			else if (e == 's')
				c = ' ';
			else if (e == '\\' || e == '|' || e == '{')
				c = e;
			else
				return -1;
		}
		if (o + 1 >= cap)
			return -1;
		out[o++] = c;
	}
	out[o] = '\0';
	return (long)o;
}

/* 1 when status is one of the '|'-separated numbers of want. */
static int status_in(int status, const char *want)
{
	for (const char *p = want; *p;) {
		if (atoi(p) == status)
			return 1;
		p = strchr(p, '|');
		if (!p)
			break;
		p++;
	}
	return 0;
}

/* The server still serves, and both good volumes are still listed. */
static void corpus_health(int port, int line)
{
	resp r;
	get(port, "/render?w=32&h=24&az=5", &r);
	if (r.status != 200)
		fail_msg("after line %d: /render %d", line, r.status);
	int w, h;
	unsigned char *px = png_decode(&r, &w, &h);
	free(px);
	assert_int_equal(w, 32);
	resp_free(&r);
	get(port, "/volumes", &r);
	assert_int_equal(r.status, 200);
	cJSON *j = json_body(&r);
	resp_free(&r);
	const char *names[] = {"ball", "cube"};
	for (int i = 0; i < 2; i++) {
		const cJSON *v = find_volume(j, names[i]);
		if (!v || strcmp(cJSON_GetObjectItem(v, "status")->valuestring,
				 "loaded") != 0)
			fail_msg("after line %d: volume %s not loaded", line,
				 names[i]);
	}
	cJSON_Delete(j);
}

static void test_bad_request_corpus(void **state)
{
	(void)state;
	char path[PATH_MAX];
	repo_path("tests/bad/requests/requests.txt", path, sizeof path);
	FILE *f = fopen(path, "r");
	if (!f)
		fail_msg("%s: cannot open the bad request corpus", path);
	char dir[300];
	snprintf(dir, sizeof dir, "%s/corpusvols", g_tmp);
	assert_int_equal(mkdir(dir, 0755), 0);
	make_ball_in(dir, "ball");
	unsigned char cube[16 * 16 * 16];
	memset(cube, 180, sizeof cube);
	write_file(dir, "cube_16x16x16_uint8.raw", cube, sizeof cube);
	write_file(dir, "broken_16x16x16_uint8.raw", "short", 5);
	srv s = {0};
	const char *extra[] = {"--quiet", NULL};
	srv_start_in(&s, dir, extra);

	static char line[140000], req[140000], target[130000], hdrs[130000];
	int lineno = 0, cases = 0, failures = 0;
	while (fgets(line, sizeof line, f)) {
		lineno++;
		line[strcspn(line, "\n")] = '\0';
		if (!line[0] || line[0] == '#')
			continue;
		/* STATUS | METHOD | TARGET [| HEADER]... */
		char *fields[16];
		int nf = 0;
		char *p = line;
		while (nf < 16) {
			fields[nf++] = p;
			char *sep = strstr(p, " | ");
			if (!sep)
				break;
			*sep = '\0';
			p = sep + 3;
		}
		if (nf < 3)
			fail_msg("%s:%d: want STATUS | METHOD | TARGET", path,
				 lineno);
		if (corpus_unescape(fields[2], target, sizeof target) < 0)
			fail_msg("%s:%d: bad escape in the target", path,
				 lineno);
		hdrs[0] = '\0';
		size_t hl = 0;
		for (int i = 3; i < nf; i++) {
			long n = corpus_unescape(fields[i], hdrs + hl,
						 sizeof hdrs - hl - 2);
			if (n < 0)
				fail_msg("%s:%d: bad escape in a header", path,
					 lineno);
			hl += (size_t)n;
			/* A field that spells its own line ends (many
			 * headers in one) gets none added. */
			if (hl < 2 || strcmp(hdrs + hl - 2, "\r\n") != 0) {
				memcpy(hdrs + hl, "\r\n", 3);
				hl += 2;
			}
		}
		int n;
		if (strcmp(fields[1], "RAW") == 0)
			n = snprintf(req, sizeof req, "%s", target);
		else
			n = snprintf(req, sizeof req,
				     "%s %s HTTP/1.1\r\nHost: 127.0.0.1\r\n"
				     "Connection: close\r\n%s\r\n",
				     fields[1], target, hdrs);
		assert_true(n > 0 && (size_t)n < sizeof req);
		int fd = connect_to(s.port);
		assert_true(fd >= 0);
		struct timeval tv = {5, 0};
		setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof tv);
		send_all(fd, req, (size_t)n);
		resp r;
		read_resp(fd, &r, strcmp(fields[1], "HEAD") == 0);
		close(fd);
		cases++;
		if (!status_in(r.status, fields[0])) {
			failures++;
			print_error("%s:%d: %s %.60s: status %d, want %s: "
				    "%.120s\n",
				    path, lineno, fields[1], fields[2],
				    r.status, fields[0],
				    r.body ? (char *)r.body : "");
		}
		if (r.body && strstr((char *)r.body, SECRET))
			fail_msg("%s:%d: served the secret", path, lineno);
		resp_free(&r);
		if (cases % 10 == 0)
			corpus_health(s.port, lineno);
	}
	fclose(f);
	corpus_health(s.port, lineno);
	print_message("      %d malformed requests, %d answered wrong\n", cases,
		      failures);
	assert_true(cases >= 50);
	assert_int_equal(failures, 0);
	/* Every one of them counted as an error response, none crashed
	 * anything: the process exits cleanly. */
	srv_stop(&s);
}

/* ---- unit tests: options, queue, stats ---------------------------------- */

static void test_options_parse(void **state)
{
	(void)state;
	server_options o;
	server_options_default(&o);
	assert_string_equal(o.listen, "127.0.0.1");
	assert_int_equal(o.port, 8080);
	assert_string_equal(o.volumes, "volumes");
	assert_true(o.threads >= 1);
	assert_int_equal(o.deadline_ms, 10000);
	assert_int_equal(o.max_header, 8192);
	assert_int_equal(o.max_uri, 4096);
	assert_int_equal(o.timeout_s, 15);
	assert_true(o.max_volume_bytes == 0);
	char *lim[] = {"cuboidd",      "--deadline-ms",
		       "250",	       "--max-header-bytes",
		       "4096",	       "--max-volume-bytes",
		       "123456789012", NULL};
	char lerr[256];
	FILE *null = fopen("/dev/null", "w");
	assert_int_equal(
	    server_options_parse(&o, 7, lim, null, lerr, sizeof lerr), 0);
	fclose(null);
	assert_int_equal(o.deadline_ms, 250);
	assert_int_equal(o.max_header, 4096);
	assert_true(o.max_volume_bytes == 123456789012LL);
	char *argv[] = {"cuboidd", "--listen",	"::1", "--port",
			"0",	   "--volumes", "v",   "--threads",
			"3",	   "--queue",	"5",   "--max-pixels",
			"1000",	   "--quiet",	NULL};
	char err[256];
	FILE *devnull = fopen("/dev/null", "w");
	assert_int_equal(
	    server_options_parse(&o, 14, argv, devnull, err, sizeof err), 0);
	assert_string_equal(o.listen, "::1");
	assert_int_equal(o.port, 0);
	assert_string_equal(o.volumes, "v");
	assert_int_equal(o.threads, 3);
	assert_int_equal(o.queue, 5);
	assert_int_equal(o.max_pixels, 1000);
	assert_int_equal(o.quiet, 1);
	char *bad[] = {"cuboidd", "--port", "12x"};
	assert_int_equal(
	    server_options_parse(&o, 3, bad, devnull, err, sizeof err), 2);
	assert_non_null(strstr(err, "--port"));
	char *help[] = {"cuboidd", "--help"};
	assert_int_equal(
	    server_options_parse(&o, 2, help, devnull, err, sizeof err), 1);
	fclose(devnull);
}

typedef struct tjob {
	jobs_item item;
	atomic_int *ran, *cancelled;
	int sleep_ms;
} tjob;

static void tjob_run(jobs_item *it, int cancelled)
{
	tjob *t = (tjob *)it;
	if (cancelled) {
		atomic_fetch_add(t->cancelled, 1);
	} else {
		struct timespec ts = {0, (long)t->sleep_ms * 1000000L};
		nanosleep(&ts, NULL);
		atomic_fetch_add(t->ran, 1);
	}
	free(t);
}

static void test_jobs_queue(void **state)
{
	(void)state;
	atomic_int ran = 0, cancelled = 0;
	jobs *j = jobs_create(1, 2);
	assert_non_null(j);
	assert_int_equal(jobs_capacity(j), 2);
	assert_int_equal(jobs_workers(j), 1);
	/* 1 running + 2 waiting fit; the 4th does not. */
	int admitted = 0;
	for (int i = 0; i < 4; i++) {
		if (jobs_reserve(j) != 0)
			continue;
		tjob *t = calloc(1, sizeof *t);
		t->item.run = tjob_run;
		t->ran = &ran;
		t->cancelled = &cancelled;
		t->sleep_ms = 200;
		jobs_commit(j, &t->item);
		admitted++;
	}
	assert_int_equal(admitted, 3);
	assert_int_equal(jobs_reserve(j), -1);
	for (int i = 0; i < 500 && jobs_running(j) == 0; i++) {
		struct timespec ts = {0, 1000000};
		nanosleep(&ts, NULL);
	}
	assert_int_equal(jobs_running(j), 1);
	assert_int_equal(jobs_depth(j), 2);
	/* Stop while one runs and up to two wait: the waiting ones are
	 * cancelled, the running one finishes. */
	jobs_stop(j);
	assert_int_equal(atomic_load(&ran), 1);
	assert_int_equal(atomic_load(&cancelled), 2);
	assert_int_equal(jobs_reserve(j), -1);
	assert_int_equal(jobs_depth(j), 0);
	assert_int_equal(jobs_running(j), 0);
	jobs_free(j);

	/* Reserve, then give the slot back. */
	j = jobs_create(1, 0);
	assert_int_equal(jobs_reserve(j), 0);
	assert_int_equal(jobs_reserve(j), -1);
	jobs_unreserve(j);
	assert_int_equal(jobs_reserve(j), 0);
	jobs_unreserve(j);
	jobs_free(j);
}

static void test_stats_quantiles(void **state)
{
	(void)state;
	const char *names[] = {"a", "b"};
	stats *s = stats_create(2, names);
	assert_non_null(s);
	assert_true(stats_quantile(s, 0, STATS_RENDER, 0.5) == 0);
	/* 1..1000 ms uniformly: p50 ~ 500, p90 ~ 900, p99 ~ 990. */
	for (int i = 1; i <= 1000; i++) {
		double ms[STATS_NLAT] = {0.01, (double)i, 1, (double)i + 1};
		stats_frame(s, 0, ms);
	}
	double p50 = stats_quantile(s, 0, STATS_RENDER, 0.5);
	double p90 = stats_quantile(s, 0, STATS_RENDER, 0.9);
	double p99 = stats_quantile(s, 0, STATS_RENDER, 0.99);
	assert_true(p50 > 470 && p50 < 530);
	assert_true(p90 > 850 && p90 < 950);
	assert_true(p99 > 940 && p99 <= 1000);
	assert_true(stats_quantile(s, 0, STATS_RENDER, 1.0) == 1000);
	assert_true(stats_quantile(s, 1, STATS_RENDER, 0.5) == 0);
	stats_request(s, 200, 10);
	stats_request(s, 503, 5);
	stats_gauges g = {.queue_depth = 3, .queue_capacity = 9};
	size_t len = 0;
	char *js = stats_json(s, &g, &len);
	assert_non_null(js);
	assert_int_equal(strlen(js), len);
	cJSON *j = cJSON_Parse(js);
	assert_non_null(j);
	assert_true(json_num(j, "frames.a") == 1000);
	assert_true(json_num(j, "errors_by_status.503") == 1);
	assert_true(json_num(j, "queue.depth") == 3);
	cJSON_Delete(j);
	free(js);
	char *prom = stats_prometheus(s, &g, &len);
	assert_non_null(prom);
	/* Buckets are cumulative: le=1 (second) holds all 1000 frames,
	 * le=0.5 about half. */
	assert_non_null(strstr(
	    prom, "cuboid_frame_render_seconds_bucket{algo=\"a\",le=\"1\"} "
		  "1000\n"));
	assert_non_null(strstr(
	    prom, "cuboid_frame_render_seconds_bucket{algo=\"a\",le=\"0.5\"} "
		  "500\n"));
	assert_non_null(strstr(prom, "cuboid_queue_depth 3\n"));
	free(prom);
	stats_free(s);
}

static void test_catalog_rules(void **state)
{
	(void)state;
	char dir[] = "/tmp/cuboid-test-catalog.XXXXXX";
	assert_non_null(mkdtemp(dir));
	unsigned char vox[8 * 8 * 8];
	memset(vox, 7, sizeof vox);
	write_file(dir, "a_8x8x8_uint8.raw", vox, sizeof vox);
	write_file(dir, "a_4x4x4_uint8.raw", vox, 64);	/* name 'a' again */
	write_file(dir, "b_8x8x8_uint8.raw", vox, 100); /* truncated */
	write_file(dir, "x.nhdr", "not an nrrd header\n", 19);
	write_file(dir, "x.raw", vox, 10); /* x.nhdr's data: skipped */
	write_file(dir, "README.md", "# volumes", 9);
	write_file(dir, "a.json", "{}", 2);
	write_file(dir, ".a_8x8x8_uint8.raw", vox, sizeof vox);
	char sub[300];
	snprintf(sub, sizeof sub, "%s/sub_8x8x8_uint8.raw", dir);
	assert_int_equal(mkdir(sub, 0755), 0);
	catalog *c = NULL;
	char err[256];
	assert_int_equal(catalog_load(&c, dir, NULL, NULL, err, sizeof err), 0);
	/* Sorted: a_4 (loads as 'a'), a_8 (duplicate), b (truncated), x. */
	assert_int_equal(c->count, 4);
	assert_int_equal(c->loaded, 1);
	assert_string_equal(c->entries[0].file, "a_4x4x4_uint8.raw");
	assert_string_equal(c->entries[0].name, "a");
	assert_non_null(c->entries[0].vol);
	assert_null(c->entries[1].vol);
	assert_non_null(strstr(c->entries[1].error, "taken"));
	assert_null(c->entries[2].vol);
	assert_true(strlen(c->entries[2].error) > 0);
	assert_string_equal(c->entries[3].file, "x.nhdr");
	assert_null(c->entries[3].vol);
	assert_ptr_equal(catalog_default(c), &c->entries[0]);
	assert_ptr_equal(catalog_find(c, "a"), &c->entries[0]);
	assert_null(catalog_find(c, "b")); /* failed: not found */
	assert_null(catalog_find(c, "nope"));
	assert_int_not_equal(c->entries[0].identity, 0);
	catalog_free(c);
	assert_int_equal(
	    catalog_load(&c, "/nonexistent/dir", NULL, NULL, err, sizeof err),
	    -1);
	assert_null(c);
	char cmd[128];
	snprintf(cmd, sizeof cmd, "rm -rf '%s'", dir);
	assert_int_equal(system(cmd), 0);
}

int main(void)
{
	const struct CMUnitTest units[] = {
	    cmocka_unit_test(test_options_parse),
	    cmocka_unit_test(test_jobs_queue),
	    cmocka_unit_test(test_stats_quantiles),
	    cmocka_unit_test(test_catalog_rules),
	    cmocka_unit_test(test_query_library_params),
	};
	const struct CMUnitTest routes[] = {
	    cmocka_unit_test(test_health),
	    cmocka_unit_test(test_volumes),
	    cmocka_unit_test(test_tf),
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
	    cmocka_unit_test(test_render_library_params),
	    cmocka_unit_test(test_default_listen_loopback),
	    cmocka_unit_test(test_header_limits),
	    cmocka_unit_test(test_many_idle_connections),
	};
	const struct CMUnitTest processes[] = {
	    cmocka_unit_test(test_queue_full_503),
	    cmocka_unit_test(test_max_pixels_flag),
	    cmocka_unit_test(test_shutdown_under_load),
	    cmocka_unit_test(test_process_flags),
	    cmocka_unit_test(test_listen_any),
	    cmocka_unit_test(test_slowloris),
	    cmocka_unit_test(test_connection_limits),
	    cmocka_unit_test(test_deadline),
	    cmocka_unit_test(test_bad_volume_directory),
	    cmocka_unit_test(test_volume_memory_budget),
	    cmocka_unit_test(test_bad_request_corpus),
	};
	signal(SIGPIPE, SIG_IGN);
	int fails =
	    cmocka_run_group_tests_name("server units", units, NULL, NULL);
	fails += cmocka_run_group_tests_name("server routes", routes,
					     setup_main, teardown_main);
	fails += cmocka_run_group_tests_name("server processes", processes,
					     setup_files, teardown_files);
	return fails ? 1 : 0;
}
