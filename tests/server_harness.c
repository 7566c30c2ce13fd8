/*
 * server_harness.c - the cuboidd test harness (server_harness.h says what
 * it is and why it is shared).
 */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <cmocka.h>

#include "server_harness.h"

#include <png.h>

#include <arpa/inet.h>
#include <errno.h>
#include <fcntl.h>
#include <libgen.h>
#include <limits.h>
#include <netinet/in.h>
#include <poll.h>
#include <pthread.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <sys/prctl.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/time.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

/* ---- fixture: files ------------------------------------------------------ */

char g_tmp[128];
char g_vols[256];
char g_web[256];
char g_bin[1024];

const char SECRET[] = "TOP-SECRET-DO-NOT-SERVE";

void write_file(const char *dir, const char *name, const void *data, size_t len)
{
	char path[PATH_MAX];
	snprintf(path, sizeof path, "%s/%s", dir, name);
	FILE *f = fopen(path, "wb");
	assert_non_null(f);
	assert_int_equal(fwrite(data, 1, len, f), len);
	fclose(f);
}

unsigned char ball_voxel(int x, int y, int z)
{
	double dx = x - 31.5, dy = y - 31.5, dz = z - 31.5;
	double r2 = dx * dx + dy * dy + dz * dz;
	int v = r2 < 28 * 28 ? 255 - (int)(r2 / 4) : 0;
	return (unsigned char)(v < 0 ? 0 : v);
}

void make_ball_in(const char *dir, const char *name)
{
	const int n = BALL_N;
	unsigned char *b = malloc((size_t)n * n * n);
	assert_non_null(b);
	for (int z = 0; z < n; z++)
		for (int y = 0; y < n; y++)
			for (int x = 0; x < n; x++)
				b[x + n * (y + n * z)] = ball_voxel(x, y, z);
	char file[160];
	snprintf(file, sizeof file, "%s_64x64x64_uint8.raw", name);
	write_file(dir, file, b, (size_t)n * n * n);
	free(b);
}

static void make_ball(void)
{
	make_ball_in(g_vols, "ball");
}

void self_dir(char *out, size_t cap)
{
	char self[900];
	ssize_t n = readlink("/proc/self/exe", self, sizeof self - 1);
	assert_true(n > 0);
	self[n] = '\0';
	snprintf(out, cap, "%s", dirname(self));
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
	char dir[900];
	self_dir(dir, sizeof dir);
	snprintf(g_bin, sizeof g_bin, "%s/../cuboidd", dir);
}

int setup_files(void **state)
{
	(void)state;
	find_binary();
	if (access(g_bin, X_OK) != 0) {
		fprintf(stderr, "%s: %s not found\n",
			program_invocation_short_name, g_bin);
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

int teardown_files(void **state)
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

/* ---- fixture: server processes ------------------------------------------- */

void srv_start_in(srv *s, const char *vols, const char *const *extra)
{
	static int seq;
	snprintf(s->log, sizeof s->log, "%s/server-%d.log", g_tmp, seq++);
	int out[2];
	assert_int_equal(pipe(out), 0);
	/* --drain-ms 0: srv_stop's SIGTERM stops at once, as these tests
	 * were written for; the drain tests ask for one in extra. */
	const char *argv[40] = {g_bin, "--port",     "0",   "--volumes",
				vols,  "--web",	     g_web, "--timeout",
				"5",   "--drain-ms", "0"};
	int argc = 11;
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

void srv_start(srv *s, const char *const *extra)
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

void srv_stop(srv *s)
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

srv g_srv;

int setup_main(void **state)
{
	if (setup_files(state))
		return -1;
	const char *extra[] = {"--threads", "2", NULL};
	srv_start(&g_srv, extra);
	return 0;
}

int teardown_main(void **state)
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

/* ---- a tiny HTTP client -------------------------------------------------- */

int connect_between(const char *src, const char *dst, int port)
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

int connect_to(int port)
{
	return connect_between(NULL, "127.0.0.1", port);
}

void send_all(int fd, const char *data, size_t len)
{
	while (len) {
		ssize_t w = send(fd, data, len, MSG_NOSIGNAL);
		if (w <= 0)
			return;
		data += w;
		len -= (size_t)w;
	}
}

const char *header(const resp *r, const char *name, char *out, size_t cap)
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

void read_resp(int fd, resp *r, int head_only)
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

void resp_free(resp *r)
{
	free(r->body);
	r->body = NULL;
}

void request_from(const char *src, int port, const char *method,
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

void request(int port, const char *method, const char *target,
	     const char *extra, resp *r)
{
	request_from(NULL, port, method, target, extra, r);
}

void get(int port, const char *target, resp *r)
{
	request(port, "GET", target, NULL, r);
}

cJSON *json_body(const resp *r)
{
	cJSON *j = cJSON_ParseWithLength((const char *)r->body, r->len);
	if (!j)
		fail_msg("not JSON: '%.200s'", r->body ? (char *)r->body : "");
	return j;
}

double json_num(const cJSON *o, const char *path)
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

unsigned char *png_decode(const resp *r, int *w, int *h)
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

unsigned char *get_png(const char *target, int want_w, int want_h, resp *r)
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

/* ---- concurrent requests ------------------------------------------------- */

void *burst_main(void *arg)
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

void run_burst(int port, const char *target, int n, burst *out)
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

/* ---- /stats, /volumes and time ------------------------------------------- */

double take_json_num(resp *r, const char *path)
{
	assert_int_equal(r->status, 200);
	cJSON *j = json_body(r);
	double n = json_num(j, path);
	cJSON_Delete(j);
	resp_free(r);
	return n;
}

double stats_num(int port, const char *path)
{
	resp r;
	get(port, "/stats", &r);
	return take_json_num(&r, path);
}

const cJSON *find_volume(const cJSON *doc, const char *name)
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

double now_ms(void)
{
	struct timespec t;
	clock_gettime(CLOCK_MONOTONIC, &t);
	return (double)t.tv_sec * 1e3 + (double)t.tv_nsec / 1e6;
}

void sleep_ms(int ms)
{
	struct timespec ts = {ms / 1000, (long)(ms % 1000) * 1000000L};
	nanosleep(&ts, NULL);
}

double slack(void)
{
	const char *pre = getenv("LD_PRELOAD");
	if (getenv("ASAN_OPTIONS") || getenv("TSAN_OPTIONS") ||
	    (pre && strstr(pre, "vgpreload")))
		return 5.0;
	return 1.0;
}
