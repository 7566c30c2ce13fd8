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
 * Connections (struct http_conn, MHD's socket context) are tracked in one
 * list for two things libmicrohttpd 0.9.75 does not do:
 *   - a request timeout: MHD's connection timeout is an idle timeout, reset
 *     by every byte received, so a client sending one header byte a second
 *     holds its connection forever. A reaper thread closes any connection
 *     that is not being answered and has gone connection_timeout without a
 *     complete request (header and body: a body trickled a byte a second
 *     is the same attack), answering 408 first when a request line
 *     arrived. A GET or HEAD body is capped (GET_BODY_MAX, 413 before it
 *     is read) and must have a Content-Length;
 *   - soft connection limits whose refusal is an HTTP answer (503), not a
 *     silent close at accept.
 * The reaper only touches a socket under conns_mutex, and MHD's
 * MHD_CONNECTION_NOTIFY_CLOSED (which takes the same mutex to unlink the
 * connection) runs before MHD closes the descriptor, so the reaper never
 * shuts down a descriptor number that was closed and reused. A connection
 * is `busy` from its complete header to the end of its reply; the reaper
 * leaves busy ones alone, except while their body is still `reading` (no
 * reply is queued before the request is complete, and the access handler
 * clears `reading` under the mutex before it answers, giving up a
 * connection the reaper has dropped), so it never writes while MHD
 * answers.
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
#include <strings.h>
#include <pthread.h>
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

/* One client connection (see the top of the file). Fields other than
 * the list links are guarded by the server's conns_mutex. */
typedef struct http_conn {
	struct http_conn *prev, *next;
	int fd;
	int family;		/* AF_INET, AF_INET6, or 0 when unknown */
	unsigned char ip[16];	/* client address, for the per-IP count */
	struct timespec t_mark; /* start, or the end of the last request */
	int busy;		/* a complete header is being handled */
	int reading;		/* and its body is still being read: the
				   reaper's timeout covers it too */
	double read_limit_ms;	/* a streamed body's time (0: the timeout) */
	int line_seen;		/* a request line arrived since t_mark */
	int over;		/* over a soft limit: its request gets 503 */
	int dropped;		/* the reaper shut it down */
	int sending;		/* a reply is queued and not yet sent */
	struct timespec t_send; /* when it was queued */
	double send_limit_ms;	/* how long it may take (min_send_rate) */
} http_conn;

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

	pthread_mutex_t conns_mutex;
	pthread_cond_t reaper_cv; /* signalled to stop the reaper */
	http_conn *conns;	  /* every open connection */
	long long nconns, refused, timed_out, slow_readers;
	int reaper_stop;
	int reaper_started;
	pthread_t reaper;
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
	if (hc) {
		pthread_mutex_lock(&srv->conns_mutex);
		hc->line_seen = 1;
		pthread_mutex_unlock(&srv->conns_mutex);
	}
	return x;
}

static void monotonic(struct timespec *t)
{
	clock_gettime(CLOCK_MONOTONIC, t);
}

static int same_ip(const http_conn *a, const http_conn *b)
{
	if (!a->family || a->family != b->family)
		return 0;
	size_t n = a->family == AF_INET ? 4 : 16;
	return memcmp(a->ip, b->ip, n) == 0;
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
		pthread_mutex_lock(&srv->conns_mutex);
		if (hc->prev)
			hc->prev->next = hc->next;
		else
			srv->conns = hc->next;
		if (hc->next)
			hc->next->prev = hc->prev;
		srv->nconns--;
		pthread_mutex_unlock(&srv->conns_mutex);
		free(hc);
		return;
	}
	http_conn *hc = calloc(1, sizeof *hc);
	*socket_context = hc;
	if (!hc)
		return; /* untracked: no timeout of ours, MHD's still apply */
	const union MHD_ConnectionInfo *ci =
	    MHD_get_connection_info(conn, MHD_CONNECTION_INFO_CONNECTION_FD);
	hc->fd = ci ? ci->connect_fd : -1;
	ci = MHD_get_connection_info(conn, MHD_CONNECTION_INFO_CLIENT_ADDRESS);
	const struct sockaddr *sa = ci ? ci->client_addr : NULL;
	if (sa && sa->sa_family == AF_INET) {
		hc->family = AF_INET;
		memcpy(hc->ip, &((const struct sockaddr_in *)sa)->sin_addr, 4);
	} else if (sa && sa->sa_family == AF_INET6) {
		hc->family = AF_INET6;
		memcpy(hc->ip, &((const struct sockaddr_in6 *)sa)->sin6_addr,
		       16);
	}
	monotonic(&hc->t_mark);
	pthread_mutex_lock(&srv->conns_mutex);
	long long from_ip = 1;
	if (srv->cfg.max_per_ip && hc->family)
		for (const http_conn *c = srv->conns; c; c = c->next)
			from_ip += same_ip(c, hc);
	srv->nconns++;
	hc->over =
	    srv->nconns > (long long)srv->cfg.max_connections ||
	    (srv->cfg.max_per_ip && from_ip > (long long)srv->cfg.max_per_ip);
	hc->next = srv->conns;
	if (srv->conns)
		srv->conns->prev = hc;
	srv->conns = hc;
	pthread_mutex_unlock(&srv->conns_mutex);
}

#define TIMEOUT_BODY                                                           \
	"{\"error\": \"request not complete within the timeout\"}\n"
static const char TIMEOUT_REPLY[] =
    "HTTP/1.1 408 Request Timeout\r\nConnection: close\r\n"
    "Content-Type: application/json\r\nContent-Length: 53\r\n\r\n" TIMEOUT_BODY;
_Static_assert(sizeof TIMEOUT_BODY - 1 == 53, "Content-Length of the 408");

/* The reaper: every 200 ms, closes the connections that went
 * connection_timeout without a complete request (see the top). */
static void *reaper_main(void *arg)
{
	http_server *srv = arg;
	const double limit_ms = (double)srv->cfg.connection_timeout * 1e3;
	pthread_mutex_lock(&srv->conns_mutex);
	while (!srv->reaper_stop) {
		struct timespec until;
		clock_gettime(CLOCK_REALTIME, &until);
		until.tv_nsec += 200000000L;
		if (until.tv_nsec >= 1000000000L) {
			until.tv_sec++;
			until.tv_nsec -= 1000000000L;
		}
		pthread_cond_timedwait(&srv->reaper_cv, &srv->conns_mutex,
				       &until);
		if (srv->reaper_stop)
			break;
		for (http_conn *c = srv->conns; c; c = c->next) {
			if (c->dropped || c->fd < 0)
				continue;
			if (c->busy && !c->reading) {
				/* Being answered: left alone unless its reply
				 * has had its time to be sent. Then only shut
				 * down (MHD is writing: no bytes of ours). */
				if (!c->sending ||
				    ms_since(&c->t_send) < c->send_limit_ms)
					continue;
				/* A reset, not a FIN: a FIN waits behind the
				 * megabytes in the socket's buffers, which a
				 * slow reader takes as long to drain. MHD's
				 * next send fails and it closes the socket,
				 * which with linger 0 resets it. */
				struct linger lg = {1, 0};
				setsockopt(c->fd, SOL_SOCKET, SO_LINGER, &lg,
					   sizeof lg);
				shutdown(c->fd, SHUT_RDWR);
				c->dropped = 1;
				srv->slow_readers++;
				continue;
			}
			if (ms_since(&c->t_mark) <
			    (c->reading && c->read_limit_ms > limit_ms
				 ? c->read_limit_ms
				 : limit_ms))
				continue;
			/* MHD is not writing to a connection that is not
			 * busy or still reading its request, so these bytes
			 * cannot interleave with a reply; best effort, never
			 * blocking. */
			if (c->line_seen) {
				ssize_t w = send(c->fd, TIMEOUT_REPLY,
						 sizeof TIMEOUT_REPLY - 1,
						 MSG_DONTWAIT | MSG_NOSIGNAL);
				(void)w;
			}
			/* MHD sees end-of-file and closes it. */
			shutdown(c->fd, SHUT_RDWR);
			c->dropped = 1;
			srv->timed_out++;
		}
	}
	pthread_mutex_unlock(&srv->conns_mutex);
	return NULL;
}

unsigned http_hard_limit(unsigned n)
{
	return n + n / 8 + 8;
}

void http_get_counters(http_server *s, http_counters *c)
{
	pthread_mutex_lock(&s->conns_mutex);
	c->open = s->nconns;
	c->refused = s->refused;
	c->timed_out = s->timed_out;
	c->slow_readers = s->slow_readers;
	pthread_mutex_unlock(&s->conns_mutex);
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

/* From queueing to the end of the reply, the reaper gives it
 * connection_timeout + bytes / min_send_rate to be sent. */
static void start_send_clock(http_pending *x, size_t bytes)
{
	http_server *srv = x->srv;
	if (!x->hc || !srv->cfg.min_send_rate || !srv->cfg.connection_timeout)
		return;
	pthread_mutex_lock(&srv->conns_mutex);
	x->hc->sending = 1;
	monotonic(&x->hc->t_send);
	x->hc->send_limit_ms =
	    (double)srv->cfg.connection_timeout * 1e3 +
	    (double)bytes * 1e3 / (double)srv->cfg.min_send_rate;
	pthread_mutex_unlock(&srv->conns_mutex);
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
		start_send_clock(x, r->body_len);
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
	if (x->hc && x->hc->family) {
		/* family and ip are set once, before MHD hands us the
		 * connection: no lock needed */
		req->client[0] = (unsigned char)x->hc->family;
		memcpy(req->client + 1, x->hc->ip, sizeof x->hc->ip);
	}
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
		if (x->hc) {
			pthread_mutex_lock(&srv->conns_mutex);
			x->hc->busy = 1;
			pthread_mutex_unlock(&srv->conns_mutex);
		}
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
		if (x->hc) {
			pthread_mutex_lock(&srv->conns_mutex);
			x->hc->reading = 1;
			pthread_mutex_unlock(&srv->conns_mutex);
		}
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
	if (x->hc) {
		/* The request is read: the reaper leaves it alone from here,
		 * unless it has already dropped it (then so do we). */
		pthread_mutex_lock(&srv->conns_mutex);
		const int dropped = x->hc->dropped;
		x->hc->reading = 0;
		pthread_mutex_unlock(&srv->conns_mutex);
		if (dropped)
			return MHD_NO;
	}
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
	if (x->hc && x->hc->over) {
		/* Read without the mutex: `over` is set once, before MHD
		 * hands us the connection. */
		pthread_mutex_lock(&srv->conns_mutex);
		srv->refused++;
		pthread_mutex_unlock(&srv->conns_mutex);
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
		if (x->hc) {
			double ms = (double)srv->cfg.connection_timeout * 1e3;
			if (srv->cfg.min_send_rate && req.content_length > 0)
				ms += (double)req.content_length * 1e3 /
				      (double)srv->cfg.min_send_rate;
			pthread_mutex_lock(&srv->conns_mutex);
			x->hc->reading = 1;
			x->hc->read_limit_ms = ms;
			pthread_mutex_unlock(&srv->conns_mutex);
		}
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
	if (hc) {
		pthread_mutex_lock(&srv->conns_mutex);
		hc->busy = 0;
		hc->reading = 0;
		hc->read_limit_ms = 0;
		hc->sending = 0;
		hc->line_seen = 0;
		monotonic(&hc->t_mark);
		pthread_mutex_unlock(&srv->conns_mutex);
	}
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
	pthread_mutex_init(&s->conns_mutex, NULL);
	pthread_cond_init(&s->reaper_cv, NULL);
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
		pthread_cond_destroy(&s->reaper_cv);
		pthread_mutex_destroy(&s->conns_mutex);
		free(s);
		return NULL;
	}
	if (cfg->connection_timeout &&
	    pthread_create(&s->reaper, NULL, reaper_main, s) == 0)
		s->reaper_started = 1;
	else if (cfg->connection_timeout)
		fprintf(stderr, "cuboidd: no request-timeout thread; only the "
				"idle timeout applies\n");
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

/* 1 when some connection has a request whose reply is not yet sent. */
static int any_busy(http_server *s)
{
	int busy = 0;
	pthread_mutex_lock(&s->conns_mutex);
	for (const http_conn *c = s->conns; c && !busy; c = c->next)
		busy = c->busy && !c->dropped;
	pthread_mutex_unlock(&s->conns_mutex);
	return busy;
}

int http_wait_idle(http_server *s, int timeout_ms)
{
	for (int waited = 0;; waited++) {
		if (atomic_load(&s->suspended) == 0 && !any_busy(s))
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
	if (s->reaper_started) {
		pthread_mutex_lock(&s->conns_mutex);
		s->reaper_stop = 1;
		pthread_cond_signal(&s->reaper_cv);
		pthread_mutex_unlock(&s->conns_mutex);
		pthread_join(s->reaper, NULL);
	}
	/* Closes every connection: on_connection(CLOSED) frees the list. */
	MHD_stop_daemon(s->daemon);
	if (s->quiesced_fd >= 0)
		close(s->quiesced_fd);
	pthread_cond_destroy(&s->reaper_cv);
	pthread_mutex_destroy(&s->conns_mutex);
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
