/* test_pool.c - the fork-join pool: coverage, concurrency, nesting. */
#include <stdarg.h>
#include <stddef.h>
#include <setjmp.h>
#include <stdint.h>
#include <cmocka.h>

#include "cuboid.h"
#include "cuboid_pool.h"

#include <pthread.h>
#include <stdatomic.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

/* Counts how often each index ran. */
typedef struct counts {
	int n;
	atomic_int *hits;
	atomic_int calls;
} counts;

static void counts_init(counts *c, int n)
{
	c->n = n;
	c->hits = calloc((size_t)(n > 0 ? n : 1), sizeof *c->hits);
	assert_non_null(c->hits);
	for (int i = 0; i < n; i++)
		atomic_init(&c->hits[i], 0);
	atomic_init(&c->calls, 0);
}

static void count_task(void *ctx, int index)
{
	counts *c = ctx;
	/* Out-of-range indices would corrupt memory: catch them first. */
	if (index < 0 || index >= c->n)
		abort();
	atomic_fetch_add(&c->hits[index], 1);
	atomic_fetch_add(&c->calls, 1);
}

static void check_once(counts *c)
{
	assert_int_equal(atomic_load(&c->calls), c->n);
	for (int i = 0; i < c->n; i++)
		if (atomic_load(&c->hits[i]) != 1)
			fail_msg("n %d: index %d ran %d times", c->n, i,
				 atomic_load(&c->hits[i]));
	free(c->hits);
}

static const int sizes[] = {0, 1, 2, 3, 4, 5, 7, 8, 16, 63, 64, 65, 1000, 4097};

static void run_sizes(cb_pool *pool)
{
	for (size_t s = 0; s < sizeof sizes / sizeof sizes[0]; s++) {
		for (int rep = 0; rep < 20; rep++) {
			counts c;
			counts_init(&c, sizes[s]);
			cb_pool_run(pool, sizes[s], count_task, &c);
			check_once(&c);
		}
	}
	/* Negative n: nothing runs. */
	counts c;
	counts_init(&c, 0);
	cb_pool_run(pool, -5, count_task, &c);
	check_once(&c);
}

static void test_every_index_once(void **state)
{
	(void)state;
	const int threads[] = {1, 2, 3, 8};
	for (size_t t = 0; t < sizeof threads / sizeof threads[0]; t++) {
		cb_pool *pool = cb_pool_create(threads[t]);
		assert_non_null(pool);
		assert_int_equal(cb_pool_threads(pool), threads[t]);
		run_sizes(pool);
		cb_pool_destroy(pool);
	}
}

/* threads == 0: everything on the caller, in order. */
typedef struct serial_ctx {
	pthread_t caller;
	int next;
	int wrong;
} serial_ctx;

static void serial_task(void *ctx, int index)
{
	serial_ctx *s = ctx;
	if (!pthread_equal(pthread_self(), s->caller) || index != s->next)
		s->wrong++;
	s->next++;
}

static void test_zero_threads(void **state)
{
	(void)state;
	cb_pool *pool = cb_pool_create(0);
	assert_non_null(pool);
	assert_int_equal(cb_pool_threads(pool), 0);
	run_sizes(pool);
	serial_ctx s = {.caller = pthread_self()};
	cb_pool_run(pool, 100, serial_task, &s);
	assert_int_equal(s.next, 100);
	assert_int_equal(s.wrong, 0);
	cb_pool_destroy(pool);

	assert_null(cb_pool_create(-1));
	cb_pool_destroy(NULL);
}

/* The cb_parallel_for adapter. */
static void test_parallel_for_adapter(void **state)
{
	(void)state;
	cb_pool *pool = cb_pool_create(2);
	assert_non_null(pool);
	cb_parallel_for pf = {cb_pool_parallel_for, pool};
	counts c;
	counts_init(&c, 333);
	pf.run(pf.self, 333, count_task, &c);
	check_once(&c);
	cb_pool_destroy(pool);
}

/* Four threads submit at once, many times, with jobs of several sizes. */
typedef struct submitter {
	cb_pool *pool;
	int seed;
	int failures;
} submitter;

static void *submit_main(void *arg)
{
	submitter *s = arg;
	for (int rep = 0; rep < 200; rep++) {
		int n = (s->seed * 7919 + rep * 104729) % 300;
		counts c;
		counts_init(&c, n);
		cb_pool_run(s->pool, n, count_task, &c);
		if (atomic_load(&c.calls) != n)
			s->failures++;
		for (int i = 0; i < n; i++)
			if (atomic_load(&c.hits[i]) != 1)
				s->failures++;
		free(c.hits);
	}
	return NULL;
}

static void test_concurrent_submitters(void **state)
{
	(void)state;
	const int threads[] = {1, 3, 4};
	for (size_t t = 0; t < sizeof threads / sizeof threads[0]; t++) {
		cb_pool *pool = cb_pool_create(threads[t]);
		assert_non_null(pool);
		pthread_t th[4];
		submitter sub[4];
		for (int i = 0; i < 4; i++) {
			sub[i] = (submitter){pool, i + 1, 0};
			assert_int_equal(
			    pthread_create(&th[i], NULL, submit_main, &sub[i]),
			    0);
		}
		for (int i = 0; i < 4; i++) {
			pthread_join(th[i], NULL);
			assert_int_equal(sub[i].failures, 0);
		}
		cb_pool_destroy(pool);
	}
}

/* A task that runs a job of its own on the same pool, two levels deep:
 * like the server rendering frames on the pool, each splitting into
 * tiles on the same pool. With every worker inside an outer task this
 * deadlocks unless submitters work on their own jobs. */
typedef struct nest_ctx {
	cb_pool *pool;
	int inner_n;
	int depth;
	atomic_int leaves;
	atomic_int bad;
} nest_ctx;

typedef struct nest_inner {
	nest_ctx *top;
	int depth;
} nest_inner;

static void nest_task(void *ctx, int index);

static void nest_run(nest_ctx *top, int depth)
{
	if (depth == top->depth) {
		atomic_fetch_add(&top->leaves, 1);
		return;
	}
	nest_inner in = {top, depth + 1};
	counts c;
	counts_init(&c, top->inner_n);
	/* Run the inner job and, inside it, go one level deeper. */
	cb_pool_run(top->pool, top->inner_n, count_task, &c);
	if (atomic_load(&c.calls) != top->inner_n)
		atomic_fetch_add(&top->bad, 1);
	for (int i = 0; i < top->inner_n; i++)
		if (atomic_load(&c.hits[i]) != 1)
			atomic_fetch_add(&top->bad, 1);
	free(c.hits);
	cb_pool_run(top->pool, top->inner_n, nest_task, &in);
}

static void nest_task(void *ctx, int index)
{
	nest_inner *in = ctx;
	(void)index;
	nest_run(in->top, in->depth);
}

static void test_nested(void **state)
{
	(void)state;
	const int threads[] = {1, 2, 4};
	for (size_t t = 0; t < sizeof threads / sizeof threads[0]; t++) {
		cb_pool *pool = cb_pool_create(threads[t]);
		assert_non_null(pool);
		for (int rep = 0; rep < 10; rep++) {
			nest_ctx top = {.pool = pool, .inner_n = 6, .depth = 3};
			atomic_init(&top.leaves, 0);
			atomic_init(&top.bad, 0);
			nest_run(&top, 0);
			/* 6^3 leaves, each inner job exactly once. */
			assert_int_equal(atomic_load(&top.leaves), 6 * 6 * 6);
			assert_int_equal(atomic_load(&top.bad), 0);
		}
		cb_pool_destroy(pool);
	}
}

/* Results written by tasks are visible after cb_pool_run returns
 * (plain, non-atomic writes: TSan would flag a missing happens-before). */
static void square_task(void *ctx, int index)
{
	long *out = ctx;
	out[index] = (long)index * index;
}

static void test_results_visible(void **state)
{
	(void)state;
	cb_pool *pool = cb_pool_create(3);
	assert_non_null(pool);
	enum { N = 10000 };
	long *out = calloc(N, sizeof *out);
	assert_non_null(out);
	for (int rep = 0; rep < 10; rep++) {
		memset(out, 0xff, N * sizeof *out);
		cb_pool_run(pool, N, square_task, out);
		for (long i = 0; i < N; i++)
			assert_int_equal(out[i], i * i);
	}
	free(out);
	cb_pool_destroy(pool);
}

/* The threads that ran a job's tasks. */
typedef struct crew {
	pthread_mutex_t lock;
	pthread_t seen[16];
	int distinct, want;
	double give_up; /* when waiting tasks stop waiting */
} crew;

static double now_s(void)
{
	struct timespec ts;
	clock_gettime(CLOCK_MONOTONIC, &ts);
	return (double)ts.tv_sec + (double)ts.tv_nsec * 1e-9;
}

/* Notes the thread, then holds its task until `want` threads have shown
 * up (or the job's 10 s have passed), so that no thread can run every
 * task alone. */
static void crew_task(void *ctx, int index)
{
	(void)index;
	crew *c = ctx;
	pthread_mutex_lock(&c->lock);
	int known = 0;
	for (int i = 0; i < c->distinct; i++)
		known |= pthread_equal(c->seen[i], pthread_self());
	if (!known && c->distinct < 16)
		c->seen[c->distinct++] = pthread_self();
	pthread_mutex_unlock(&c->lock);
	for (;;) {
		pthread_mutex_lock(&c->lock);
		const int enough = c->distinct >= c->want;
		pthread_mutex_unlock(&c->lock);
		if (enough || now_s() > c->give_up)
			return;
		const struct timespec pause = {0, 100000};
		nanosleep(&pause, NULL);
	}
}

/* A pool of k workers runs a job on k + 1 threads: the workers and the
 * caller. The tools rely on it (a pool for N threads in all is
 * cb_pool_create(N - 1)); counting the caller twice had them run N + 1
 * threads on N cores. */
static void test_workers_plus_caller(void **state)
{
	(void)state;
	for (int k = 1; k <= 3; k += 2) {
		cb_pool *pool = cb_pool_create(k);
		assert_non_null(pool);
		crew c = {.distinct = 0};
		pthread_mutex_init(&c.lock, NULL);
		c.want = k + 1;
		c.give_up = now_s() + 10.0;
		cb_pool_run(pool, 4 * (k + 1), crew_task, &c);
		assert_int_equal(c.distinct, k + 1);
		int caller = 0;
		for (int i = 0; i < c.distinct; i++)
			caller |= pthread_equal(c.seen[i], pthread_self());
		assert_true(caller);
		pthread_mutex_destroy(&c.lock);
		cb_pool_destroy(pool);
	}
}

/* Destroying a pool right after creating it joins idle workers. */
static void test_create_destroy(void **state)
{
	(void)state;
	for (int i = 0; i < 50; i++) {
		cb_pool *pool = cb_pool_create(1 + i % 4);
		assert_non_null(pool);
		cb_pool_destroy(pool);
	}
}

int main(void)
{
	const struct CMUnitTest tests[] = {
	    cmocka_unit_test(test_every_index_once),
	    cmocka_unit_test(test_zero_threads),
	    cmocka_unit_test(test_parallel_for_adapter),
	    cmocka_unit_test(test_concurrent_submitters),
	    cmocka_unit_test(test_nested),
	    cmocka_unit_test(test_results_visible),
	    cmocka_unit_test(test_workers_plus_caller),
	    cmocka_unit_test(test_create_destroy),
	};
	return cmocka_run_group_tests(tests, NULL, NULL);
}
