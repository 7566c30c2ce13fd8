/*
 * slab_pipeline.c - the band pipeline of a frame across MPI ranks (see
 * slab_pipeline.h; docs/SCALING.md, "One volume across MPI ranks").
 */
#include "mpi/slab_pipeline.h"

#include <stdlib.h>
#include <string.h>
#include <time.h>

/* The message streams between two ranks (MPI tags, two each: the mask
 * and the states): a sweep's states, and an up sweep's last states sent
 * straight to rank 0. MPI keeps each stream's messages in order. */
enum { STREAM_SWEEP = 0, STREAM_FINAL = 2 };

double slabpipe_now_ms(void)
{
	struct timespec ts;
	clock_gettime(CLOCK_MONOTONIC, &ts);
	return (double)ts.tv_sec * 1e3 + (double)ts.tv_nsec / 1e6;
}

/* Waits for n requests (exchanged with rank peer): MPI_Waitall, or with
 * poll MPI_Testall every 50 us, idle between, until the deadline.
 * 0, or -1 at the deadline (late_rank = peer). */
static int wait_all(slabpipe_job *j, int n, MPI_Request *r, MPI_Status *st,
		    int peer)
{
	if (!j->poll) {
		MPI_Waitall(n, r, st ? st : MPI_STATUSES_IGNORE);
		return 0;
	}
	const struct timespec nap = {0, 50000};
	for (;;) {
		int done = 0;
		MPI_Testall(n, r, &done, st ? st : MPI_STATUSES_IGNORE);
		if (done)
			return 0;
		if (j->deadline_ms > 0 && slabpipe_now_ms() > j->deadline_ms) {
			j->late_rank = peer;
			return -1;
		}
		if (j->idle)
			j->idle(j->idle_ctx);
		nanosleep(&nap, NULL);
	}
}

/* Band b's rows: [*row0, *row0 + *rows). */
static void band_rows(const slabpipe_job *j, int b, int *row0, int *rows)
{
	const int h = j->p->camera.height;
	*row0 = b * j->band;
	*rows = h - *row0 < j->band ? h - *row0 : j->band;
}

/* Band b's states: the frame's, from its first row on. */
static float *band_state(const slabpipe_job *j, int b, int *count)
{
	int row0, rows;
	band_rows(j, b, &row0, &rows);
	*count = rows * j->p->camera.width * 4;
	return j->state + (size_t)row0 * (size_t)j->p->camera.width * 4;
}

/* One pass of cb_render_slab over band b of this rank's slab; an error
 * is kept (the first) and the states go on as they are. */
static void pass(slabpipe_job *j, int b, int dir, int carried, int last,
		 slabpipe_times *t)
{
	cb_slab s = {.z0 = j->z0, .z1 = j->z1, .direction = dir};
	band_rows(j, b, &s.row0, &s.rows);
	int count;
	s.state_out = band_state(j, b, &count);
	s.state_in = carried ? s.state_out : NULL;
	if (j->carried)
		s.carried_out =
		    j->carried + (size_t)s.row0 * j->p->camera.width;
	s.rgb = last ? j->rgb + (size_t)s.row0 * j->p->camera.width * 3 : NULL;
	cb_render_stats st;
	cb_error err = {0};
	const double t0 = slabpipe_now_ms();
	int rc = cb_render_slab(j->vol, j->p, j->pf, &s, &st, &err);
	t->render_ms += slabpipe_now_ms() - t0;
	if (rc) {
		if (!j->rc) {
			j->rc = rc;
			j->err = err;
		}
		return;
	}
	t->slab_rays += st.rays;
}

/* Band b's states from rank from: all of them (dense), or the mask and
 * the states it marks, unpacked into place (the others are not read).
 * 0, or -1 at the deadline. */
static int recv_band(slabpipe_job *j, int b, int from, int stream,
		     slabpipe_times *t)
{
	int count;
	float *at = band_state(j, b, &count);
	const double t0 = slabpipe_now_ms();
	MPI_Request r[2];
	MPI_Status st[2];
	if (!j->carried) {
		MPI_Irecv(at, count, MPI_FLOAT, from, stream, j->comm, r);
		int rc = wait_all(j, 1, r, st, from);
		t->wait_ms += slabpipe_now_ms() - t0;
		return rc;
	}
	const int pixels = count / 4;
	MPI_Irecv(j->rmask, pixels, MPI_BYTE, from, stream, j->comm, &r[0]);
	MPI_Irecv(j->rpack, count, MPI_FLOAT, from, stream + 1, j->comm, &r[1]);
	int rc = wait_all(j, 2, r, st, from);
	t->wait_ms += slabpipe_now_ms() - t0;
	if (rc)
		return rc;
	int got;
	MPI_Get_count(&st[1], MPI_FLOAT, &got);
	int n = 0;
	for (int i = 0; i < pixels && n + 4 <= got; i++)
		if (j->rmask[i]) {
			memcpy(at + (size_t)i * 4, j->rpack + n,
			       4 * sizeof *at);
			n += 4;
		}
	return 0;
}

/* Sends band b on without waiting (the rank goes on to the next band):
 * all its states, or the mask of the carried ones and those packed;
 * send_wait before its states change again. */
static void send_band(const slabpipe_job *j, int b, int to, int stream,
		      slabpipe_times *t)
{
	int count;
	float *at = band_state(j, b, &count);
	const int final = stream == STREAM_FINAL;
	MPI_Request *req = final ? &j->freqs[2 * b] : &j->reqs[2 * b];
	if (!j->carried) {
		MPI_Isend(at, count, MPI_FLOAT, to, stream, j->comm, req);
		t->sent_bytes += (double)count * sizeof(float);
		return;
	}
	const int pixels = count / 4;
	const size_t first = (size_t)(at - j->state) / 4;
	uint8_t *mask = j->carried + first;
	float *pack = (final ? j->fpack : j->pack) + first * 4;
	if (final) {
		memcpy(j->fmask + first, mask, (size_t)pixels);
		mask = j->fmask + first;
	}
	int n = 0;
	for (int i = 0; i < pixels; i++)
		if (mask[i]) {
			memcpy(pack + n, at + (size_t)i * 4, 4 * sizeof *at);
			n += 4;
		}
	MPI_Isend(mask, pixels, MPI_BYTE, to, stream, j->comm, req);
	MPI_Isend(pack, n, MPI_FLOAT, to, stream + 1, j->comm, req + 1);
	t->sent_bytes += (double)pixels + (double)n * sizeof(float);
}

static int send_wait(slabpipe_job *j, MPI_Request *reqs, int to,
		     slabpipe_times *t)
{
	const double t0 = slabpipe_now_ms();
	int rc = wait_all(j, 2 * j->bands, reqs, NULL, to);
	t->wait_ms += slabpipe_now_ms() - t0;
	return rc;
}

/*
 * One frame: the sweeps in order, band by band, so that rank r renders
 * band b while rank r + 1 (or r - 1) renders band b - 1 (a pipeline);
 * rank 0 ends with the pixels. The up sweep's last states go to rank 0
 * straight from rank K-1 (sparse), or with the down sweep (dense: every
 * state rides along).
 */
int slabpipe_frame(slabpipe_job *j, slabpipe_times *t)
{
	const int dirs = cb_slab_directions(j->vol, j->p);
	const int r = j->rank, k = j->size, up_only = !(dirs & CB_SLAB_DOWN);
	/* the up sweep's last states straight to rank 0 */
	const int direct = k > 1 && (up_only || j->carried);
	int carried = 0;
	j->rc = 0;
	j->late_rank = -1;
	for (int b = 0; b < 2 * j->bands; b++)
		j->reqs[b] = j->freqs[b] = MPI_REQUEST_NULL;
	if (dirs & CB_SLAB_UP) {
		for (int b = 0; b < j->bands; b++) {
			if (r > 0 && recv_band(j, b, r - 1, STREAM_SWEEP, t))
				return -1;
			pass(j, b, CB_SLAB_UP, r > 0, 0, t);
			if (r < k - 1)
				send_band(j, b, r + 1, STREAM_SWEEP, t);
			else if (direct)
				send_band(j, b, 0, STREAM_FINAL, t);
		}
		/* the final stream waits below */
		if (send_wait(j, j->reqs, r + 1, t))
			return -1;
		carried = r == k - 1;
	}
	if (!up_only) {
		for (int b = 0; b < j->bands; b++) {
			if (r < k - 1 &&
			    recv_band(j, b, r + 1, STREAM_SWEEP, t))
				return -1;
			if (r == 0 && direct && (dirs & CB_SLAB_UP) &&
			    recv_band(j, b, k - 1, STREAM_FINAL, t))
				return -1;
			pass(j, b, CB_SLAB_DOWN, carried || r < k - 1, r == 0,
			     t);
			if (r > 0)
				send_band(j, b, r - 1, STREAM_SWEEP, t);
		}
		if (send_wait(j, j->reqs, r - 1, t) ||
		    send_wait(j, j->freqs, 0, t))
			return -1;
		return 0;
	}
	if (send_wait(j, j->freqs, 0, t))
		return -1;
	if (r != 0)
		return 0;
	/* rank 0 resolves the up sweep's states: an empty slab at the top
	 * (no samples) */
	slabpipe_job top = *j;
	top.z0 = top.z1 = j->nz;
	for (int b = 0; b < j->bands; b++) {
		if (k > 1 && recv_band(&top, b, k - 1, STREAM_FINAL, t)) {
			j->late_rank = top.late_rank;
			return -1;
		}
		pass(&top, b, CB_SLAB_UP, 1, 1, t);
	}
	if (top.rc && !j->rc) {
		j->rc = top.rc;
		j->err = top.err;
	}
	return 0;
}

int slabpipe_size(slabpipe_job *j, int width, int height, int band, int dense)
{
	const size_t pixels = (size_t)width * (size_t)height;
	j->band = band > 0 && band < height ? band : height;
	j->bands = (height + j->band - 1) / j->band;
	if (j->state && dense == j->dense && pixels <= j->cap_pixels &&
	    j->bands <= j->cap_bands)
		return 0;
	if (j->state && dense != j->dense)
		return -1; /* one kind of exchange per job */
	/* grow: never free what a pending request may still use (a
	 * server's timed-out frame); the old buffers leak then, once */
	const size_t cap = pixels > j->cap_pixels ? pixels : j->cap_pixels;
	const int cap_b = j->bands > j->cap_bands ? j->bands : j->cap_bands;
	slabpipe_job n = *j;
	n.state = malloc(cap * 4 * sizeof *n.state);
	n.reqs = malloc((size_t)cap_b * 2 * sizeof *n.reqs);
	n.freqs = malloc((size_t)cap_b * 2 * sizeof *n.freqs);
	n.carried = n.rmask = n.fmask = NULL;
	n.pack = n.rpack = n.fpack = NULL;
	if (!dense) {
		n.carried = malloc(cap);
		n.rmask = malloc(cap);
		n.fmask = malloc(cap);
		n.pack = malloc(cap * 4 * sizeof *n.pack);
		n.rpack = malloc(cap * 4 * sizeof *n.rpack);
		n.fpack = malloc(cap * 4 * sizeof *n.fpack);
	}
	if (!n.state || !n.reqs || !n.freqs ||
	    (!dense && (!n.carried || !n.rmask || !n.fmask || !n.pack ||
			!n.rpack || !n.fpack))) {
		slabpipe_free(&n);
		return -1;
	}
	if (j->late_rank < 0)
		slabpipe_free(j);
	n.cap_pixels = cap;
	n.cap_bands = cap_b;
	n.dense = dense;
	*j = n;
	return 0;
}

void slabpipe_free(slabpipe_job *j)
{
	free(j->fpack);
	free(j->rpack);
	free(j->pack);
	free(j->fmask);
	free(j->rmask);
	free(j->carried);
	free(j->freqs);
	free(j->reqs);
	free(j->state);
	j->fpack = j->rpack = j->pack = NULL;
	j->fmask = j->rmask = j->carried = NULL;
	j->freqs = j->reqs = NULL;
	j->state = NULL;
	j->cap_pixels = 0;
	j->cap_bands = 0;
}
