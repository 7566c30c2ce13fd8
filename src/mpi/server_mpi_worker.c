/*
 * server_mpi_worker.c - the loop of cuboidd --mpi's ranks other than 0
 * (see server_mpi.c's top): load the slabs, then take rank 0's commands
 * (a frame, or the quit) and answer its pings, polling rather than
 * blocking (Open MPI's blocking waits keep a core busy).
 */
#include "mpi/server_mpi_internal.h"
#include "server/stoppable.h"

#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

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

/* stoppable's test of a worker's frame: stop the tiles it reaches past
 * the frame's deadline (self: the deadline, slabpipe_now_ms(); 0: none),
 * as frames.c does on rank 0. The frame is then a 504 on rank 0, its
 * states unused. */
static int past_deadline(void *self, int index)
{
	(void)index;
	const double *end = self;
	return *end > 0 && slabpipe_now_ms() > *end;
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
	double end = left > 0 ? slabpipe_now_ms() + left : 0;
	stoppable tiles;
	stoppable_init(&tiles, (cb_parallel_for){cb_pool_parallel_for, pool},
		       past_deadline, &end);
	cb_parallel_for pf = stoppable_pf(&tiles);
	if (mpi_server__job_for(m, e->vol, &p, &pf)) {
		catalog_release(e);
		snprintf(y.message, sizeof y.message, "out of memory");
		goto send;
	}
	slabpipe_job *j = &m->job;
	j->rgb = NULL;
	j->deadline_ms = 0; /* a lost rank 0 ends the job (mpirun) */
	j->idle = mpi_server__answer_pings;
	j->idle_ctx = m;
	slabpipe_times t = {0};
	slabpipe_frame(j, &t);
	catalog_release(e);
	y.rc = j->rc;
	y.cut = stoppable_cut(&tiles);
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
	if (!pool ||
	    catalog_load_with(&cat, o->volumes, &lo, mpi_server__slab_load, m,
			      NULL, err, sizeof err) != 0) {
		fprintf(stderr, "cuboidd: rank %d: %s\n", m->rank,
			pool ? err : "cannot start the threads");
		MPI_Abort(m->comm, 1);
	}
	mpi_server__agree(m, 0, 0, "the end of the listing");
	const struct timespec nap = {0, IDLE_NS};
	char *buf = NULL;
	int cap = 0;
	for (;;) {
		mpi_server__answer_pings(m);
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
