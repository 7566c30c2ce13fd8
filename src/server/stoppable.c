/*
 * stoppable.c - the parallel-for that skips what is left once a test
 * says stop (stoppable.h).
 */
#include "server/stoppable.h"

void stoppable_init(stoppable *s, cb_parallel_for inner, stoppable_test stop,
		    void *self)
{
	s->inner = inner;
	s->stop = stop;
	s->self = self;
	atomic_init(&s->cut, 0);
}

/* One run's task and its stoppable, as the inner parallel-for's ctx. */
typedef struct stoppable_task {
	stoppable *s;
	cb_task_fn fn;
	void *ctx;
} stoppable_task;

static void stoppable_one(void *arg, int index)
{
	stoppable_task *t = arg;
	stoppable *s = t->s;
	/* Relaxed: the flag only saves work; what a task wrote is ordered
	 * by the pool's own end of the run, and a task that starts just
	 * after another cut s merely runs. */
	if (atomic_load_explicit(&s->cut, memory_order_relaxed))
		return;
	if (s->stop(s->self, index)) {
		atomic_store_explicit(&s->cut, 1, memory_order_relaxed);
		return;
	}
	t->fn(t->ctx, index);
}

static void stoppable_run(void *self, int n, cb_task_fn fn, void *ctx)
{
	stoppable *s = self;
	stoppable_task t = {s, fn, ctx};
	s->inner.run(s->inner.self, n, stoppable_one, &t);
}

cb_parallel_for stoppable_pf(stoppable *s)
{
	return (cb_parallel_for){stoppable_run, s};
}

int stoppable_cut(stoppable *s)
{
	return atomic_load(&s->cut);
}
