/*
 * http.c - libmicrohttpd glue: the only file that includes microhttpd.h.
 *
 * Mode. Internal thread pool with epoll (MHD_USE_INTERNAL_POLLING_THREAD |
 * MHD_USE_EPOLL, MHD_OPTION_THREAD_POOL_SIZE): each polling thread owns
 * its connections; nothing here blocks, rendering happens elsewhere.
 *
 * Per-request state (struct http_pending) is created by the URI log
 * callback, which MHD calls with the raw request target before anything
 * else, so we see the URI exactly as sent (still percent-encoded) and can
 * split path and query ourselves. MHD hands it back as *req_cls to every
 * access-handler call and to the completion callback, which frees it.
 *
 * Suspend/resume protocol (libmicrohttpd 0.9.75):
 *   1. first access-handler call (headers read): GET/HEAD only note it
 *      and return MHD_YES; answering this early would cost keep-alive;
 *   2. the call that ends the request (*upload_data_size == 0): the
 *      handler answers at once (we queue the response) or calls
 *      http_defer(), which calls MHD_suspend_connection() - from inside
 *      the handler, the only safe place - before the job is queued, and
 *      we return MHD_YES with nothing queued;
 *   3. a worker calls http_finish(): it stores the reply, marks the state
 *      FINISHED (release) and calls MHD_resume_connection(), which is
 *      thread-safe. It may do so before the handler of step 2 returned:
 *      0.9.75 suspends inside MHD_suspend_connection() and a resume only
 *      sets a flag that the polling thread acts on in its next round;
 *   4. MHD calls the access handler again; seeing FINISHED (acquire) we
 *      queue the stored reply.
 * The state only moves forward, so stray extra calls (body bytes of a
 * GET) are answered by consuming the data.
 */
#include "server/http.h"

#include <microhttpd.h>

#include <arpa/inet.h>
#include <assert.h>
#include <errno.h>
#include <netinet/in.h>
#include <poll.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <time.h>
#include <unistd.h>

enum {
	ST_FRESH,    /* headers seen, not yet handled */
	ST_READING,  /* waiting for the end of the request (body, if any) */
	ST_DEFERRED, /* suspended, a worker holds the request */
	ST_FINISHED, /* the worker's reply is stored, resume pending */
	ST_QUEUED    /* a response is queued */
};

struct http_pending {
	http_server *srv;
	struct MHD_Connection *conn;
	char *uri;   /* raw request target; path and query split below */
	char *path;  /* NUL-terminated copy of the path part */
	char *query; /* points into path's buffer, "" when none */
	size_t uri_len;
	char method[16];
	struct timespec t0;
	atomic_int state;
	int fd;		  /* client socket, for http_client_gone() */
	http_reply reply; /* the reply to send (moved in) */
	int status;	  /* status queued, 0 = none */
	size_t bytes;	  /* body bytes queued */
	double render_ms, encode_ms;
};

struct http_server {
	http_config cfg;
	struct MHD_Daemon *daemon;
	int port;
	int quiesced_fd; /* listen socket MHD_quiesce_daemon gave back */
	atomic_int suspended;
};

static double ms_since(const struct timespec *t0)
{
	struct timespec t;
	clock_gettime(CLOCK_MONOTONIC, &t);
	return (double)(t.tv_sec - t0->tv_sec) * 1e3 +
	       (double)(t.tv_nsec - t0->tv_nsec) / 1e6;
}

/* Allocates the state of one request from its raw target. */
static http_pending *pending_new(http_server *srv, const char *uri)
{
	http_pending *x = calloc(1, sizeof *x);
	if (!x)
		return NULL;
	size_t n = strlen(uri);
	x->uri = malloc(n + 1);
	x->path = malloc(n + 2);
	if (!x->uri || !x->path) {
		free(x->uri);
		free(x->path);
		free(x);
		return NULL;
	}
	memcpy(x->uri, uri, n + 1);
	x->uri_len = n;
	/* path and query share one buffer: "path\0query\0". */
	const char *q = memchr(uri, '?', n);
	size_t plen = q ? (size_t)(q - uri) : n;
	memcpy(x->path, uri, plen);
	x->path[plen] = '\0';
	x->query = x->path + plen + 1;
	if (q)
		memcpy(x->query, q + 1, n - plen); /* includes the NUL */
	else
		x->query[0] = '\0';
	x->srv = srv;
	x->fd = -1;
	x->render_ms = x->encode_ms = -1;
	atomic_init(&x->state, ST_FRESH);
	clock_gettime(CLOCK_MONOTONIC, &x->t0);
	http_reply_init(&x->reply);
	return x;
}

static void pending_free(http_pending *x)
{
	http_reply_clear(&x->reply);
	free(x->uri);
	free(x->path);
	free(x);
}

/* MHD_OPTION_URI_LOG_CALLBACK: the first thing MHD tells us about a
 * request; the return value becomes *req_cls. */
static void *on_uri(void *cls, const char *uri, struct MHD_Connection *conn)
{
	(void)conn;
	return pending_new(cls, uri);
}

/* Turns x->reply into an MHD response and queues it. */
static enum MHD_Result queue_reply(http_pending *x)
{
	http_reply *r = &x->reply;
	struct MHD_Response *resp;
	if (r->body && r->body_len && r->body_free) {
		resp = MHD_create_response_from_buffer_with_free_callback(
		    r->body_len, r->body, r->body_free);
		if (resp)
			r->body = NULL, r->body_free = NULL; /* MHD owns it */
	} else {
		resp = MHD_create_response_from_buffer(
		    r->body ? r->body_len : 0, r->body ? r->body : "",
		    MHD_RESPMEM_PERSISTENT);
	}
	if (!resp)
		return MHD_NO;
	if (r->content_type[0])
		MHD_add_response_header(resp, MHD_HTTP_HEADER_CONTENT_TYPE,
					r->content_type);
	for (int i = 0; i < r->nheaders; i++)
		MHD_add_response_header(resp, r->headers[i].name,
					r->headers[i].value);
	enum MHD_Result ret =
	    MHD_queue_response(x->conn, (unsigned)r->status, resp);
	MHD_destroy_response(resp);
	if (ret == MHD_YES) {
		x->status = r->status;
		x->bytes = r->body_len;
		x->render_ms = r->render_ms;
		x->encode_ms = r->encode_ms;
	}
	http_reply_clear(r);
	atomic_store_explicit(&x->state, ST_QUEUED, memory_order_relaxed);
	return ret;
}

static enum MHD_Result on_access(void *cls, struct MHD_Connection *conn,
				 const char *url, const char *method,
				 const char *version, const char *upload_data,
				 size_t *upload_data_size, void **req_cls)
{
	http_server *srv = cls;
	http_pending *x = *req_cls;
	(void)version;
	(void)upload_data;
	if (!x) {
		/* The URI callback ran out of memory: fall back to the
		 * decoded URL MHD gives us. */
		x = pending_new(srv, url);
		if (!x)
			return MHD_NO;
		*req_cls = x;
	}
	x->conn = conn;
	if (!x->method[0])
		snprintf(x->method, sizeof x->method, "%s", method);

	int st = atomic_load_explicit(&x->state, memory_order_acquire);
	if (st == ST_FINISHED) {
		/* Back from a suspension: the worker's reply is ready. */
		atomic_fetch_sub(&srv->suspended, 1);
		*upload_data_size = 0;
		return queue_reply(x);
	}
	if (st == ST_FRESH &&
	    (strcmp(method, "GET") == 0 || strcmp(method, "HEAD") == 0)) {
		/* Answer on the next call, once the whole request is read:
		 * a response queued earlier makes 0.9.75 close the
		 * connection (it cannot tell whether a body follows), and
		 * keep-alive matters for frame throughput. */
		atomic_store_explicit(&x->state, ST_READING,
				      memory_order_relaxed);
		return MHD_YES;
	}
	if (st == ST_READING && *upload_data_size) {
		*upload_data_size = 0; /* a GET body: ignored */
		return MHD_YES;
	}
	if (st != ST_FRESH && st != ST_READING) {
		/* Body bytes of a request we already answered, or a call
		 * while suspended that MHD should not make: consume. */
		*upload_data_size = 0;
		return MHD_YES;
	}
	/* Here: a complete GET/HEAD, or another method at once (it gets
	 * 405; answering before its body arrives closes the connection,
	 * which is what we want for a body we will not read). */
	if (x->uri_len > srv->cfg.max_uri) {
		http_reply_init(&x->reply);
		static const char msg[] = "{\"error\": \"request target too "
					  "long\"}";
		x->reply.status = 414;
		snprintf(x->reply.content_type, sizeof x->reply.content_type,
			 "application/json");
		x->reply.body = (void *)msg;
		x->reply.body_len = sizeof msg - 1;
		*upload_data_size = 0;
		return queue_reply(x);
	}

	http_request req = {
	    .method = x->method,
	    .raw_path = x->path,
	    .raw_query = x->query,
	    .uri_len = x->uri_len,
	    .if_none_match = MHD_lookup_connection_value(
		conn, MHD_HEADER_KIND, MHD_HTTP_HEADER_IF_NONE_MATCH),
	    .pending = x,
	};
	http_reply rep;
	http_reply_init(&rep);
	int how = srv->cfg.handler(srv->cfg.ctx, &req, &rep);
	*upload_data_size = 0;
	if (how == HTTP_REPLY_LATER) {
		/* http_defer() suspended us; rep must be untouched. The
		 * worker may already have finished: then MHD calls us again
		 * right away. */
		http_reply_clear(&rep);
		return MHD_YES;
	}
	x->reply = rep;
	return queue_reply(x);
}

static void on_completed(void *cls, struct MHD_Connection *conn, void **req_cls,
			 enum MHD_RequestTerminationCode toe)
{
	http_server *srv = cls;
	http_pending *x = *req_cls;
	(void)conn;
	if (!x)
		return;
	*req_cls = NULL;
	int st = atomic_load_explicit(&x->state, memory_order_acquire);
	if (srv->cfg.done) {
		http_done_info info = {
		    .method = x->method[0] ? x->method : "-",
		    .uri = x->uri,
		    .status = x->status,
		    .bytes = x->bytes,
		    .total_ms = ms_since(&x->t0),
		    .render_ms = x->render_ms,
		    .encode_ms = x->encode_ms,
		    .aborted = toe != MHD_REQUEST_TERMINATED_COMPLETED_OK,
		};
		srv->cfg.done(srv->cfg.ctx, &info);
	}
	if (st == ST_DEFERRED) {
		/* A worker still holds x and will call http_finish() on it:
		 * freeing now would be a use after free. It cannot happen
		 * while the shutdown order (jobs first, daemon last) is kept;
		 * if it does, leak rather than crash. */
		fprintf(stderr, "cuboidd: request %s ended while suspended\n",
			x->uri);
		return;
	}
	pending_free(x);
}

static int parse_listen(const char *listen, int port,
			struct sockaddr_storage *ss, int *v6)
{
	memset(ss, 0, sizeof *ss);
	struct sockaddr_in *a4 = (struct sockaddr_in *)ss;
	struct sockaddr_in6 *a6 = (struct sockaddr_in6 *)ss;
	if (inet_pton(AF_INET, listen, &a4->sin_addr) == 1) {
		a4->sin_family = AF_INET;
		a4->sin_port = htons((uint16_t)port);
		*v6 = 0;
		return 0;
	}
	if (inet_pton(AF_INET6, listen, &a6->sin6_addr) == 1) {
		a6->sin6_family = AF_INET6;
		a6->sin6_port = htons((uint16_t)port);
		*v6 = 1;
		return 0;
	}
	return -1;
}

http_server *http_start(const http_config *cfg, char *err, size_t errlen)
{
	assert(cfg && cfg->handler);
	struct sockaddr_storage ss;
	int v6 = 0;
	if (parse_listen(cfg->listen, cfg->port, &ss, &v6) != 0) {
		snprintf(err, errlen,
			 "--listen %s: not a numeric IPv4 or IPv6 address",
			 cfg->listen);
		return NULL;
	}
	http_server *s = calloc(1, sizeof *s);
	if (!s) {
		snprintf(err, errlen, "out of memory");
		return NULL;
	}
	s->cfg = *cfg;
	s->quiesced_fd = -1;
	atomic_init(&s->suspended, 0);
	/* Not MHD_USE_AUTO_INTERNAL_THREAD | MHD_USE_EPOLL: 0.9.75 refuses
	 * MHD_USE_AUTO together with an explicit polling mode (start fails
	 * without a message). Internal polling threads with epoll is what
	 * AUTO would pick on Linux anyway. */
	unsigned flags = MHD_USE_INTERNAL_POLLING_THREAD | MHD_USE_EPOLL |
			 MHD_ALLOW_SUSPEND_RESUME | MHD_USE_ERROR_LOG;
	if (v6)
		flags |= MHD_USE_IPv6;
	s->daemon = MHD_start_daemon(
	    flags, (uint16_t)cfg->port, NULL, NULL, on_access, s,
	    MHD_OPTION_SOCK_ADDR, (struct sockaddr *)&ss,
	    MHD_OPTION_LISTENING_ADDRESS_REUSE, 1u, MHD_OPTION_THREAD_POOL_SIZE,
	    cfg->threads ? cfg->threads : 1u, MHD_OPTION_CONNECTION_TIMEOUT,
	    cfg->connection_timeout, MHD_OPTION_CONNECTION_LIMIT,
	    cfg->max_connections, MHD_OPTION_PER_IP_CONNECTION_LIMIT,
	    cfg->max_per_ip, MHD_OPTION_URI_LOG_CALLBACK, on_uri, s,
	    MHD_OPTION_NOTIFY_COMPLETED, on_completed, s, MHD_OPTION_END);
	if (!s->daemon) {
		snprintf(err, errlen,
			 "cannot listen on %s port %d (in use, or not "
			 "permitted?)",
			 cfg->listen, cfg->port);
		free(s);
		return NULL;
	}
	const union MHD_DaemonInfo *info =
	    MHD_get_daemon_info(s->daemon, MHD_DAEMON_INFO_BIND_PORT);
	s->port = info ? (int)info->port : cfg->port;
	return s;
}

int http_port(const http_server *s)
{
	return s->port;
}

void http_quiesce(http_server *s)
{
	if (!s || s->quiesced_fd >= 0)
		return;
	MHD_socket fd = MHD_quiesce_daemon(s->daemon);
	if (fd != MHD_INVALID_SOCKET)
		s->quiesced_fd = fd;
}

int http_wait_idle(http_server *s, int timeout_ms)
{
	for (int waited = 0;; waited++) {
		if (atomic_load(&s->suspended) == 0)
			return 1;
		if (waited >= timeout_ms)
			return 0;
		struct timespec ts = {0, 1000000};
		nanosleep(&ts, NULL);
	}
}

void http_stop(http_server *s)
{
	if (!s)
		return;
	MHD_stop_daemon(s->daemon);
	if (s->quiesced_fd >= 0)
		close(s->quiesced_fd);
	free(s);
}

http_pending *http_defer(const http_request *req)
{
	http_pending *x = req->pending;
	assert(atomic_load(&x->state) == ST_FRESH ||
	       atomic_load(&x->state) == ST_READING);
	const union MHD_ConnectionInfo *ci =
	    MHD_get_connection_info(x->conn, MHD_CONNECTION_INFO_CONNECTION_FD);
	x->fd = ci ? ci->connect_fd : -1;
	atomic_fetch_add(&x->srv->suspended, 1);
	atomic_store_explicit(&x->state, ST_DEFERRED, memory_order_relaxed);
	MHD_suspend_connection(x->conn);
	return x;
}

void http_finish(http_pending *x, http_reply *rep)
{
	assert(atomic_load(&x->state) == ST_DEFERRED);
	x->reply = *rep;
	http_reply_init(rep);
	struct MHD_Connection *conn = x->conn;
	/* Release: the polling thread that sees FINISHED sees the reply.
	 * x may be freed as soon as the resume is processed, so it is not
	 * touched after this store except through conn. */
	atomic_store_explicit(&x->state, ST_FINISHED, memory_order_release);
	MHD_resume_connection(conn);
}

int http_client_gone(http_pending *x)
{
	if (x->fd < 0)
		return 0;
	struct pollfd pfd = {.fd = x->fd, .events = POLLRDHUP};
	int n = poll(&pfd, 1, 0);
	if (n < 0)
		return errno == EBADF;
	return n > 0 &&
	       (pfd.revents & (POLLRDHUP | POLLHUP | POLLERR | POLLNVAL));
}
