/*
 * stats.h - request counters and latency histograms of cuboidd, served
 * as /stats (JSON) and /metrics (Prometheus text format 0.0.4).
 *
 * Latencies go into log-spaced histograms (8 buckets per octave from
 * 1 us to about 2 minutes, so a percentile is within ~5 % of the truth)
 * and, for Prometheus, into a few fixed buckets with round bounds.
 * Recording takes one mutex for a few additions; thread-safe.
 */
#ifndef CUBOIDD_STATS_H
#define CUBOIDD_STATS_H

#include <stddef.h>

typedef struct stats stats;

/* Algorithms are counted by index; names come from the caller. */
#define STATS_MAX_ALGOS 4

/* The latencies recorded per frame. */
enum { STATS_QUEUE, STATS_RENDER, STATS_ENCODE, STATS_TOTAL, STATS_NLAT };

/* One slab a rank holds (cuboidd --mpi): of volume, the slices [z0, z1)
 * it renders, [held_lo, held_hi) it holds (the halo, the border slices
 * -1 and nz) and their resident bytes. */
typedef struct stats_mpi_slab {
	char volume[128];
	int z0, z1, held_lo, held_hi;
	long long resident_bytes;
} stats_mpi_slab;

/* One rank's totals over the frames it took part in. */
typedef struct stats_mpi_rank {
	long long frames;
	double render_ms, wait_ms; /* cb_render_slab; waiting for states */
	double sent_bytes;	   /* ray states sent */
	long long slab_rays;	   /* rays with samples in its slabs */
	long long resident_bytes;  /* its slabs of every volume */
	int nslabs;
	const stats_mpi_slab *slabs;
} stats_mpi_rank;

/* The MPI backend's numbers (server_backend.snapshot). */
typedef struct stats_mpi {
	int ranks, halo, timeout_ms;
	int broken;
	char reason[256]; /* why broken, else "" */
	long long frames, frames_failed;
	const stats_mpi_rank *rank; /* ranks entries */
} stats_mpi;

/* Point-in-time values the caller owns (queue depth and so on). */
typedef struct stats_gauges {
	int queue_depth, queue_capacity, running, workers, threads;
	long long started; /* frames a worker took up since start */
	int volumes_loaded, volumes_failed;
	int draining;
	/* From the HTTP layer: open connections now, and since start those
	 * refused over a connection limit (503) and those dropped for not
	 * sending a complete request in time (slowloris). */
	long long conns_open, conns_refused, conns_timed_out;
	long long conns_slow_readers; /* closed: reply sent too slowly */
	/* The frame budget (admit.h): held now and its limit, and frames
	 * refused over the server-wide budget or a client's share. */
	long long frame_bytes_held, frame_bytes_limit, frames_held;
	long long refused_budget, refused_client_share;
	const stats_mpi *mpi; /* cuboidd --mpi's numbers, else NULL */
} stats_gauges;

/* algo_names[0..nalgos) label the per-algorithm series. NULL when out of
 * memory. */
stats *stats_create(int nalgos, const char *const *algo_names);
void stats_free(stats *s);

/* One finished HTTP request: its status and body bytes. */
void stats_request(stats *s, int status, size_t bytes);

/* One rendered frame: its algorithm index and latencies in ms
 * (queue wait, render, encode, total from request to reply). */
void stats_frame(stats *s, int algo, const double ms[STATS_NLAT]);

/* A frame dropped because its client went away. */
void stats_cancelled(stats *s);

/* A frame stopped by its deadline (--deadline-ms). */
void stats_deadline(stats *s);

/* Value at quantile q (0..1) of the latencies of kind for algo, in ms;
 * 0 when nothing was recorded. */
double stats_quantile(stats *s, int algo, int kind, double q);

/* Renders /stats as a JSON document (malloc'd, NUL-terminated; *len set)
 * or NULL when out of memory. */
char *stats_json(stats *s, const stats_gauges *g, size_t *len);

/* Renders /metrics in the Prometheus text format, as stats_json. */
char *stats_prometheus(stats *s, const stats_gauges *g, size_t *len);

#endif /* CUBOIDD_STATS_H */
