/*
 * server_mpi.c - cuboidd --mpi: the MPI render backend of rank 0 and the
 * loop of the other ranks (see server_mpi.h; docs/SCALING.md, "The
 * server across MPI ranks"). With server_mpi_load.c (the loads, on every
 * rank) and server_mpi_worker.c (the other ranks' loop), the only server
 * files that touch MPI; server_mpi_internal.h is what they share.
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
#include "mpi/server_mpi_internal.h"

#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>
#include <unistd.h>

/* ---- waits --------------------------------------------------------------- */

/* See server_mpi_internal.h. */
void mpi_server__answer_pings(void *self)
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

/* See server_mpi_internal.h. */
int mpi_server__job_for(mpi_server *m, const cb_volume *vol,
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
	double left = frame_end > 0 ? frame_end - now : 0;
	/* "%.3f" would print a positive span under 0.0005 ms as 0.000,
	 * which the ranks read as no deadline at all */
	if (frame_end > 0 && left < 1e-3)
		left = 1e-3;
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
	if (mpi_server__job_for(m, vol, p, pf))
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

/* server_backend.loaded: rank 0's end of the listing, paired with the
 * workers' (mpi_server_work) before the server takes a request, so that
 * no frame's MPI calls run beside this collective. */
static void mpi_loaded(void *self)
{
	mpi_server__agree(self, 0, 0, "the end of the listing");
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
	    .load = mpi_server__slab_load,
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
