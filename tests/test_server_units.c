/*
 * test_server_units.c - the pieces of cuboidd that need no socket, tested
 * in-process: option parsing, the job queue, the stats (JSON and
 * Prometheus), the volume catalog's rules and the /render parameters of
 * the library (query.c).
 */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <cmocka.h>

#include "server_harness.h"

#include "cuboid.h"
#include "server/catalog.h"
#include "server/jobs.h"
#include "server/query.h"
#include "server/server.h"
#include "server/stats.h"

#include <signal.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <time.h>

/* ---- options, queue, stats, catalog -------------------------------------- */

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
	/* --mpi's flags: the halo from 2 (trilinear) up, default 7 */
	assert_int_equal(o.mpi_halo, 7);
	char *mpi[] = {"cuboidd",	   "--mpi", "--mpi-halo", "9",
		       "--mpi-timeout-ms", "1500"};
	assert_int_equal(
	    server_options_parse(&o, 6, mpi, devnull, err, sizeof err), 0);
	assert_int_equal(o.mpi, 1);
	assert_int_equal(o.mpi_halo, 9);
	assert_int_equal(o.mpi_timeout_ms, 1500);
	char *thin[] = {"cuboidd", "--mpi-halo", "1"};
	assert_int_equal(
	    server_options_parse(&o, 3, thin, devnull, err, sizeof err), 2);
	assert_non_null(strstr(err, "--mpi-halo"));
	char *bad[] = {"cuboidd", "--port", "12x"};
	assert_int_equal(
	    server_options_parse(&o, 3, bad, devnull, err, sizeof err), 2);
	assert_non_null(strstr(err, "--port"));
	char *help[] = {"cuboidd", "--help"};
	assert_int_equal(
	    server_options_parse(&o, 2, help, devnull, err, sizeof err), 1);
	fclose(devnull);
}

/* Parses one flag (and its value, if v) into defaults; the return code. */
static int parse_one(server_options *o, const char *flag, const char *v,
		     char *err, size_t errlen)
{
	char *argv[] = {"cuboidd", (char *)flag, (char *)v, NULL};
	server_options_default(o);
	FILE *devnull = fopen("/dev/null", "w");
	assert_non_null(devnull);
	int rc = server_options_parse(o, v ? 3 : 2, argv, devnull, err, errlen);
	fclose(devnull);
	return rc;
}

/* Each flag's field, written out apart from the table (the oracle of
 * test_flag_table: a row pointing at the wrong field fails it). */
static const struct {
	const char *name;
	size_t offset;
} flag_fields[] = {
    {"--listen", offsetof(server_options, listen)},
    {"--port", offsetof(server_options, port)},
    {"--volumes", offsetof(server_options, volumes)},
    {"--web", offsetof(server_options, web)},
    {"--threads", offsetof(server_options, threads)},
    {"--workers", offsetof(server_options, workers)},
    {"--queue", offsetof(server_options, queue)},
    {"--max-pixels", offsetof(server_options, max_pixels)},
    {"--http-threads", offsetof(server_options, http_threads)},
    {"--timeout", offsetof(server_options, timeout_s)},
    {"--max-conns", offsetof(server_options, max_conns)},
    {"--max-conns-per-ip", offsetof(server_options, max_per_ip)},
    {"--max-uri", offsetof(server_options, max_uri)},
    {"--max-header-bytes", offsetof(server_options, max_header)},
    {"--deadline-ms", offsetof(server_options, deadline_ms)},
    {"--max-volume-bytes", offsetof(server_options, max_volume_bytes)},
    {"--max-response-bytes", offsetof(server_options, max_response_bytes)},
    {"--max-response-bytes-per-ip",
     offsetof(server_options, max_response_bytes_per_ip)},
    {"--max-frames-per-ip", offsetof(server_options, max_frames_per_ip)},
    {"--min-send-rate", offsetof(server_options, min_send_rate)},
    {"--drain-ms", offsetof(server_options, drain_ms)},
    {"--admin-token-file", offsetof(server_options, admin_token_file)},
    {"--max-upload-bytes", offsetof(server_options, max_upload_bytes)},
    {"--mpi", offsetof(server_options, mpi)},
    {"--mpi-halo", offsetof(server_options, mpi_halo)},
    {"--mpi-timeout-ms", offsetof(server_options, mpi_timeout_ms)},
    {"--quiet", offsetof(server_options, quiet)},
};

/* Whether o and the defaults differ outside f's field. */
static int changed_elsewhere(const server_options *o, const server_flag *f)
{
	server_options d;
	server_options_default(&d);
	const unsigned char *a = (const unsigned char *)o,
			    *b = (const unsigned char *)&d;
	for (size_t k = 0; k < sizeof d; k++)
		if ((k < f->offset || k >= f->offset + f->size) && a[k] != b[k])
			return 1;
	return 0;
}

/* Every row of the flag table does what its row says: a number row
 * takes its bounds into its field and refuses one past either, naming
 * itself; a text row points its field at the value and refuses an empty
 * one; a switch sets its field to 1; each needs its value. */
static void test_flag_table(void **state)
{
	(void)state;
	assert_true(server_flag_count() > 20);
	assert_null(server_flag_at(-1));
	assert_null(server_flag_at(server_flag_count()));
	char err[256];
	server_options o;
	const int nfields = (int)(sizeof flag_fields / sizeof flag_fields[0]);
	assert_int_equal(server_flag_count(), nfields + 1); /* and --help */
	for (int i = 0; i < server_flag_count(); i++) {
		const server_flag *f = server_flag_at(i);
		char lo[32], hi[32], below[32], above[32];
		int named = f->kind == SERVER_FLAG_HELP;
		for (int k = 0; k < nfields; k++)
			if (strcmp(flag_fields[k].name, f->name) == 0) {
				if (f->offset != flag_fields[k].offset)
					fail_msg("%s sets the wrong field",
						 f->name);
				named = 1;
			}
		if (!named)
			fail_msg("%s: no field named for it", f->name);
		switch (f->kind) {
		case SERVER_FLAG_NUMBER:
			snprintf(lo, sizeof lo, "%lld", f->lo);
			snprintf(hi, sizeof hi, "%lld", f->hi);
			snprintf(below, sizeof below, "%lld", f->lo - 1);
			snprintf(above, sizeof above, "%lld", f->hi + 1);
			assert_int_equal(
			    parse_one(&o, f->name, lo, err, sizeof err), 0);
			assert_true(server_flag_number(&o, f) == f->lo);
			assert_false(changed_elsewhere(&o, f));
			assert_int_equal(
			    parse_one(&o, f->name, hi, err, sizeof err), 0);
			assert_true(server_flag_number(&o, f) == f->hi);
			const char *bad[] = {below, above, "7x", ""};
			for (int b = 0; b < 4; b++) {
				err[0] = '\0';
				assert_int_equal(parse_one(&o, f->name, bad[b],
							   err, sizeof err),
						 2);
				assert_non_null(strstr(err, f->name));
			}
			break;
		case SERVER_FLAG_TEXT: {
			assert_int_equal(
			    parse_one(&o, f->name, "x/y", err, sizeof err), 0);
			const char *text;
			memcpy(&text, (const char *)&o + f->offset,
			       sizeof text);
			assert_string_equal(text, "x/y");
			assert_false(changed_elsewhere(&o, f));
			assert_int_equal(
			    parse_one(&o, f->name, "", err, sizeof err), 2);
			assert_non_null(strstr(err, f->name));
			break;
		}
		case SERVER_FLAG_SWITCH:
			assert_int_equal(
			    parse_one(&o, f->name, NULL, err, sizeof err), 0);
			assert_true(server_flag_number(&o, f) == 1);
			assert_false(changed_elsewhere(&o, f));
			break;
		case SERVER_FLAG_HELP:
			assert_int_equal(
			    parse_one(&o, f->name, NULL, err, sizeof err), 1);
			break;
		}
		if (f->kind == SERVER_FLAG_NUMBER ||
		    f->kind == SERVER_FLAG_TEXT) {
			err[0] = '\0';
			assert_int_equal(
			    parse_one(&o, f->name, NULL, err, sizeof err), 2);
			assert_non_null(strstr(err, "needs a value"));
		}
	}
	assert_int_equal(parse_one(&o, "--no-such-flag", NULL, err, sizeof err),
			 2);
	assert_non_null(strstr(err, "--no-such-flag"));
}

/* The usage text and docs/SERVER.md's flag table list the same flags as
 * the table: every row is in both, and SERVER.md has no flag row the
 * table lacks. */
static void test_flags_documented(void **state)
{
	(void)state;
	static char usage[1 << 14];
	FILE *mem = fmemopen(usage, sizeof usage - 1, "w");
	assert_non_null(mem);
	server_options_usage(mem);
	fclose(mem);
	char path[1100];
	self_dir(path, 900);
	strcat(path, "/../../docs/SERVER.md");
	FILE *f = fopen(path, "r");
	if (!f)
		fail_msg("%s not found: the flags' doc is part of the tree",
			 path);
	static char doc[1 << 18];
	size_t n = fread(doc, 1, sizeof doc - 1, f);
	doc[n] = '\0';
	fclose(f);
	for (int i = 0; i < server_flag_count(); i++) {
		const server_flag *fl = server_flag_at(i);
		char want[64];
		snprintf(want, sizeof want, "  %s ", fl->name);
		if (!strstr(usage, want))
			fail_msg("the usage does not list %s", fl->name);
		if (fl->kind == SERVER_FLAG_HELP)
			continue;
		snprintf(want, sizeof want, "| `%s%s", fl->name,
			 fl->arg ? " " : "`");
		if (!strstr(doc, want))
			fail_msg("docs/SERVER.md does not list %s", want);
	}
	/* each "| `--name" row of SERVER.md is a flag of the table */
	for (const char *p = doc; (p = strstr(p, "\n| `--")) != NULL; p++) {
		char name[64];
		size_t len = strcspn(p + 4, " `");
		assert_true(len < sizeof name);
		memcpy(name, p + 4, len);
		name[len] = '\0';
		int known = 0;
		for (int i = 0; i < server_flag_count(); i++)
			known |= strcmp(server_flag_at(i)->name, name) == 0;
		if (!known)
			fail_msg("docs/SERVER.md lists %s, not a flag", name);
	}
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
	jobs_counts q = {0};
	for (int i = 0; i < 500 && q.running == 0; i++) {
		struct timespec ts = {0, 1000000};
		nanosleep(&ts, NULL);
		jobs_snapshot(j, &q);
	}
	assert_int_equal(q.running, 1);
	assert_int_equal(q.waiting, 2);
	assert_int_equal(q.started, 1);
	/* Stop while one runs and up to two wait: the waiting ones are
	 * cancelled, the running one finishes. */
	jobs_stop(j);
	assert_int_equal(atomic_load(&ran), 1);
	assert_int_equal(atomic_load(&cancelled), 2);
	assert_int_equal(jobs_reserve(j), -1);
	jobs_snapshot(j, &q);
	assert_int_equal(q.waiting, 0);
	assert_int_equal(q.running, 0);
	/* The cancelled ones were answered by jobs_stop(), not started. */
	assert_int_equal(q.started, 1);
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
	stats_gauges g = {
	    .queue_depth = 3, .queue_capacity = 9, .started = 1234567890123LL};
	size_t len = 0;
	char *js = stats_json(s, &g, &len);
	assert_non_null(js);
	assert_int_equal(strlen(js), len);
	cJSON *j = cJSON_Parse(js);
	assert_non_null(j);
	assert_true(json_num(j, "frames.a") == 1000);
	assert_true(json_num(j, "errors_by_status.503") == 1);
	assert_true(json_num(j, "queue.depth") == 3);
	assert_true(json_num(j, "queue.started") == 1234567890123.0);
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
	assert_non_null(
	    strstr(prom, "cuboid_frames_started_total 1234567890123\n"));
	free(prom);
	stats_free(s);
}

/* cuboidd --mpi's numbers: /stats' "mpi" object and the per-rank series
 * of /metrics, labelled rank="N", only when a backend gives them. */
static void test_stats_mpi(void **state)
{
	(void)state;
	const char *names[] = {"a"};
	stats *s = stats_create(1, names);
	assert_non_null(s);
	stats_mpi_slab slabs[2] = {{"ball", 0, 32, -1, 39, 1000},
				   {"ball", 32, 64, 25, 65, 1100}};
	stats_mpi_rank ranks[2] = {
	    {3, 12.5, 4.25, 9216, 30, 1000, 1, &slabs[0]},
	    {3, 20, 1.5, 71088, 31, 1100, 1, &slabs[1]}};
	stats_mpi m = {.ranks = 2, .halo = 7, .timeout_ms = 2000, .frames = 3};
	m.rank = ranks;
	stats_gauges g = {.queue_capacity = 1};
	char *js = stats_json(s, &g, NULL);
	assert_non_null(js);
	assert_null(strstr(js, "\"mpi\""));
	free(js);
	g.mpi = &m;
	js = stats_json(s, &g, NULL);
	cJSON *j = cJSON_Parse(js);
	assert_non_null(j);
	assert_true(json_num(j, "mpi.ranks") == 2);
	assert_true(json_num(j, "mpi.timeout_ms") == 2000);
	cJSON *per =
	    cJSON_GetObjectItem(cJSON_GetObjectItem(j, "mpi"), "per_rank");
	assert_int_equal(cJSON_GetArraySize(per), 2);
	cJSON *r1 = cJSON_GetArrayItem(per, 1);
	assert_true(json_num(r1, "render_ms") == 20);
	assert_true(json_num(r1, "sent_bytes") == 71088);
	assert_true(json_num(r1, "resident_bytes") == 1100);
	cJSON *sl = cJSON_GetArrayItem(cJSON_GetObjectItem(r1, "slabs"), 0);
	assert_true(json_num(sl, "z0") == 32 && json_num(sl, "z1") == 64);
	cJSON_Delete(j);
	free(js);
	char *prom = stats_prometheus(s, &g, NULL);
	assert_non_null(prom);
	assert_non_null(strstr(
	    prom,
	    "cuboid_mpi_rank_render_seconds_total{rank=\"1\"} 0.020000\n"));
	assert_non_null(strstr(
	    prom, "cuboid_mpi_rank_wait_seconds_total{rank=\"0\"} 0.004250\n"));
	assert_non_null(strstr(
	    prom,
	    "cuboid_mpi_rank_sent_bytes_total{rank=\"0\"} 9216.000000\n"));
	assert_non_null(strstr(
	    prom, "cuboid_mpi_rank_resident_bytes{rank=\"1\"} 1100.000000\n"));
	free(prom);
	stats_free(s);
}

/* What catalog_each shows, copied out. */
typedef struct collected {
	int n;
	char name[8][128], file[8][256], error[8][512];
	int state[8];
} collected;

static void collect(void *ctx, const catalog_item *it)
{
	collected *g = ctx;
	if (g->n >= 8)
		return;
	snprintf(g->name[g->n], sizeof g->name[0], "%s", it->name);
	snprintf(g->file[g->n], sizeof g->file[0], "%s", it->file);
	snprintf(g->error[g->n], sizeof g->error[0], "%s", it->error);
	g->state[g->n] = it->state;
	g->n++;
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
	collected got = {0};
	catalog_counts k;
	catalog_each(c, collect, &got, &k);
	assert_int_equal(k.files, 4);
	assert_int_equal(k.loaded, 1);
	assert_int_equal(k.failed, 3);
	assert_int_equal(got.n, 4);
	assert_string_equal(got.file[0], "a_4x4x4_uint8.raw");
	assert_string_equal(got.name[0], "a");
	assert_int_equal(got.state[0], CATALOG_LOADED);
	assert_int_equal(got.state[1], CATALOG_FAILED);
	assert_non_null(strstr(got.error[1], "taken"));
	assert_int_equal(got.state[2], CATALOG_FAILED);
	assert_true(strlen(got.error[2]) > 0);
	assert_string_equal(got.file[3], "x.nhdr");
	assert_int_equal(got.state[3], CATALOG_FAILED);
	catalog_entry *a = catalog_acquire(c, NULL); /* the default */
	assert_non_null(a);
	assert_string_equal(a->file, "a_4x4x4_uint8.raw");
	catalog_entry *a2 = catalog_acquire(c, "a");
	assert_ptr_equal(a, a2);
	catalog_release(a2);
	assert_null(catalog_acquire(c, "b")); /* failed: not found */
	assert_null(catalog_acquire(c, "nope"));
	assert_int_not_equal(a->identity, 0);
	/* A rescan (no loader thread: on this thread) with a_4 removed and
	 * b fixed: a_8 now loads as 'a', b loads; the reference taken
	 * before still holds the old 'a', whole. */
	char path[400];
	snprintf(path, sizeof path, "%s/a_4x4x4_uint8.raw", dir);
	assert_int_equal(unlink(path), 0);
	write_file(dir, "b_8x8x8_uint8.raw", vox, sizeof vox);
	assert_int_equal(catalog_rescan(c), 1);
	catalog_each(c, NULL, NULL, &k);
	assert_int_equal(k.scans_done, 1);
	assert_int_equal(k.files, 3);
	assert_int_equal(k.loaded, 2);
	catalog_entry *na = catalog_acquire(c, "a");
	assert_non_null(na);
	assert_string_equal(na->file, "a_8x8x8_uint8.raw");
	assert_int_not_equal(na->identity, a->identity);
	assert_int_equal(a->vol->dims[0], 4); /* the old one, still whole */
	/* both count against the budget until the old one is let go */
	size_t both = k.resident;
	catalog_release(a);
	catalog_each(c, NULL, NULL, &k);
	assert_true(k.resident < both);
	catalog_release(na);
	catalog_free(c);
	assert_int_equal(
	    catalog_load(&c, "/nonexistent/dir", NULL, NULL, err, sizeof err),
	    -1);
	assert_null(c);
	char cmd[128];
	snprintf(cmd, sizeof cmd, "rm -rf '%s'", dir);
	assert_int_equal(system(cmd), 0);
}

/* ---- the library's /render parameters ------------------------------------ */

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
	assert_int_equal(rq.params.isa, d.isa);
	assert_int_equal(rq.params.cuboid_budget, d.cuboid_budget);

	assert_int_equal(qparse("compositing=back-to-front&termination=0.5&"
				"skip=1&scalar=1&cuboid=64x16x8&cuboid_budget="
				"4096",
				&rq, err, sizeof err),
			 0);
	assert_int_equal(rq.params.compositing, CB_BACK_TO_FRONT);
	assert_true(rq.params.termination == 0.5);
	assert_int_equal(rq.params.skip, 1);
	assert_int_equal(rq.params.isa, CB_ISA_SCALAR);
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
	assert_int_equal(rq.params.isa, p.isa);
	assert_int_equal(rq.params.cuboid_budget, p.cuboid_budget);
	assert_int_equal(
	    qparse("compositing=front-to-back&paper=1", &rq, err, sizeof err),
	    0);
	assert_int_equal(rq.params.compositing, CB_FRONT_TO_BACK);
	assert_int_equal(rq.params.isa, CB_ISA_SCALAR);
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

int main(void)
{
	const struct CMUnitTest units[] = {
	    cmocka_unit_test(test_options_parse),
	    cmocka_unit_test(test_flag_table),
	    cmocka_unit_test(test_flags_documented),
	    cmocka_unit_test(test_jobs_queue),
	    cmocka_unit_test(test_stats_quantiles),
	    cmocka_unit_test(test_stats_mpi),
	    cmocka_unit_test(test_catalog_rules),
	    cmocka_unit_test(test_query_library_params),
	};
	signal(SIGPIPE, SIG_IGN);
	int fails =
	    cmocka_run_group_tests_name("server units", units, NULL, NULL);
	return fails ? 1 : 0;
}
