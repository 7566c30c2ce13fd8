/*
 * http_conns.c - the connection table of the HTTP layer (http_conns.h):
 * what http.c tracks of every client connection, apart from
 * libmicrohttpd, which it does not include.
 *
 * Connections (struct http_conn, MHD's socket context) are tracked in one
 * list for two things libmicrohttpd 0.9.75 does not do:
 *   - a request timeout: MHD's connection timeout is an idle timeout, reset
 *     by every byte received, so a client sending one header byte a second
 *     holds its connection forever. A reaper thread closes any connection
 *     that is not being answered and has gone connection_timeout without a
 *     complete request (header and body: a body trickled a byte a second
 *     is the same attack), answering 408 first when a request line
 *     arrived. (A GET or HEAD body is capped by http.c, GET_BODY_MAX, 413
 *     before it is read, and must have a Content-Length.) A reply not sent
 *     within its time (min_send_rate) has its connection reset;
 *   - soft connection limits whose refusal is an HTTP answer (503), not a
 *     silent close at accept.
 * The reaper only touches a socket under the table's mutex, and MHD's
 * MHD_CONNECTION_NOTIFY_CLOSED (where http.c calls http_conns_close, which
 * takes the same mutex to unlink the connection) runs before MHD closes
 * the descriptor, so the reaper never shuts down a descriptor number that
 * was closed and reused. A connection is `busy` from its complete header
 * to the end of its reply; the reaper leaves busy ones alone, except
 * while their body is still `reading` (no reply is queued before the
 * request is complete, and the access handler clears `reading` under the
 * mutex before it answers, giving up a connection the reaper has
 * dropped), so it never writes while MHD answers.
 */
#include "server/http_conns.h"

#include <errno.h>
#include <netinet/in.h>
#include <poll.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/socket.h>
#include <unistd.h>

/* One client connection (see the top of the file). Fields other than
 * the list links are guarded by the table's mutex. */
struct http_conn {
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
};

/* http.h's; here with the soft limits it sits above. */
unsigned http_hard_limit(unsigned n)
{
	return n + n / 8 + 8;
}

double http_ms_since(const struct timespec *t0)
{
	struct timespec t;
	clock_gettime(CLOCK_MONOTONIC, &t);
	return (double)(t.tv_sec - t0->tv_sec) * 1e3 +
	       (double)(t.tv_nsec - t0->tv_nsec) / 1e6;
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

void http_conns_init(http_conns *t, const http_config *cfg)
{
	memset(t, 0, sizeof *t);
	t->connection_timeout = cfg->connection_timeout;
	t->max_connections = cfg->max_connections;
	t->max_per_ip = cfg->max_per_ip;
	t->min_send_rate = cfg->min_send_rate;
	pthread_mutex_init(&t->mutex, NULL);
	pthread_cond_init(&t->reaper_cv, NULL);
}

void http_conns_destroy(http_conns *t)
{
	pthread_cond_destroy(&t->reaper_cv);
	pthread_mutex_destroy(&t->mutex);
}

http_conn *http_conns_open(http_conns *t, int fd, const struct sockaddr *sa)
{
	http_conn *hc = calloc(1, sizeof *hc);
	if (!hc)
		return NULL;
	hc->fd = fd;
	if (sa && sa->sa_family == AF_INET) {
		hc->family = AF_INET;
		memcpy(hc->ip, &((const struct sockaddr_in *)sa)->sin_addr, 4);
	} else if (sa && sa->sa_family == AF_INET6) {
		hc->family = AF_INET6;
		memcpy(hc->ip, &((const struct sockaddr_in6 *)sa)->sin6_addr,
		       16);
	}
	monotonic(&hc->t_mark);
	pthread_mutex_lock(&t->mutex);
	long long from_ip = 1;
	if (t->max_per_ip && hc->family)
		for (const http_conn *c = t->conns; c; c = c->next)
			from_ip += same_ip(c, hc);
	t->nconns++;
	hc->over = t->nconns > (long long)t->max_connections ||
		   (t->max_per_ip && from_ip > (long long)t->max_per_ip);
	hc->next = t->conns;
	if (t->conns)
		t->conns->prev = hc;
	t->conns = hc;
	pthread_mutex_unlock(&t->mutex);
	return hc;
}

void http_conns_close(http_conns *t, http_conn *hc)
{
	if (!hc)
		return;
	pthread_mutex_lock(&t->mutex);
	if (hc->prev)
		hc->prev->next = hc->next;
	else
		t->conns = hc->next;
	if (hc->next)
		hc->next->prev = hc->prev;
	t->nconns--;
	pthread_mutex_unlock(&t->mutex);
	free(hc);
}

void http_conns_mark(http_conns *t, http_conn *hc, http_conn_mark what)
{
	if (!hc)
		return;
	pthread_mutex_lock(&t->mutex);
	if (what == HTTP_CONN_LINE)
		hc->line_seen = 1;
	else if (what == HTTP_CONN_HEADER)
		hc->busy = 1;
	else
		hc->reading = 1;
	pthread_mutex_unlock(&t->mutex);
}

void http_conns_reading_body(http_conns *t, http_conn *hc,
			     long long content_length)
{
	if (!hc)
		return;
	double ms = (double)t->connection_timeout * 1e3;
	if (t->min_send_rate && content_length > 0)
		ms += (double)content_length * 1e3 / (double)t->min_send_rate;
	pthread_mutex_lock(&t->mutex);
	hc->reading = 1;
	hc->read_limit_ms = ms;
	pthread_mutex_unlock(&t->mutex);
}

int http_conns_read_done(http_conns *t, http_conn *hc)
{
	if (!hc)
		return 0;
	pthread_mutex_lock(&t->mutex);
	const int dropped = hc->dropped;
	hc->reading = 0;
	pthread_mutex_unlock(&t->mutex);
	return dropped;
}

int http_conns_refuse(http_conns *t, http_conn *hc)
{
	/* Read without the mutex: `over` is set once, before MHD hands us
	 * the connection. */
	if (!hc || !hc->over)
		return 0;
	pthread_mutex_lock(&t->mutex);
	t->refused++;
	pthread_mutex_unlock(&t->mutex);
	return 1;
}

void http_conns_sending(http_conns *t, http_conn *hc, size_t bytes)
{
	if (!hc || !t->min_send_rate || !t->connection_timeout)
		return;
	pthread_mutex_lock(&t->mutex);
	hc->sending = 1;
	monotonic(&hc->t_send);
	hc->send_limit_ms = (double)t->connection_timeout * 1e3 +
			    (double)bytes * 1e3 / (double)t->min_send_rate;
	pthread_mutex_unlock(&t->mutex);
}

void http_conns_request_done(http_conns *t, http_conn *hc)
{
	if (!hc)
		return;
	pthread_mutex_lock(&t->mutex);
	hc->busy = 0;
	hc->reading = 0;
	hc->read_limit_ms = 0;
	hc->sending = 0;
	hc->line_seen = 0;
	monotonic(&hc->t_mark);
	pthread_mutex_unlock(&t->mutex);
}

int http_conns_any_busy(http_conns *t)
{
	int busy = 0;
	pthread_mutex_lock(&t->mutex);
	for (const http_conn *c = t->conns; c && !busy; c = c->next)
		busy = c->busy && !c->dropped;
	pthread_mutex_unlock(&t->mutex);
	return busy;
}

void http_conns_counters(http_conns *t, http_counters *c)
{
	pthread_mutex_lock(&t->mutex);
	c->open = t->nconns;
	c->refused = t->refused;
	c->timed_out = t->timed_out;
	c->slow_readers = t->slow_readers;
	pthread_mutex_unlock(&t->mutex);
}

int http_socket_gone(int fd)
{
	if (fd < 0)
		return 0;
	struct pollfd pfd = {.fd = fd, .events = POLLRDHUP};
	int n = poll(&pfd, 1, 0);
	if (n < 0)
		return errno == EBADF;
	return n > 0 &&
	       (pfd.revents & (POLLRDHUP | POLLHUP | POLLERR | POLLNVAL));
}

void http_conns_client(const http_conn *hc, unsigned char client[17])
{
	if (!hc || !hc->family)
		return;
	client[0] = (unsigned char)hc->family;
	memcpy(client + 1, hc->ip, sizeof hc->ip);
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
	http_conns *t = arg;
	const double limit_ms = (double)t->connection_timeout * 1e3;
	pthread_mutex_lock(&t->mutex);
	while (!t->reaper_stop) {
		struct timespec until;
		clock_gettime(CLOCK_REALTIME, &until);
		until.tv_nsec += 200000000L;
		if (until.tv_nsec >= 1000000000L) {
			until.tv_sec++;
			until.tv_nsec -= 1000000000L;
		}
		pthread_cond_timedwait(&t->reaper_cv, &t->mutex, &until);
		if (t->reaper_stop)
			break;
		for (http_conn *c = t->conns; c; c = c->next) {
			if (c->dropped || c->fd < 0)
				continue;
			if (c->busy && !c->reading) {
				/* Being answered: left alone unless its reply
				 * has had its time to be sent. Then only shut
				 * down (MHD is writing: no bytes of ours). */
				if (!c->sending || http_ms_since(&c->t_send) <
						       c->send_limit_ms)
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
				t->slow_readers++;
				continue;
			}
			if (http_ms_since(&c->t_mark) <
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
			t->timed_out++;
		}
	}
	pthread_mutex_unlock(&t->mutex);
	return NULL;
}

void http_conns_start_reaper(http_conns *t)
{
	if (t->connection_timeout &&
	    pthread_create(&t->reaper, NULL, reaper_main, t) == 0)
		t->reaper_started = 1;
	else if (t->connection_timeout)
		fprintf(stderr, "cuboidd: no request-timeout thread; only the "
				"idle timeout applies\n");
}

void http_conns_stop_reaper(http_conns *t)
{
	if (!t->reaper_started)
		return;
	pthread_mutex_lock(&t->mutex);
	t->reaper_stop = 1;
	pthread_cond_signal(&t->reaper_cv);
	pthread_mutex_unlock(&t->mutex);
	pthread_join(t->reaper, NULL);
}
