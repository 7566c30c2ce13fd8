/*
 * parallel.h - running a frame's tasks over the injected parallel-for.
 *
 * The lowest room of the renderer: the traversals (render_pixel.c,
 * render_cuboid.c) and empty-space skipping (skip.c) call it, and it calls
 * nothing of theirs, so none of them has to call back up into render.c
 * (docs/DESIGN.md, "Layering"). frame.h includes it for the traversals.
 */
#ifndef CUBOID_PARALLEL_H
#define CUBOID_PARALLEL_H

#include "cuboid.h"

/* Runs fn(ctx, i) for every i in 0..n-1 with pf, or serially, in order,
 * when pf or pf->run is NULL; returns when all are done. pf may skip tasks
 * to cancel a frame (cb_parallel_for, include/cuboid.h): a caller must
 * then stay safe, though its output is thrown away. */
void cb__parallel_run(const cb_parallel_for *pf, int n, cb_task_fn fn,
		      void *ctx);

#endif /* CUBOID_PARALLEL_H */
