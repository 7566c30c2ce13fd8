/*
 * test_server_lifecycle.c - cuboidd as a process: the exit status and the
 * one stderr line of every bad flag, and SIGTERM under load (every
 * client answered, frames in flight finished, exit 0).
 */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <cmocka.h>

#include "server_harness.h"

#include <pthread.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/wait.h>

/* ---- helpers ------------------------------------------------------------- */

/* Requests the server holds or has answered, from one /stats: frames
 * rendering, queued and taken up by a worker since start, and 503s
 * sent. depth + started counts each frame once (one reading of the
 * queue); running + frames.total would count a frame twice between its
 * stats being recorded and its worker going idle. */
typedef struct held {
	double running, depth, started, n503;
} held;

static held stats_held(int port)
{
	resp r;
	get(port, "/stats", &r);
	assert_int_equal(r.status, 200);
	cJSON *j = json_body(&r);
	held h = {json_num(j, "queue.running"), json_num(j, "queue.depth"),
		  json_num(j, "queue.started"), 0};
	const cJSON *e = cJSON_GetObjectItem(
	    cJSON_GetObjectItem(j, "errors_by_status"), "503");
	if (cJSON_IsNumber(e))
		h.n503 = e->valuedouble;
	cJSON_Delete(j);
	resp_free(&r);
	return h;
}

/* ---- process tests ------------------------------------------------------- */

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
	    {"--drain-ms -1", 2},
	    {"--drain-ms 600001", 2},
	    {"--max-header-bytes 10", 2},
	    {"--max-volume-bytes lots", 2},
	    {"--max-conns 0", 2},
	    {"--timeout 0", 2},
	    {"--max-upload-bytes 0", 2},
	    {"--admin-token-file", 2},
	    {"--admin-token-file /nonexistent/token --port 0", 1},
	    /* an empty token */
	    {"--admin-token-file /dev/null --port 0", 1},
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

/* SIGHUP (a closed terminal, a service manager's reload) must not kill
 * the server (issue 16: it exited 129): it rescans the volume directory
 * (issue 14; what a rescan changes is tested in test_server_reload), is
 * logged, and the server keeps serving, then exits 0 on SIGTERM. */
static void test_sighup_keeps_serving(void **state)
{
	(void)state;
	srv s = {0};
	srv_start(&s, NULL);
	assert_int_equal(kill(s.pid, SIGHUP), 0);
	/* the log line says it was seen, and the rescan is done */
	double t0 = now_ms();
	int seen = 0;
	double done = 0;
	while ((!seen || done < 1) && now_ms() - t0 < 5000 * slack()) {
		FILE *f = fopen(s.log, "r");
		char line[512];
		while (f && fgets(line, sizeof line, f))
			seen |=
			    strstr(line, "SIGHUP received: rescanning") != NULL;
		if (f)
			fclose(f);
		resp v;
		get(s.port, "/volumes", &v);
		assert_int_equal(v.status, 200);
		cJSON *j = json_body(&v);
		done = json_num(j, "reload.done");
		cJSON_Delete(j);
		resp_free(&v);
		if (!seen || done < 1)
			sleep_ms(20);
	}
	if (!seen || done < 1)
		fail_msg("no SIGHUP line or no rescan (done %.0f) in %s", done,
			 s.log);
	resp r;
	get(s.port, "/healthz", &r);
	assert_int_equal(r.status, 200);
	resp_free(&r);
	/* the volumes are still there */
	get(s.port, "/render?w=32&h=32", &r);
	assert_int_equal(r.status, 200);
	resp_free(&r);
	srv_stop(&s); /* asserts exit 0 */
}

static void test_shutdown_after_clients_left(void **state)
{
	(void)state;
	srv s = {0};
	const char *extra[] = {"--threads", "2", "--quiet", NULL};
	srv_start(&s, extra);
	/* Clients that leave while their frames are queued or rendering,
	 * and a SIGTERM soon after: each frame is answered (cancelled) and
	 * resumed after its connection is gone. That used to
	 * leave the suspended-connection count up by one, and shutdown then
	 * waited 5 s for replies that did not exist. */
	enum { N = 8 };
	int fd[N];
	for (int i = 0; i < N; i++) {
		fd[i] = connect_to(s.port);
		assert_true(fd[i] >= 0);
		char req[160];
		int n = snprintf(req, sizeof req,
				 "GET /render?w=1024&h=1024&interp=linear&"
				 "step=0.25&az=%d HTTP/1.1\r\nHost: x\r\n\r\n",
				 i);
		send_all(fd[i], req, (size_t)n);
	}
	/* all in: rendering, and the rest queued */
	for (int i = 0; i < 500; i++) {
		if (stats_num(s.port, "queue.running") +
			stats_num(s.port, "queue.depth") >=
		    N)
			break;
		sleep_ms(10);
	}
	for (int i = 0; i < N; i++)
		close(fd[i]);
	sleep_ms(300);
	double t0 = now_ms();
	srv_stop(&s);
	double dt = now_ms() - t0;
	print_message("      SIGTERM to exit, clients gone: %.0f ms\n", dt);
	if (dt > 2500 * slack())
		fail_msg("exit took %.0f ms after SIGTERM (waiting for "
			 "connections that are gone?)",
			 dt);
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
		/* step=0.2: frames long enough (150 ms here) that the
		 * queue fills even when the clients are slow to send (this
		 * test under valgrind: at step 1 every frame was done
		 * before the next request came, and none was refused) */
		b[i] = (burst){.port = s.port,
			       .target = "/render?w=1024&h=1024&interp=linear"
					 "&step=0.2&az=%d",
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
		    h.depth + h.started + h.n503 >= N)
			break;
		if (now_ms() - t0 > 10000 * slack())
			fail_msg("never saw all %d frames held: running %.0f, "
				 "queued %.0f, started %.0f, 503 %.0f",
				 N, h.running, h.depth, h.started, h.n503);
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
	/* And the server did not give up on a suspended connection or a
	 * reply still being written. */
	FILE *f = fopen(s.log, "r");
	assert_non_null(f);
	char line[1024];
	while (fgets(line, sizeof line, f))
		if (strstr(line, "suspended") || strstr(line, "unsent"))
			fail_msg("cuboidd: %s", line);
	fclose(f);
	print_message("      SIGTERM with %.0f rendering, %.0f queued: %d "
		      "finished, %d got 503\n",
		      h.running, h.depth, finished, refused);
}

/* Waits up to ms for pid to exit; its wait status, or -1 (then killed). */
static int exit_within(pid_t pid, double ms)
{
	double t0 = now_ms();
	while (now_ms() - t0 < ms) {
		int st;
		if (waitpid(pid, &st, WNOHANG) == pid)
			return st;
		sleep_ms(10);
	}
	kill(pid, SIGKILL);
	waitpid(pid, NULL, 0);
	return -1;
}

/* Polls /readyz until it answers want; fails after ms. */
static void readyz_becomes(int port, int want, double ms)
{
	double t0 = now_ms();
	for (;;) {
		resp r;
		get(port, "/readyz", &r);
		int st = r.status;
		resp_free(&r);
		if (st == want)
			return;
		if (now_ms() - t0 > ms)
			fail_msg("/readyz stayed %d, want %d", st, want);
		sleep_ms(20);
	}
}

/* Issue 17: a SIGTERM drains. /readyz turns 503 (the load balancer takes
 * the replica out) while frames and the rest are still served, and after
 * --drain-ms the process stops as before, exit 0. Without the drain the
 * SIGTERM stops the server: the frame gets 503 or no connection. */
static void test_drain_keeps_serving(void **state)
{
	(void)state;
	char drain[32];
	int drain_ms = (int)(3000 * slack());
	snprintf(drain, sizeof drain, "%d", drain_ms);
	const char *extra[] = {"--drain-ms", drain, "--threads", "1", NULL};
	srv s = {0};
	srv_start(&s, extra);
	readyz_becomes(s.port, 200, 5000 * slack());
	assert_int_equal(kill(s.pid, SIGTERM), 0);
	readyz_becomes(s.port, 503, 5000 * slack());
	/* every request still served, frames included */
	resp r;
	get(s.port, "/render?w=64&h=48&az=30", &r);
	assert_int_equal(r.status, 200);
	int w = 0, h = 0;
	free(png_decode(&r, &w, &h));
	assert_int_equal(w, 64);
	assert_int_equal(h, 48);
	resp_free(&r);
	get(s.port, "/metrics", &r);
	assert_int_equal(r.status, 200);
	assert_non_null(strstr((const char *)r.body, "\ncuboid_draining 1\n"));
	resp_free(&r);
	get(s.port, "/healthz", &r);
	assert_int_equal(r.status, 200);
	resp_free(&r);
	/* and then it stops by itself, cleanly */
	int st = exit_within(s.pid, drain_ms + 10000 * slack());
	if (st == -1)
		fail_msg("still running %d ms after a %d-ms drain",
			 (int)(10000 * slack()), drain_ms);
	if (!WIFEXITED(st) || WEXITSTATUS(st) != 0)
		fail_msg("exit status 0x%x after the drain (log %s)", st,
			 s.log);
}

/* A second SIGTERM during a drain, or a SIGINT at any time, stops at once:
 * with a 10-minute drain, srv_stop's 10-s bound only holds if so. */
static void test_drain_cut_short(void **state)
{
	(void)state;
	const char *extra[] = {"--drain-ms", "600000", "--threads", "1", NULL};
	srv s = {0};
	srv_start(&s, extra);
	assert_int_equal(kill(s.pid, SIGTERM), 0);
	readyz_becomes(s.port, 503, 5000 * slack());
	srv_stop(&s); /* the second SIGTERM; asserts exit 0 within 10 s */
	srv_start(&s, extra);
	readyz_becomes(s.port, 200, 5000 * slack());
	assert_int_equal(kill(s.pid, SIGINT), 0);
	int st = exit_within(s.pid, 10000 * slack());
	if (st == -1 || !WIFEXITED(st) || WEXITSTATUS(st) != 0)
		fail_msg("SIGINT with --drain-ms 600000: status %d", st);
}

int main(void)
{
	const struct CMUnitTest processes[] = {
	    cmocka_unit_test(test_shutdown_under_load),
	    cmocka_unit_test(test_shutdown_after_clients_left),
	    cmocka_unit_test(test_sighup_keeps_serving),
	    cmocka_unit_test(test_process_flags),
	    cmocka_unit_test(test_drain_keeps_serving),
	    cmocka_unit_test(test_drain_cut_short),
	};
	signal(SIGPIPE, SIG_IGN);
	int fails = cmocka_run_group_tests_name("server lifecycle", processes,
						setup_files, teardown_files);
	return fails ? 1 : 0;
}
