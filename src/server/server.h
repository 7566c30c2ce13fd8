/*
 * server.h - cuboidd as a library: options, start, graceful shutdown.
 * main.c is only flags and signals around these calls, so tests can
 * check option parsing without starting a process.
 */
#ifndef CUBOIDD_SERVER_H
#define CUBOIDD_SERVER_H

#include "cuboid.h"

#include <stddef.h>
#include <stdint.h>
#include <stdio.h>

struct stats_mpi;

/*
 * How the server renders a frame and loads a volume: the library in this
 * process (server_options.backend NULL), or another backend (cuboidd
 * --mpi: src/mpi/server_mpi.c, every frame across MPI ranks). Every
 * member but self may be NULL: the in-process behaviour. Called from any
 * thread; the backend serialises what it must.
 */
typedef struct server_backend {
	void *self;
	/* loads one volume (catalog_loader's contract, catalog.h) */
	int (*load)(void *self, const char *path, const char *series,
		    const char *name, const cb_load_options *lo,
		    cb_volume **out, cb_error *err);
	/* a frame the backend cannot render at all: its HTTP status (4xx)
	 * with msg set; 0 to go on */
	int (*check)(void *self, const cb_render_params *p, char *msg,
		     size_t len);
	/* the volumes are loaded (every load call made), before the server
	 * takes its first request: a backend that pairs its loads across
	 * processes ends that phase here */
	void (*loaded)(void *self);
	/* cb_render's work: renders p of vol (served as volume) into rgb
	 * with the frame's pf, which stops at the frame's deadline, left_ms
	 * from now (0 or less: none, so a deadline already passed comes as
	 * a small positive left_ms; the backend stops its other processes
	 * there too); 0 with *rs set (the MPI backend sets rays only), or the
	 * reply's HTTP status (400 bad parameters, 500 a render error, 503
	 * unavailable, 504 stopped at the deadline elsewhere) with
	 * err->message set */
	int (*render)(void *self, const char *volume, const cb_volume *vol,
		      const cb_render_params *p, const cb_parallel_for *pf,
		      double left_ms, uint8_t *rgb, cb_render_stats *rs,
		      cb_error *err);
	/* 1 with why set when no frame can be rendered any more (frames get
	 * 503 at once, /readyz fails), else 0 */
	int (*broken)(void *self, char *why, size_t len);
	/* the backend's own numbers for /stats and /metrics, one malloc'd
	 * block the caller frees, or NULL */
	struct stats_mpi *(*snapshot)(void *self);
	/* NULL, or why the volume set is fixed at start-up: rescans
	 * (SIGHUP, POST /admin/reload) and uploads are refused with 409 */
	const char *fixed_volumes;
} server_backend;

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
	/* --mpi (cuboidd-mpi, docs/SCALING.md): the slices each rank holds
	 * either side of its slab, and the bound on every wait of rank 0 in
	 * a frame (0: --deadline-ms + 5000) */
	int mpi;
	int mpi_halo;
	int mpi_timeout_ms;
	const server_backend *backend; /* NULL: cb_render in this process */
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

/* What a flag takes: nothing (sets its int field to 1), a non-empty
 * string (its const char * field points into argv), a whole number in
 * lo..hi (its int, long or long long field), or --help. */
typedef enum server_flag_kind {
	SERVER_FLAG_SWITCH,
	SERVER_FLAG_TEXT,
	SERVER_FLAG_NUMBER,
	SERVER_FLAG_HELP
} server_flag_kind;

/* One row of cuboidd's flag table (options.c), which the parser, the
 * usage text and the tests read. */
typedef struct server_flag {
	const char *name; /* "--port" */
	const char *arg;  /* the value's name in the usage, NULL: none */
	server_flag_kind kind;
	size_t offset, size; /* the server_options field it sets */
	long long lo, hi;    /* SERVER_FLAG_NUMBER: the range */
	const char *help;    /* usage lines, '\n' between them */
} server_flag;

/* The rows, 0 <= i < server_flag_count(); NULL outside. */
int server_flag_count(void);
const server_flag *server_flag_at(int i);

/* The number row f's field holds in o. */
long long server_flag_number(const server_options *o, const server_flag *f);

/* Writes the usage text (every row of the table) to out. */
void server_options_usage(FILE *out);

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
 * Returns at once: 0, or -1 when the backend fixes the volume set
 * (server_backend.fixed_volumes: nothing is done). For SIGHUP. */
int server_reload(server *s);

/* 1 with why set when the backend can render no more frames (see
 * server_backend.broken), else 0. */
int server_broken(server *s, char *why, size_t len);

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
