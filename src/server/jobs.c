/*
 * jobs.c - bounded FIFO of work items on worker pthreads (see jobs.h).
 *
 * One mutex guards the list and the counters; workers sleep on `work`,
 * jobs_stop() waits on `idle`. Items are run outside the lock.
 *
 * The owners with an item waiting or running have an entry each (a list:
 * at most capacity + workers long), freed with their last item; a worker
 * picks by walking the waiting items (see jobs.h, "Order").
 */
#include "server/jobs.h"

#include <assert.h>
#include <pthread.h>
#include <stdlib.h>
#include <time.h>

typedef struct jobs_owner {
	struct jobs_owner *next;
	unsigned long long id;
	int waiting, running;
	long long last_start; /* `started` when its last item started */
} jobs_owner;

struct jobs {
	pthread_mutex_t mutex;
	pthread_cond_t work; /* an item was queued, or stopping */
	pthread_cond_t idle; /* running or reserved dropped */
	jobs_item *head, *tail;
	int capacity;
	int reserved; /* slots taken: waiting + reserved-not-committed */
	int waiting;
	int running;
	long long started; /* items taken by a worker, ever */
	int stopping;
	int nworkers;
	pthread_t *threads;
	jobs_owner *owners;
};

/* The entry of owner id, made when missing (NULL when out of memory: the
 * item is then ordered as an owner with nothing running). Under mutex. */
static jobs_owner *owner_get(jobs *j, unsigned long long id)
{
	for (jobs_owner *o = j->owners; o; o = o->next)
		if (o->id == id)
			return o;
	jobs_owner *o = calloc(1, sizeof *o);
	if (o) {
		o->id = id;
		o->next = j->owners;
		j->owners = o;
	}
	return o;
}

/* Frees o once it has nothing waiting or running. Under mutex. */
static void owner_put(jobs *j, jobs_owner *o)
{
	if (!o || o->waiting || o->running)
		return;
	jobs_owner **p = &j->owners;
	while (*p != o)
		p = &(*p)->next;
	*p = o->next;
	free(o);
}

/* 1 when waiting item a should start before b (see jobs.h, "Order";
 * a is older than b). */
static int goes_first(const jobs_item *a, const jobs_item *b)
{
	const jobs_owner *oa = a->queue_owner, *ob = b->queue_owner;
	int ra = oa ? oa->running : 0, rb = ob ? ob->running : 0;
	if (ra != rb)
		return ra < rb;
	long long la = oa ? oa->last_start : 0, lb = ob ? ob->last_start : 0;
	return la <= lb;
}

/* Unlinks and returns the waiting item to start next. Under mutex, with
 * j->head set. */
static jobs_item *take_next(jobs *j)
{
	jobs_item *best = j->head, *best_prev = NULL;
	for (jobs_item *prev = j->head, *it = j->head->next; it;
	     prev = it, it = it->next)
		if (!goes_first(best, it)) {
			best = it;
			best_prev = prev;
		}
	if (best_prev)
		best_prev->next = best->next;
	else
		j->head = best->next;
	if (j->tail == best)
		j->tail = best_prev;
	return best;
}

double jobs_now_ms(void)
{
	struct timespec t;
	clock_gettime(CLOCK_MONOTONIC, &t);
	return (double)t.tv_sec * 1e3 + (double)t.tv_nsec / 1e6;
}

static void *worker_main(void *arg)
{
	jobs *j = arg;
	pthread_mutex_lock(&j->mutex);
	for (;;) {
		while (!j->head && !j->stopping)
			pthread_cond_wait(&j->work, &j->mutex);
		if (!j->head)
			break; /* stopping and nothing left */
		jobs_item *it = take_next(j);
		j->waiting--;
		j->reserved--;
		j->running++;
		j->started++;
		jobs_owner *o = it->queue_owner;
		if (o) {
			o->waiting--;
			o->running++;
			o->last_start = j->started;
		}
		int cancelled = j->stopping;
		pthread_mutex_unlock(&j->mutex);
		it->next = NULL;
		it->run(it, cancelled); /* it may be gone after this */
		pthread_mutex_lock(&j->mutex);
		if (o) {
			o->running--;
			owner_put(j, o);
		}
		if (--j->running == 0)
			pthread_cond_broadcast(&j->idle);
	}
	pthread_mutex_unlock(&j->mutex);
	return NULL;
}

jobs *jobs_create(int workers, int capacity)
{
	assert(workers >= 1 && capacity >= 0);
	jobs *j = calloc(1, sizeof *j);
	if (!j)
		return NULL;
	j->threads = calloc((size_t)workers, sizeof *j->threads);
	if (!j->threads) {
		free(j);
		return NULL;
	}
	pthread_mutex_init(&j->mutex, NULL);
	pthread_cond_init(&j->work, NULL);
	pthread_cond_init(&j->idle, NULL);
	j->capacity = capacity;
	for (int i = 0; i < workers; i++) {
		if (pthread_create(&j->threads[i], NULL, worker_main, j) != 0)
			break;
		j->nworkers++;
	}
	if (j->nworkers < workers) {
		jobs_free(j);
		return NULL;
	}
	return j;
}

int jobs_reserve(jobs *j)
{
	pthread_mutex_lock(&j->mutex);
	int ok = !j->stopping &&
		 j->reserved < j->capacity + j->nworkers - j->running;
	/* Why the worker term: an idle worker takes an item at once, so a
	 * queue of capacity 0 still admits as many items as there are idle
	 * workers, and capacity N means N may wait while all are busy. */
	if (ok)
		j->reserved++;
	pthread_mutex_unlock(&j->mutex);
	return ok ? 0 : -1;
}

void jobs_unreserve(jobs *j)
{
	pthread_mutex_lock(&j->mutex);
	assert(j->reserved > j->waiting);
	j->reserved--;
	pthread_cond_broadcast(&j->idle);
	pthread_mutex_unlock(&j->mutex);
}

void jobs_commit(jobs *j, jobs_item *item)
{
	item->next = NULL;
	item->enqueued_ms = jobs_now_ms();
	pthread_mutex_lock(&j->mutex);
	if (j->stopping) {
		/* Stopped between reserve and commit: answer it here. */
		j->reserved--;
		pthread_cond_broadcast(&j->idle);
		pthread_mutex_unlock(&j->mutex);
		item->run(item, 1);
		return;
	}
	item->queue_owner = owner_get(j, item->owner);
	if (item->queue_owner)
		item->queue_owner->waiting++;
	if (j->tail)
		j->tail->next = item;
	else
		j->head = item;
	j->tail = item;
	j->waiting++;
	pthread_cond_signal(&j->work);
	pthread_mutex_unlock(&j->mutex);
}

void jobs_snapshot(jobs *j, jobs_counts *out)
{
	pthread_mutex_lock(&j->mutex);
	out->waiting = j->waiting;
	out->running = j->running;
	out->started = j->started;
	pthread_mutex_unlock(&j->mutex);
}

int jobs_capacity(const jobs *j)
{
	return j->capacity;
}

int jobs_workers(const jobs *j)
{
	return j->nworkers;
}

void jobs_stop(jobs *j)
{
	pthread_mutex_lock(&j->mutex);
	j->stopping = 1;
	/* Take the waiting items off the queue and answer them here, so
	 * shutdown does not wait for frames nobody will render. */
	jobs_item *list = j->head;
	j->head = j->tail = NULL;
	for (jobs_item *it = list; it; it = it->next) {
		j->waiting--;
		j->reserved--;
		if (it->queue_owner) {
			it->queue_owner->waiting--;
			owner_put(j, it->queue_owner);
			it->queue_owner = NULL;
		}
	}
	pthread_cond_broadcast(&j->work);
	pthread_mutex_unlock(&j->mutex);
	while (list) {
		jobs_item *next = list->next;
		list->next = NULL;
		list->run(list, 1);
		list = next;
	}
	/* Also wait for slots reserved but not yet committed: their
	 * submitter is between jobs_reserve() and jobs_commit() and will
	 * commit (and so answer, cancelled) or give the slot back. After
	 * this, no item is left that someone still has to answer. */
	pthread_mutex_lock(&j->mutex);
	while (j->running > 0 || j->reserved > 0)
		pthread_cond_wait(&j->idle, &j->mutex);
	pthread_mutex_unlock(&j->mutex);
}

void jobs_free(jobs *j)
{
	if (!j)
		return;
	jobs_stop(j);
	for (int i = 0; i < j->nworkers; i++)
		pthread_join(j->threads[i], NULL);
	pthread_cond_destroy(&j->work);
	pthread_cond_destroy(&j->idle);
	pthread_mutex_destroy(&j->mutex);
	free(j->threads);
	free(j);
}
