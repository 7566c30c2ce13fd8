/*
 * stats.c - counters and latency histograms (see stats.h).
 */
#include "server/stats.h"

#include <cjson/cJSON.h>

#include <assert.h>
#include <math.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#define PER_OCTAVE 8
#define OCTAVES 27 /* 1 us .. 2^27 us = 134 s */
#define NFINE (PER_OCTAVE * OCTAVES)
#define MAX_STATUS 600

/* Prometheus bucket bounds in seconds: round numbers people can read. */
static const double PROM_LE[] = {0.0005, 0.001, 0.0025, 0.005, 0.01,
				 0.025,	 0.05,	0.1,	0.25,  0.5,
				 1,	 2.5,	5,	10};
#define NPROM (sizeof PROM_LE / sizeof PROM_LE[0])

typedef struct hist {
	long long fine[NFINE];
	long long prom[NPROM]; /* non-cumulative; +Inf is count - sum */
	long long count;
	double sum_ms, min_ms, max_ms;
} hist;

struct stats {
	pthread_mutex_t mutex;
	struct timespec started;
	int nalgos;
	char algo_names[STATS_MAX_ALGOS][16];
	long long frames[STATS_MAX_ALGOS];
	hist lat[STATS_MAX_ALGOS][STATS_NLAT];
	long long by_status[MAX_STATUS];
	long long requests, bytes, cancelled, deadline;
};

static const char *const LAT_NAMES[STATS_NLAT] = {"queue", "render", "encode",
						  "total"};

stats *stats_create(int nalgos, const char *const *algo_names)
{
	assert(nalgos > 0 && nalgos <= STATS_MAX_ALGOS);
	stats *s = calloc(1, sizeof *s);
	if (!s)
		return NULL;
	pthread_mutex_init(&s->mutex, NULL);
	clock_gettime(CLOCK_MONOTONIC, &s->started);
	s->nalgos = nalgos;
	for (int i = 0; i < nalgos; i++)
		snprintf(s->algo_names[i], sizeof s->algo_names[i], "%s",
			 algo_names[i]);
	return s;
}

void stats_free(stats *s)
{
	if (!s)
		return;
	pthread_mutex_destroy(&s->mutex);
	free(s);
}

static int fine_bucket(double ms)
{
	double us = ms * 1e3;
	if (!(us > 1.0))
		return 0;
	int k = (int)floor(log2(us) * PER_OCTAVE);
	return k < 0 ? 0 : k >= NFINE ? NFINE - 1 : k;
}

static void hist_add(hist *h, double ms)
{
	if (!isfinite(ms) || ms < 0)
		ms = 0;
	h->fine[fine_bucket(ms)]++;
	for (size_t i = 0; i < NPROM; i++)
		if (ms <= PROM_LE[i] * 1e3) {
			h->prom[i]++;
			break;
		}
	if (h->count == 0 || ms < h->min_ms)
		h->min_ms = ms;
	if (h->count == 0 || ms > h->max_ms)
		h->max_ms = ms;
	h->count++;
	h->sum_ms += ms;
}

/* Quantile by geometric interpolation inside the bucket that holds the
 * rank, clamped to the observed range. Caller holds the mutex. */
static double hist_quantile(const hist *h, double q)
{
	if (h->count == 0)
		return 0;
	if (q <= 0)
		return h->min_ms;
	if (q >= 1)
		return h->max_ms;
	double rank = q * (double)h->count;
	long long cum = 0;
	for (int k = 0; k < NFINE; k++) {
		if (!h->fine[k])
			continue;
		if ((double)(cum + h->fine[k]) >= rank) {
			double f = (rank - (double)cum) / (double)h->fine[k];
			double lo_us =
			    k == 0 ? 0.0 : exp2((double)k / PER_OCTAVE);
			double hi_us = exp2((double)(k + 1) / PER_OCTAVE);
			double us =
			    k == 0 ? hi_us * f : lo_us * pow(hi_us / lo_us, f);
			double ms = us / 1e3;
			if (ms < h->min_ms)
				ms = h->min_ms;
			if (ms > h->max_ms)
				ms = h->max_ms;
			return ms;
		}
		cum += h->fine[k];
	}
	return h->max_ms;
}

void stats_request(stats *s, int status, size_t bytes)
{
	pthread_mutex_lock(&s->mutex);
	s->requests++;
	s->bytes += (long long)bytes;
	/* 0: no response was queued (the client left first). */
	if (status >= 100 && status < MAX_STATUS)
		s->by_status[status]++;
	pthread_mutex_unlock(&s->mutex);
}

void stats_frame(stats *s, int algo, const double ms[STATS_NLAT])
{
	if (algo < 0 || algo >= s->nalgos)
		return;
	pthread_mutex_lock(&s->mutex);
	s->frames[algo]++;
	for (int k = 0; k < STATS_NLAT; k++)
		hist_add(&s->lat[algo][k], ms[k]);
	pthread_mutex_unlock(&s->mutex);
}

void stats_cancelled(stats *s)
{
	pthread_mutex_lock(&s->mutex);
	s->cancelled++;
	pthread_mutex_unlock(&s->mutex);
}

void stats_deadline(stats *s)
{
	pthread_mutex_lock(&s->mutex);
	s->deadline++;
	pthread_mutex_unlock(&s->mutex);
}

double stats_quantile(stats *s, int algo, int kind, double q)
{
	if (algo < 0 || algo >= s->nalgos || kind < 0 || kind >= STATS_NLAT)
		return 0;
	pthread_mutex_lock(&s->mutex);
	double v = hist_quantile(&s->lat[algo][kind], q);
	pthread_mutex_unlock(&s->mutex);
	return v;
}

static double uptime_s(const stats *s)
{
	struct timespec t;
	clock_gettime(CLOCK_MONOTONIC, &t);
	return (double)(t.tv_sec - s->started.tv_sec) +
	       (double)(t.tv_nsec - s->started.tv_nsec) / 1e9;
}

/* Rounds to 3 decimals so the JSON stays readable. */
static double r3(double x)
{
	return round(x * 1e3) / 1e3;
}

/* /stats' "mpi": the ranks, the bounds and each rank's totals. */
static void mpi_json(cJSON *root, const stats_mpi *m)
{
	cJSON *o = cJSON_AddObjectToObject(root, "mpi");
	cJSON_AddNumberToObject(o, "ranks", m->ranks);
	cJSON_AddNumberToObject(o, "halo", m->halo);
	cJSON_AddNumberToObject(o, "timeout_ms", m->timeout_ms);
	cJSON_AddBoolToObject(o, "broken", m->broken);
	cJSON_AddStringToObject(o, "reason", m->reason);
	cJSON_AddNumberToObject(o, "frames", (double)m->frames);
	cJSON_AddNumberToObject(o, "frames_failed", (double)m->frames_failed);
	cJSON *arr = cJSON_AddArrayToObject(o, "per_rank");
	for (int r = 0; r < m->ranks; r++) {
		const stats_mpi_rank *k = &m->rank[r];
		cJSON *e = cJSON_CreateObject();
		cJSON_AddItemToArray(arr, e);
		cJSON_AddNumberToObject(e, "rank", r);
		cJSON_AddNumberToObject(e, "frames", (double)k->frames);
		cJSON_AddNumberToObject(e, "render_ms", r3(k->render_ms));
		cJSON_AddNumberToObject(e, "wait_ms", r3(k->wait_ms));
		cJSON_AddNumberToObject(e, "sent_bytes", k->sent_bytes);
		cJSON_AddNumberToObject(e, "slab_rays", (double)k->slab_rays);
		cJSON_AddNumberToObject(e, "resident_bytes",
					(double)k->resident_bytes);
		cJSON *slabs = cJSON_AddArrayToObject(e, "slabs");
		for (int i = 0; i < k->nslabs; i++) {
			const stats_mpi_slab *sl = &k->slabs[i];
			cJSON *so = cJSON_CreateObject();
			cJSON_AddItemToArray(slabs, so);
			cJSON_AddStringToObject(so, "volume", sl->volume);
			cJSON_AddNumberToObject(so, "z0", sl->z0);
			cJSON_AddNumberToObject(so, "z1", sl->z1);
			int held[2] = {sl->held_lo, sl->held_hi};
			cJSON_AddItemToObject(so, "held",
					      cJSON_CreateIntArray(held, 2));
			cJSON_AddNumberToObject(so, "resident_bytes",
						(double)sl->resident_bytes);
		}
	}
}

char *stats_json(stats *s, const stats_gauges *g, size_t *len)
{
	cJSON *root = cJSON_CreateObject();
	if (!root)
		return NULL;
	pthread_mutex_lock(&s->mutex);
	cJSON_AddNumberToObject(root, "uptime_s", r3(uptime_s(s)));
	cJSON_AddNumberToObject(root, "requests", (double)s->requests);
	cJSON_AddNumberToObject(root, "bytes_sent", (double)s->bytes);
	cJSON_AddNumberToObject(root, "frames_cancelled", (double)s->cancelled);
	cJSON_AddNumberToObject(root, "frames_deadline", (double)s->deadline);
	cJSON *frames = cJSON_AddObjectToObject(root, "frames");
	long long total = 0;
	for (int a = 0; a < s->nalgos; a++) {
		cJSON_AddNumberToObject(frames, s->algo_names[a],
					(double)s->frames[a]);
		total += s->frames[a];
	}
	cJSON_AddNumberToObject(frames, "total", (double)total);
	cJSON *by = cJSON_AddObjectToObject(root, "responses_by_status");
	cJSON *errs = cJSON_AddObjectToObject(root, "errors_by_status");
	for (int st = 0; st < MAX_STATUS; st++) {
		if (!s->by_status[st])
			continue;
		/* 12: room for any int, so GCC at -O1 (sanitizer builds)
		 * sees no truncation either. */
		char key[12];
		snprintf(key, sizeof key, "%d", st);
		cJSON_AddNumberToObject(by, key, (double)s->by_status[st]);
		if (st >= 400)
			cJSON_AddNumberToObject(errs, key,
						(double)s->by_status[st]);
	}
	cJSON *q = cJSON_AddObjectToObject(root, "queue");
	cJSON_AddNumberToObject(q, "depth", g->queue_depth);
	cJSON_AddNumberToObject(q, "capacity", g->queue_capacity);
	cJSON_AddNumberToObject(q, "running", g->running);
	cJSON_AddNumberToObject(q, "started", (double)g->started);
	cJSON_AddNumberToObject(q, "workers", g->workers);
	cJSON_AddNumberToObject(q, "threads", g->threads);
	cJSON *vols = cJSON_AddObjectToObject(root, "volumes");
	cJSON_AddNumberToObject(vols, "loaded", g->volumes_loaded);
	cJSON_AddNumberToObject(vols, "failed", g->volumes_failed);
	cJSON_AddBoolToObject(root, "draining", g->draining);
	cJSON *conns = cJSON_AddObjectToObject(root, "connections");
	cJSON_AddNumberToObject(conns, "open", (double)g->conns_open);
	cJSON_AddNumberToObject(conns, "refused", (double)g->conns_refused);
	cJSON_AddNumberToObject(conns, "timed_out", (double)g->conns_timed_out);
	cJSON_AddNumberToObject(conns, "slow_readers",
				(double)g->conns_slow_readers);
	cJSON *fb = cJSON_AddObjectToObject(root, "frame_budget");
	cJSON_AddNumberToObject(fb, "bytes_held", (double)g->frame_bytes_held);
	cJSON_AddNumberToObject(fb, "bytes_limit",
				(double)g->frame_bytes_limit);
	cJSON_AddNumberToObject(fb, "frames_held", (double)g->frames_held);
	cJSON_AddNumberToObject(fb, "refused_budget",
				(double)g->refused_budget);
	cJSON_AddNumberToObject(fb, "refused_client_share",
				(double)g->refused_client_share);
	if (g->mpi)
		mpi_json(root, g->mpi);
	cJSON *lat = cJSON_AddObjectToObject(root, "latency_ms");
	for (int a = 0; a < s->nalgos; a++) {
		cJSON *al = cJSON_AddObjectToObject(lat, s->algo_names[a]);
		for (int k = 0; k < STATS_NLAT; k++) {
			const hist *h = &s->lat[a][k];
			cJSON *o = cJSON_AddObjectToObject(al, LAT_NAMES[k]);
			cJSON_AddNumberToObject(o, "count", (double)h->count);
			cJSON_AddNumberToObject(
			    o, "mean",
			    h->count ? r3(h->sum_ms / (double)h->count) : 0);
			cJSON_AddNumberToObject(o, "p50",
						r3(hist_quantile(h, 0.50)));
			cJSON_AddNumberToObject(o, "p90",
						r3(hist_quantile(h, 0.90)));
			cJSON_AddNumberToObject(o, "p99",
						r3(hist_quantile(h, 0.99)));
			cJSON_AddNumberToObject(o, "max", r3(h->max_ms));
		}
	}
	pthread_mutex_unlock(&s->mutex);
	char *out = cJSON_PrintUnformatted(root);
	cJSON_Delete(root);
	if (out && len)
		*len = strlen(out);
	return out;
}

/* A growable string for the Prometheus text. */
typedef struct sbuf {
	char *p;
	size_t n, cap;
	int oom;
} sbuf;

static void sb_printf(sbuf *b, const char *fmt, ...)
    __attribute__((format(printf, 2, 3)));

static void sb_printf(sbuf *b, const char *fmt, ...)
{
	if (b->oom)
		return;
	for (;;) {
		va_list ap;
		va_start(ap, fmt);
		int n = vsnprintf(b->p + b->n, b->cap - b->n, fmt, ap);
		va_end(ap);
		if (n < 0) {
			b->oom = 1;
			return;
		}
		if ((size_t)n < b->cap - b->n) {
			b->n += (size_t)n;
			return;
		}
		size_t ncap = (b->cap + (size_t)n + 1) * 2;
		char *np = realloc(b->p, ncap);
		if (!np) {
			b->oom = 1;
			return;
		}
		b->p = np;
		b->cap = ncap;
	}
}

static void prom_header(sbuf *b, const char *name, const char *type,
			const char *help)
{
	sb_printf(b, "# HELP %s %s\n# TYPE %s %s\n", name, help, name, type);
}

/* cuboidd --mpi's series, labelled rank="N". */
static void mpi_prometheus(sbuf *b, const stats_mpi *m)
{
	prom_header(b, "cuboid_mpi_ranks", "gauge",
		    "MPI ranks the volumes are split across.");
	sb_printf(b, "cuboid_mpi_ranks %d\n", m->ranks);
	prom_header(b, "cuboid_mpi_broken", "gauge",
		    "1 once a rank stopped answering (frames get 503).");
	sb_printf(b, "cuboid_mpi_broken %d\n", m->broken ? 1 : 0);
	static const struct {
		const char *name, *type, *help;
	} series[] = {
	    {"cuboid_mpi_rank_frames_total", "counter",
	     "Frames the rank took part in."},
	    {"cuboid_mpi_rank_render_seconds_total", "counter",
	     "Seconds the rank spent rendering its slab (cb_render_slab)."},
	    {"cuboid_mpi_rank_wait_seconds_total", "counter",
	     "Seconds the rank spent waiting for ray states."},
	    {"cuboid_mpi_rank_sent_bytes_total", "counter",
	     "Bytes of ray state the rank sent."},
	    {"cuboid_mpi_rank_resident_bytes", "gauge",
	     "Bytes of volume slabs the rank holds."},
	};
	for (size_t k = 0; k < sizeof series / sizeof series[0]; k++) {
		prom_header(b, series[k].name, series[k].type, series[k].help);
		for (int r = 0; r < m->ranks; r++) {
			const stats_mpi_rank *e = &m->rank[r];
			const double v[] = {(double)e->frames,
					    e->render_ms / 1e3,
					    e->wait_ms / 1e3, e->sent_bytes,
					    (double)e->resident_bytes};
			sb_printf(b, "%s{rank=\"%d\"} %.6f\n", series[k].name,
				  r, v[k]);
		}
	}
}

char *stats_prometheus(stats *s, const stats_gauges *g, size_t *len)
{
	sbuf b = {malloc(16384), 0, 16384, 0};
	if (!b.p)
		return NULL;
	b.p[0] = '\0';
	pthread_mutex_lock(&s->mutex);
	prom_header(&b, "cuboid_uptime_seconds", "gauge",
		    "Seconds since cuboidd started.");
	sb_printf(&b, "cuboid_uptime_seconds %.3f\n", uptime_s(s));
	prom_header(&b, "cuboid_http_requests_total", "counter",
		    "HTTP requests answered, by status code.");
	for (int st = 0; st < MAX_STATUS; st++)
		if (s->by_status[st])
			sb_printf(&b,
				  "cuboid_http_requests_total{code=\"%d\"} "
				  "%lld\n",
				  st, s->by_status[st]);
	prom_header(&b, "cuboid_http_response_bytes_total", "counter",
		    "Body bytes of all responses.");
	sb_printf(&b, "cuboid_http_response_bytes_total %lld\n", s->bytes);
	prom_header(&b, "cuboid_frames_total", "counter",
		    "Frames rendered, by traversal algorithm.");
	for (int a = 0; a < s->nalgos; a++)
		sb_printf(&b, "cuboid_frames_total{algo=\"%s\"} %lld\n",
			  s->algo_names[a], s->frames[a]);
	prom_header(&b, "cuboid_frames_cancelled_total", "counter",
		    "Frames dropped because the client went away.");
	sb_printf(&b, "cuboid_frames_cancelled_total %lld\n", s->cancelled);
	prom_header(&b, "cuboid_frames_deadline_total", "counter",
		    "Frames stopped by the render deadline (503/504).");
	sb_printf(&b, "cuboid_frames_deadline_total %lld\n", s->deadline);
	prom_header(&b, "cuboid_connections_open", "gauge",
		    "Client connections open now.");
	sb_printf(&b, "cuboid_connections_open %lld\n", g->conns_open);
	prom_header(&b, "cuboid_connections_refused_total", "counter",
		    "Connections answered 503 over a connection limit.");
	sb_printf(&b, "cuboid_connections_refused_total %lld\n",
		  g->conns_refused);
	prom_header(&b, "cuboid_connections_timed_out_total", "counter",
		    "Connections dropped for not sending a complete request "
		    "in time.");
	sb_printf(&b, "cuboid_connections_timed_out_total %lld\n",
		  g->conns_timed_out);
	prom_header(&b, "cuboid_connections_slow_readers_total", "counter",
		    "Connections closed for reading a reply slower than "
		    "--min-send-rate.");
	sb_printf(&b, "cuboid_connections_slow_readers_total %lld\n",
		  g->conns_slow_readers);
	prom_header(&b, "cuboid_frame_bytes_held", "gauge",
		    "Bytes of frames admitted and not yet sent (pixels, then "
		    "the encoded reply).");
	sb_printf(&b, "cuboid_frame_bytes_held %lld\n", g->frame_bytes_held);
	prom_header(&b, "cuboid_frame_bytes_limit", "gauge",
		    "The frame budget (--max-response-bytes).");
	sb_printf(&b, "cuboid_frame_bytes_limit %lld\n", g->frame_bytes_limit);
	prom_header(&b, "cuboid_frames_refused_total", "counter",
		    "Frames answered 503 over the frame budget or a client's "
		    "share of it.");
	sb_printf(&b, "cuboid_frames_refused_total{reason=\"budget\"} %lld\n",
		  g->refused_budget);
	sb_printf(&b,
		  "cuboid_frames_refused_total{reason=\"client_share\"} "
		  "%lld\n",
		  g->refused_client_share);
	prom_header(&b, "cuboid_queue_depth", "gauge",
		    "Frames waiting for a render worker.");
	sb_printf(&b, "cuboid_queue_depth %d\n", g->queue_depth);
	prom_header(&b, "cuboid_queue_capacity", "gauge",
		    "Frames that may wait before requests get 503.");
	sb_printf(&b, "cuboid_queue_capacity %d\n", g->queue_capacity);
	prom_header(&b, "cuboid_frames_in_flight", "gauge",
		    "Frames being rendered or encoded now.");
	sb_printf(&b, "cuboid_frames_in_flight %d\n", g->running);
	prom_header(&b, "cuboid_frames_started_total", "counter",
		    "Frames a render worker took up (finished or not).");
	sb_printf(&b, "cuboid_frames_started_total %lld\n", g->started);
	prom_header(&b, "cuboid_render_workers", "gauge",
		    "Frames that can render at once.");
	sb_printf(&b, "cuboid_render_workers %d\n", g->workers);
	prom_header(&b, "cuboid_volumes", "gauge",
		    "Volumes in the catalog, by load state.");
	sb_printf(&b, "cuboid_volumes{state=\"loaded\"} %d\n",
		  g->volumes_loaded);
	sb_printf(&b, "cuboid_volumes{state=\"failed\"} %d\n",
		  g->volumes_failed);
	prom_header(&b, "cuboid_draining", "gauge", "1 while shutting down.");
	sb_printf(&b, "cuboid_draining %d\n", g->draining ? 1 : 0);
	if (g->mpi)
		mpi_prometheus(&b, g->mpi);
	for (int k = 0; k < STATS_NLAT; k++) {
		char name[64], help[128];
		snprintf(name, sizeof name, "cuboid_frame_%s_seconds",
			 LAT_NAMES[k]);
		snprintf(help, sizeof help,
			 "Per-frame %s time, by traversal algorithm.",
			 LAT_NAMES[k]);
		prom_header(&b, name, "histogram", help);
		for (int a = 0; a < s->nalgos; a++) {
			const hist *h = &s->lat[a][k];
			long long cum = 0;
			for (size_t i = 0; i < NPROM; i++) {
				cum += h->prom[i];
				sb_printf(&b,
					  "%s_bucket{algo=\"%s\",le=\"%g\"} "
					  "%lld\n",
					  name, s->algo_names[a], PROM_LE[i],
					  cum);
			}
			sb_printf(&b,
				  "%s_bucket{algo=\"%s\",le=\"+Inf\"} %lld\n",
				  name, s->algo_names[a], h->count);
			sb_printf(&b, "%s_sum{algo=\"%s\"} %.6f\n", name,
				  s->algo_names[a], h->sum_ms / 1e3);
			sb_printf(&b, "%s_count{algo=\"%s\"} %lld\n", name,
				  s->algo_names[a], h->count);
		}
	}
	pthread_mutex_unlock(&s->mutex);
	if (b.oom) {
		free(b.p);
		return NULL;
	}
	if (len)
		*len = b.n;
	return b.p;
}
