/*
 * server_harness.h - what the cuboidd tests (tests/test_server_*.c) share:
 * cuboidd tested from outside, as a client sees it. A real server process
 * on an ephemeral loopback port, a tiny HTTP client on plain sockets that
 * sends targets exactly as given, and readers for /stats and JSON bodies.
 *
 * The server binary is $CUBOIDD, else $BUILD/cuboidd, else ../cuboidd
 * next to the test binary. Every server is started with PR_SET_PDEATHSIG,
 * so none outlives a crashed test.
 *
 * Linked into each test_server_* binary by the Makefile (libcuboidtest.a).
 * The fixture is process-wide, as cmocka group fixtures are: setup_files()
 * fills the paths below once per group, and the route groups share one
 * server, g_srv. Failures are cmocka failures (fail_msg, assert_*).
 */
#ifndef CUBOID_TESTS_SERVER_HARNESS_H
#define CUBOID_TESTS_SERVER_HARNESS_H

#include <cjson/cJSON.h>

#include <stddef.h>
#include <sys/types.h>

/* ---- fixture: files ----------------------------------------------------- */

/* Sizes keep every path built from them provably short (-Werror). */
extern char g_tmp[128];	 /* temp root */
extern char g_vols[256]; /* volume directory */
extern char g_web[256];	 /* web root */
extern char g_bin[1024]; /* cuboidd */

/* A file that the web root links to from outside and holds as a dotfile:
 * a test fails if a body ever contains it. */
extern const char SECRET[];

/* Writes len bytes of data to dir/name (asserts success). */
void write_file(const char *dir, const char *name, const void *data,
		size_t len);

/* A 64^3 ball with a soft edge: nearly every ray of a fitted view hits.
 * Written to dir as name_64x64x64_uint8.raw; ball_voxel(x, y, z) is its
 * voxel (x, y, z), for tests that need to know what the server holds. */
#define BALL_N 64
void make_ball_in(const char *dir, const char *name);
unsigned char ball_voxel(int x, int y, int z);

/* The directory of the running test binary (BUILD/tests/), into out. */
void self_dir(char *out, size_t cap);

/* Group setup: finds cuboidd, makes a temp root with a volume directory
 * (the ball, a broken raw file, a note and a dotfile) and a web root
 * (pages, a dotfile, links out of the root, a FIFO). 0, or -1 when
 * cuboidd or a file is missing. */
int setup_files(void **state);

/* Group teardown: removes the temp root. Always 0. */
int teardown_files(void **state);

/* ---- fixture: server processes ------------------------------------------ */

typedef struct srv {
	pid_t pid;
	int port;
	char log[256];
} srv;

/* Starts cuboidd on volume directory vols with the test web root and
 * --drain-ms 0 (SIGTERM stops at once) plus extra args (NULL-terminated;
 * a later flag overrides an earlier one); waits for its "listening on"
 * line. */
void srv_start_in(srv *s, const char *vols, const char *const *extra);

/* srv_start_in on the fixture's volume directory. */
void srv_start(srv *s, const char *const *extra);

/* SIGTERM, then asserts a clean exit 0 within 10 s (longer under a
 * sanitizer: mk/check.mk exports CUBOID_SANITIZER). */
void srv_stop(srv *s);

/* The shared server of the route groups (--threads 2 on the fixture's
 * volumes), started by setup_main after setup_files; teardown_main stops
 * it without the exit checks and removes the files. */
extern srv g_srv;
int setup_main(void **state);
int teardown_main(void **state);

/* ---- a tiny HTTP client ------------------------------------------------- */

typedef struct resp {
	int status;
	char head[16384]; /* status line and headers */
	unsigned char *body;
	size_t len;
	int closed_early; /* connection ended before a full response */
} resp;

/* Connects from source address src (NULL: any) to dst:port; -1 when it
 * cannot. Every 127.x.y.z is this host, so 127.0.0.2, .3, ... act as
 * distinct clients for the per-address limit. */
int connect_between(const char *src, const char *dst, int port);

/* connect_between(NULL, "127.0.0.1", port). */
int connect_to(int port);

/* Sends all of data, stopping quietly if the peer closes. */
void send_all(int fd, const char *data, size_t len);

/* Value of header name in r (case-insensitive), copied to out; NULL when
 * absent. */
const char *header(const resp *r, const char *name, char *out, size_t cap);

/* Reads one response from fd (Content-Length framed, or to EOF; headers
 * only when head_only). The body is NUL-terminated; free with
 * resp_free. */
void read_resp(int fd, resp *r, int head_only);

/* Frees r's body. */
void resp_free(resp *r);

/* One request on a fresh connection from src (NULL: any): method, raw
 * target (sent exactly as given, no normalisation), extra header lines
 * ("Name: v\r\n..." or NULL). */
void request_from(const char *src, int port, const char *method,
		  const char *target, const char *extra, resp *r);

/* request_from any source address. */
void request(int port, const char *method, const char *target,
	     const char *extra, resp *r);

/* A GET of target. */
void get(int port, const char *target, resp *r);

/* r's body parsed as JSON (fails the test when it is not). */
cJSON *json_body(const resp *r);

/* The number at a dotted path ("queue.depth") of o (fails the test when
 * there is none). */
double json_num(const cJSON *o, const char *path);

/* Decodes a PNG; returns its RGB pixels (malloc'd) and size. */
unsigned char *png_decode(const resp *r, int *w, int *h);

/* Fetches a PNG frame from g_srv and checks its headers and size; returns
 * its pixels (malloc'd) and leaves the response in r. */
unsigned char *get_png(const char *target, int want_w, int want_h, resp *r);

/* ---- concurrent requests ------------------------------------------------ */

/* One request of a burst and what came back. */
typedef struct burst {
	int port;
	const char *target; /* printf format, %d = idx */
	int status;	    /* -1: no connection */
	int retry_after;    /* the reply had Retry-After */
	int closed_early;
	int idx;
} burst;

/* Thread body: one request as b (a burst *) says; fills its results. */
void *burst_main(void *arg);

/* Runs n concurrent requests of target (a printf format with %d = the
 * request index); fills out[0..n). */
void run_burst(int port, const char *target, int n, burst *out);

/* ---- /stats, /volumes and time ------------------------------------------ */

/* The number at path in r's JSON body (r must be a 200); frees r. */
double take_json_num(resp *r, const char *path);

/* The number at path in the server's /stats. */
double stats_num(int port, const char *path);

/* Entry of volume name in a /volumes document, or NULL. */
const cJSON *find_volume(const cJSON *doc, const char *name);

/* Monotonic milliseconds. */
double now_ms(void);

/* Sleeps ms milliseconds. */
void sleep_ms(int ms);

/* Factor for time bounds: they are for the production build; sanitizers
 * and valgrind (mk/check.mk runs these tests under all three) slow both
 * ends down. */
double slack(void);

#endif /* CUBOID_TESTS_SERVER_HARNESS_H */
