/*
 * slab_pipeline.h - one frame of one volume across MPI ranks, byte for
 * byte cb_render's image: the band pipeline of docs/SCALING.md ("One
 * volume across MPI ranks"), shared by cuboid-render-mpi and cuboidd-mpi
 * so that there is one copy of it.
 *
 * Every rank of comm calls slabpipe_frame with the same parameters and
 * its own slab [z0, z1) of the volume; rank 0 ends with the pixels. A
 * frame is one or two sweeps (cb_slab_directions): up, the ray states
 * pass rank 0, 1, .., K-1; down, K-1, .., 0; each rank renders its slab's
 * part of every ray of the sweep (cb_render_slab) between receiving the
 * states and sending them on, band of rows by band, so that the ranks of
 * a sweep work at once on different bands.
 *
 * Waits. By default a wait is MPI_Wait (the offline tool). A server sets
 * poll: every wait is MPI_Test with a short sleep between tests (Open
 * MPI's blocking waits keep a core busy), calls idle between tests (a
 * worker answers rank 0's pings there), and gives up at deadline_ms.
 */
#ifndef CUBOID_SLAB_PIPELINE_H
#define CUBOID_SLAB_PIPELINE_H

#include <mpi.h>

#include "cuboid.h"
#include "cuboid_slab.h"

/* What a rank measured over a frame. */
typedef struct slabpipe_times {
	double render_ms, wait_ms; /* cb_render_slab; receiving */
	double sent_bytes;	   /* ray state sent */
	long long slab_rays;	   /* rays with samples in the slab */
} slabpipe_times;

typedef struct slabpipe_job {
	MPI_Comm comm;
	int rank, size, nz, z0, z1;
	int band, bands; /* rows per band; bands per frame (slabpipe_size) */
	const cb_volume *vol;
	const cb_render_params *p;
	const cb_parallel_for *pf;
	uint8_t *rgb; /* rank 0: width * height * 3, the caller's */
	/* waits (see the top): poll with MPI_Test; give up at deadline_ms
	 * (slabpipe_now_ms; 0: never); idle(idle_ctx) between tests */
	int poll;
	double deadline_ms;
	void (*idle)(void *ctx);
	void *idle_ctx;
	/* the outcome: the first cb_render_slab error (the pipeline goes on
	 * after one, so that no other rank waits for states that never
	 * come); the rank a wait gave up on, -1 */
	int rc;
	cb_error err;
	int late_rank;
	/* buffers, grown by slabpipe_size and kept across frames */
	size_t cap_pixels;
	int cap_bands, dense;
	float *state;	    /* width * height * 4 */
	MPI_Request *reqs;  /* two per band */
	MPI_Request *freqs; /* the same for the final stream */
	/* sparse exchange (the default; NULL: dense): per pixel whether
	 * the state leaving this rank's pass carries samples (cb_slab's
	 * carried_out), the states of those packed, and a received band's
	 * mask and states */
	uint8_t *carried, *rmask, *fmask;
	float *pack, *rpack, *fpack; /* f: the final stream's own, which
					the down sweep does not overwrite */
} slabpipe_job;

/* Milliseconds on the monotonic clock. */
double slabpipe_now_ms(void);

/*
 * Sizes j's buffers for a width x height frame in bands of band rows (0
 * or >= height: one band), every ray state sent when dense, else only
 * those that carry samples. Buffers only grow (a server's timed-out
 * frame may still have requests on them). 0, or -1 out of memory.
 */
int slabpipe_size(slabpipe_job *j, int width, int height, int band, int dense);

/* Frees j's buffers (not rgb). */
void slabpipe_free(slabpipe_job *j);

/*
 * One frame of j->p on every rank of j->comm (see the top); j->rc and
 * j->err hold a render error of this rank. Returns 0, or -1 when a wait
 * passed j->deadline_ms (j->late_rank: the rank it waited on); the
 * frame's requests may then still be pending on j's buffers.
 */
int slabpipe_frame(slabpipe_job *j, slabpipe_times *t);

#endif /* CUBOID_SLAB_PIPELINE_H */
