/*
 * http_conns.h - the connection table of the HTTP layer (http_conns.c):
 * every open client connection, for the soft connection limits, the
 * request timeout and the send deadline, which libmicrohttpd 0.9.75 does
 * not give. Below http.c, its one user, and without libmicrohttpd: http.c
 * reports what libmicrohttpd tells it (a connection opened, a request
 * line, a complete header, a reply queued, a request done, a connection
 * closed), and the table's reaper thread acts on a connection only
 * through its socket descriptor. Not for outside src/server.
 *
 * Every function taking an http_conn accepts NULL (a connection left
 * untracked for want of memory) and then does nothing (or returns 0).
 */
#ifndef CUBOIDD_HTTP_CONNS_H
#define CUBOIDD_HTTP_CONNS_H

#include "server/http.h"

#include <pthread.h>
#include <stddef.h>
#include <sys/socket.h>
#include <time.h>

/* One client connection (opaque: http_conns.c). */
typedef struct http_conn http_conn;

/* The table. Declared here only so that http.c can hold it in its server
 * struct; the fields are http_conns.c's. */
typedef struct http_conns {
	unsigned connection_timeout; /* seconds; 0: no reaper */
	unsigned max_connections, max_per_ip;
	size_t min_send_rate;

	pthread_mutex_t mutex;	  /* guards the list, counters and flags */
	pthread_cond_t reaper_cv; /* signalled to stop the reaper */
	http_conn *conns;	  /* every open connection */
	long long nconns, refused, timed_out, slow_readers;
	int reaper_stop;
	int reaper_started;
	pthread_t reaper;
} http_conns;

/* Milliseconds on the monotonic clock since t0 (CLOCK_MONOTONIC), for
 * the table's deadlines and http.c's request times alike. */
double http_ms_since(const struct timespec *t0);

/* Sets up an empty table with cfg's limits and timeouts (copied). */
void http_conns_init(http_conns *t, const http_config *cfg);

/* Frees what http_conns_init set up; the table must be empty and its
 * reaper stopped. */
void http_conns_destroy(http_conns *t);

/* Starts the reaper thread when connection_timeout is set; when it cannot
 * start, says so on stderr (only libmicrohttpd's idle timeout applies). */
void http_conns_start_reaper(http_conns *t);

/* Stops and joins the reaper, if it runs. */
void http_conns_stop_reaper(http_conns *t);

/* Adds a connection on socket fd from sa (NULL or another family than
 * IPv4 and IPv6: address unknown, not counted per address) and marks it
 * over a soft limit. Returns it, or NULL out of memory (untracked). */
http_conn *http_conns_open(http_conns *t, int fd, const struct sockaddr *sa);

/* Unlinks and frees hc: before its descriptor is closed, so that the
 * reaper never touches a descriptor number closed and reused. */
void http_conns_close(http_conns *t, http_conn *hc);

/* How far the request on a connection has come (http_conns_mark). */
typedef enum http_conn_mark {
	/* its request line arrived: a timeout from now on is answered 408 */
	HTTP_CONN_LINE,
	/* its header is complete: from here to the end of its reply the
	 * reaper leaves the connection alone (but see HTTP_CONN_READING) */
	HTTP_CONN_HEADER,
	/* it waits for the rest of itself (a GET's end): the request
	 * timeout covers it until http_conns_read_done */
	HTTP_CONN_READING
} http_conn_mark;

/* Notes on hc that its request has come as far as what says. */
void http_conns_mark(http_conns *t, http_conn *hc, http_conn_mark what);

/* As HTTP_CONN_READING, for a streamed body of content_length bytes (-1:
 * unknown): the request timeout is stretched by content_length /
 * min_send_rate seconds (when min_send_rate is set). */
void http_conns_reading_body(http_conns *t, http_conn *hc,
			     long long content_length);

/* The whole request is read: the reaper leaves hc alone from here.
 * Returns 1 when the reaper has already shut it down (then drop it). */
int http_conns_read_done(http_conns *t, http_conn *hc);

/* 1 when hc came in over a soft limit (its request gets 503), counting
 * the refusal; 0 otherwise. */
int http_conns_refuse(http_conns *t, http_conn *hc);

/* A reply of bytes was queued on hc: with min_send_rate and a timeout it
 * has connection_timeout + bytes / min_send_rate seconds to be sent. */
void http_conns_sending(http_conns *t, http_conn *hc, size_t bytes);

/* The request on hc ended: the next request's time starts now. */
void http_conns_request_done(http_conns *t, http_conn *hc);

/* 1 when some connection has a request whose reply is not yet sent. */
int http_conns_any_busy(http_conns *t);

/* The counters of http_get_counters (http.h). */
void http_conns_counters(http_conns *t, http_counters *c);

/* 1 when the peer of socket fd has closed its end or the socket failed
 * (http_client_gone); 0 for fd < 0. One poll(), never blocking. */
int http_socket_gone(int fd);

/* Writes hc's address as http_request.client's key to client; leaves it
 * as it is when the address is unknown. No lock: the address is set
 * once, before libmicrohttpd hands over the connection. */
void http_conns_client(const http_conn *hc, unsigned char client[17]);

#endif /* CUBOIDD_HTTP_CONNS_H */
