/*
 * server_mpi_internal.h - what the three files of cuboidd --mpi's backend
 * share (server_mpi.c: rank 0's frames, waits and life;
 * server_mpi_load.c: the loads, on every rank; server_mpi_worker.c: the
 * other ranks' loop). Not for the server: server_mpi.h is its interface.
 */
#ifndef CUBOIDD_SERVER_MPI_INTERNAL_H
#define CUBOIDD_SERVER_MPI_INTERNAL_H

#include "mpi/server_mpi.h"

#include "cuboid_pool.h"
#include "cuboid_slab.h"
#include "mpi/slab_pipeline.h"
#include "server/catalog.h"
#include "server/stats.h"

#include <pthread.h>
#include <stdatomic.h>

/* Message tags beside the pipeline's (0..3). */
enum { TAG_CMD = 10, TAG_REPLY = 11, TAG_PING = 12, TAG_PONG = 13 };

/* How long rank 0 waits for pongs after a frame's timeout, and how long a
 * worker sleeps between polls when idle. */
#define PING_MS 1000
#define IDLE_NS 500000L
/* How often rank 0 checks between frames that every worker answers. */
#define HEARTBEAT_MS 1000

/* What a worker sends back after each frame. */
typedef struct reply {
	long long seq;
	int rc;	 /* cb_render_slab's code, or CB_E_INVALID: not rendered */
	int cut; /* 1: tiles left out at the frame's deadline */
	double render_ms, wait_ms, sent_bytes;
	long long slab_rays;
	char message[256];
} reply;

struct mpi_server {
	MPI_Comm comm;
	int rank, size, provided;
	int halo, timeout_ms, band, threads;
	/* one frame on the ranks at a time; and the numbers /stats reads
	 * (never held across an MPI call) */
	pthread_mutex_t frame_mu, stats_mu;
	atomic_int broken;
	char reason[256]; /* under stats_mu */
	long long seq, ping_id;
	/* the heartbeat thread (rank 0): a hung rank is found between
	 * frames too */
	pthread_t beat;
	int beating;
	atomic_int stop_beat;
	slabpipe_job job; /* rank 0's, or a worker's: buffers kept */
	char *cmd;	  /* the last command (its sends may be pending) */
	size_t cmd_cap;
	MPI_Request *reqs;	/* size: a request per rank */
	reply *replies;		/* size */
	long long *pongs;	/* size */
	MPI_Request *ping_reqs; /* 2 * size: a ping's sends, then its
				   receives (kept: a send to a stopped rank
				   may stay pending) */
	stats_mpi_rank *ranks;
	stats_mpi_slab *slabs; /* nvols * size: volume v, rank r at v*size+r */
	int nvols, cap_vols;
	long long frames, failed;
	server_backend be;
};

/* Every rank at the same step: kind (1 a file, 0 the end of the listing)
 * and h (the file's hash) the same everywhere. Aborts the job when not:
 * collectives paired across different files would mix volumes.
 * Collective. */
void mpi_server__agree(mpi_server *m, int kind, int h, const char *what);

/* catalog_loader of every rank (server_mpi_load.c); collective: every
 * rank calls it for the same files in the same order. */
int mpi_server__slab_load(void *self, const char *path, const char *series,
			  const char *name, const cb_load_options *lo,
			  cb_volume **out, cb_error *err);

/* A worker: answers every ping from rank 0 waiting now (idle or in a
 * frame: rank 0 asks who still answers). */
void mpi_server__answer_pings(void *self);

/* Sets m's job up for a frame of p on vol, this rank's slab, its
 * buffers grown to the frame. 0, or -1 out of memory. */
int mpi_server__job_for(mpi_server *m, const cb_volume *vol,
			const cb_render_params *p, const cb_parallel_for *pf);

#endif
