/*
 * server.c - start-up and the ordered shutdown of cuboidd (its flags:
 * options.c).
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
