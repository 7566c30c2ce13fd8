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
 *
 * Streamed bodies (http_read_body, for PUT /volumes/NAME): the handler of
 * a request other than GET/HEAD runs at step 1, before the body; when it
 * takes the body the state becomes READING, each call with body bytes
 * hands them to the reader's chunk callback, and the call that ends the
 * request calls the reader's end in place of the handler (step 2 from
 * there). A request that ends while READING (client gone, reaper) has
 * its reader aborted in pending_free(). While a body streams, `reading`
 * keeps the reaper's request timeout on, stretched by the body's length
 * at min_send_rate (read_limit_ms).
 *
 * Connections are tracked in the connection table (http_conns.c, which
 * has the request timeout, the soft connection limits and the send
 * deadline): libmicrohttpd's callbacks here tell it what happens to each
 * connection. A GET or HEAD body is capped (GET_BODY_MAX, 413 before it
 * is read) and must have a Content-Length.
 */
#include "server/http.h"
#include "server/http_conns.h"

#include <microhttpd.h>

#include <arpa/inet.h>
#include <assert.h>
#include <netinet/in.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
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
	http_conn *hc; /* NULL when untracked (out of memory) */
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
	http_body body;	  /* a streamed body's consumer (http_read_body) */
	int has_body;	  /* body is set, end/abort not yet called */
	int body_stop;	  /* chunk said stop: drop the rest */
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

	http_conns conns; /* every open connection (http_conns.h) */
};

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
	if (x->has_body) {
		/* the request ended before its body did */
		x->has_body = 0;
		x->body.abort(x->body.cls);
	}
	http_reply_clear(&x->reply);
	free(x->uri);
	free(x->path);
	free(x);
}

static http_conn *conn_of(struct MHD_Connection *conn)
{
	const union MHD_ConnectionInfo *ci =
	    MHD_get_connection_info(conn, MHD_CONNECTION_INFO_SOCKET_CONTEXT);
	return ci ? ci->socket_context : NULL;
}

/* MHD_OPTION_URI_LOG_CALLBACK: the first thing MHD tells us about a
 * request; the return value becomes *req_cls. */
static void *on_uri(void *cls, const char *uri, struct MHD_Connection *conn)
{
	http_server *srv = cls;
	http_pending *x = pending_new(srv, uri);
	http_conn *hc = conn_of(conn);
	if (x)
		x->hc = hc;
	http_conns_mark(&srv->conns, hc, HTTP_CONN_LINE);
	return x;
}

/* MHD_OPTION_NOTIFY_CONNECTION: track, count and mark over-limit
 * connections on start; unlink on close (before MHD closes the fd). */
static void on_connection(void *cls, struct MHD_Connection *conn,
			  void **socket_context,
			  enum MHD_ConnectionNotificationCode code)
{
	http_server *srv = cls;
	if (code == MHD_CONNECTION_NOTIFY_CLOSED) {
		http_conn *hc = *socket_context;
		if (!hc)
			return;
		*socket_context = NULL;
		http_conns_close(&srv->conns, hc);
		return;
	}
	const union MHD_ConnectionInfo *ci =
	    MHD_get_connection_info(conn, MHD_CONNECTION_INFO_CONNECTION_FD);
	const int fd = ci ? ci->connect_fd : -1;
	ci = MHD_get_connection_info(conn, MHD_CONNECTION_INFO_CLIENT_ADDRESS);
	/* NULL out of memory: untracked, no timeout of ours, MHD's still
	 * apply */
	*socket_context =
	    http_conns_open(&srv->conns, fd, ci ? ci->client_addr : NULL);
}

void http_get_counters(http_server *s, http_counters *c)
{
	http_conns_counters(&s->conns, c);
}

http_server *http_server_of(const http_request *req)
{
	return req->pending->srv;
}

/* MHD_KeyValueIterator: adds a header line's bytes to *cls. */
static enum MHD_Result add_header_bytes(void *cls, enum MHD_ValueKind kind,
					const char *key, const char *value)
{
	(void)kind;
	size_t *sum = cls;
	*sum += strlen(key) + (value ? strlen(value) : 0) + 4; /* ": ", CRLF */
	return MHD_YES;
}

/* What framing the header fields declare (framing_error). */
typedef struct framing {
	int content_length, transfer_encoding, host;
	int other_coding; /* a Transfer-Encoding other than "chunked" */
} framing;

static enum MHD_Result count_framing(void *cls, enum MHD_ValueKind kind,
				     const char *key, const char *value)
{
	(void)kind;
	framing *fr = cls;
	if (strcasecmp(key, "Content-Length") == 0)
		fr->content_length++;
	else if (strcasecmp(key, "Host") == 0)
		fr->host++;
	else if (strcasecmp(key, "Transfer-Encoding") == 0) {
		fr->transfer_encoding++;
		fr->other_coding |= !value || strcasecmp(value, "chunked") != 0;
	}
	return MHD_YES;
}

/*
 * A request whose framing a proxy in front of us could read otherwise
 * (request smuggling, RFC 9112 section 6.3) or that we cannot read: more
 * than one Content-Length, Content-Length with Transfer-Encoding, or an
 * HTTP/1.1 request without exactly one Host get 400; a transfer coding
 * other than chunked alone, 501. Returns the status (0: none) and sets
 * *json to the body.
 */
static int framing_error(struct MHD_Connection *conn, const char *version,
			 const char **json)
{
	framing fr = {0, 0, 0, 0};
	MHD_get_connection_values(conn, MHD_HEADER_KIND, count_framing, &fr);
	if (fr.content_length > 1) {
		*json = "{\"error\": \"more than one Content-Length\"}";
		return 400;
	}
	if (fr.content_length && fr.transfer_encoding) {
		*json = "{\"error\": \"Content-Length and Transfer-Encoding "
			"together\"}";
		return 400;
	}
	if (fr.transfer_encoding > 1 || fr.other_coding) {
		*json = "{\"error\": \"transfer coding not implemented "
			"(chunked only)\"}";
		return 501;
	}
	if (version && strcmp(version, "HTTP/1.1") == 0 && fr.host != 1) {
		*json = "{\"error\": \"an HTTP/1.1 request needs one Host "
			"header field\"}";
		return 400;
	}
	return 0;
}

/* The most body a GET or HEAD may carry (read and ignored): a few KB, so
 * that a body cannot hold a connection or the reader long. */
#define GET_BODY_MAX 4096
#define STR_(x) #x
#define STR(x) STR_(x)

/*
 * A GET or HEAD body we will not read: a Content-Length over GET_BODY_MAX
 * gets 413, a chunked one (no length to cap) 400. Returns the status (0:
 * none) and sets *json. Called with framing_error, before the body.
 */
static int get_body_error(struct MHD_Connection *conn, const char *method,
			  const char **json)
{
	if (strcmp(method, "GET") != 0 && strcmp(method, "HEAD") != 0)
		return 0;
	if (MHD_lookup_connection_value(conn, MHD_HEADER_KIND,
					MHD_HTTP_HEADER_TRANSFER_ENCODING)) {
		*json = "{\"error\": \"a GET or HEAD body needs a "
			"Content-Length (at most " STR(GET_BODY_MAX) ")\"}";
		return 400;
	}
	const char *cl = MHD_lookup_connection_value(
	    conn, MHD_HEADER_KIND, MHD_HTTP_HEADER_CONTENT_LENGTH);
	/* MHD has checked that it is a number */
	if (cl && (strlen(cl) > 9 || strtol(cl, NULL, 10) > GET_BODY_MAX)) {
		*json = "{\"error\": \"a GET or HEAD body is at most " STR(
		    GET_BODY_MAX) " bytes\"}";
		return 413;
	}
	return 0;
}

/* Sets x->reply to a small static JSON error. */
static void static_error(http_pending *x, int status, const char *json)
{
	http_reply_init(&x->reply);
	x->reply.status = status;
	snprintf(x->reply.content_type, sizeof x->reply.content_type,
		 "application/json");
	x->reply.body = (void *)json;
	x->reply.body_len = strlen(json);
}

/* An owned body and the reply's release hook, run when MHD destroys the
 * response (sent, or its connection gone). */
typedef struct owned_body {
	void *body;
	void (*body_free)(void *body);
	void (*release)(void *cls);
	void *release_cls;
} owned_body;

static void owned_body_free(void *cls)
{
	owned_body *o = cls;
	if (o->body && o->body_free)
		o->body_free(o->body);
	if (o->release)
		o->release(o->release_cls);
	free(o);
}

/* Turns x->reply into an MHD response and queues it. */
static enum MHD_Result queue_reply(http_pending *x)
{
	http_reply *r = &x->reply;
	struct MHD_Response *resp;
	if (r->drop) {
		x->status = r->status;
		http_reply_clear(r);
		atomic_store_explicit(&x->state, ST_QUEUED,
				      memory_order_relaxed);
		return MHD_NO; /* MHD closes the connection */
	}
	if ((r->body && r->body_len && r->body_free) || r->on_release) {
		owned_body *o = malloc(sizeof *o);
		if (!o)
			return MHD_NO; /* pending_free releases the reply */
		*o = (owned_body){r->body, r->body_free, r->on_release,
				  r->release_cls};
		resp = MHD_create_response_from_buffer_with_free_callback_cls(
		    r->body ? r->body_len : 0, r->body ? r->body : "",
		    owned_body_free, o);
		if (resp) { /* MHD owns them */
			r->body = NULL, r->body_free = NULL;
			r->on_release = NULL, r->release_cls = NULL;
		} else {
			free(o);
		}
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
		/* the reaper gives it connection_timeout + bytes /
		 * min_send_rate to be sent */
		http_conns_sending(&x->srv->conns, x->hc, r->body_len);
		x->status = r->status;
		x->bytes = r->body_len;
		x->render_ms = r->render_ms;
		x->encode_ms = r->encode_ms;
	}
	http_reply_clear(r);
	atomic_store_explicit(&x->state, ST_QUEUED, memory_order_relaxed);
	return ret;
}

/* The handler's view of the request x on conn. */
static void fill_request(http_pending *x, struct MHD_Connection *conn,
			 http_request *req)
{
	*req = (http_request){
	    .method = x->method,
	    .raw_path = x->path,
	    .raw_query = x->query,
	    .uri_len = x->uri_len,
	    .if_none_match = MHD_lookup_connection_value(
		conn, MHD_HEADER_KIND, MHD_HTTP_HEADER_IF_NONE_MATCH),
	    .content_length = -1,
	    .pending = x,
	};
	const char *cl = MHD_lookup_connection_value(
	    conn, MHD_HEADER_KIND, MHD_HTTP_HEADER_CONTENT_LENGTH);
	/* MHD has checked that it is a number; chunked has none */
	if (cl && !MHD_lookup_connection_value(
		      conn, MHD_HEADER_KIND, MHD_HTTP_HEADER_TRANSFER_ENCODING))
		req->content_length = strtoll(cl, NULL, 10);
	http_conns_client(x->hc, req->client);
}

const char *http_request_header(const http_request *req, const char *name)
{
	return MHD_lookup_connection_value(req->pending->conn, MHD_HEADER_KIND,
					   name);
}

void http_read_body(const http_request *req, const http_body *body)
{
	http_pending *x = req->pending;
	assert(!x->has_body && body->chunk && body->end && body->abort);
	x->body = *body;
	x->has_body = 1;
	x->body_stop = 0;
}

static enum MHD_Result on_access(void *cls, struct MHD_Connection *conn,
				 const char *url, const char *method,
				 const char *version, const char *upload_data,
				 size_t *upload_data_size, void **req_cls)
{
	http_server *srv = cls;
	http_pending *x = *req_cls;
	(void)upload_data;
	if (!x) {
		/* The URI callback ran out of memory: fall back to the
		 * decoded URL MHD gives us. */
		x = pending_new(srv, url);
		if (!x)
			return MHD_NO;
		x->hc = conn_of(conn);
		*req_cls = x;
	}
	x->conn = conn;
	if (!x->method[0]) {
		snprintf(x->method, sizeof x->method, "%s", method);
		/* The first call: the header is complete. From here to the
		 * end of the reply the reaper leaves the connection alone. */
		http_conns_mark(&srv->conns, x->hc, HTTP_CONN_HEADER);
	}

	int st = atomic_load_explicit(&x->state, memory_order_acquire);
	if (st == ST_FRESH) {
		/* Refused before any body is read: answering now closes
		 * the connection, which is what a request we cannot frame
		 * needs. */
		const char *json = NULL;
		int bad = framing_error(conn, version, &json);
		if (!bad)
			bad = get_body_error(conn, method, &json);
		if (bad) {
			*upload_data_size = 0;
			static_error(x, bad, json);
			http_reply_header(&x->reply, "Connection", "close");
			return queue_reply(x);
		}
	}
	if (st == ST_FINISHED) {
		/* Back from a suspension: the worker's reply is ready. Not
		 * FINISHED from here on, even if queueing fails, so that
		 * on_completed does not count it off a second time. */
		atomic_fetch_sub(&srv->suspended, 1);
		atomic_store_explicit(&x->state, ST_QUEUED,
				      memory_order_relaxed);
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
		http_conns_mark(&srv->conns, x->hc, HTTP_CONN_READING);
		return MHD_YES;
	}
	if (st == ST_READING && *upload_data_size) {
		/* a streamed body's bytes; a GET body is ignored */
		if (x->has_body && !x->body_stop)
			x->body_stop = x->body.chunk(x->body.cls, upload_data,
						     *upload_data_size) != 0;
		*upload_data_size = 0;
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
	*upload_data_size = 0;
	/* The request is read: the reaper leaves it alone from here,
	 * unless it has already dropped it (then so do we). */
	if (http_conns_read_done(&srv->conns, x->hc))
		return MHD_NO;
	if (x->has_body) {
		/* the whole body is in: its consumer answers */
		http_request req;
		fill_request(x, conn, &req);
		http_reply rep;
		http_reply_init(&rep);
		x->has_body = 0;
		int how = x->body.end(x->body.cls, &req, &rep);
		if (how == HTTP_REPLY_LATER) {
			http_reply_clear(&rep);
			return MHD_YES;
		}
		x->reply = rep;
		return queue_reply(x);
	}
	if (http_conns_refuse(&srv->conns, x->hc)) {
		static_error(x, 503,
			     "{\"error\": \"too many connections (total or "
			     "from this address); retry later\"}");
		http_reply_header(&x->reply, "Retry-After", "1");
		http_reply_header(&x->reply, "Connection", "close");
		return queue_reply(x);
	}
	if (x->uri_len > srv->cfg.max_uri) {
		static_error(x, 414,
			     "{\"error\": \"request target too long\"}");
		return queue_reply(x);
	}
	size_t header_bytes = 0;
	MHD_get_connection_values(conn, MHD_HEADER_KIND, add_header_bytes,
				  &header_bytes);
	if (header_bytes > srv->cfg.max_header) {
		static_error(x, 431,
			     "{\"error\": \"request header fields too "
			     "large\"}");
		http_reply_header(&x->reply, "Connection", "close");
		return queue_reply(x);
	}

	http_request req;
	fill_request(x, conn, &req);
	http_reply rep;
	http_reply_init(&rep);
	int how = srv->cfg.handler(srv->cfg.ctx, &req, &rep);
	if (how == HTTP_REPLY_BODY && x->has_body) {
		/* The handler takes the body: read it, within the request
		 * timeout stretched by its length (see http.h). */
		http_reply_clear(&rep);
		atomic_store_explicit(&x->state, ST_READING,
				      memory_order_relaxed);
		http_conns_reading_body(&srv->conns, x->hc, req.content_length);
		return MHD_YES;
	}
	if (how == HTTP_REPLY_BODY) {
		http_reply_clear(&rep);
		static_error(x, 500, "{\"error\": \"no body reader\"}");
		return queue_reply(x);
	}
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
	/* The next request's time starts now. */
	http_conn *hc = x ? x->hc : conn_of(conn);
	http_conns_request_done(&srv->conns, hc);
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
		    .total_ms = http_ms_since(&x->t0),
		    .render_ms = x->render_ms,
		    .encode_ms = x->encode_ms,
		    .aborted = toe != MHD_REQUEST_TERMINATED_COMPLETED_OK,
		};
		srv->cfg.done(srv->cfg.ctx, &info);
	}
	if (st == ST_FINISHED) { /* resumed, never queued */
		/* Resumed, but the connection ended before MHD called us
		 * back to queue the reply (a client gone while its frame
		 * rendered): this request no longer counts as suspended, or
		 * shutdown would wait for it in vain. */
		atomic_fetch_sub(&srv->suspended, 1);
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
	http_conns_init(&s->conns, cfg);
	/* The reaper acts at connection_timeout; MHD's idle timeout one
	 * second later is the backstop for what the reaper leaves alone (a
	 * client that stops reading its reply). */
	unsigned mhd_timeout =
	    cfg->connection_timeout ? cfg->connection_timeout + 1 : 0;
	/* Room in MHD's per-connection pool for the longest request target
	 * and header we accept plus MHD's own use, so that our limits (414,
	 * 431 with a JSON body) apply rather than MHD's pool size; a request
	 * beyond the pool still gets MHD's own 414/431. */
	size_t pool = cfg->max_uri + cfg->max_header + 16384;
	if (pool < 32768)
		pool = 32768;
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
	    mhd_timeout, MHD_OPTION_CONNECTION_LIMIT,
	    http_hard_limit(cfg->max_connections),
	    MHD_OPTION_PER_IP_CONNECTION_LIMIT,
	    cfg->max_per_ip ? http_hard_limit(cfg->max_per_ip) : 0u,
	    MHD_OPTION_CONNECTION_MEMORY_LIMIT, pool,
	    MHD_OPTION_URI_LOG_CALLBACK, on_uri, s, MHD_OPTION_NOTIFY_COMPLETED,
	    on_completed, s, MHD_OPTION_NOTIFY_CONNECTION, on_connection, s,
	    MHD_OPTION_END);
	if (!s->daemon) {
		snprintf(err, errlen,
			 "cannot listen on %s port %d (in use, or not "
			 "permitted?)",
			 cfg->listen, cfg->port);
		http_conns_destroy(&s->conns);
		free(s);
		return NULL;
	}
	http_conns_start_reaper(&s->conns);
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
		if (atomic_load(&s->suspended) == 0 &&
		    !http_conns_any_busy(&s->conns))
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
	http_conns_stop_reaper(&s->conns);
	/* Closes every connection: on_connection(CLOSED) frees the list. */
	MHD_stop_daemon(s->daemon);
	if (s->quiesced_fd >= 0)
		close(s->quiesced_fd);
	http_conns_destroy(&s->conns);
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
	return http_socket_gone(x->fd);
}
