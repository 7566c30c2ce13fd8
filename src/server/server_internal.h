/*
 * server_internal.h - what server.c, handlers.c and frames.c share: the
 * server struct and their entry points. Not for outside src/server. (The
 * reply builders of handlers.c and frames.c are in reply.h, below both.)
 */
#ifndef CUBOIDD_SERVER_INTERNAL_H
#define CUBOIDD_SERVER_INTERNAL_H

#include "cuboid.h"
#include "cuboid_pool.h"
#include "server/admit.h"
#include "server/catalog.h"
#include "server/http.h"
#include "server/jobs.h"
#include "server/query.h"
#include "server/server.h"
#include "server/stats.h"

#include <limits.h>
#include <stdatomic.h>
#include <stdint.h>

struct server {
	server_options opt;
	char web_real[PATH_MAX]; /* "" when the web directory is missing */
	catalog *cat;
	cb_pool *pool;
	cb_parallel_for load_pf; /* the pool, for the volume loads */
	jobs *jobs;
	admit *admit; /* the frame budget */
	stats *stats;
	http_server *http;
	/* draining: /readyz is 503 (server_drain; shutdown too). stopping:
	 * new frames are refused with 503 (shutdown only). Two flags, as a
	 * drain must keep serving while it is taken out of rotation. */
	atomic_int draining;
	atomic_int stopping;
	/* --admin-token-file's token (admin.c); length 0: no admin routes */
	char admin_token[1025];
	size_t admin_token_len;
	/* Identity of the running binary (size and mtime of the executable):
	 * part of every frame's ETag, so frames cached from an older
	 * renderer are not revalidated by a newer one. */
	uint64_t build_id;
};

/* The access handler (handlers.c). */
int server_handle(void *ctx, const http_request *req, http_reply *rep);

/* Per-request completion: access log line and counters (handlers.c). */
void server_request_done(void *ctx, const http_done_info *info);

/*
 * Queues the frame of rq on vol (frames.c). Returns HTTP_REPLY_LATER
 * after deferring req, or HTTP_REPLY_NOW with rep set to 503 when the
 * queue is full or the server is stopping.
 */
/* The bytes a width x height frame may hold at its peak (pixels and
 * encoder output): what it takes from the frame budget (frames.c). */
long long frames_bytes(long long width, long long height);

/* Takes over the reference e (catalog_acquire): dropped when the frame is
 * done, or at once when it is refused. */
int frames_submit(server *s, catalog_entry *e, const render_query *rq,
		  const char *etag, const http_request *req, http_reply *rep);

/*
 * The admin routes (admin.c): POST /admin/reload and PUT /volumes/NAME,
 * 404 without a token, 401 (WWW-Authenticate: Bearer) without the right
 * one. Returns -1 when req is not one of them (rep untouched), else what
 * a handler returns.
 */
int admin_handle(server *s, const http_request *req, http_reply *rep);

/* 1 when given (given_len bytes) is token, in a time that depends only on
 * token_len. */
int admin_token_equal(const char *given, size_t given_len, const char *token,
		      size_t token_len);

/* Reads the token of file into out (cap bytes): one line of 16 to cap - 1
 * printable characters, trailing whitespace dropped. 0 with *len set, or
 * -1 with err set. */
int admin_token_load(const char *file, char *out, size_t cap, size_t *len,
		     char *err, size_t errlen);

#endif /* CUBOIDD_SERVER_INTERNAL_H */
