/*
 * schedule.c - the thread speed-up that a frame's split into tasks allows,
 * measured without threads (docs/BENCHMARKS.md, section 6).
 *
 * cb_render takes an injected parallel-for. This one runs every task on
 * the calling thread and times each, so a frame yields its serial part
 * (everything outside the tasks) and the cost of each task. The worker
 * pool hands out task indices in order from one atomic counter (pool.c),
 * so N workers take each next index as soon as one is free: the frame on
 * N threads cannot finish before that greedy schedule's makespan plus the
 * serial part. Dividing the one-thread frame time by it gives the
 * speed-up bound of the software; what the real threads reach below it
 * is the machine's (shared caches, memory, other guests).
 *
 *   build/schedule VOLUME [THREADS] [TASK_TILE]     (default 2, 64)
 *
 * Renders the six quick views (as cuboid-bench --views quick), trilinear,
 * product defaults, 512 x 512, pixel and cuboid order, one warm-up frame
 * then the median of five; prints one JSON object per (view, algorithm).
 */
#include "cuboid.h"

#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#define FRAMES 5

static double now_s(void)
{
	struct timespec ts;
	clock_gettime(CLOCK_MONOTONIC, &ts);
	return (double)ts.tv_sec + (double)ts.tv_nsec * 1e-9;
}

/* What one frame's parallel-for calls did. */
typedef struct timing {
	int threads;
	double in_tasks;  /* seconds spent inside tasks, all calls */
	double makespan;  /* sum over calls of the greedy schedule's span */
	double task_max;  /* longest single task */
	int calls, tasks; /* parallel-for calls and tasks in all of them */
	double *worker;	  /* scratch: per-worker finish time */
} timing;

/* The injected parallel-for: the tasks in index order on this thread,
 * each timed and given to the worker that is free first. */
static void run_timed(void *self, int n, cb_task_fn fn, void *ctx)
{
	timing *t = self;
	for (int w = 0; w < t->threads; w++)
		t->worker[w] = 0.0;
	for (int i = 0; i < n; i++) {
		const double t0 = now_s();
		fn(ctx, i);
		const double d = now_s() - t0;
		int free_first = 0;
		for (int w = 1; w < t->threads; w++)
			if (t->worker[w] < t->worker[free_first])
				free_first = w;
		t->worker[free_first] += d;
		t->in_tasks += d;
		t->task_max = d > t->task_max ? d : t->task_max;
	}
	double span = 0.0;
	for (int w = 0; w < t->threads; w++)
		span = t->worker[w] > span ? t->worker[w] : span;
	t->makespan += span;
	t->calls++;
	t->tasks += n;
}

/* A whole number in lo..hi, or -1. */
static long parse_count(const char *s, long lo, long hi)
{
	char *end;
	const long v = strtol(s, &end, 10);
	return end != s && *end == '\0' && v >= lo && v <= hi ? v : -1;
}

static int cmp_double(const void *a, const void *b)
{
	const double x = *(const double *)a, y = *(const double *)b;
	return (x > y) - (x < y);
}

int main(int argc, char **argv)
{
	if (argc < 2 || argc > 4) {
		fprintf(stderr,
			"usage: schedule VOLUME [THREADS] [TASK_TILE]\n");
		return 2;
	}
	const int threads = argc > 2 ? (int)parse_count(argv[2], 1, 1024) : 2;
	const int task_tile =
	    argc > 3 ? (int)parse_count(argv[3], 1, 4096) : 64;
	if (threads < 0 || task_tile < 0) {
		fprintf(stderr, "schedule: THREADS must be 1..1024 and "
				"TASK_TILE 1..4096\n");
		return 2;
	}
	cb_volume *vol;
	cb_error err;
	if (cb_volume_load(argv[1], NULL, &vol, &err)) {
		fprintf(stderr, "schedule: %s\n", err.message);
		return 1;
	}
	static const struct {
		const char *name;
		double az, el;
	} views[] = {{"0-0", 0, 0},	 {"+00", 90, 0},   {"00+", 0, 90},
		     {"+-+", 45, 35.26}, {"obl1", 30, 20}, {"obl3", 160, 40}};
	cb_render_params p;
	cb_render_params_default(&p);
	p.interp = CB_INTERP_LINEAR;
	p.task_tile = task_tile;
	uint8_t *rgb = malloc((size_t)p.camera.width * p.camera.height * 3);
	double *worker = malloc((size_t)threads * sizeof *worker);
	if (!rgb || !worker) {
		fprintf(stderr, "schedule: out of memory\n");
		return 1;
	}
	const cb_algo algos[2] = {CB_ALGO_PIXEL, CB_ALGO_CUBOID};
	for (size_t v = 0; v < sizeof views / sizeof views[0]; v++)
		for (int a = 0; a < 2; a++) {
			p.camera.azimuth_deg = views[v].az;
			p.camera.elevation_deg = views[v].el;
			p.algo = algos[a];
			double total[FRAMES], bound[FRAMES], serial[FRAMES];
			timing t = {0};
			for (int k = -1; k < FRAMES; k++) {
				t = (timing){.threads = threads,
					     .worker = worker};
				const cb_parallel_for pf = {run_timed, &t};
				const double t0 = now_s();
				if (cb_render(vol, &p, &pf, rgb, NULL, &err)) {
					fprintf(stderr, "schedule: %s\n",
						err.message);
					return 1;
				}
				const double d = now_s() - t0;
				if (k < 0)
					continue; /* warm-up */
				total[k] = d;
				serial[k] = d - t.in_tasks;
				bound[k] = d / (serial[k] + t.makespan);
			}
			qsort(total, FRAMES, sizeof total[0], cmp_double);
			qsort(serial, FRAMES, sizeof serial[0], cmp_double);
			qsort(bound, FRAMES, sizeof bound[0], cmp_double);
			printf(
			    "{\"view\":\"%s\",\"algo\":\"%s\",\"threads\":%d,"
			    "\"task_tile\":%d,\"tasks\":%d,\"calls\":%d,"
			    "\"frame_ms\":%.3f,\"serial_ms\":%.3f,"
			    "\"longest_task_ms\":%.3f,"
			    "\"speedup_bound\":%.3f}\n",
			    views[v].name, a ? "cuboid" : "pixel", threads,
			    task_tile, t.tasks, t.calls,
			    total[FRAMES / 2] * 1e3, serial[FRAMES / 2] * 1e3,
			    t.task_max * 1e3, bound[FRAMES / 2]);
		}
	free(worker);
	free(rgb);
	cb_volume_free(vol);
	return 0;
}
