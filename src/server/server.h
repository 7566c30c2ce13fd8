/*
 * server.h - cuboidd as a library: options, start, graceful shutdown.
 * main.c is only flags and signals around these calls, so tests can
 * check option parsing without starting a process.
 */
#ifndef CUBOIDD_SERVER_H
#define CUBOIDD_SERVER_H

#include <stddef.h>
#include <stdio.h>

typedef struct server_options {
	const char *listen;  /* numeric address, default 127.0.0.1 */
	int port;	     /* default 8080; 0 = ephemeral */
	const char *volumes; /* directory, default "volumes" */
	const char *web;     /* viewer files, default "web" */
	int threads;	     /* render threads, default online cores */
	int workers;	     /* frames rendered at once, 0 = threads */
	int queue;	     /* frames that may wait, default 64 */
	long max_pixels;     /* w * h limit, default 4096 * 4096 */
	int http_threads;    /* libmicrohttpd polling threads, default 2 */
	int timeout_s;	     /* idle connection timeout, default 15 */
	int max_conns;	     /* total connections, default 1024 */
	int max_per_ip;	     /* per client address, default 256 */
	long max_uri;	     /* request target bytes, default 4096 */
	long max_header;     /* request header bytes, default 8192 */
	int deadline_ms;     /* per frame, request to reply; 0 = none */
	long long max_volume_bytes; /* all volumes together; 0 = 3/4 of RAM */
	/* The frame budget (frames.c): bytes of frames in flight, from
	 * admission to the reply's last byte; 0 = 1/16 of RAM, at least
	 * two of the largest frames. */
	long long max_response_bytes;
	long long max_response_bytes_per_ip; /* 0 = 3/4 of it */
	int max_frames_per_ip;		     /* waiting or rendering; 0 = 3/4 of
						(queue + workers), at least 1 */
	long min_send_rate; /* reply bytes/s; default 65536; 0 = none */
	int drain_ms; /* SIGTERM: unready but serving this long, default 3000 */
	/* the admin routes' bearer token is read from this file at start;
	 * NULL: no admin routes (they are 404) */
	const char *admin_token_file;
	long long max_upload_bytes; /* PUT /volumes/NAME; default 1 GiB */
	int quiet;		    /* no access log */
} server_options;

/* Fills the defaults above (threads from the online CPU count). */
void server_options_default(server_options *o);

/*
 * Parses argv (argv[0] is the program) into o, which should hold the
 * defaults. Returns 0 to run, 1 when --help was asked (usage printed to
 * out), or 2 on a bad flag with a one-line message in err.
 */
int server_options_parse(server_options *o, int argc, char **argv, FILE *out,
			 char *err, size_t errlen);

typedef struct server server;

/*
 * Loads the volumes, starts the render workers and the HTTP daemon.
 * Progress and per-volume results go to log. Returns NULL with err set
 * when the server cannot run (unreadable volume directory, port taken).
 */
server *server_start(const server_options *o, FILE *log, char *err,
		     size_t errlen);

/* The bound port (useful with port 0). */
int server_port(const server *s);

/* Rescans the volume directory in the background (as POST /admin/reload
 * does): new files load, changed ones reload, removed ones are dropped.
 * Returns at once. For SIGHUP. */
void server_reload(server *s);

/*
 * Begins a drain: from now on /readyz answers 503 ("draining") and
 * /metrics says cuboid_draining 1, so a load balancer's health check takes
 * the server out of rotation, while every request, frames included, is
 * still served as before. Idempotent; server_shutdown() ends it.
 */
void server_drain(server *s);

/*
 * Graceful stop: stop accepting, answer queued frames with 503, let the
 * frames in flight finish, resume every suspended connection, stop the
 * daemon, drain the pool and free everything (s is gone after).
 */
void server_shutdown(server *s);

#endif /* CUBOIDD_SERVER_H */
