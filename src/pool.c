/*
 * pool.c - a fork-join thread pool (see cuboid_pool.h).
 *
 * Model. A job is "fn(ctx, i) for i in 0..n-1". cb_pool_run puts its job,
 * which lives on the submitter's stack, at the tail of a FIFO list and
 * wakes the workers. Indices are handed out by an atomic counter in the
 * job (next), so taking one costs no lock. A worker picks the oldest job
 * that still has indices left, takes indices from it until none are left,
 * then picks again; the list lock is held only to pick a job and to report
 * how many indices it ran (done).
 *
 * The submitting thread takes indices of its own job too, until none are
 * left, and only then waits (on the job's condvar) for the indices still
 * in flight on workers. Why:
 *  - No deadlock. A task may itself call cb_pool_run (the server renders
 *    frames on the pool, and each frame runs its tiles on the same pool).
 *    If the submitter only waited, a pool whose workers are all inside
 *    such tasks would have nobody left to run the inner jobs. Because the
 *    submitter can run every index of its own job alone, each job
 *    finishes even when no worker is free; a wait only ever waits for
 *    tasks that some thread is running right now.
 *  - Low latency. The submitter starts at once instead of sleeping while a
 *    worker wakes up, and a small job (n == 1) never touches the pool.
 *
 * Lifetime. The job is freed when cb_pool_run returns, so the submitter
 * must not return while a worker can still touch it: it takes the job off
 * the list (no new worker can pick it) and waits until every worker that
 * picked it has let go (refs == 0). Every index is taken by then, and
 * every taken index is finished, so done == n.
 *
 * Memory ordering. Workers report under the pool mutex and the submitter
 * reads under it, so everything a task wrote happens-before the return
 * from cb_pool_run; the atomic counter needs no more than relaxed order.
 */
#include "cuboid_pool.h"

#include <assert.h>
#include <pthread.h>
#include <stdatomic.h>
#include <stdlib.h>

typedef struct pool_job {
	cb_pool_fn fn;
	void *ctx;
	int n;
	/* Next index to take. A long so that the increments past n (one
	 * per thread that finds the job empty) cannot overflow. */
	atomic_long next;
	/* The rest is guarded by the pool mutex. */
	int done;		 /* indices finished */
	int refs;		 /* workers that picked the job */
	int queued;		 /* still in the list */
	struct pool_job *link;	 /* next job in the list */
	pthread_cond_t finished; /* signalled when refs drops to 0 */
} pool_job;

struct cb_pool {
	pthread_mutex_t mutex;
	pthread_cond_t work; /* a job was queued, or stop */
	pool_job *head, *tail;
	int stop;
	int threads;
	pthread_t *workers;
};

/* Takes and runs indices of job until none are left; returns how many. */
static int run_indices(pool_job *job)
{
	int ran = 0;
	for (;;) {
		long i = atomic_fetch_add_explicit(&job->next, 1,
						   memory_order_relaxed);
		if (i >= job->n)
			return ran;
		job->fn(job->ctx, (int)i);
		ran++;
	}
}

static int has_work(pool_job *job)
{
	return atomic_load_explicit(&job->next, memory_order_relaxed) < job->n;
}

/* Unlinks job from the list. Caller holds the mutex. */
static void unlink_job(cb_pool *pool, pool_job *job)
{
	assert(job->queued);
	pool_job **pp = &pool->head, *prev = NULL;
	while (*pp != job) {
		assert(*pp);
		prev = *pp;
		pp = &(*pp)->link;
	}
	*pp = job->link;
	if (pool->tail == job)
		pool->tail = prev;
	job->link = NULL;
	job->queued = 0;
}

/* The oldest job with indices left, or NULL; drops exhausted jobs from
 * the head on the way so later picks do not scan them. Caller holds the
 * mutex. */
static pool_job *pick_job(cb_pool *pool)
{
	while (pool->head && !has_work(pool->head))
		unlink_job(pool, pool->head);
	for (pool_job *job = pool->head; job; job = job->link)
		if (has_work(job))
			return job;
	return NULL;
}

static void *worker_main(void *arg)
{
	cb_pool *pool = arg;
	pthread_mutex_lock(&pool->mutex);
	for (;;) {
		pool_job *job = pick_job(pool);
		if (!job) {
			/* Stop only once nothing is left to help with. */
			if (pool->stop)
				break;
			pthread_cond_wait(&pool->work, &pool->mutex);
			continue;
		}
		job->refs++;
		pthread_mutex_unlock(&pool->mutex);

		int ran = run_indices(job);

		pthread_mutex_lock(&pool->mutex);
		job->done += ran;
		assert(job->refs > 0);
		if (--job->refs == 0 && !job->queued)
			pthread_cond_signal(&job->finished);
		/* job may be gone once the mutex is released: not used
		 * again. */
	}
	pthread_mutex_unlock(&pool->mutex);
	return NULL;
}

static void run_serial(int n, cb_pool_fn fn, void *ctx)
{
	for (int i = 0; i < n; i++)
		fn(ctx, i);
}

cb_pool *cb_pool_create(int threads)
{
	if (threads < 0)
		return NULL;
	cb_pool *pool = calloc(1, sizeof *pool);
	if (!pool)
		return NULL;
	if (threads > 0) {
		pool->workers = calloc((size_t)threads, sizeof *pool->workers);
		if (!pool->workers) {
			free(pool);
			return NULL;
		}
	}
	if (pthread_mutex_init(&pool->mutex, NULL) != 0) {
		free(pool->workers);
		free(pool);
		return NULL;
	}
	if (pthread_cond_init(&pool->work, NULL) != 0) {
		pthread_mutex_destroy(&pool->mutex);
		free(pool->workers);
		free(pool);
		return NULL;
	}
	for (int i = 0; i < threads; i++) {
		if (pthread_create(&pool->workers[i], NULL, worker_main,
				   pool) != 0) {
			/* Stop and join the ones already started. */
			pool->threads = i;
			cb_pool_destroy(pool);
			return NULL;
		}
	}
	pool->threads = threads;
	return pool;
}

void cb_pool_run(cb_pool *pool, int n, cb_pool_fn fn, void *ctx)
{
	if (n <= 0)
		return;
	assert(fn);
	/* Nothing to share: skip the lock and the wake-ups. */
	if (!pool || pool->threads == 0 || n == 1) {
		run_serial(n, fn, ctx);
		return;
	}

	pool_job job = {.fn = fn, .ctx = ctx, .n = n, .queued = 1};
	atomic_init(&job.next, 0);
	int cond_ok = pthread_cond_init(&job.finished, NULL) == 0;
	if (!cond_ok) {
		/* Cannot wait for helpers, so take none. */
		run_serial(n, fn, ctx);
		return;
	}

	/* The list points at this stack frame only until the job is unlinked
	 * below, before returning (see Lifetime at the top). */
	pthread_mutex_lock(&pool->mutex);
	if (pool->tail)
		pool->tail->link = &job;
	else
		// cppcheck-suppress autoVariables
		pool->head = &job;
	// cppcheck-suppress autoVariables
	pool->tail = &job;
	/* One index stays with the caller; wake at most one worker for each
	 * of the others. */
	if (n - 1 >= pool->threads)
		pthread_cond_broadcast(&pool->work);
	else
		for (int i = 0; i < n - 1; i++)
			pthread_cond_signal(&pool->work);
	pthread_mutex_unlock(&pool->mutex);

	int ran = run_indices(&job);

	pthread_mutex_lock(&pool->mutex);
	job.done += ran;
	/* A worker may already have dropped the exhausted job. */
	if (job.queued)
		unlink_job(pool, &job);
	while (job.refs > 0)
		pthread_cond_wait(&job.finished, &pool->mutex);
	assert(job.done == n);
	pthread_mutex_unlock(&pool->mutex);
	pthread_cond_destroy(&job.finished);
}

void cb_pool_parallel_for(void *pool, int n, cb_pool_fn fn, void *ctx)
{
	cb_pool_run(pool, n, fn, ctx);
}

int cb_pool_threads(const cb_pool *pool)
{
	return pool ? pool->threads : 0;
}

void cb_pool_destroy(cb_pool *pool)
{
	if (!pool)
		return;
	pthread_mutex_lock(&pool->mutex);
	pool->stop = 1;
	pthread_cond_broadcast(&pool->work);
	pthread_mutex_unlock(&pool->mutex);
	for (int i = 0; i < pool->threads; i++)
		pthread_join(pool->workers[i], NULL);
	assert(!pool->head);
	pthread_cond_destroy(&pool->work);
	pthread_mutex_destroy(&pool->mutex);
	free(pool->workers);
	free(pool);
}
