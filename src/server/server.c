/*
 * server.c - options, start-up and the ordered shutdown of cuboidd.
 *
 * Threads. libmicrohttpd's polling threads (--http-threads) parse
 * requests and answer everything but frames. Frames go to the render
 * workers of jobs.c (--workers, one frame each at a time), which split
 * each frame into screen tiles run on the shared cb_pool: --threads - 1
 * pool threads plus the worker itself, so one frame alone uses every
 * core, and many frames keep the cores busy while others encode.
 */
#include "server/server_internal.h"

#include <errno.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

static const char USAGE[] =
    "usage: cuboidd [options]\n"
    "  --listen ADDR        numeric IPv4/IPv6 address (default "
    "127.0.0.1;\n"
    "                       0.0.0.0 serves every network: a choice)\n"
    "  --port P             TCP port, 0 = ephemeral (default 8080)\n"
    "  --volumes DIR        volume directory (default volumes)\n"
    "  --web DIR            viewer files (default web)\n"
    "  --threads N          render threads (default: online cores)\n"
    "  --workers N          frames rendered at once (default: threads)\n"
    "  --queue N            frames that may wait; more get 503 "
    "(default 64)\n"
    "  --max-pixels N       largest w*h per frame; more get 413\n"
    "                       (default 16777216)\n"
    "  --http-threads N     HTTP polling threads (default 2)\n"
    "  --timeout S          idle connection timeout, seconds (default "
    "15)\n"
    "  --max-conns N        connection limit (default 1024)\n"
    "  --max-conns-per-ip N per client address (default 256: a\n"
    "                       quarter; behind a proxy, raise it)\n"
    "  --max-uri N          longest request target; longer get 414\n"
    "                       (default 4096)\n"
    "  --max-header-bytes N request header bytes; more get 431\n"
    "                       (default 8192)\n"
    "  --deadline-ms N      a frame not answered N ms after its request\n"
    "                       is stopped: 503 (still queued) or 504\n"
    "                       (rendering); 0 = none (default 10000)\n"
    "  --max-volume-bytes N memory for all volumes together; a volume\n"
    "                       that does not fit is refused (default 3/4\n"
    "                       of physical memory)\n"
    "  --max-response-bytes N\n"
    "                       memory for frames in flight, from admission\n"
    "                       to their reply's last byte; a frame that\n"
    "                       does not fit gets 503 (default 1/16 of\n"
    "                       physical memory, at least two of the\n"
    "                       largest frames)\n"
    "  --max-response-bytes-per-ip N\n"
    "                       one client's share of it (default 3/4)\n"
    "  --max-frames-per-ip N\n"
    "                       one client's frames waiting or rendering;\n"
    "                       more get 503 (default 3/4 of queue +\n"
    "                       workers)\n"
    "  --min-send-rate N    bytes/s a reply must be read at: one not\n"
    "                       sent --timeout + size / N seconds after it\n"
    "                       was ready is cut; 0 = none (default 65536)\n"
    "  --drain-ms N         on SIGTERM, answer /readyz 503 but keep\n"
    "                       serving for N ms, then stop; a second\n"
    "                       SIGTERM or SIGINT stops at once (default\n"
    "                       3000: two 1-s health checks and a margin)\n"
    "  --admin-token-file FILE\n"
    "                       bearer token (one line) for POST /admin/reload\n"
    "                       and PUT /volumes/NAME; without it they are 404\n"
    "  --max-upload-bytes N largest PUT /volumes/NAME body; more get 413\n"
    "                       (default 1073741824)\n"
    "  --mpi                run under mpirun: every rank holds a slab of\n"
    "                       each volume, rank 0 serves (cuboidd-mpi;\n"
    "                       docs/SCALING.md)\n"
    "  --mpi-halo N         slices held either side of a rank's slab; a\n"
    "                       frame that needs more gets 422 (default 7:\n"
    "                       linear, gradients, iso at step <= 4)\n"
    "  --mpi-timeout-ms N   bound on each frame's wait for the other\n"
    "                       ranks; past it frames get 503 and the job\n"
    "                       ends (default --deadline-ms + 5000)\n"
    "  --quiet              no access log on stderr\n"
    "  --help               this text\n";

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

/* Parses a whole decimal number in lo..hi. */
static int num(const char *flag, const char *v, long long lo, long long hi,
	       long long *out, char *err, size_t errlen)
{
	if (!v) {
		snprintf(err, errlen, "%s needs a value", flag);
		return -1;
	}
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

int server_options_parse(server_options *o, int argc, char **argv, FILE *out,
			 char *err, size_t errlen)
{
	for (int i = 1; i < argc; i++) {
		const char *a = argv[i];
		const char *v = i + 1 < argc ? argv[i + 1] : NULL;
		long long x = 0;
		int rc = 0;
		if (strcmp(a, "--help") == 0 || strcmp(a, "-h") == 0) {
			fputs(USAGE, out);
			return 1;
		} else if (strcmp(a, "--quiet") == 0) {
			o->quiet = 1;
			continue;
		} else if (strcmp(a, "--mpi") == 0) {
			o->mpi = 1;
			continue;
		} else if (strcmp(a, "--mpi-halo") == 0) {
			rc = num(a, v, 2, 64, &x, err, errlen);
			o->mpi_halo = (int)x;
		} else if (strcmp(a, "--mpi-timeout-ms") == 0) {
			rc = num(a, v, 1, 86400000, &x, err, errlen);
			o->mpi_timeout_ms = (int)x;
		} else if (strcmp(a, "--listen") == 0 ||
			   strcmp(a, "--volumes") == 0 ||
			   strcmp(a, "--web") == 0 ||
			   strcmp(a, "--admin-token-file") == 0) {
			if (!v || !*v) {
				snprintf(err, errlen, "%s needs a value", a);
				return 2;
			}
			if (a[2] == 'a')
				o->admin_token_file = v;
			else if (a[2] == 'l')
				o->listen = v;
			else if (a[2] == 'v')
				o->volumes = v;
			else
				o->web = v;
		} else if (strcmp(a, "--port") == 0) {
			rc = num(a, v, 0, 65535, &x, err, errlen);
			o->port = (int)x;
		} else if (strcmp(a, "--threads") == 0) {
			rc = num(a, v, 1, 256, &x, err, errlen);
			o->threads = (int)x;
		} else if (strcmp(a, "--workers") == 0) {
			rc = num(a, v, 1, 256, &x, err, errlen);
			o->workers = (int)x;
		} else if (strcmp(a, "--queue") == 0) {
			rc = num(a, v, 0, 100000, &x, err, errlen);
			o->queue = (int)x;
		} else if (strcmp(a, "--max-pixels") == 0) {
			rc = num(a, v, 1, CB_MAX_PIXELS, &x, err, errlen);
			o->max_pixels = (long)x;
		} else if (strcmp(a, "--http-threads") == 0) {
			rc = num(a, v, 1, 64, &x, err, errlen);
			o->http_threads = (int)x;
		} else if (strcmp(a, "--timeout") == 0) {
			rc = num(a, v, 1, 86400, &x, err, errlen);
			o->timeout_s = (int)x;
		} else if (strcmp(a, "--max-conns") == 0) {
			rc = num(a, v, 1, 1000000, &x, err, errlen);
			o->max_conns = (int)x;
		} else if (strcmp(a, "--max-conns-per-ip") == 0) {
			rc = num(a, v, 1, 1000000, &x, err, errlen);
			o->max_per_ip = (int)x;
		} else if (strcmp(a, "--max-uri") == 0) {
			rc = num(a, v, 64, 1 << 20, &x, err, errlen);
			o->max_uri = (long)x;
		} else if (strcmp(a, "--max-header-bytes") == 0) {
			rc = num(a, v, 256, 1 << 20, &x, err, errlen);
			o->max_header = (long)x;
		} else if (strcmp(a, "--deadline-ms") == 0) {
			rc = num(a, v, 0, 86400000, &x, err, errlen);
			o->deadline_ms = (int)x;
		} else if (strcmp(a, "--max-response-bytes") == 0) {
			rc = num(a, v, 1, (long long)1 << 50, &x, err, errlen);
			o->max_response_bytes = x;
		} else if (strcmp(a, "--max-response-bytes-per-ip") == 0) {
			rc = num(a, v, 1, (long long)1 << 50, &x, err, errlen);
			o->max_response_bytes_per_ip = x;
		} else if (strcmp(a, "--max-frames-per-ip") == 0) {
			rc = num(a, v, 1, 1000000, &x, err, errlen);
			o->max_frames_per_ip = (int)x;
		} else if (strcmp(a, "--min-send-rate") == 0) {
			rc = num(a, v, 0, (long long)1 << 40, &x, err, errlen);
			o->min_send_rate = (long)x;
		} else if (strcmp(a, "--drain-ms") == 0) {
			rc = num(a, v, 0, 600000, &x, err, errlen);
			o->drain_ms = (int)x;
		} else if (strcmp(a, "--max-upload-bytes") == 0) {
			rc = num(a, v, 1, (long long)1 << 50, &x, err, errlen);
			o->max_upload_bytes = x;
		} else if (strcmp(a, "--max-volume-bytes") == 0) {
			rc = num(a, v, 0, (long long)1 << 50, &x, err, errlen);
			o->max_volume_bytes = x;
		} else {
			snprintf(err, errlen,
				 "unknown option '%s' (see --help)", a);
			return 2;
		}
		if (rc)
			return 2;
		i++; /* the value */
	}
	return 0;
}

/*
 * Fills the frame budget's defaults into o (see server.h) and refuses
 * limits that could never admit the largest frame --max-pixels allows.
 * 0, or -1 with err set.
 */
static int frame_budget(server_options *o, char *err, size_t errlen)
{
	/* the largest frame: max_pixels, at its most elongated shape
	 * (height adds a filter byte per PNG row) */
	long long h = o->max_pixels < 16384 ? o->max_pixels : 16384;
	long long one = frames_bytes((o->max_pixels + h - 1) / h, h);
	if (!o->max_response_bytes) {
		long pages = sysconf(_SC_PHYS_PAGES);
		long psize = sysconf(_SC_PAGESIZE);
		long long ram = pages > 0 && psize > 0
				    ? (long long)pages * psize
				    : (long long)4 << 30;
		o->max_response_bytes = ram / 16 > 2 * one ? ram / 16 : 2 * one;
	}
	/* A client's share: three quarters, so that one client alone
	 * (a load test, a proxy in front) can use most of the server, and
	 * a quarter is always left to the others. */
	if (!o->max_response_bytes_per_ip) {
		long long q = o->max_response_bytes / 4 * 3;
		o->max_response_bytes_per_ip = q > one ? q : one;
	}
	if (!o->max_frames_per_ip) {
		int q = (o->queue + o->workers) * 3 / 4;
		o->max_frames_per_ip = q > 1 ? q : 1;
	}
	const char *flag = o->max_response_bytes < one ? "--max-response-bytes"
			   : o->max_response_bytes_per_ip < one
			       ? "--max-response-bytes-per-ip"
			       : NULL;
	if (flag) {
		snprintf(err, errlen,
			 "%s is less than the %lld bytes one frame of "
			 "--max-pixels %ld may hold; raise it or lower "
			 "--max-pixels",
			 flag, one, o->max_pixels);
		return -1;
	}
	return 0;
}

server *server_start(const server_options *o, FILE *log, char *err,
		     size_t errlen)
{
	server *s = calloc(1, sizeof *s);
	if (!s) {
		snprintf(err, errlen, "out of memory");
		return NULL;
	}
	s->opt = *o;
	if (s->opt.workers <= 0)
		s->opt.workers = s->opt.threads;
	atomic_init(&s->draining, 0);
	atomic_init(&s->stopping, 0);
	struct stat st;
	s->build_id = CATALOG_HASH_SEED;
	if (stat("/proc/self/exe", &st) == 0) {
		uint64_t f[3] = {(uint64_t)st.st_size,
				 (uint64_t)st.st_mtim.tv_sec,
				 (uint64_t)st.st_mtim.tv_nsec};
		s->build_id = catalog_hash(s->build_id, f, sizeof f);
	}
	/* A missing web directory is not fatal (the API still works),
	 * but the viewer is then 404: say so. */
	if (!realpath(o->web, s->web_real)) {
		s->web_real[0] = '\0';
		if (log)
			fprintf(log,
				"cuboidd: --web %s: not found; the viewer is "
				"not served\n",
				o->web);
	}
	/* The worker that submits a frame works on it too (cb_pool_run),
	 * so threads - 1 pool threads make `threads` per frame. Made
	 * before the volumes, whose load passes run on it too. */
	s->pool = cb_pool_create(s->opt.threads - 1);
	s->load_pf = (cb_parallel_for){cb_pool_parallel_for, s->pool};
	if (o->admin_token_file &&
	    admin_token_load(o->admin_token_file, s->admin_token,
			     sizeof s->admin_token, &s->admin_token_len, err,
			     errlen) != 0)
		goto fail;
	cb_load_options lo;
	cb_load_options_default(&lo);
	lo.max_bytes = (size_t)o->max_volume_bytes;
	/* in the server, not on this stack: reloads load on the catalog's
	 * thread long after server_start returned */
	lo.parallel = s->pool ? &s->load_pf : NULL;
	const server_backend *be = o->backend;
	if (catalog_load_with(&s->cat, o->volumes, &lo,
			      be && be->load ? be->load : NULL,
			      be ? be->self : NULL, log, err, errlen) != 0)
		goto fail;
	if (be && be->loaded)
		be->loaded(be->self);
	/* the traversals' names for /stats, from the library's one list
	 * (stats copies them) */
	const char *algo_names[3];
	for (int i = 0; i < 3; i++)
		algo_names[i] = cb_algo_name((cb_algo)i);
	s->stats = stats_create(3, algo_names);
	s->jobs = jobs_create(s->opt.workers, s->opt.queue);
	if (frame_budget(&s->opt, err, errlen) != 0)
		goto fail;
	admit_limits lim = {s->opt.max_response_bytes,
			    s->opt.max_response_bytes_per_ip,
			    s->opt.max_frames_per_ip};
	s->admit = admit_create(&lim);
	if (!s->stats || !s->pool || !s->jobs || !s->admit) {
		snprintf(err, errlen, "cannot start %d render threads",
			 s->opt.threads);
		goto fail;
	}
	http_config hc = {
	    .listen = o->listen,
	    .port = o->port,
	    .threads = (unsigned)o->http_threads,
	    .connection_timeout = (unsigned)o->timeout_s,
	    .max_connections = (unsigned)o->max_conns,
	    .max_per_ip = (unsigned)o->max_per_ip,
	    .max_uri = (size_t)o->max_uri,
	    .max_header = (size_t)o->max_header,
	    .min_send_rate = (size_t)o->min_send_rate,
	    .handler = server_handle,
	    .done = server_request_done,
	    .ctx = s,
	};
	s->http = http_start(&hc, err, errlen);
	if (!s->http)
		goto fail;
	/* Rescans and uploads load on their own thread from here on (none
	 * when the backend fixes the volume set). */
	if (!(be && be->fixed_volumes) && catalog_start(s->cat) != 0 && log)
		fprintf(log, "cuboidd: no loader thread; a reload loads on "
			     "the thread that asks for it\n");
	return s;
fail:
	jobs_free(s->jobs);
	admit_free(s->admit);
	catalog_free(s->cat); /* its loader thread may use the pool */
	cb_pool_destroy(s->pool);
	stats_free(s->stats);
	free(s);
	return NULL;
}

int server_port(const server *s)
{
	return http_port(s->http);
}

void server_drain(server *s)
{
	if (s)
		atomic_store(&s->draining, 1);
}

int server_reload(server *s)
{
	if (s->opt.backend && s->opt.backend->fixed_volumes)
		return -1;
	catalog_rescan(s->cat);
	return 0;
}

int server_broken(server *s, char *why, size_t len)
{
	const server_backend *be = s->opt.backend;
	return be && be->broken && be->broken(be->self, why, len);
}

void server_shutdown(server *s)
{
	if (!s)
		return;
	/* Order matters: a suspended connection must be resumed while the
	 * daemon still runs, and a worker must not call back into a
	 * stopped daemon. So: stop accepting, refuse new frames, answer the
	 * waiting ones and let the running ones finish (each resumes its
	 * connection), wait for MHD to pick every resumed one up, and only
	 * then stop the daemon and free what the workers used. */
	atomic_store(&s->draining, 1);
	atomic_store(&s->stopping, 1);
	http_quiesce(s->http);
	/* the loader answers the uploads it holds before the daemon goes */
	catalog_stop(s->cat);
	jobs_stop(s->jobs);
	if (!http_wait_idle(s->http, 5000))
		fprintf(stderr, "cuboidd: replies still unsent after 5 s; "
				"stopping anyway\n");
	http_stop(s->http);
	jobs_free(s->jobs);
	admit_free(s->admit);
	cb_pool_destroy(s->pool);
	stats_free(s->stats);
	catalog_free(s->cat);
	free(s);
}
