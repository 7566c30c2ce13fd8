/*
 * jobs.h - the bounded render queue: a FIFO of work items consumed by a
 * fixed set of worker pthreads. It knows nothing of frames or HTTP; an
 * item is a callback the submitter fills in.
 *
 * Admission is two-step so that the HTTP layer can suspend a connection
 * only once a slot is certain: jobs_reserve() either takes a slot or says
 * "full" at once (the caller answers 503), then jobs_commit() enqueues.
 * Capacity counts waiting items only; up to `workers` more are running.
 *
 * Order. Not first come, first served: a free worker takes the oldest
 * item of the owner (the submitter's client) with the fewest items
 * running, and among those the one whose last item started longest ago.
 * So one owner's backlog cannot make another's single item wait behind
 * all of it: with N workers, an item waits for at most N running items
 * of others whichever the backlog.
 */
#ifndef CUBOIDD_JOBS_H
#define CUBOIDD_JOBS_H

typedef struct jobs jobs;

/* A work item, embedded in the submitter's own struct. run is called
 * exactly once, on a worker thread (or, for items committed after
 * jobs_stop(), on the committing thread), with cancelled = 1 when the
 * queue is shutting down and the work should be answered, not done.
 * run owns the item from then on (it usually frees its container). */
typedef struct jobs_item {
	struct jobs_item *next;
	void (*run)(struct jobs_item *item, int cancelled);
	double enqueued_ms;		/* set by jobs_commit (monotonic ms) */
	unsigned long long owner;	/* set by the submitter; 0: anonymous */
	struct jobs_owner *queue_owner; /* jobs.c's own */
} jobs_item;

/* Starts `workers` threads (>= 1) with room for `capacity` (>= 0)
 * waiting items. NULL when threads cannot be created. */
jobs *jobs_create(int workers, int capacity);

/* Takes a slot: 0, or -1 when the queue is full or stopping. */
int jobs_reserve(jobs *j);

/* Gives back a slot taken with jobs_reserve() and not committed. */
void jobs_unreserve(jobs *j);

/* Enqueues item into a reserved slot; never fails. */
void jobs_commit(jobs *j, jobs_item *item);

/* One consistent reading of the queue (for /stats): the counts are
 * taken under one lock, so waiting + started counts every committed item
 * exactly once (an item moves from waiting to started atomically). */
typedef struct jobs_counts {
	int waiting;	   /* committed, not yet taken by a worker */
	int running;	   /* taken by a worker, run() not yet returned */
	long long started; /* taken by a worker since jobs_create() */
} jobs_counts;
void jobs_snapshot(jobs *j, jobs_counts *out);

/* Capacity and workers, fixed at jobs_create(). */
int jobs_capacity(const jobs *j);
int jobs_workers(const jobs *j);

/* Stops admission (jobs_reserve fails from now on), runs every waiting
 * item with cancelled = 1, and waits for the running ones to finish and
 * for every reserved slot to be committed (run cancelled) or given back.
 * Idempotent. */
void jobs_stop(jobs *j);

/* Stops (if needed), joins the workers and frees j (NULL allowed). */
void jobs_free(jobs *j);

/* Monotonic clock in milliseconds (the queue's time base). */
double jobs_now_ms(void);

#endif /* CUBOIDD_JOBS_H */
