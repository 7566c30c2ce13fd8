/*
 * server_mpi.h - cuboidd --mpi (cuboidd-mpi): the server's MPI render
 * backend and the worker ranks' loop (docs/SCALING.md, "The server across
 * MPI ranks"). Rank 0 is cuboidd as ever, with server_options.backend set
 * to render every frame across the ranks; every other rank holds its slab
 * of each volume and renders its part of each frame rank 0 sends.
 *
 * No MPI type appears here: main.c includes this, and only
 * src/mpi/server_mpi*.c (with the shared src/mpi/slab_pipeline.c) touch
 * MPI.
 */
#ifndef CUBOIDD_SERVER_MPI_H
#define CUBOIDD_SERVER_MPI_H

#include "server/server.h"

typedef struct mpi_server mpi_server;

/*
 * MPI_Init_thread (MPI_THREAD_SERIALIZED at least: rank 0's frames come
 * from several render workers, one at a time under a mutex) and the
 * context of this rank, with o's threads, halo and timeouts. Call with
 * SIGINT, SIGTERM and SIGHUP blocked, so that MPI's own threads inherit
 * the mask and main's sigwait() gets them. NULL with err set (MPI_Init
 * failed, or a thread level below SERIALIZED: then MPI is finalized).
 */
mpi_server *mpi_server_init(int *argc, char ***argv, const server_options *o,
			    char *err, size_t errlen);

/* This process's rank: 0 serves HTTP, the others mpi_server_work. */
int mpi_server_rank(const mpi_server *m);

/* Rank 0: sets o->backend to m's (valid while m lives). */
void mpi_server_configure(mpi_server *m, server_options *o);

/*
 * Rank 0, after server_start has loaded the volumes: checks that every
 * rank loaded the same files (each rank lists the directory itself).
 * 0, or MPI_Abort with a message naming the mismatch.
 */
int mpi_server_loaded(mpi_server *m);

/*
 * A worker rank (not 0): loads its slab of every volume of o->volumes
 * (collectively with rank 0's server_start), then renders each frame rank
 * 0 sends until told to quit. Idle, it polls with a 0.5 ms sleep (a
 * blocking receive would keep a core busy). Returns the exit status after
 * MPI_Finalize.
 */
int mpi_server_work(mpi_server *m, const server_options *o);

/*
 * Rank 0 at exit, after server_shutdown: tells the workers to quit and
 * finalizes MPI, returning rc; or, once a rank stopped answering, ends
 * the whole job with MPI_Abort (a lost rank cannot be waited for).
 */
int mpi_server_finish(mpi_server *m, int rc);

/* Ends the whole job now (rank 0 could not start): MPI_Abort. */
void mpi_server_abort(mpi_server *m, const char *why);

#endif /* CUBOIDD_SERVER_MPI_H */
