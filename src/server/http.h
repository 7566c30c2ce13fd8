/*
 * http.h - the HTTP layer of cuboidd: the only part that knows
 * libmicrohttpd. Handlers see a request as plain data and answer with a
 * plain http_reply struct; http.c turns it into an MHD response. A handler
 * that cannot answer at once (a frame to render) defers the request: the
 * connection is suspended, and whoever finishes the work calls
 * http_finish() from any thread, which resumes it.
 *
 * Threads. Handlers run on libmicrohttpd's polling threads and must not
 * block for long; http_finish() and http_client_gone() are thread-safe.
 */
#ifndef CUBOIDD_HTTP_H
#define CUBOIDD_HTTP_H

#include <stddef.h>
#include <stdint.h>

#define HTTP_MAX_HEADERS 12

/* One response header; the value is copied into the struct. */
typedef struct http_header {
	char name[40];
	char value[200];
} http_header;

/*
 * A response. body is owned by the reply when body_free is set (it is
 * called once the bytes are sent or the reply is dropped); otherwise it
 * must stay valid for the life of the process (a string literal).
 * The *_ms fields are only for the access log (-1 = not applicable).
 */
typedef struct http_reply {
	int status;
	char content_type[64];
	void *body;
	size_t body_len;
	void (*body_free)(void *body);
	/* Called once when the reply is done with: its last byte sent, its
	 * connection gone, or the reply dropped unsent (NULL: nothing).
	 * Set it after the body (http_reply_take clears a reply). */
	void (*on_release)(void *cls);
	void *release_cls;
	/* Close the connection without an answer (status is then only for
	 * the access log): for a client that went away, whose connection
	 * may be half-closed and still readable, a made-up status on the
	 * wire would be worse than none. */
	int drop;
	int nheaders;
	http_header headers[HTTP_MAX_HEADERS];
	double render_ms, encode_ms;
} http_reply;

/* A request as handlers see it. raw_path and raw_query are exactly as
 * the client sent them (still percent-encoded); raw_query is "" when the
 * URI had no '?'. The strings live until the reply is queued. */
typedef struct http_request {
	const char *method;
	const char *raw_path;
	const char *raw_query;
	size_t uri_len; /* bytes of the whole request target */
	/* Who asks, as a key: the address family, then the address (16
	 * bytes, an IPv4 one in the first 4); all zero when unknown. */
	unsigned char client[17];
	const char *if_none_match;    /* header value or NULL */
	long long content_length;     /* -1: none (absent or chunked) */
	struct http_pending *pending; /* for http_defer() only */
} http_request;

/* The value of request header name (case-insensitive), or NULL. Only
 * while the request's strings live (see http_request). */
const char *http_request_header(const http_request *req, const char *name);

/* Opaque handle of a deferred request. */
typedef struct http_pending http_pending;

/* What a handler returns (HTTP_REPLY_BODY: see http_read_body). */
enum { HTTP_REPLY_NOW = 0, HTTP_REPLY_LATER = 1, HTTP_REPLY_BODY = 2 };

/*
 * A request body, streamed. The handler of a request other than GET and
 * HEAD runs as soon as its header is complete, before any body byte is
 * read: it answers at once (a refusal; the connection then closes, the
 * body unread), or calls http_read_body() and returns HTTP_REPLY_BODY.
 * Then chunk gets the body's bytes in order as they arrive, on a polling
 * thread (it must not block for long); a non-zero return stops the calls
 * (the rest of the body is read and dropped). Once the whole body is in,
 * end is called just as the handler is (it fills rep and returns
 * HTTP_REPLY_NOW, or HTTP_REPLY_LATER after http_defer()). If the request
 * ends first (client gone, request timeout), abort is called instead.
 * Exactly one of end and abort is called, and nothing after it.
 *
 * The request timeout covers the body: the whole request must arrive
 * within connection_timeout + content_length / min_send_rate seconds (just
 * connection_timeout when min_send_rate is 0), so a body trickled forever
 * is cut (408) like a trickled header.
 */
typedef struct http_body {
	int (*chunk)(void *cls, const char *data, size_t len);
	int (*end)(void *cls, const struct http_request *req,
		   struct http_reply *rep);
	void (*abort)(void *cls);
	void *cls;
} http_body;

/* Takes the body of req (see http_body). Only from a handler, which then
 * returns HTTP_REPLY_BODY; at most once per request. */
void http_read_body(const http_request *req, const http_body *body);

/*
 * The application's request handler: fills rep and returns
 * HTTP_REPLY_NOW, or calls http_defer(req) and returns HTTP_REPLY_LATER
 * after handing the token to someone who will call http_finish() on it
 * exactly once. rep arrives initialised by http_reply_init().
 */
typedef int (*http_handler_fn)(void *ctx, const http_request *req,
			       http_reply *rep);

/* Summary of a finished request, for the access log and statistics.
 * status is 0 when no response was queued (the client went away). */
typedef struct http_done_info {
	const char *method;
	const char *uri; /* raw request target, possibly truncated */
	int status;
	size_t bytes;	 /* body bytes of the reply */
	double total_ms; /* from request line to completion */
	double render_ms, encode_ms;
	int aborted; /* the connection ended abnormally */
} http_done_info;

typedef void (*http_done_fn)(void *ctx, const http_done_info *info);

/*
 * Connection limits. max_connections and max_per_ip are soft: a
 * connection over either is still accepted and its first request is
 * answered 503 with Retry-After and Connection: close, so the client
 * learns why. libmicrohttpd's own (hard) limits sit a margin above
 * (http_hard_limit()); a connection over those is closed at accept,
 * without an answer.
 *
 * connection_timeout bounds how long a connection may go without a
 * complete request header: from its start, or from the end of its last
 * request. A client that trickles a header byte by byte (slowloris) is
 * answered 408 and closed at the timeout even though it is never idle,
 * which libmicrohttpd's idle timeout alone does not do.
 *
 * min_send_rate bounds how long a reply may take to send: a reply of n
 * bytes not sent connection_timeout + n / min_send_rate seconds after it
 * was queued has its connection closed (a client that reads a big frame
 * a few bytes at a time would otherwise hold its memory for hours).
 */
typedef struct http_config {
	const char *listen;	     /* numeric IPv4 or IPv6 address */
	int port;		     /* 0: an ephemeral port */
	unsigned threads;	     /* libmicrohttpd polling threads */
	unsigned connection_timeout; /* seconds to send a whole request */
	unsigned max_connections;    /* soft: more get 503 */
	unsigned max_per_ip;	     /* soft, per client address; 0: none */
	size_t max_uri;		     /* longer request targets get 414 */
	size_t max_header;	     /* more header bytes get 431 */
	size_t min_send_rate;	     /* bytes/s a reply must flow; 0: none */
	http_handler_fn handler;
	http_done_fn done; /* may be NULL */
	void *ctx;	   /* passed to handler and done */
} http_config;

typedef struct http_server http_server;

/* Starts listening and serving on cfg->threads polling threads.
 * Returns NULL and writes a message to err on failure. */
http_server *http_start(const http_config *cfg, char *err, size_t errlen);

/* The port actually bound (useful with port 0). */
int http_port(const http_server *s);

/* libmicrohttpd's hard limit above a soft limit of n: n + n / 8 + 8. */
unsigned http_hard_limit(unsigned n);

/* Connection counters for /stats: open now, refused over a limit (503),
 * closed by the request timeout and closed for reading a reply slower
 * than min_send_rate, since start. */
typedef struct http_counters {
	long long open, refused, timed_out, slow_readers;
} http_counters;
void http_get_counters(http_server *s, http_counters *c);

/* The server a request came in on (for handlers, which run before
 * http_start() has returned the pointer to whoever started it). */
http_server *http_server_of(const http_request *req);

/* Stops accepting new connections; requests on open ones still run.
 * Idempotent. */
void http_quiesce(http_server *s);

/* Waits until no connection is suspended (every deferred request was
 * finished and picked up again) and no reply is still being written,
 * at most timeout_ms: a reply resumed but not yet sent would otherwise
 * be cut off by http_stop(). Returns 1 when none is left, 0 on timeout
 * (a client that stops reading its reply holds it to the timeout). */
int http_wait_idle(http_server *s, int timeout_ms);

/* Stops the daemon, closes every connection and frees s (NULL is
 * allowed). Call after every deferred request was finished. */
void http_stop(http_server *s);

/* Suspends the connection of req; returns the token to finish it with.
 * Only from a handler, at most once per request. */
http_pending *http_defer(const http_request *req);

/* Answers a deferred request with rep (moved: its body now belongs to
 * the HTTP layer) and resumes the connection. Any thread, exactly once. */
void http_finish(http_pending *p, http_reply *rep);

/* 1 when the client of a deferred request has closed its connection or
 * it failed, so the work for it can be dropped. Any thread; cheap (one
 * poll() of the socket). */
int http_client_gone(http_pending *p);

/* ---- reply helpers (no I/O) -------------------------------------------- */

/* Sets rep to an empty 500 reply with no body and no headers. */
void http_reply_init(http_reply *rep);

/* Adds a header (printf-style value); returns 0, or -1 when the header
 * table is full or the value does not fit (a programming error). */
int http_reply_header(http_reply *rep, const char *name, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));

/* Sets the body to a copy of len bytes of data (owned). Returns 0 or -1
 * when out of memory (the reply is then a bodiless 500). */
int http_reply_copy(http_reply *rep, int status, const char *content_type,
		    const void *data, size_t len);

/* Sets the body to buf (malloc'd, owned from now on). */
void http_reply_take(http_reply *rep, int status, const char *content_type,
		     void *buf, size_t len);

/* Frees an owned body, calls on_release, and resets both (after
 * http_reply_init only). */
void http_reply_clear(http_reply *rep);

/* Reason phrase of a status ("Not Found"), "" when unknown. */
const char *http_status_text(int status);

/* Decodes %XX escapes (and '+' as space when plus_space) of src[0..len)
 * into out (capacity outcap, NUL-terminated). Returns the decoded length,
 * or -1 on a malformed escape, a decoded NUL byte, or no room. */
long http_unescape(const char *src, size_t len, int plus_space, char *out,
		   size_t outcap);

/* 1 when if_none_match (an If-None-Match header value: "*" or a list of
 * entity tags, weak or strong) matches etag (a quoted strong tag). */
int http_etag_match(const char *if_none_match, const char *etag);

#endif /* CUBOIDD_HTTP_H */
