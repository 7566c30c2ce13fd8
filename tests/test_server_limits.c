/*
 * test_server_limits.c - what cuboidd refuses, and how it stays up: the
 * default loopback address and --listen 0.0.0.0, header and URI limits,
 * idle and slow (slowloris) clients, the connection limits, a full queue
 * (503 + Retry-After), the frame deadline (503/504), --max-pixels and the
 * volume memory budget. The first group shares one server; the second
 * starts a server per test with the flags it tests.
 */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <cmocka.h>

#include "server_harness.h"

#include <errno.h>
#include <poll.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <unistd.h>

/* ---- helpers ------------------------------------------------------------- */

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

/* ---- limits on the shared server ----------------------------------------- */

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
	 * once; the polling threads wait on epoll, not on clients. From 4
	 * addresses, each under the per-address limit (256). */
	int fds[N];
	for (int i = 0; i < N; i++) {
		char src[32];
		snprintf(src, sizeof src, "127.0.0.%d", 2 + i % 4);
		fds[i] = connect_between(src, "127.0.0.1", g_srv.port);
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

/* ---- limits with their own server ---------------------------------------- */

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
	 * so an idle timeout alone keeps it forever), one its body (a GET
	 * of 4000 bytes, under the cap: the timeout must cover the body
	 * too, issue 16), and one connects and sends nothing. All must be
	 * gone within the timeout plus the reaper's 200 ms round, the
	 * tricklers with a 408. */
	int fd[3] = {connect_to(s.port), connect_to(s.port),
		     connect_to(s.port)};
	const char *what[3] = {"header trickler", "body trickler",
			       "silent client"};
	assert_true(fd[0] >= 0 && fd[1] >= 0 && fd[2] >= 0);
	send_all(fd[0], "GET /render?w=16&h=16 HTTP/1.1\r\nHost: x\r\n", 42);
	const char body_head[] =
	    "GET /healthz HTTP/1.1\r\nHost: x\r\nContent-Length: 4000\r\n\r\n";
	send_all(fd[1], body_head, sizeof body_head - 1);
	double t0 = now_ms(), end[3] = {0, 0, 0};
	char got[2][256] = {"", ""};
	size_t ngot[2] = {0, 0};
	int served_meanwhile = 0;
	while ((!end[0] || !end[1] || !end[2]) &&
	       now_ms() - t0 < 8000 * slack()) {
		struct pollfd p[3];
		for (int i = 0; i < 3; i++) {
			if (i < 2 && !end[i])
				send(fd[i], "X", 1,
				     MSG_NOSIGNAL | MSG_DONTWAIT);
			p[i] = (struct pollfd){.fd = end[i] ? -1 : fd[i],
					       .events = POLLIN};
		}
		poll(p, 3, 300);
		for (int i = 0; i < 3; i++) {
			if (end[i] || !p[i].revents)
				continue;
			char b[256];
			ssize_t n = recv(fd[i], b, sizeof b - 1, MSG_DONTWAIT);
			if (n > 0 && i == 2)
				fail_msg("a silent connection got an answer");
			if (n > 0 && i < 2) {
				const size_t room = sizeof got[i] - 1 - ngot[i];
				const size_t k =
				    (size_t)n < room ? (size_t)n : room;
				memcpy(got[i] + ngot[i], b, k);
				ngot[i] += k;
			} else if (n == 0 || (n < 0 && errno != EAGAIN)) {
				end[i] = now_ms() - t0;
			}
		}
		if (!served_meanwhile && now_ms() - t0 > 1000) {
			resp r;
			get(s.port, "/render?w=16&h=16", &r);
			assert_int_equal(r.status, 200);
			resp_free(&r);
			served_meanwhile = 1;
		}
	}
	for (int i = 0; i < 3; i++)
		close(fd[i]);
	for (int i = 0; i < 3; i++) {
		if (!end[i])
			fail_msg("%s still connected after %.0f ms", what[i],
				 now_ms() - t0);
		if (end[i] > 3500 * slack() || (i < 2 && end[i] < 1800))
			fail_msg("%s dropped after %.0f ms, want ~2000",
				 what[i], end[i]);
	}
	for (int i = 0; i < 2; i++) {
		got[i][ngot[i]] = '\0';
		if (strncmp(got[i], "HTTP/1.1 408", 12) != 0)
			fail_msg("%s got '%.60s', want a 408", what[i], got[i]);
	}
	assert_true(stats_num(s.port, "connections.timed_out") >= 3);
	print_message("      --timeout 2: header trickler got 408 at %.0f ms, "
		      "body trickler at %.0f ms, silent client dropped at "
		      "%.0f ms\n",
		      end[0], end[1], end[2]);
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

int main(void)
{
	const struct CMUnitTest shared[] = {
	    cmocka_unit_test(test_default_listen_loopback),
	    cmocka_unit_test(test_header_limits),
	    cmocka_unit_test(test_many_idle_connections),
	};
	const struct CMUnitTest own[] = {
	    cmocka_unit_test(test_queue_full_503),
	    cmocka_unit_test(test_max_pixels_flag),
	    cmocka_unit_test(test_listen_any),
	    cmocka_unit_test(test_slowloris),
	    cmocka_unit_test(test_connection_limits),
	    cmocka_unit_test(test_deadline),
	    cmocka_unit_test(test_volume_memory_budget),
	};
	signal(SIGPIPE, SIG_IGN);
	int fails = cmocka_run_group_tests_name("server limits", shared,
						setup_main, teardown_main);
	fails += cmocka_run_group_tests_name("server limit processes", own,
					     setup_files, teardown_files);
	return fails ? 1 : 0;
}
