/*
 * stoppable.h - a cb_parallel_for that runs its tasks on another one and
 * skips those still to run once a stop test says so: how a frame stops
 * at its deadline or when its client is gone (frames.c), and a worker
 * rank of cuboidd --mpi at the frame's deadline (src/mpi). The tasks of
 * a frame are independent tiles whose half-drawn image is thrown away,
 * so a skipped task needs no undoing.
 *
 * Below both of its users, which would otherwise each keep a copy (the
 * MPI backend sits above src/server; docs/DESIGN.md, "Layering"). It
 * calls only the parallel-for it wraps.
 */
#ifndef CUBOIDD_STOPPABLE_H
#define CUBOIDD_STOPPABLE_H

#include "cuboid.h"

#include <stdatomic.h>

/* Returns nonzero when task index and every task still to run are not
 * worth running (it may say why in self). Called on the inner
 * parallel-for's threads, several at a time, before each task until one
 * call says stop. */
typedef int (*stoppable_test)(void *self, int index);

typedef struct stoppable {
	cb_parallel_for inner; /* runs the tasks */
	stoppable_test stop;
	void *self;	/* stop's */
	atomic_int cut; /* a test said stop: the rest are skipped */
} stoppable;

/* Sets s up to run on inner with the test stop(self, .), not yet cut. s
 * must outlive every run of the parallel-for stoppable_pf gives. */
void stoppable_init(stoppable *s, cb_parallel_for inner, stoppable_test stop,
		    void *self);

/* The parallel-for of s: inner's, with each task run only if s is not
 * cut and stop does not say so (which cuts s, for this run and every
 * later one). */
cb_parallel_for stoppable_pf(stoppable *s);

/* 1 once a test has said stop (some tasks were skipped), else 0. */
int stoppable_cut(stoppable *s);

#endif /* CUBOIDD_STOPPABLE_H */
