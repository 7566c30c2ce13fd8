/*
 * server_mpi.c - cuboidd --mpi: the MPI render backend of rank 0 and the
 * loop of the other ranks (see server_mpi.h; docs/SCALING.md, "The
 * server across MPI ranks"). The only server file that touches MPI.
 *
 * Volumes. Every rank runs the catalog's own listing of the directory
 * (catalog_load_with, the same code, sorted): no list to send, and a
 * rank loads each file in the same order as rank 0. Each load begins
 * with a collective check that every rank is at the same file (a rank
 * whose listing differs aborts the job with a message, rather than pair
 * the wrong collectives); a raw, NIfTI or NRRD file is read for its slab
 * and halo only (cb_volume_probe, cb_load_options.slices_set), and so
 * is the one series of a DICOM directory (only the slices that hold the
 * slab are decoded); a series named in a directory of several is loaded
 * whole and then cut (cb_volume_keep_slices), as cuboid-render-mpi
 * does. The ranks then
 * agree on success, add up their histograms over their own slices (not
 * the halo) into the whole volume's, from which the value range (MIP's
 * stop) follows, and rank 0 gathers each rank's slab and resident bytes.
 *
 * Frames. One frame on the ranks at a time (frame_mu): rank 0 sends each
 * worker a command, the volume's name and the parameters as canonical
 * text (cb_render_params_format, which cb_render_params_set_list reads
 * back: the table's one parser), then runs the band pipeline of
 * slab_pipeline.h with them; each worker answers with its times and any
 * render error. The command carries the time left to the frame's
 * --deadline-ms: every rank leaves out the tiles it reaches past it (as
 * rank 0's own frame does), so a frame that is merely slow ends as a 504
 * on every rank at about the same time. Every wait of rank 0 is bounded
 * by --mpi-timeout-ms from the frame's start, well past that. Past it rank 0
 * pings every worker (a worker answers pings while it waits, idle or in a
 * frame) to name the ranks that do not answer, answers 503, marks itself broken
 * (every later frame 503 at once, /readyz 503) and sends itself SIGTERM:
 * main drains (--drain-ms) and mpi_server_finish ends the job with
 * MPI_Abort.
 */
#include "mpi/server_mpi.h"

#include "cuboid_pool.h"
#include "cuboid_slab.h"
#include "mpi/slab_pipeline.h"
#include "server/catalog.h"
#include "server/stats.h"

#include <pthread.h>
#include <signal.h>
#include <stdatomic.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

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

/* ---- the loads, on every rank ------------------------------------------ */

/* Every rank at the same step: kind (1 a file, 0 the end of the listing)
 * and h (the file's hash) the same everywhere. Aborts the job when not:
 * collectives paired across different files would mix volumes. */
static void agree(mpi_server *m, int kind, int h, const char *what)
{
	int v[4] = {kind, -kind, h, -h};
	MPI_Allreduce(MPI_IN_PLACE, v, 4, MPI_INT, MPI_MAX, m->comm);
	if (v[0] == -v[1] && v[2] == -v[3])
		return;
	fprintf(stderr,
		"cuboidd: rank %d: the ranks list different volume files "
		"(at %s): every rank must see the same --volumes directory; "
		"ending the job\n",
		m->rank, what);
	MPI_Abort(m->comm, 2);
}

static int name_hash(const char *path, const char *series)
{
	const char *base = strrchr(path, '/');
	uint64_t h = catalog_hash(CATALOG_HASH_SEED, base ? base + 1 : path,
				  strlen(base ? base + 1 : path));
	h = catalog_hash(h, series, strlen(series));
	return (int)(h & 0x3fffffff) + 1;
}

/* Loads this rank's slab of path and its halo: a file or a directory of
 * one DICOM series with headers to probe (cb_volume_probe) as a slab, a
 * named series of a directory (no probe takes a series) whole and then
 * cut. Sets *z0, *z1. */
static int load_own(const mpi_server *m, const char *path, const char *series,
		    const char *name, const cb_load_options *lo_in,
		    cb_volume **out, int *z0, int *z1, cb_error *err)
{
	cb_load_options lo = *lo_in;
	int dims[3];
	cb_error ignored = {0};
	*out = NULL;
	if (!series[0] && cb_volume_probe(path, &lo, dims, &ignored) == CB_OK) {
		cb_slab_bounds(dims[2], m->size, m->rank, z0, z1);
		lo.slices_set = 1;
		lo.slice_lo = *z0 - m->halo;
		lo.slice_hi = *z1 + m->halo;
		return cb_volume_load(path, &lo, out, err);
	}
	int rc = series[0] ? cb_dicom_load(path, series, name, &lo, out, err)
			   : cb_volume_load(path, &lo, out, err);
	if (rc)
		return rc;
	cb_slab_bounds((*out)->dims[2], m->size, m->rank, z0, z1);
	rc = cb_volume_keep_slices(*out, *z0 - m->halo, *z1 + m->halo, err);
	if (rc) {
		cb_volume_free(*out);
		*out = NULL;
	}
	return rc;
}

/* Rank 0 keeps each rank's slab of the volume just loaded. */
static void keep_slabs(mpi_server *m, const char *name, const long long *info)
{
	pthread_mutex_lock(&m->stats_mu);
	if (m->nvols == m->cap_vols) {
		int cap = m->cap_vols ? 2 * m->cap_vols : 8;
		stats_mpi_slab *n = realloc(
		    m->slabs, (size_t)cap * (size_t)m->size * sizeof *n);
		if (!n) {
			pthread_mutex_unlock(&m->stats_mu);
			return; /* /stats then lacks it; the frames do not */
		}
		m->slabs = n;
		m->cap_vols = cap;
	}
	for (int r = 0; r < m->size; r++) {
		stats_mpi_slab *s = &m->slabs[m->nvols * m->size + r];
		const long long *k = info + 5 * r;
		snprintf(s->volume, sizeof s->volume, "%s", name);
		s->z0 = (int)k[0];
		s->z1 = (int)k[1];
		s->held_lo = (int)k[2];
		s->held_hi = (int)k[3];
		s->resident_bytes = k[4];
		m->ranks[r].resident_bytes += k[4];
	}
	m->nvols++;
	pthread_mutex_unlock(&m->stats_mu);
}

/* catalog_loader of every rank (see the top); collective: every rank
 * calls it for the same files in the same order. */
static int slab_load(void *self, const char *path, const char *series,
		     const char *name, const cb_load_options *lo,
		     cb_volume **out, cb_error *err)
{
	mpi_server *m = self;
	agree(m, 1, name_hash(path, series), path);
	int z0 = 0, z1 = 0;
	cb_volume *v = NULL;
	int rc = load_own(m, path, series, name, lo, &v, &z0, &z1, err);
	/* the first rank that failed, and the dims (the same everywhere) */
	int d[7] = {rc ? -m->rank : -m->size};
	for (int i = 0; i < 3; i++) {
		d[1 + i] = v ? v->dims[i] : 0;
		d[4 + i] = v ? -v->dims[i] : 0;
	}
	MPI_Allreduce(MPI_IN_PLACE, d, 7, MPI_INT, MPI_MAX, m->comm);
	const int failed = -d[0];
	if (failed < m->size) {
		/* every rank fails it, with that rank's message */
		char msg[sizeof err->message];
		snprintf(msg, sizeof msg, "%s", err->message);
		MPI_Bcast(msg, (int)sizeof msg, MPI_CHAR, failed, m->comm);
		cb_volume_free(v);
		*out = NULL;
		int code = rc ? rc : CB_E_IO;
		MPI_Bcast(&code, 1, MPI_INT, failed, m->comm);
		return cb_error_set(err, code, "rank %d: %.200s", failed, msg);
	}
	if (d[1] != -d[4] || d[2] != -d[5] || d[3] != -d[6]) {
		cb_volume_free(v);
		*out = NULL;
		return cb_error_set(err, CB_E_INVALID,
				    "%s: the ranks read different dims", path);
	}
	/* the whole volume's histogram: each rank's own slices, added */
	uint64_t h[256];
	if (cb_volume_histogram_slices(v, z0, z1, h, NULL) != CB_OK) {
		/* load_own kept [z0, z1): a bug if not; every rank must
		 * take part in the sum, so the job ends rather than this
		 * load */
		fprintf(stderr,
			"cuboidd: rank %d: %s: slab %d..%d not held "
			"(slices %d..%d)\n",
			m->rank, path, z0, z1, v->slice_lo, v->slice_hi);
		MPI_Abort(m->comm, 2);
	}
	MPI_Allreduce(h, v->histogram, 256, MPI_UINT64_T, MPI_SUM, m->comm);
	v->value_lo = 255;
	v->value_hi = 0;
	for (int k = 0; k < 256; k++)
		if (v->histogram[k]) {
			if (k < v->value_lo)
				v->value_lo = (uint8_t)k;
			v->value_hi = (uint8_t)k;
		}
	long long mine[5] = {z0, z1, v->slice_lo, v->slice_hi,
			     (long long)cb_volume_resident_bytes(v)};
	long long *all =
	    m->rank == 0 ? calloc((size_t)m->size * 5, sizeof *all) : NULL;
	long long dummy[5];
	MPI_Gather(mine, 5, MPI_LONG_LONG, all ? all : dummy, 5, MPI_LONG_LONG,
		   0, m->comm);
	if (all)
		keep_slabs(m, name, all);
	free(all);
	*out = v;
	return CB_OK;
}

/* ---- waits --------------------------------------------------------------- */

/* Answers every ping from rank 0 waiting now (a worker, idle or in a
 * frame: rank 0 asks who still answers). */
static void answer_pings(void *self)
{
	mpi_server *m = self;
	for (;;) {
		int flag = 0;
		MPI_Iprobe(0, TAG_PING, m->comm, &flag, MPI_STATUS_IGNORE);
		if (!flag)
			return;
		long long id;
		MPI_Recv(&id, 1, MPI_LONG_LONG, 0, TAG_PING, m->comm,
			 MPI_STATUS_IGNORE);
		MPI_Send(&id, 1, MPI_LONG_LONG, 0, TAG_PONG, m->comm);
	}
}

/* Rank 0: waits for the requests reqs[1..size) until deadline. 0, or -1
 * with *late the first rank whose request is not done. */
static int wait_workers(mpi_server *m, double deadline, int *late)
{
	const struct timespec nap = {0, 50000};
	for (;;) {
		/* one by one: MPI_Testall completes none unless all are done,
		 * and the first one pending is the rank to name */
		int pending = -1;
		for (int r = 1; r < m->size; r++) {
			int flag = 1;
			if (m->reqs[r] != MPI_REQUEST_NULL)
				MPI_Test(&m->reqs[r], &flag, MPI_STATUS_IGNORE);
			if (!flag && pending < 0)
				pending = r;
		}
		if (pending < 0)
			return 0;
		if (slabpipe_now_ms() > deadline) {
			*late = pending;
			return -1;
		}
		nanosleep(&nap, NULL);
	}
}

/* Which workers answer a ping within wait_ms (after a frame's timeout,
 * and the heartbeat). Writes the others' ranks into names. Returns how
 * many did not. */
static int silent_ranks(mpi_server *m, int wait_ms, char *names, size_t len)
{
	/* in m: a send to a stopped rank may stay pending */
	m->ping_id++;
	MPI_Request *sends = m->ping_reqs, *recvs = m->ping_reqs + m->size;
	sends[0] = recvs[0] = MPI_REQUEST_NULL;
	for (int r = 1; r < m->size; r++) {
		MPI_Isend(&m->ping_id, 1, MPI_LONG_LONG, r, TAG_PING, m->comm,
			  &sends[r]);
		MPI_Irecv(&m->pongs[r], 1, MPI_LONG_LONG, r, TAG_PONG, m->comm,
			  &recvs[r]);
	}
	const struct timespec nap = {0, 200000};
	const double end = slabpipe_now_ms() + wait_ms;
	int silent = 0;
	for (;;) {
		silent = 0;
		for (int r = 1; r < m->size; r++) {
			int flag = 0;
			if (recvs[r] != MPI_REQUEST_NULL)
				MPI_Test(&recvs[r], &flag, MPI_STATUS_IGNORE);
			/* a late pong of an earlier ping does not count */
			if (flag && m->pongs[r] != m->ping_id)
				MPI_Irecv(&m->pongs[r], 1, MPI_LONG_LONG, r,
					  TAG_PONG, m->comm, &recvs[r]);
			silent += recvs[r] != MPI_REQUEST_NULL;
		}
		if (!silent || slabpipe_now_ms() > end)
			break;
		nanosleep(&nap, NULL);
	}
	size_t n = 0;
	names[0] = '\0';
	for (int r = 1; r < m->size && n < len; r++)
		if (recvs[r] != MPI_REQUEST_NULL) {
			int w = snprintf(names + n, len - n, "%s%d",
					 n ? ", " : "", r);
			n += w > 0 ? (size_t)w : 0;
		}
	if (!silent) /* every rank took its ping: the sends are done */
		MPI_Waitall(m->size, sends, MPI_STATUSES_IGNORE);
	/* else the requests stay pending: the job is ending */
	return silent;
}

/* Marks m broken with why (the first reason stays) and asks main to
 * drain and end the job (SIGTERM, which main waits for). */
static void go_broken(mpi_server *m, const char *why)
{
	pthread_mutex_lock(&m->stats_mu);
	if (!atomic_load(&m->broken))
		snprintf(m->reason, sizeof m->reason, "%s", why);
	atomic_store(&m->broken, 1);
	pthread_mutex_unlock(&m->stats_mu);
	fprintf(stderr, "cuboidd: %s\n", why);
	kill(getpid(), SIGTERM);
}

/* A frame's wait passed its deadline (late: the rank it waited on):
 * names the silent ranks, breaks m, fills err. 503. */
static int timed_out(mpi_server *m, int late, cb_error *err)
{
	char names[128], why[256];
	/* Every rank stops its frame at the frame's deadline (the command
	 * carries it), so a healthy job finishes a frame well within the
	 * timeout; past it a rank is stuck or lost, whether or not it still
	 * answers pings (a rank stuck in its render does not), and the
	 * frame's messages are still in flight: no later frame could pair
	 * its own with them. The job ends either way. */
	if (silent_ranks(m, PING_MS, names, sizeof names))
		snprintf(why, sizeof why,
			 "mpi: rank %s did not answer within %d ms "
			 "(--mpi-timeout-ms); the job is ending",
			 names, m->timeout_ms);
	else
		snprintf(why, sizeof why,
			 "mpi: a frame did not finish within %d ms "
			 "(--mpi-timeout-ms; waiting on rank %d), though every "
			 "rank answers; the job is ending",
			 m->timeout_ms, late);
	go_broken(m, why);
	cb_error_set(err, CB_E_IO, "%s", why);
	return 503;
}

/*
 * Rank 0's heartbeat: every HEARTBEAT_MS, between frames (under
 * frame_mu, so that MPI stays serialized), every worker must answer a
 * ping within --mpi-timeout-ms, or m breaks as after a frame's timeout:
 * a rank that hangs while no frame is asked for still fails /readyz and
 * ends the job.
 */
static void *heartbeat(void *arg)
{
	mpi_server *m = arg;
	const struct timespec nap = {0, 50L * 1000000L};
	double next = slabpipe_now_ms() + HEARTBEAT_MS;
	while (!atomic_load(&m->stop_beat) && !atomic_load(&m->broken)) {
		if (slabpipe_now_ms() < next) {
			nanosleep(&nap, NULL);
			continue;
		}
		pthread_mutex_lock(&m->frame_mu);
		char names[128], why[256];
		if (!atomic_load(&m->broken) &&
		    silent_ranks(m, m->timeout_ms, names, sizeof names)) {
			snprintf(why, sizeof why,
				 "mpi: rank %s did not answer a heartbeat "
				 "within %d ms (--mpi-timeout-ms); the job is "
				 "ending",
				 names, m->timeout_ms);
			go_broken(m, why);
		}
		pthread_mutex_unlock(&m->frame_mu);
		next = slabpipe_now_ms() + HEARTBEAT_MS;
	}
	return NULL;
}

/* ---- frames -------------------------------------------------------------- */

/* Job of m for a frame of p on vol, this rank's slab. -1 out of memory. */
static int job_for(mpi_server *m, const cb_volume *vol,
		   const cb_render_params *p, const cb_parallel_for *pf)
{
	slabpipe_job *j = &m->job;
	j->comm = m->comm;
	j->rank = m->rank;
	j->size = m->size;
	j->vol = vol;
	j->p = p;
	j->pf = pf;
	j->nz = vol->dims[2];
	cb_slab_bounds(j->nz, m->size, m->rank, &j->z0, &j->z1);
	j->poll = 1;
	return slabpipe_size(j, p->camera.width, p->camera.height, m->band, 0);
}

static int mpi_check(void *self, const cb_render_params *p, char *msg,
		     size_t len)
{
	const mpi_server *m = self;
	const int need = cb_slab_halo(p);
	if (need <= m->halo)
		return 0;
	snprintf(msg, len,
		 "this frame reads %d slices beyond each rank's slab (iso at "
		 "sample_distance %g); the ranks hold %d: start cuboidd with "
		 "--mpi-halo %d",
		 need, p->sample_distance, m->halo, need);
	return 422;
}

static int mpi_broken(void *self, char *why, size_t len)
{
	mpi_server *m = self;
	if (!atomic_load(&m->broken))
		return 0;
	pthread_mutex_lock(&m->stats_mu);
	snprintf(why, len, "%s", m->reason);
	pthread_mutex_unlock(&m->stats_mu);
	return 1;
}

/* Adds a frame's times of rank r. Under stats_mu. */
static void add_times(stats_mpi_rank *k, const slabpipe_times *t)
{
	k->frames++;
	k->render_ms += t->render_ms;
	k->wait_ms += t->wait_ms;
	k->sent_bytes += t->sent_bytes;
	k->slab_rays += t->slab_rays;
}

/* The frame under frame_mu (see mpi_render). */
static int render_locked(mpi_server *m, const char *volume,
			 const cb_volume *vol, const cb_render_params *p,
			 const cb_parallel_for *pf, double frame_end,
			 uint8_t *rgb, cb_render_stats *rs, cb_error *err)
{
	char why[256];
	if (mpi_broken(m, why, sizeof why))
		return cb_error_set(err, CB_E_IO, "%s", why), 503;
	const double now = slabpipe_now_ms();
	if (frame_end > 0 && now >= frame_end)
		return cb_error_set(err, CB_E_IO,
				    "the frame waited for the ranks (busy with "
				    "other frames) past its deadline; retry "
				    "later"),
		       503;
	const double deadline = now + m->timeout_ms;
	const long long seq = ++m->seq;
	/* the command: F, the sequence number, the ms left to the frame's
	 * deadline (0: none; as a span, since the ranks' clocks differ),
	 * the volume, the parameters */
	const double left = frame_end > 0 ? frame_end - now : 0;
	for (;;) {
		int n = snprintf(m->cmd, m->cmd_cap, "F\n%lld\n%.3f\n%s\n", seq,
				 left, volume);
		if (n >= 0 && (size_t)n < m->cmd_cap &&
		    cb_render_params_format(p, m->cmd + n, m->cmd_cap - n) >= 0)
			break;
		/* the previous command's sends are done (or m is broken) */
		char *c = realloc(m->cmd, 2 * m->cmd_cap);
		if (!c)
			return cb_error_set(err, CB_E_NOMEM, "out of memory"),
			       503;
		m->cmd = c;
		m->cmd_cap *= 2;
	}
	if (job_for(m, vol, p, pf))
		return cb_error_set(err, CB_E_NOMEM,
				    "out of memory for the frame's ray states"),
		       503;
	const int len = (int)strlen(m->cmd) + 1;
	for (int r = 1; r < m->size; r++)
		MPI_Isend(m->cmd, len, MPI_CHAR, r, TAG_CMD, m->comm,
			  &m->reqs[r]);
	int late = -1;
	if (wait_workers(m, deadline, &late))
		return timed_out(m, late, err);
	slabpipe_job *j = &m->job;
	j->rgb = rgb;
	j->deadline_ms = deadline;
	slabpipe_times t = {0};
	if (slabpipe_frame(j, &t))
		return timed_out(m, j->late_rank, err);
	for (int r = 1; r < m->size; r++)
		MPI_Irecv(&m->replies[r], (int)sizeof(reply), MPI_BYTE, r,
			  TAG_REPLY, m->comm, &m->reqs[r]);
	if (wait_workers(m, deadline, &late))
		return timed_out(m, late, err);
	int status = 0;
	if (j->rc) {
		status = 500;
		cb_error_set(err, j->rc, "mpi: rank 0: %.200s", j->err.message);
	}
	pthread_mutex_lock(&m->stats_mu);
	add_times(&m->ranks[0], &t);
	long long rays = t.slab_rays;
	for (int r = 1; r < m->size; r++) {
		const reply *y = &m->replies[r];
		slabpipe_times w = {y->render_ms, y->wait_ms, y->sent_bytes,
				    y->slab_rays};
		add_times(&m->ranks[r], &w);
		rays += y->slab_rays;
		if (!status && (y->rc || y->seq != seq)) {
			status = 500;
			cb_error_set(err, y->rc ? y->rc : CB_E_IO,
				     "mpi: rank %d: %.200s", r,
				     y->seq != seq ? "answered another frame"
						   : y->message);
		}
		if (!status && y->cut) {
			status = 504;
			cb_error_set(err, CB_E_IO,
				     "render stopped at the deadline "
				     "(rank %d, %.0f ms rendering); ask for a "
				     "smaller or cheaper frame",
				     r, y->render_ms);
		}
	}
	m->frames++;
	m->failed += status != 0;
	pthread_mutex_unlock(&m->stats_mu);
	memset(rs, 0, sizeof *rs);
	rs->rays = rays; /* rays with samples, counted once per slab */
	return status;
}

/* server_backend.render: the frame across the ranks, one at a time. */
static int mpi_render(void *self, const char *volume, const cb_volume *vol,
		      const cb_render_params *p, const cb_parallel_for *pf,
		      double left_ms, uint8_t *rgb, cb_render_stats *rs,
		      cb_error *err)
{
	mpi_server *m = self;
	/* the deadline as a time of this clock, before the wait for the
	 * ranks (other frames) */
	const double end = left_ms > 0 ? slabpipe_now_ms() + left_ms : 0;
	pthread_mutex_lock(&m->frame_mu);
	int status = render_locked(m, volume, vol, p, pf, end, rgb, rs, err);
	pthread_mutex_unlock(&m->frame_mu);
	return status;
}

/* server_backend.snapshot: one block, stats_mpi then the ranks then
 * every slab. */
static stats_mpi *mpi_snapshot(void *self)
{
	mpi_server *m = self;
	pthread_mutex_lock(&m->stats_mu);
	const size_t nslabs = (size_t)m->nvols * (size_t)m->size;
	stats_mpi *s =
	    calloc(1, sizeof *s + (size_t)m->size * sizeof(stats_mpi_rank) +
			  nslabs * sizeof(stats_mpi_slab));
	if (!s) {
		pthread_mutex_unlock(&m->stats_mu);
		return NULL;
	}
	stats_mpi_rank *ranks = (stats_mpi_rank *)(s + 1);
	stats_mpi_slab *slabs = (stats_mpi_slab *)(ranks + m->size);
	s->ranks = m->size;
	s->halo = m->halo;
	s->timeout_ms = m->timeout_ms;
	s->broken = atomic_load(&m->broken);
	snprintf(s->reason, sizeof s->reason, "%s", m->reason);
	s->frames = m->frames;
	s->frames_failed = m->failed;
	s->rank = ranks;
	for (int r = 0; r < m->size; r++) {
		ranks[r] = m->ranks[r];
		ranks[r].nslabs = m->nvols;
		ranks[r].slabs = slabs + (size_t)r * m->nvols;
		for (int v = 0; v < m->nvols; v++)
			slabs[(size_t)r * m->nvols + v] =
			    m->slabs[(size_t)v * m->size + r];
	}
	pthread_mutex_unlock(&m->stats_mu);
	return s;
}

/* ---- the worker ranks ---------------------------------------------------- */

/* Splits "a=1&b=2" in place into at most max names and values. */
static int split_params(char *text, char **names, char **values, int max)
{
	int n = 0;
	for (char *s = text; s && *s && n < max;) {
		char *amp = strchr(s, '&');
		if (amp)
			*amp = '\0';
		char *eq = strchr(s, '=');
		if (eq) {
			*eq = '\0';
			names[n] = s;
			values[n++] = eq + 1;
		}
		s = amp ? amp + 1 : NULL;
	}
	return n;
}

/* A worker's parallel-for: the pool's, leaving out the tiles it reaches
 * past the frame's deadline (the frame is then a 504 on rank 0, its
 * states unused), as frames.c does on rank 0. */
typedef struct deadline_pf {
	cb_parallel_for pool;
	double end; /* slabpipe_now_ms(); 0: none */
	atomic_int cut;
} deadline_pf;

typedef struct deadline_task {
	deadline_pf *d;
	cb_task_fn fn;
	void *ctx;
} deadline_task;

static void deadline_tile(void *arg, int index)
{
	deadline_task *t = arg;
	if (atomic_load_explicit(&t->d->cut, memory_order_relaxed))
		return;
	if (t->d->end > 0 && slabpipe_now_ms() > t->d->end) {
		atomic_store_explicit(&t->d->cut, 1, memory_order_relaxed);
		return;
	}
	t->fn(t->ctx, index);
}

static void deadline_run(void *self, int n, cb_task_fn fn, void *ctx)
{
	deadline_pf *d = self;
	deadline_task t = {d, fn, ctx};
	d->pool.run(d->pool.self, n, deadline_tile, &t);
}

/* One FRAME command (text after "F\n"): the frame's part of this rank,
 * and the reply. A frame it cannot take part in (a command it cannot
 * read: a bug) gets an error reply only; rank 0 then times out. */
static void worker_frame(mpi_server *m, catalog *cat, cb_pool *pool, char *text)
{
	reply y = {0};
	char *left_line = strchr(text, '\n');
	char *vol_line = left_line ? strchr(left_line + 1, '\n') : NULL;
	char *params = vol_line ? strchr(vol_line + 1, '\n') : NULL;
	y.seq = atoll(text);
	y.rc = CB_E_INVALID;
	if (!params) {
		snprintf(y.message, sizeof y.message, "a malformed command");
		goto send;
	}
	const double left = atof(left_line + 1);
	*vol_line++ = '\0';
	*params++ = '\0';
	char *names[128], *values[128];
	int n = split_params(params, names, values, 128);
	cb_render_params p;
	cb_render_params_default(&p);
	cb_tf tf;
	cb_error err = {0};
	if (cb_render_params_set_list(&p, &tf, n, (const char *const *)names,
				      (const char *const *)values, &err)) {
		snprintf(y.message, sizeof y.message, "%.250s", err.message);
		goto send;
	}
	catalog_entry *e = catalog_acquire(cat, vol_line);
	if (!e) {
		snprintf(y.message, sizeof y.message, "no volume %.128s",
			 vol_line);
		goto send;
	}
	deadline_pf d = {.pool = {cb_pool_parallel_for, pool},
			 .end = left > 0 ? slabpipe_now_ms() + left : 0};
	atomic_init(&d.cut, 0);
	cb_parallel_for pf = {deadline_run, &d};
	if (job_for(m, e->vol, &p, &pf)) {
		catalog_release(e);
		snprintf(y.message, sizeof y.message, "out of memory");
		goto send;
	}
	slabpipe_job *j = &m->job;
	j->rgb = NULL;
	j->deadline_ms = 0; /* a lost rank 0 ends the job (mpirun) */
	j->idle = answer_pings;
	j->idle_ctx = m;
	slabpipe_times t = {0};
	slabpipe_frame(j, &t);
	catalog_release(e);
	y.rc = j->rc;
	y.cut = atomic_load(&d.cut);
	if (j->rc)
		snprintf(y.message, sizeof y.message, "%.250s", j->err.message);
	y.render_ms = t.render_ms;
	y.wait_ms = t.wait_ms;
	y.sent_bytes = t.sent_bytes;
	y.slab_rays = t.slab_rays;
send:
	MPI_Send(&y, (int)sizeof y, MPI_BYTE, 0, TAG_REPLY, m->comm);
}

int mpi_server_work(mpi_server *m, const server_options *o)
{
	cb_pool *pool = cb_pool_create(o->threads - 1);
	cb_parallel_for lpf = {cb_pool_parallel_for, pool};
	cb_load_options lo;
	cb_load_options_default(&lo);
	lo.max_bytes = (size_t)o->max_volume_bytes;
	lo.parallel = pool ? &lpf : NULL;
	catalog *cat = NULL;
	char err[512];
	if (!pool || catalog_load_with(&cat, o->volumes, &lo, slab_load, m,
				       NULL, err, sizeof err) != 0) {
		fprintf(stderr, "cuboidd: rank %d: %s\n", m->rank,
			pool ? err : "cannot start the threads");
		MPI_Abort(m->comm, 1);
	}
	agree(m, 0, 0, "the end of the listing");
	const struct timespec nap = {0, IDLE_NS};
	char *buf = NULL;
	int cap = 0;
	for (;;) {
		answer_pings(m);
		int flag = 0;
		MPI_Status st;
		MPI_Iprobe(0, TAG_CMD, m->comm, &flag, &st);
		if (!flag) {
			nanosleep(&nap, NULL);
			continue;
		}
		int n = 0;
		MPI_Get_count(&st, MPI_CHAR, &n);
		if (n + 1 > cap) {
			char *b = realloc(buf, (size_t)n + 1);
			if (!b) {
				fprintf(stderr,
					"cuboidd: rank %d: out of "
					"memory\n",
					m->rank);
				MPI_Abort(m->comm, 1);
			}
			buf = b;
			cap = n + 1;
		}
		MPI_Recv(buf, n, MPI_CHAR, 0, TAG_CMD, m->comm,
			 MPI_STATUS_IGNORE);
		buf[n] = '\0';
		if (buf[0] != 'F')
			break; /* Q: quit */
		/* "F" alone is malformed: its (empty) text says so */
		worker_frame(m, cat, pool, n >= 2 ? buf + 2 : buf + n);
	}
	/* the quit taken: rank 0 waits for this before MPI_Finalize (a
	 * quit's send completes whether or not it was received) */
	reply ack = {.seq = -1};
	MPI_Send(&ack, (int)sizeof ack, MPI_BYTE, 0, TAG_REPLY, m->comm);
	free(buf);
	slabpipe_free(&m->job);
	catalog_free(cat);
	cb_pool_destroy(pool);
	MPI_Finalize();
	return 0;
}

/* server_backend.loaded: rank 0's end of the listing, paired with the
 * workers' (mpi_server_work) before the server takes a request, so that
 * no frame's MPI calls run beside this collective. */
static void mpi_loaded(void *self)
{
	agree(self, 0, 0, "the end of the listing");
}

/* ---- life ---------------------------------------------------------------- */

mpi_server *mpi_server_init(int *argc, char ***argv, const server_options *o,
			    char *err, size_t errlen)
{
	int provided = 0;
	if (MPI_Init_thread(argc, argv, MPI_THREAD_MULTIPLE, &provided) !=
	    MPI_SUCCESS) {
		snprintf(err, errlen, "MPI_Init_thread failed");
		return NULL;
	}
	if (provided < MPI_THREAD_SERIALIZED) {
		snprintf(err, errlen,
			 "this MPI provides thread level %d, below "
			 "MPI_THREAD_SERIALIZED (frames come from several "
			 "threads, one at a time)",
			 provided);
		MPI_Finalize();
		return NULL;
	}
	mpi_server *m = calloc(1, sizeof *m);
	if (!m) {
		/* MPI_Abort does not return: said here, not through err */
		fprintf(stderr, "cuboidd: out of memory\n");
		MPI_Abort(MPI_COMM_WORLD, 1);
		return NULL;
	}
	m->comm = MPI_COMM_WORLD;
	MPI_Comm_rank(m->comm, &m->rank);
	MPI_Comm_size(m->comm, &m->size);
	m->provided = provided;
	m->halo = o->mpi_halo;
	/* past the frame deadline, by a margin: a frame that is merely
	 * slow ends at --deadline-ms (504) before its ranks are suspected */
	m->timeout_ms = o->mpi_timeout_ms ? o->mpi_timeout_ms
			: o->deadline_ms  ? o->deadline_ms + 5000
					  : 60000;
	m->band = 32;
	m->threads = o->threads;
	pthread_mutex_init(&m->frame_mu, NULL);
	pthread_mutex_init(&m->stats_mu, NULL);
	atomic_init(&m->broken, 0);
	atomic_init(&m->stop_beat, 0);
	m->cmd_cap = 4096;
	m->cmd = malloc(m->cmd_cap);
	m->reqs = calloc((size_t)m->size, sizeof *m->reqs);
	m->replies = calloc((size_t)m->size, sizeof *m->replies);
	m->pongs = calloc((size_t)m->size, sizeof *m->pongs);
	m->ping_reqs = calloc((size_t)m->size * 2, sizeof *m->ping_reqs);
	m->ranks = calloc((size_t)m->size, sizeof *m->ranks);
	if (!m->cmd || !m->reqs || !m->replies || !m->pongs || !m->ping_reqs ||
	    !m->ranks) {
		/* MPI_Abort does not return: said here, not through err */
		fprintf(stderr, "cuboidd: rank %d: out of memory\n", m->rank);
		MPI_Abort(m->comm, 1);
	}
	for (int r = 0; r < m->size; r++)
		m->reqs[r] = MPI_REQUEST_NULL;
	m->be = (server_backend){
	    .self = m,
	    .load = slab_load,
	    .loaded = mpi_loaded,
	    .check = mpi_check,
	    .render = mpi_render,
	    .broken = mpi_broken,
	    .snapshot = mpi_snapshot,
	    .fixed_volumes = "not available with --mpi: the volumes are "
			     "fixed at start-up (restart the job to change "
			     "them)",
	};
	return m;
}

int mpi_server_rank(const mpi_server *m)
{
	return m->rank;
}

void mpi_server_configure(mpi_server *m, server_options *o)
{
	o->backend = &m->be;
}

int mpi_server_loaded(mpi_server *m)
{
	/* MPI from a second thread, serialized by frame_mu: MULTIPLE or
	 * SERIALIZED, both of which allow it */
	m->beating =
	    m->size > 1 && pthread_create(&m->beat, NULL, heartbeat, m) == 0;
	if (m->size > 1 && !m->beating)
		fprintf(stderr, "cuboidd: --mpi: no heartbeat thread: a rank "
				"that hangs between frames is found by the "
				"next frame only\n");
	fprintf(stderr,
		"cuboidd: --mpi: %d ranks (thread level %d), halo %d "
		"slices, frames bounded by %d ms (--mpi-timeout-ms)\n",
		m->size, m->provided, m->halo, m->timeout_ms);
	return 0;
}

void mpi_server_abort(mpi_server *m, const char *why)
{
	fprintf(stderr, "cuboidd: rank %d: %s: ending the job\n", m->rank, why);
	MPI_Abort(m->comm, 1);
}

int mpi_server_finish(mpi_server *m, int rc)
{
	atomic_store(&m->stop_beat, 1);
	if (m->beating)
		pthread_join(m->beat, NULL);
	if (atomic_load(&m->broken)) {
		fprintf(stderr, "cuboidd: ending the MPI job (MPI_Abort): %s\n",
			m->reason);
		MPI_Abort(m->comm, 3);
		return 3;
	}
	/* quit, with the same bound as a frame: a worker that does not
	 * take it ends the job */
	static const char quit[] = "Q";
	const double end = slabpipe_now_ms() + m->timeout_ms;
	for (int r = 1; r < m->size; r++)
		MPI_Isend(quit, 2, MPI_CHAR, r, TAG_CMD, m->comm, &m->reqs[r]);
	int late = -1;
	int gone = wait_workers(m, end, &late);
	/* the workers' acknowledgements: a small send completes at once,
	 * taken or not, so only an answer shows the quit was taken */
	for (int r = 1; r < m->size && !gone; r++)
		MPI_Irecv(&m->replies[r], (int)sizeof(reply), MPI_BYTE, r,
			  TAG_REPLY, m->comm, &m->reqs[r]);
	if (gone || wait_workers(m, end, &late)) {
		fprintf(stderr,
			"cuboidd: rank %d does not take the quit: ending "
			"the job (MPI_Abort)\n",
			late);
		MPI_Abort(m->comm, 3);
		return 3;
	}
	slabpipe_free(&m->job);
	free(m->cmd);
	free(m->reqs);
	free(m->replies);
	free(m->pongs);
	free(m->ping_reqs);
	free(m->ranks);
	free(m->slabs);
	pthread_mutex_destroy(&m->frame_mu);
	pthread_mutex_destroy(&m->stats_mu);
	free(m);
	MPI_Finalize();
	return rc;
}
