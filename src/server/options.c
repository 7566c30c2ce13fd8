/*
 * options.c - cuboidd's command-line flags: one table (server_flags)
 * that the parser, --help and the tests read, so a flag, its range and
 * its help are written once. docs/SERVER.md's flag table is checked
 * against it by test_server_units.
 */
#include "server/server.h"

#include <errno.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

/* The field of server_options a row sets: its offset and size. */
#define FIELD(f) offsetof(server_options, f), sizeof(((server_options *)0)->f)

/* A flag, a field, and help lines; help lines after the first are
 * separated by '\n' and printed under the first. */
static const server_flag server_flags[] = {
    {"--listen", "ADDR", SERVER_FLAG_TEXT, FIELD(listen), 0, 0,
     "numeric IPv4/IPv6 address (default 127.0.0.1;\n"
     "0.0.0.0 serves every network: a choice)"},
    {"--port", "P", SERVER_FLAG_NUMBER, FIELD(port), 0, 65535,
     "TCP port, 0 = ephemeral (default 8080)"},
    {"--volumes", "DIR", SERVER_FLAG_TEXT, FIELD(volumes), 0, 0,
     "volume directory (default volumes)"},
    {"--web", "DIR", SERVER_FLAG_TEXT, FIELD(web), 0, 0,
     "viewer files (default web)"},
    {"--threads", "N", SERVER_FLAG_NUMBER, FIELD(threads), 1, 256,
     "render threads (default: online cores)"},
    {"--workers", "N", SERVER_FLAG_NUMBER, FIELD(workers), 1, 256,
     "frames rendered at once (default: threads)"},
    {"--queue", "N", SERVER_FLAG_NUMBER, FIELD(queue), 0, 100000,
     "frames that may wait; more get 503 (default 64)"},
    {"--max-pixels", "N", SERVER_FLAG_NUMBER, FIELD(max_pixels), 1,
     CB_MAX_PIXELS,
     "largest w*h per frame; more get 413\n"
     "(default 16777216)"},
    {"--http-threads", "N", SERVER_FLAG_NUMBER, FIELD(http_threads), 1, 64,
     "HTTP polling threads (default 2)"},
    {"--timeout", "S", SERVER_FLAG_NUMBER, FIELD(timeout_s), 1, 86400,
     "idle connection timeout, seconds (default 15)"},
    {"--max-conns", "N", SERVER_FLAG_NUMBER, FIELD(max_conns), 1, 1000000,
     "connection limit (default 1024)"},
    {"--max-conns-per-ip", "N", SERVER_FLAG_NUMBER, FIELD(max_per_ip), 1,
     1000000,
     "per client address (default 256: a\n"
     "quarter; behind a proxy, raise it)"},
    {"--max-uri", "N", SERVER_FLAG_NUMBER, FIELD(max_uri), 64, 1 << 20,
     "longest request target; longer get 414\n"
     "(default 4096)"},
    {"--max-header-bytes", "N", SERVER_FLAG_NUMBER, FIELD(max_header), 256,
     1 << 20,
     "request header bytes; more get 431\n"
     "(default 8192)"},
    {"--deadline-ms", "N", SERVER_FLAG_NUMBER, FIELD(deadline_ms), 0, 86400000,
     "a frame not answered N ms after its request\n"
     "is stopped: 503 (still queued) or 504\n"
     "(rendering); 0 = none (default 10000)"},
    {"--max-volume-bytes", "N", SERVER_FLAG_NUMBER, FIELD(max_volume_bytes), 0,
     1LL << 50,
     "memory for all volumes together; a volume\n"
     "that does not fit is refused (default 3/4\n"
     "of physical memory)"},
    {"--max-response-bytes", "N", SERVER_FLAG_NUMBER, FIELD(max_response_bytes),
     1, 1LL << 50,
     "memory for frames in flight, from admission\n"
     "to their reply's last byte; a frame that\n"
     "does not fit gets 503 (default 1/16 of\n"
     "physical memory, at least two of the\n"
     "largest frames)"},
    {"--max-response-bytes-per-ip", "N", SERVER_FLAG_NUMBER,
     FIELD(max_response_bytes_per_ip), 1, 1LL << 50,
     "one client's share of it (default 3/4)"},
    {"--max-frames-per-ip", "N", SERVER_FLAG_NUMBER, FIELD(max_frames_per_ip),
     1, 1000000,
     "one client's frames waiting or rendering;\n"
     "more get 503 (default 3/4 of queue +\n"
     "workers)"},
    {"--min-send-rate", "N", SERVER_FLAG_NUMBER, FIELD(min_send_rate), 0,
     1LL << 40,
     "bytes/s a reply must be read at: one not\n"
     "sent --timeout + size / N seconds after it\n"
     "was ready is cut; 0 = none (default 65536)"},
    {"--drain-ms", "N", SERVER_FLAG_NUMBER, FIELD(drain_ms), 0, 600000,
     "on SIGTERM, answer /readyz 503 but keep\n"
     "serving for N ms, then stop; a second\n"
     "SIGTERM or SIGINT stops at once (default\n"
     "3000: two 1-s health checks and a margin)"},
    {"--admin-token-file", "FILE", SERVER_FLAG_TEXT, FIELD(admin_token_file), 0,
     0,
     "bearer token (one line) for POST /admin/reload\n"
     "and PUT /volumes/NAME; without it they are 404"},
    {"--max-upload-bytes", "N", SERVER_FLAG_NUMBER, FIELD(max_upload_bytes), 1,
     1LL << 50,
     "largest PUT /volumes/NAME body; more get 413\n"
     "(default 1073741824)"},
    {"--mpi", NULL, SERVER_FLAG_SWITCH, FIELD(mpi), 0, 0,
     "run under mpirun: every rank holds a slab of\n"
     "each volume, rank 0 serves (cuboidd-mpi;\n"
     "docs/SCALING.md)"},
    {"--mpi-halo", "N", SERVER_FLAG_NUMBER, FIELD(mpi_halo), 2, 64,
     "slices held either side of a rank's slab; a\n"
     "frame that needs more gets 422 (default 7:\n"
     "linear, gradients, iso at step <= 4)"},
    {"--mpi-timeout-ms", "N", SERVER_FLAG_NUMBER, FIELD(mpi_timeout_ms), 1,
     86400000,
     "bound on each frame's wait for the other\n"
     "ranks; past it frames get 503 and the job\n"
     "ends (default --deadline-ms + 5000)"},
    {"--quiet", NULL, SERVER_FLAG_SWITCH, FIELD(quiet), 0, 0,
     "no access log on stderr"},
    {"--help", NULL, SERVER_FLAG_HELP, 0, 0, 0, 0, "this text"},
};

enum { FLAG_COUNT = sizeof server_flags / sizeof server_flags[0] };

int server_flag_count(void)
{
	return FLAG_COUNT;
}

const server_flag *server_flag_at(int i)
{
	return i >= 0 && i < FLAG_COUNT ? &server_flags[i] : NULL;
}

void server_options_default(server_options *o)
{
	memset(o, 0, sizeof *o);
	o->listen = "127.0.0.1";
	o->port = 8080;
	o->volumes = "volumes";
	o->web = "web";
	long n = sysconf(_SC_NPROCESSORS_ONLN);
	o->threads = n > 0 ? (int)(n > 256 ? 256 : n) : 1;
	o->workers = 0;
	o->queue = 64;
	o->max_pixels = 4096L * 4096L;
	o->http_threads = 2;
	o->timeout_s = 15;
	o->max_conns = 1024;
	/* A quarter of the total, so that one client cannot hold every
	 * connection (issue 16); a proxy in front, whose address every
	 * request has, needs it raised (deploy/cuboidd.service). */
	o->max_per_ip = 256;
	o->max_uri = 4096;
	o->max_header = 8192;
	o->deadline_ms = 10000;
	o->max_volume_bytes = 0;
	o->min_send_rate = 65536;
	/* deploy/haproxy*.cfg check /readyz every 1 s and take a server
	 * out after 2 failures: up to 2 s plus a check's own time. */
	o->drain_ms = 3000;
	o->max_upload_bytes = 1LL << 30;
	/* cb_slab_halo: 2 for trilinear samples and gradients, iso 3 +
	 * ceil(sample_distance): 7 covers iso at sample_distance <= 4 */
	o->mpi_halo = 7;
}

/* Column of the help text: a flag and its argument that leave no space
 * before it get their help on the next line. */
enum { HELP_COLUMN = 23 };

void server_options_usage(FILE *out)
{
	fputs("usage: cuboidd [options]\n", out);
	for (int i = 0; i < FLAG_COUNT; i++) {
		const server_flag *f = &server_flags[i];
		char head[64];
		int n = snprintf(head, sizeof head, "  %s%s%s", f->name,
				 f->arg ? " " : "", f->arg ? f->arg : "");
		if (n >= HELP_COLUMN)
			fprintf(out, "%s\n%*s", head, HELP_COLUMN, "");
		else
			fprintf(out, "%-*s", HELP_COLUMN, head);
		for (const char *line = f->help; *line;) {
			const char *nl = strchr(line, '\n');
			int len = nl ? (int)(nl - line) : (int)strlen(line);
			fprintf(out, "%.*s\n", len, line);
			if (!nl)
				break;
			line = nl + 1;
			fprintf(out, "%*s", HELP_COLUMN, "");
		}
	}
}

/* The row named a (and -h for --help), or NULL. */
static const server_flag *find_flag(const char *a)
{
	if (strcmp(a, "-h") == 0)
		a = "--help";
	for (int i = 0; i < FLAG_COUNT; i++)
		if (strcmp(server_flags[i].name, a) == 0)
			return &server_flags[i];
	return NULL;
}

/* Parses a whole decimal number in lo..hi. */
static int num(const char *flag, const char *v, long long lo, long long hi,
	       long long *out, char *err, size_t errlen)
{
	errno = 0;
	char *end;
	long long x = strtoll(v, &end, 10);
	if (!*v || *end || errno || x < lo || x > hi) {
		snprintf(err, errlen, "%s: '%s' is not a number in %lld..%lld",
			 flag, v, lo, hi);
		return -1;
	}
	*out = x;
	return 0;
}

/* Stores x into f's field of o, whatever its integer width. */
static void store_number(server_options *o, const server_flag *f, long long x)
{
	char *field = (char *)o + f->offset;
	if (f->size == sizeof(int)) {
		int v = (int)x;
		memcpy(field, &v, sizeof v);
	} else if (f->size == sizeof(long)) {
		long v = (long)x;
		memcpy(field, &v, sizeof v);
	} else {
		memcpy(field, &x, sizeof x);
	}
}

long long server_flag_number(const server_options *o, const server_flag *f)
{
	const char *field = (const char *)o + f->offset;
	if (f->size == sizeof(int)) {
		int v;
		memcpy(&v, field, sizeof v);
		return v;
	}
	if (f->size == sizeof(long)) {
		long v;
		memcpy(&v, field, sizeof v);
		return v;
	}
	long long v;
	memcpy(&v, field, sizeof v);
	return v;
}

int server_options_parse(server_options *o, int argc, char **argv, FILE *out,
			 char *err, size_t errlen)
{
	for (int i = 1; i < argc; i++) {
		const char *a = argv[i];
		const server_flag *f = find_flag(a);
		if (!f) {
			snprintf(err, errlen,
				 "unknown option '%s' (see --help)", a);
			return 2;
		}
		if (f->kind == SERVER_FLAG_HELP) {
			server_options_usage(out);
			return 1;
		}
		if (f->kind == SERVER_FLAG_SWITCH) {
			store_number(o, f, 1);
			continue;
		}
		const char *v = i + 1 < argc ? argv[++i] : NULL;
		if (!v || (f->kind == SERVER_FLAG_TEXT && !*v)) {
			snprintf(err, errlen, "%s needs a value", a);
			return 2;
		}
		if (f->kind == SERVER_FLAG_TEXT) {
			memcpy((char *)o + f->offset, &v, sizeof v);
			continue;
		}
		long long x;
		if (num(a, v, f->lo, f->hi, &x, err, errlen))
			return 2;
		store_number(o, f, x);
	}
	return 0;
}
