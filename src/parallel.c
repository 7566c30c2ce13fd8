/*
 * parallel.c - cb__parallel_run, below every caller (parallel.h says why
 * it has a file of its own).
 */
#include "parallel.h"

void cb__parallel_run(const cb_parallel_for *pf, int n, cb_task_fn fn,
		      void *ctx)
{
	if (pf && pf->run) {
		pf->run(pf->self, n, fn, ctx);
		return;
	}
	for (int i = 0; i < n; i++)
		fn(ctx, i);
}
