/*
 * cuboid_pool.h - a fork-join thread pool. It knows nothing of rendering
 * or HTTP: it runs "n tasks of fn(ctx, i)" jobs, several at once from any
 * number of submitting threads, on a fixed set of worker threads.
 */
#ifndef CUBOID_POOL_H
#define CUBOID_POOL_H

#ifdef __cplusplus
extern "C" {
#endif

typedef struct cb_pool cb_pool;

/* Task function: called once for every index of a job. */
typedef void (*cb_pool_fn)(void *ctx, int index);

/* Starts a pool of `threads` workers (>= 0; 0 runs every job on the
 * submitting thread alone). The submitting thread works on its job too,
 * so a job runs on threads + 1 threads: for N threads in all, create
 * N - 1 workers. Returns NULL if threads cannot be created. */
cb_pool *cb_pool_create(int threads);

/* Runs fn(ctx, i) for i in 0..n-1 and returns when all have finished.
 * The calling thread works on its own job too, so nested or concurrent
 * calls from many threads never deadlock. Thread-safe. */
void cb_pool_run(cb_pool *pool, int n, cb_pool_fn fn, void *ctx);

/* Adapter with the signature of cb_parallel_for.run (self = the pool). */
void cb_pool_parallel_for(void *pool, int n, cb_pool_fn fn, void *ctx);

/* Number of worker threads. */
int cb_pool_threads(const cb_pool *pool);

/* Stops the workers (after the jobs in flight finish) and frees the pool.
 * NULL is allowed. */
void cb_pool_destroy(cb_pool *pool);

#ifdef __cplusplus
}
#endif
#endif /* CUBOID_POOL_H */
