/*
 * test_server_budget.c - what one client can hold of cuboidd (issue 16,
 * defects 3 and 5): the frame budget of bytes in flight
 * (--max-response-bytes, its per-client share), the time a reply may take
 * to be read (--min-send-rate), one client's share of the render queue
 * (--max-frames-per-ip) and the queue's order between clients. Each test
 * starts its own server with the flags it tests.
 */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <cmocka.h>

#include "server_harness.h"

#include <arpa/inet.h>
#include <errno.h>
#include <fcntl.h>
#include <poll.h>
#include <pthread.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <unistd.h>

/* ---- helpers ------------------------------------------------------------- */

/* Resident memory of process pid in bytes (VmRSS), -1 when unknown. */
static long long rss_of(pid_t pid)
{
	char path[64], line[256];
	snprintf(path, sizeof path, "/proc/%d/status", (int)pid);
	FILE *f = fopen(path, "r");
	if (!f)
		return -1;
	long long kb = -1;
	while (fgets(line, sizeof line, f))
		if (sscanf(line, "VmRSS: %lld kB", &kb) == 1)
			break;
	fclose(f);
	return kb < 0 ? -1 : kb * 1024;
}

/* A 2048 x 2048 x 1 slab of pseudo-random voxels: seen from above,
 * orthographic, about every pixel of a 2048^2 frame is one voxel, so its
 * PNG hardly compresses (about 6 MB: more than the kernel's socket
 * buffers take off the server's hands). */
static void make_noise_in(const char *dir)
{
	enum { N = 2048 };
	unsigned char *v = malloc((size_t)N * N);
	assert_non_null(v);
	uint32_t x = 12345;
	for (size_t i = 0; i < (size_t)N * N; i++) {
		x ^= x << 13, x ^= x >> 17, x ^= x << 5;
		v[i] = (unsigned char)(x >> 7);
	}
	write_file(dir, "noise_2048x2048x1_uint8.raw", v, (size_t)N * N);
	free(v);
}

#define NOISE_FRAME "/render?volume=noise&el=90&ortho=1&w=2048&h=2048&tf=xray"

/* One connection read slowly: its reply's status and how it ended. */
typedef struct slow_conn {
	int fd;
	char head[4096];
	size_t head_len;
	int status;	  /* 0 until the status line is in */
	long long clen;	  /* Content-Length, -1 until known */
	long long body;	  /* body bytes read */
	int eof;	  /* the server closed it */
	int refused;	  /* a 503 naming the frame budget */
	double closed_ms; /* when it ended */
} slow_conn;

/* Reads at most cap bytes from c (non-blocking); parses the head. */
static void slow_read(slow_conn *c, size_t cap)
{
	char buf[8192];
	if (cap > sizeof buf)
		cap = sizeof buf;
	ssize_t n = recv(c->fd, buf, cap, MSG_DONTWAIT);
	if (n == 0 || (n < 0 && errno != EAGAIN && errno != EWOULDBLOCK)) {
		c->eof = 1;
		c->closed_ms = now_ms();
		return;
	}
	if (n < 0)
		return;
	size_t off = 0;
	if (c->clen < 0) {
		size_t room = sizeof c->head - 1 - c->head_len;
		size_t take = (size_t)n < room ? (size_t)n : room;
		memcpy(c->head + c->head_len, buf, take);
		c->head_len += take;
		c->head[c->head_len] = '\0';
		char *end = strstr(c->head, "\r\n\r\n");
		if (!end)
			return;
		sscanf(c->head, "HTTP/1.1 %d", &c->status);
		const char *cl = strcasestr(c->head, "Content-Length:");
		c->clen = cl ? atoll(cl + 15) : 0;
		size_t head_bytes = (size_t)(end + 4 - c->head);
		c->body = (long long)(c->head_len - head_bytes);
		c->refused = c->status == 503 &&
			     strcasestr(c->head, "Retry-After:") != NULL;
		off = take; /* counted above */
	}
	c->body += (long long)((size_t)n - off);
}

/* A connection from src with a 4 KB receive buffer, set before the
 * handshake so that the window it offers stays small: the kernel then
 * takes little of a reply off the server. */
static int connect_small(const char *src, int port)
{
	int fd = socket(AF_INET, SOCK_STREAM, 0);
	assert_true(fd >= 0);
	int small = 4096;
	assert_int_equal(
	    setsockopt(fd, SOL_SOCKET, SO_RCVBUF, &small, sizeof small), 0);
	struct sockaddr_in a = {.sin_family = AF_INET};
	assert_int_equal(inet_pton(AF_INET, src, &a.sin_addr), 1);
	assert_int_equal(bind(fd, (struct sockaddr *)&a, sizeof a), 0);
	a.sin_port = htons((uint16_t)port);
	assert_int_equal(inet_pton(AF_INET, "127.0.0.1", &a.sin_addr), 1);
	assert_int_equal(connect(fd, (struct sockaddr *)&a, sizeof a), 0);
	return fd;
}

/* ---- defect 3: the frame budget ------------------------------------------ */

static void test_frame_budget(void **state)
{
	(void)state;
	char dir[300];
	snprintf(dir, sizeof dir, "%s/noise", g_tmp);
	assert_int_equal(mkdir(dir, 0755), 0);
	make_noise_in(dir);
	/* Room for two 2048^2 frames as they render (frames_bytes: about
	 * 39 MB each), and a reply must be read at 8 MB/s after the 3 s
	 * timeout. */
	srv s = {0};
	const char *extra[] = {"--max-pixels",
			       "4194304",
			       "--max-response-bytes",
			       "80000000",
			       "--timeout",
			       "3",
			       "--min-send-rate",
			       "8000000",
			       "--deadline-ms",
			       "0",
			       "--quiet",
			       NULL};
	srv_start_in(&s, dir, extra);
	resp r;
	get(s.port, "/render?volume=noise&w=64&h=64", &r);
	assert_int_equal(r.status, 200);
	resp_free(&r);
	const long long rss0 = rss_of(s.pid);

	/* 40 requests for big frames from 8 addresses (so that no
	 * client's share, only the server's budget, limits them), read at
	 * a few KB/s: what the kernel does not buffer stays in the server
	 * (before the budget: all 40). */
	enum { NCONN = 40 };
	slow_conn c[NCONN];
	memset(c, 0, sizeof c);
	for (int i = 0; i < NCONN; i++) {
		char src[32];
		snprintf(src, sizeof src, "127.0.0.%d", 2 + i % 8);
		c[i].fd = connect_small(src, s.port);
		c[i].clen = -1;
		const char req[] =
		    "GET " NOISE_FRAME " HTTP/1.1\r\nHost: 127.0.0.1\r\n\r\n";
		send_all(c[i].fd, req, sizeof req - 1);
	}
	long long rss_max = rss0;
	double t0 = now_ms();
	int open = NCONN;
	while (open > 0 && now_ms() - t0 < 30000 * slack()) {
		for (int i = 0; i < NCONN; i++)
			if (!c[i].eof &&
			    (c[i].clen < 0 || c[i].body < c[i].clen))
				slow_read(&c[i], 2048);
			else if (!c[i].eof && c[i].closed_ms == 0)
				c[i].closed_ms = now_ms(); /* all read */
		open = 0;
		for (int i = 0; i < NCONN; i++)
			open += !c[i].eof && c[i].closed_ms == 0;
		long long rss = rss_of(s.pid);
		if (rss > rss_max)
			rss_max = rss;
		sleep_ms(100);
	}
	int n200 = 0, nrefused = 0, cut = 0;
	for (int i = 0; i < NCONN; i++) {
		if (c[i].status == 200) {
			n200++;
			cut += c[i].eof && c[i].body < c[i].clen;
		} else if (c[i].refused) {
			nrefused++;
		} else {
			fail_msg("connection %d: status %d, want 200 or a 503 "
				 "with Retry-After",
				 i, c[i].status);
		}
		close(c[i].fd);
	}
	print_message("      %d frames admitted, %d refused (503), %d cut "
		      "as slow readers; server RSS %lld -> %lld MB at most\n",
		      n200, nrefused, cut, rss0 >> 20, rss_max >> 20);
	/* The budget admits two at a time (and a few more once the first
	 * are encoded and hold only their PNG); the slow readers hold
	 * theirs until they are cut, so the others are refused at once. */
	assert_true(n200 >= 1 && n200 <= 8);
	assert_true(nrefused >= NCONN - 8);
	assert_int_equal(cut, n200);
	if (!getenv("CUBOID_SANITIZER")) {
		/* The frames' memory stays within the budget (80 MB;
		 * slack for the allocator). ASan's quarantine keeps freed
		 * memory resident, so only the production build is held to
		 * it. */
		assert_true(rss_max - rss0 <= 80000000LL + (40LL << 20));
	}
	/* All of it came back: a reader at full speed gets its frame. */
	double held = 1;
	for (int i = 0; i < 100 && held > 0; i++) {
		held = stats_num(s.port, "frame_budget.bytes_held");
		if (held > 0)
			sleep_ms(50);
	}
	assert_true(held == 0);
	assert_true(stats_num(s.port, "connections.slow_readers") >= cut);
	assert_true(stats_num(s.port, "frame_budget.refused_budget") >=
		    nrefused);
	get(s.port, NOISE_FRAME, &r);
	assert_int_equal(r.status, 200);
	assert_true(r.len > 4000000);
	resp_free(&r);
	srv_stop(&s);
}

/* One client's share of the budget: a frame that would take more than
 * it is refused even when the server has room. */
static void test_client_bytes_share(void **state)
{
	(void)state;
	srv s = {0};
	/* one 512^2 frame takes ~3.5 MB of the budget (frames_bytes): a
	 * client may hold two, the server eleven */
	const char *extra[] = {"--max-pixels",
			       "262144",
			       "--max-response-bytes",
			       "40000000",
			       "--max-response-bytes-per-ip",
			       "10000000",
			       "--threads",
			       "1",
			       "--workers",
			       "1",
			       "--deadline-ms",
			       "0",
			       "--quiet",
			       NULL};
	srv_start(&s, extra);
	burst b[6];
	run_burst(s.port, "/render?w=512&h=512&interp=linear&step=0.1&az=%d", 6,
		  b);
	int ok = 0, refused = 0;
	for (int i = 0; i < 6; i++) {
		ok += b[i].status == 200;
		refused += b[i].status == 503 && b[i].retry_after;
	}
	assert_true(ok >= 1);
	assert_true(refused >= 1);
	assert_int_equal(ok + refused, 6);
	assert_true(stats_num(s.port, "frame_budget.refused_client_share") >=
		    refused);
	/* another address still has its share */
	resp r;
	request_from("127.0.0.2", s.port, "GET", "/render?w=512&h=512", NULL,
		     &r);
	assert_int_equal(r.status, 200);
	resp_free(&r);
	srv_stop(&s);
}

/* A budget that cannot hold one frame of --max-pixels is a start-up
 * error that names the flag. */
static void test_budget_flag_checked(void **state)
{
	(void)state;
	char cmd[1400];
	snprintf(cmd, sizeof cmd,
		 "'%s' --port 0 --volumes '%s' --max-response-bytes 1000 "
		 "2>&1",
		 g_bin, g_vols);
	FILE *p = popen(cmd, "r");
	assert_non_null(p);
	char out[4096];
	size_t n = fread(out, 1, sizeof out - 1, p);
	out[n] = '\0';
	int rc = pclose(p);
	assert_true(WIFEXITED(rc) && WEXITSTATUS(rc) != 0);
	assert_non_null(strstr(out, "--max-response-bytes"));
}

/* ---- defect 5: one client's share of the queue, and its order ------------ */

typedef struct timed_req {
	int port;
	const char *src;
	char target[160];
	int status;
	int retry_after;
	char body[512];
	double done_ms;
} timed_req;

static void *timed_main(void *arg)
{
	timed_req *t = arg;
	resp r;
	request_from(t->src, t->port, "GET", t->target, NULL, &r);
	t->done_ms = now_ms();
	t->status = r.status;
	char v[64];
	t->retry_after = header(&r, "Retry-After", v, sizeof v) != NULL;
	snprintf(t->body, sizeof t->body, "%s",
		 r.body ? (const char *)r.body : "");
	resp_free(&r);
	return NULL;
}

static void test_client_queue_share(void **state)
{
	(void)state;
	srv s = {0};
	/* One worker, room for 16, and a client may have 4 frames waiting
	 * or rendering. */
	const char *extra[] = {
	    "--threads",	   "1", "--workers",	 "1", "--queue", "16",
	    "--max-frames-per-ip", "4", "--deadline-ms", "0", "--quiet", NULL};
	srv_start(&s, extra);
	enum { NA = 12 };
	timed_req a[NA];
	pthread_t ta[NA];
	for (int i = 0; i < NA; i++) {
		a[i] = (timed_req){.port = s.port, .src = "127.0.0.1"};
		snprintf(a[i].target, sizeof a[i].target,
			 "/render?w=768&h=768&interp=linear&step=0.1&az=%d", i);
		assert_int_equal(
		    pthread_create(&ta[i], NULL, timed_main, &a[i]), 0);
	}
	/* B asks once A's backlog is in: at least one A frame rendering
	 * and some waiting. */
	for (int i = 0; i < 400; i++) {
		if (stats_num(s.port, "queue.running") >= 1 &&
		    stats_num(s.port, "queue.depth") >= 2)
			break;
		sleep_ms(10);
	}
	timed_req b = {.port = s.port, .src = "127.0.0.2"};
	snprintf(b.target, sizeof b.target, "/render?w=64&h=64");
	timed_main(&b);
	for (int i = 0; i < NA; i++)
		pthread_join(ta[i], NULL);
	int ok = 0, share = 0;
	double last_a = 0;
	for (int i = 0; i < NA; i++) {
		if (a[i].status == 200) {
			ok++;
			if (a[i].done_ms > last_a)
				last_a = a[i].done_ms;
		} else if (a[i].status == 503 && a[i].retry_after &&
			   strstr(a[i].body, "--max-frames-per-ip")) {
			share++;
		} else {
			fail_msg("A's frame %d: status %d (%s)", i, a[i].status,
				 a[i].body);
		}
	}
	print_message("      A: %d frames served, %d refused over its share; "
		      "B's frame done %.0f ms before A's last\n",
		      ok, share, last_a - b.done_ms);
	assert_true(ok >= 1 && ok <= 8);
	assert_true(share >= NA - 8);
	/* B's frame is served, and not after all of A's backlog: a free
	 * worker takes the client with nothing running first. */
	assert_int_equal(b.status, 200);
	assert_true(ok < 2 || b.done_ms < last_a);
	srv_stop(&s);
}

int main(void)
{
	const struct CMUnitTest tests[] = {
	    cmocka_unit_test(test_frame_budget),
	    cmocka_unit_test(test_client_bytes_share),
	    cmocka_unit_test(test_budget_flag_checked),
	    cmocka_unit_test(test_client_queue_share),
	};
	signal(SIGPIPE, SIG_IGN);
	return cmocka_run_group_tests_name("server budget", tests, setup_files,
					   teardown_files);
}
