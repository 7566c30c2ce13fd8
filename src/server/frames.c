/*
 * frames.c - one /render request as a job: queued on the render workers,
 * rendered with the tiles spread over the shared cb_pool, encoded, and
 * handed back to the HTTP layer, which resumes the connection.
 *
 * Cancellation. A frame whose client has closed its connection is not
 * worth finishing: the worker checks before it starts, and the
 * parallel-for wrapper (stoppable.h) checks every few tiles and skips the
 * rest (the tiles are independent, and the half-drawn image is thrown
 * away).
 *
 * Deadline. The same wrapper stops a frame that is still unanswered
 * --deadline-ms after its request arrived, so an expensive frame (4096^2,
 * linear, step 0.05) cannot hold a worker for minutes while the queue
 * behind it turns into 503s. Still queued at the deadline: 503 with
 * Retry-After (the server is busy; later may work). Rendering at the
 * deadline: 504 without Retry-After (this frame is too expensive for the
 * deadline; asking again will not help, a smaller one will). The check is
 * one vDSO clock read per screen tile, so a frame overruns by at most
 * one tile's time per thread.
 *
 * Memory. A frame is admitted only when the frame budget (admit.h) has
 * room for frames_bytes() of it, server-wide and within its client's
 * share, and its client holds fewer than its share of frames not yet
 * rendered; otherwise 503 with Retry-After at once. When the render is
 * over the ticket keeps only the encoded reply's bytes, and the HTTP
 * layer gives those back once the reply is sent or dropped (on_release).
 */
#include "server/reply.h"
#include "server/server_internal.h"
#include "server/stoppable.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>

typedef struct frame_job {
	jobs_item item; /* first: the queue hands us &item */
	server *srv;
	catalog_entry *entry; /* a reference: the version it started with */
	render_query rq;
	char etag[40];
	http_pending *pending;
	admit_ticket *ticket; /* its hold on the frame budget */
	double t_request;     /* when the handler saw the request */
	double deadline;      /* jobs_now_ms() limit; 0 = none */
	atomic_int cancel;    /* CANCEL_* */
} frame_job;

enum { CANCEL_NONE, CANCEL_CLIENT, CANCEL_DEADLINE };

/* stoppable's test of a frame: stop at its deadline, or once its client
 * is gone, saying which in f->cancel. */
static int frame_stop(void *self, int index)
{
	frame_job *f = self;
	if (f->deadline > 0 && jobs_now_ms() > f->deadline) {
		atomic_store_explicit(&f->cancel, CANCEL_DEADLINE,
				      memory_order_relaxed);
		return 1;
	}
	/* One poll() per 8 tiles: ~10 syscalls for a 512 x 512 frame. */
	if ((index & 7) == 7 && http_client_gone(f->pending)) {
		atomic_store_explicit(&f->cancel, CANCEL_CLIENT,
				      memory_order_relaxed);
		return 1;
	}
	return 0;
}

/* http_reply.on_release of a frame: its bytes go back to the budget. */
static void release_ticket(void *ticket)
{
	admit_release(ticket);
}

/* The left_ms a backend is given when the frame's deadline has passed
 * already (it may, between frame_run's check and here). Not 0 or less:
 * server_backend.render reads those as no deadline, and the backend's
 * other processes would render the frame without one. A microsecond is
 * a deadline the backend has passed by the time it looks, so it stops
 * the frame at once (the MPI backend finds it passed before it sends
 * the frame to its ranks: 503). */
static const double LEFT_PASSED_MS = 1e-3;

/* The frame of p on e into rgb: by the server's backend, or cb_render
 * here. 0, or the reply's HTTP status with err set (server_backend). */
static int render(server *s, const frame_job *f, const cb_render_params *p,
		  const cb_parallel_for *pf, uint8_t *rgb, cb_render_stats *rs,
		  cb_error *err)
{
	const catalog_entry *e = f->entry;
	const server_backend *be = s->opt.backend;
	if (be && be->render) {
		double left = 0; /* none */
		if (f->deadline > 0) {
			left = f->deadline - jobs_now_ms();
			if (left <= 0)
				left = LEFT_PASSED_MS;
		}
		return be->render(be->self, e->name, e->vol, p, pf, left, rgb,
				  rs, err);
	}
	int rc = cb_render(e->vol, p, pf, rgb, rs, err);
	if (rc == CB_OK)
		return 0;
	if (rc == CB_E_INVALID)
		return 400;
	char why[sizeof err->message];
	snprintf(why, sizeof why, "%s", err->message);
	snprintf(err->message, sizeof err->message, "render failed: %.200s",
		 why);
	return 503;
}

static void frame_run(jobs_item *item, int cancelled)
{
	frame_job *f = (frame_job *)item;
	server *s = f->srv;
	http_reply rep;
	http_reply_init(&rep);
	double t0 = jobs_now_ms();
	double lat[STATS_NLAT] = {0};
	lat[STATS_QUEUE] = t0 - item->enqueued_ms;
	const render_query *rq = &f->rq;
	const cb_camera *cam = &rq->params.camera;
	uint8_t *rgb = NULL;

	if (cancelled) {
		server_reply_error(&rep, 503, "server is shutting down");
		http_reply_header(&rep, "Retry-After", "1");
		goto done;
	}
	if (http_client_gone(f->pending)) {
		stats_cancelled(s->stats);
		server_reply_error(&rep, 499, "client closed the connection");
		rep.drop = 1;
		goto done;
	}
	if (f->deadline > 0 && t0 > f->deadline) {
		stats_deadline(s->stats);
		server_reply_error(
		    &rep, 503,
		    "frame waited %.0f ms for a worker, past the "
		    "%d ms deadline; retry later",
		    t0 - f->t_request, s->opt.deadline_ms);
		http_reply_header(&rep, "Retry-After", "1");
		goto done;
	}
	size_t npix = (size_t)cam->width * (size_t)cam->height;
	rgb = malloc(npix * 3);
	if (!rgb) {
		server_reply_error(&rep, 503, "out of memory for a %dx%d frame",
				   cam->width, cam->height);
		http_reply_header(&rep, "Retry-After", "1");
		goto done;
	}
	cb_render_params p;
	render_query_params(rq, &p);
	/* the server's pool, with cancellation */
	stoppable tiles;
	stoppable_init(&tiles, (cb_parallel_for){cb_pool_parallel_for, s->pool},
		       frame_stop, f);
	cb_parallel_for pf = stoppable_pf(&tiles);
	cb_render_stats rs;
	cb_error err = {0};
	int rc = render(s, f, &p, &pf, rgb, &rs, &err);
	double t1 = jobs_now_ms();
	if (rc != 0) {
		server_reply_error(&rep, rc, "%s", err.message);
		if (rc == 503)
			http_reply_header(&rep, "Retry-After", "1");
		if (rc == 504)
			stats_deadline(s->stats);
		goto done;
	}
	int why = atomic_load(&f->cancel);
	if (why == CANCEL_DEADLINE) {
		stats_deadline(s->stats);
		server_reply_error(&rep, 504,
				   "render stopped at the %d ms deadline "
				   "(%.0f ms rendering); ask for a smaller or "
				   "cheaper frame",
				   s->opt.deadline_ms, t1 - t0);
		goto done;
	}
	if (why == CANCEL_CLIENT) {
		stats_cancelled(s->stats);
		server_reply_error(&rep, 499, "client closed the connection");
		rep.drop = 1;
		goto done;
	}
	uint8_t *img = NULL;
	size_t img_len = 0;
	if (rq->format == QUERY_JPEG)
		rc = cb_jpeg_encode(rgb, cam->width, cam->height, rq->quality,
				    NULL, &img, &img_len, &err);
	else
		rc = cb_png_encode(rgb, cam->width, cam->height, NULL, &img,
				   &img_len, &err);
	double t2 = jobs_now_ms();
	if (rc != CB_OK) {
		cb_free(NULL, img);
		if (rc == CB_E_NOMEM) {
			/* The same condition as a render without memory: the
			 * server is short now, a retry may succeed. */
			server_reply_error(&rep, 503, "encode failed: %s",
					   err.message);
			http_reply_header(&rep, "Retry-After", "1");
		} else {
			server_reply_error(&rep, 500, "encode failed: %s",
					   err.message);
		}
		goto done;
	}
	lat[STATS_RENDER] = t1 - t0;
	lat[STATS_ENCODE] = t2 - t1;
	lat[STATS_TOTAL] = t2 - f->t_request;
	/* The pixels are done with; the ticket keeps the reply's bytes
	 * until the HTTP layer has sent or dropped it. */
	free(rgb);
	rgb = NULL;
	admit_rendered(f->ticket, (long long)img_len);
	/* cb_free(NULL, .) is free(): the system allocator made img. */
	http_reply_take(&rep, 200,
			rq->format == QUERY_JPEG ? "image/jpeg" : "image/png",
			img, img_len);
	rep.on_release = release_ticket;
	rep.release_cls = f->ticket;
	f->ticket = NULL;
	rep.render_ms = lat[STATS_RENDER];
	rep.encode_ms = lat[STATS_ENCODE];
	http_reply_header(&rep, "ETag", "%s", f->etag);
	http_reply_header(&rep, "Cache-Control", "public, max-age=3600");
	http_reply_header(&rep, "Server-Timing",
			  "queue;dur=%.3f, render;dur=%.3f, encode;dur=%.3f",
			  lat[STATS_QUEUE], lat[STATS_RENDER],
			  lat[STATS_ENCODE]);
	http_reply_header(&rep, "Access-Control-Expose-Headers",
			  "Server-Timing, ETag, X-Cuboid-Frame");
	http_reply_header(&rep, "X-Cuboid-Frame",
			  "volume=%s; algo=%s; rays=%lld; samples=%lld; "
			  "skipped=%lld; cuboids=%lld",
			  f->entry->name, cb_algo_name(rq->params.algo),
			  rs.rays, rs.samples, rs.samples_skipped, rs.cuboids);
	stats_frame(s->stats, (int)rq->params.algo, lat);
done:
	free(rgb);
	admit_release(f->ticket); /* not answered with a frame */
	http_finish(f->pending, &rep);
	/* A volume replaced while this frame rendered is freed here when
	 * this was its last frame. */
	catalog_release(f->entry);
	free(f);
}

long long frames_bytes(long long width, long long height)
{
	long long n = width * height;
	/* The RGB pixels, then the encoder's output, which grows by
	 * doubling and so may hold twice the image while it copies, plus
	 * the filter bytes and headers of a PNG that does not compress,
	 * plus zlib's or libjpeg's own state. */
	return 3 * n + 2 * (3 * n + height + 65536) + (1LL << 20);
}

/* The 503 for a frame the budget refused (why: an ADMIT_* code). */
static void refuse(server *s, int why, long long bytes, http_reply *rep)
{
	const admit_limits *lim = admit_get_limits(s->admit);
	if (why == ADMIT_BYTES)
		server_reply_error(rep, 503,
				   "frame memory budget spent (this frame "
				   "needs %lld of the %lld bytes of "
				   "--max-response-bytes); retry later",
				   bytes, lim->bytes);
	else if (why == ADMIT_CLIENT_BYTES)
		server_reply_error(rep, 503,
				   "this client's share of the frame memory "
				   "is spent (%lld bytes, "
				   "--max-response-bytes-per-ip); retry "
				   "later",
				   lim->client_bytes);
	else if (why == ADMIT_CLIENT_SLOTS)
		server_reply_error(rep, 503,
				   "this client has %d frames waiting or "
				   "rendering (--max-frames-per-ip); retry "
				   "later",
				   lim->client_slots);
	else
		server_reply_error(rep, 503, "out of memory");
	http_reply_header(rep, "Retry-After", "1");
}

int frames_submit(server *s, catalog_entry *e, const render_query *rq,
		  const char *etag, const http_request *req, http_reply *rep)
{
	if (atomic_load(&s->stopping)) {
		catalog_release(e);
		server_reply_error(rep, 503, "server is shutting down");
		http_reply_header(rep, "Retry-After", "1");
		return HTTP_REPLY_NOW;
	}
	/* a backend that can render no more (a lost MPI rank): at once,
	 * not after a turn in the queue */
	char broken[256];
	if (server_broken(s, broken, sizeof broken)) {
		catalog_release(e);
		server_reply_error(rep, 503, "%s", broken);
		return HTTP_REPLY_NOW;
	}
	frame_job *f = calloc(1, sizeof *f);
	if (!f) {
		catalog_release(e);
		server_reply_error(rep, 503, "out of memory");
		http_reply_header(rep, "Retry-After", "1");
		return HTTP_REPLY_NOW;
	}
	admit_key key;
	_Static_assert(sizeof key.bytes == sizeof req->client,
		       "a client key is the HTTP layer's address bytes");
	memcpy(key.bytes, req->client, sizeof key.bytes);
	const cb_camera *cam = &rq->params.camera;
	long long bytes = frames_bytes(cam->width, cam->height);
	int why = admit_take(s->admit, &key, bytes, &f->ticket);
	if (why != ADMIT_OK) {
		free(f);
		catalog_release(e);
		refuse(s, why, bytes, rep);
		return HTTP_REPLY_NOW;
	}
	/* Reserve before suspending: "full" must be answered at once, and
	 * a suspended connection must have a job that will resume it. */
	if (jobs_reserve(s->jobs) != 0) {
		admit_release(f->ticket);
		free(f);
		catalog_release(e);
		server_reply_error(rep, 503,
				   "render queue full (%d waiting); retry "
				   "later",
				   jobs_capacity(s->jobs));
		http_reply_header(rep, "Retry-After", "1");
		return HTTP_REPLY_NOW;
	}
	f->item.run = frame_run;
	/* The queue's order is fair between clients (jobs.h): the owner is
	 * the client key folded to 64 bits (a collision only merges two
	 * clients' turns). */
	f->item.owner =
	    catalog_hash(CATALOG_HASH_SEED, key.bytes, sizeof key.bytes);
	f->srv = s;
	f->entry = e;
	f->rq = *rq;
	snprintf(f->etag, sizeof f->etag, "%s", etag);
	f->t_request = jobs_now_ms();
	f->deadline = s->opt.deadline_ms > 0
			  ? f->t_request + (double)s->opt.deadline_ms
			  : 0;
	atomic_init(&f->cancel, CANCEL_NONE);
	f->pending = http_defer(req);
	jobs_commit(s->jobs, &f->item);
	return HTTP_REPLY_LATER;
}
