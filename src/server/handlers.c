/*
 * handlers.c - the routes of cuboidd. Each handler builds a plain
 * http_reply; JSON is made with cJSON. Only cb_* calls reach the
 * renderer; only http_* calls reach the HTTP layer.
 */
#include "server/reply.h"
#include "server/server_internal.h"
#include "server/webfiles.h"

#include <cjson/cJSON.h>

#include <inttypes.h>
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

static cJSON *int3(const int v[3])
{
	return cJSON_CreateIntArray(v, 3);
}

/* Where the volume lies (docs/SERVER.md, "World coordinates"): the
 * voxel -> world affine (RAS+ mm, rows; voxel centres), the storage
 * axes' directions ("LPS" when axis-aligned), the file's, and what gave
 * them. */
static void add_orientation(cJSON *o, const cb_volume *v)
{
	cJSON *rows = cJSON_AddArrayToObject(o, "affine");
	for (int r = 0; r < 4; r++)
		cJSON_AddItemToArray(rows,
				     cJSON_CreateDoubleArray(v->affine[r], 4));
	cJSON * or = cJSON_AddObjectToObject(o, "orientation");
	cJSON_AddStringToObject(or, "axes", v->axes);
	cJSON_AddStringToObject(or, "file_axes", v->file_axes);
	cJSON_AddStringToObject(or, "from", v->orientation_from);
}

static const char *state_name(int state)
{
	return state == CATALOG_LOADING	 ? "loading"
	       : state == CATALOG_LOADED ? "loaded"
					 : "failed";
}

/* What handle_volumes collects from catalog_each. */
typedef struct volumes_doc {
	cJSON *arr;
	const char *def; /* the first served volume's name */
	char def_name[128];
} volumes_doc;

/* One file of /volumes (catalog_each callback, under the catalog lock):
 * its state, its progress while loading, its error, and the details of
 * the version served now (a file that is reloading, or whose new version
 * failed, goes on serving the previous one: serving is true). */
static void volume_json(void *ctx, const catalog_item *it)
{
	volumes_doc *d = ctx;
	cJSON *o = cJSON_CreateObject();
	cJSON_AddItemToArray(d->arr, o);
	const catalog_entry *e = it->live;
	cJSON_AddStringToObject(o, "name", e ? e->name : it->name);
	cJSON_AddStringToObject(o, "file", it->file);
	cJSON_AddStringToObject(o, "status", state_name(it->state));
	cJSON_AddBoolToObject(o, "serving", e != NULL);
	if (it->state == CATALOG_FAILED)
		cJSON_AddStringToObject(o, "error", it->error);
	if (it->state == CATALOG_LOADING) {
		cJSON *p = cJSON_AddObjectToObject(o, "progress");
		cJSON_AddNumberToObject(p, "bytes_read",
					(double)it->bytes_read);
		cJSON_AddNumberToObject(p, "bytes_total",
					(double)it->bytes_total);
		cJSON_AddNumberToObject(p, "fraction",
					it->bytes_total > 0
					    ? (double)it->bytes_read /
						  (double)it->bytes_total
					    : 0.0);
	}
	if (!e)
		return;
	if (!d->def) {
		snprintf(d->def_name, sizeof d->def_name, "%s", e->name);
		d->def = d->def_name;
	}
	{
		const cb_volume *v = e->vol;
		cJSON_AddItemToObject(o, "dims", int3(v->dims));
		cJSON_AddItemToObject(o, "spacing",
				      cJSON_CreateDoubleArray(v->spacing, 3));
		add_orientation(o, v);
		cJSON_AddStringToObject(o, "source", v->source);
		cJSON_AddStringToObject(o, "source_type",
					cb_type_name(v->source_type));
		double win[2] = {v->window_lo, v->window_hi};
		cJSON_AddItemToObject(o, "window",
				      cJSON_CreateDoubleArray(win, 2));
		cJSON_AddNumberToObject(o, "resident_bytes",
					(double)cb_volume_resident_bytes(v));
		cJSON_AddNumberToObject(o, "brick", CB_BRICK);
		cJSON_AddItemToObject(o, "nbricks", int3(v->nbricks));
		cJSON_AddNumberToObject(o, "load_ms",
					(double)(long)(e->load_ms * 10) / 10);
	}
}

static int handle_volumes(server *s, http_reply *rep)
{
	cJSON *root = cJSON_CreateObject();
	volumes_doc d = {cJSON_AddArrayToObject(root, "volumes"), NULL, ""};
	catalog_counts k;
	catalog_each(s->cat, volume_json, &d, &k);
	cJSON_AddItemToObject(root, "default",
			      d.def ? cJSON_CreateString(d.def)
				    : cJSON_CreateNull());
	cJSON_AddNumberToObject(root, "resident_bytes", (double)k.resident);
	cJSON_AddNumberToObject(root, "budget_bytes", (double)k.budget);
	/* the largest w * h a frame may have (--max-pixels): what a client
	 * may ask of /render, e.g. the viewer's full-resolution download */
	cJSON_AddNumberToObject(root, "max_pixels", (double)s->opt.max_pixels);
	/* rescans asked for (SIGHUP, POST /admin/reload) and done: a scan
	 * numbered n is over once done >= n */
	cJSON *r = cJSON_AddObjectToObject(root, "reload");
	cJSON_AddNumberToObject(r, "requested", (double)k.scans_requested);
	cJSON_AddNumberToObject(r, "done", (double)k.scans_done);
	cJSON_AddNumberToObject(r, "loading", k.loading);
	return server_reply_json(rep, 200, root, "no-cache");
}

/* What the histogram's 8-bit values stand for in the file: the loader's
 * window, linear from lo (value 0) to hi (255) with the values outside
 * clamped into the end bins. NULL (JSON null: unknown) when the window is
 * a threshold (lo == hi: a constant volume, whose two bins say only
 * "at most lo" and "above it") or not a number. No loader records value
 * units (NIfTI and NRRD files carry none for the values), so units is
 * null until one does. */
static cJSON *histogram_source(const cb_volume *v)
{
	if (!(isfinite(v->window_lo) && isfinite(v->window_hi)) ||
	    v->window_lo == v->window_hi)
		return cJSON_CreateNull();
	cJSON *o = cJSON_CreateObject();
	cJSON_AddStringToObject(o, "type", cb_type_name(v->source_type));
	cJSON_AddNumberToObject(o, "lo", v->window_lo);
	cJSON_AddNumberToObject(o, "hi", v->window_hi);
	cJSON_AddNullToObject(o, "units");
	/* uint8 files are copied as they are: nothing lies outside */
	cJSON_AddBoolToObject(o, "clamped", v->source_type != CB_TYPE_UINT8);
	return o;
}

/* GET /volumes/NAME/histogram: the counts cb_volume_finish made at load,
 * so a request only prints them. tail is what follows "/volumes/". */
static int handle_volume_route(server *s, const char *tail, http_reply *rep)
{
	static const char suffix[] = "/histogram";
	const char *slash = strchr(tail, '/');
	if (!slash || strcmp(slash, suffix) != 0) {
		server_reply_error(rep, 404,
				   "not found: the route under /volumes/NAME "
				   "is /volumes/NAME/histogram");
		return HTTP_REPLY_NOW;
	}
	char name[sizeof((catalog_entry *)0)->name];
	if (slash == tail || http_unescape(tail, (size_t)(slash - tail), 0,
					   name, sizeof name) < 0) {
		server_reply_error(rep, 400,
				   "volume: the name in the path is empty, "
				   "too long or badly percent-encoded");
		return HTTP_REPLY_NOW;
	}
	catalog_entry *e = catalog_acquire(s->cat, name);
	if (!e) {
		server_reply_error(rep, 404,
				   "volume: no volume named '%.128s' (see "
				   "/volumes)",
				   name);
		return HTTP_REPLY_NOW;
	}
	const cb_volume *v = e->vol;
	cJSON *root = cJSON_CreateObject();
	cJSON_AddStringToObject(root, "volume", e->name);
	cJSON *bins = cJSON_AddArrayToObject(root, "bins");
	for (int k = 0; k < 256; k++)
		cJSON_AddItemToArray(
		    bins, cJSON_CreateNumber((double)v->histogram[k]));
	cJSON_AddItemToObject(root, "source", histogram_source(v));
	catalog_release(e);
	return server_reply_json(rep, 200, root, "no-cache");
}

static int handle_tf(http_reply *rep)
{
	cJSON *root = cJSON_CreateObject();
	cJSON_AddStringToObject(root, "default", "grey");
	cJSON *arr = cJSON_AddArrayToObject(root, "presets");
	for (int i = 0; i < cb_tf_preset_count(); i++) {
		const char *name = cb_tf_preset_name(i);
		cb_tf tf;
		if (!name || cb_tf_parse(name, &tf, NULL) != CB_OK)
			continue;
		cJSON *o = cJSON_CreateObject();
		cJSON_AddItemToArray(arr, o);
		cJSON_AddStringToObject(o, "name", name);
		/* Points as [value, r, g, b, a]: compact, and what a
		 * gradient swatch needs. */
		cJSON *pts = cJSON_AddArrayToObject(o, "points");
		for (int k = 0; k < tf.count; k++) {
			const cb_tf_point *p = &tf.points[k];
			double f[5] = {p->value, p->r, p->g, p->b, p->a};
			/* Floats printed as doubles show their binary noise
			 * (0.157000005...): round to what a spec can say. */
			for (int j = 0; j < 5; j++)
				f[j] = round(f[j] * 1e4) / 1e4;
			cJSON_AddItemToArray(pts,
					     cJSON_CreateDoubleArray(f, 5));
		}
	}
	return server_reply_json(rep, 200, root, "public, max-age=300");
}

/* An enum's "values" (its names) and either kind's "aliases", the other
 * spellings by what they stand for: {"0": "off"}, {"true": "1"}. */
static void value_json(cJSON *o, const cb_param *row)
{
	cJSON *vals = row->kind == CB_PARAM_ENUM
			  ? cJSON_AddArrayToObject(o, "values")
			  : NULL;
	cJSON *also = NULL;
	for (const cb_param_value *v = row->values; v && v->name; v++) {
		if (!v->alias) {
			cJSON_AddItemToArray(vals, cJSON_CreateString(v->name));
			continue;
		}
		if (!also)
			also = cJSON_AddObjectToObject(o, "aliases");
		char flag[2] = {(char)('0' + (v->value != 0)), '\0'};
		const char *canon = row->kind == CB_PARAM_FLAG ? flag : NULL;
		for (const cb_param_value *c = row->values; !canon && c->name;
		     c++)
			if (!c->alias && c->value == v->value)
				canon = c->name;
		cJSON_AddStringToObject(also, v->name, canon ? canon : "?");
	}
}

/* One row of a parameter table as JSON; scope: "render" (the library's
 * table: the tools take it too) or "request" (/render only). */
static cJSON *param_json(const cb_param *row, const char *scope)
{
	cJSON *o = cJSON_CreateObject();
	cJSON_AddStringToObject(o, "name", row->name);
	cJSON_AddStringToObject(o, "kind", cb_param_kind_name(row->kind));
	cJSON_AddStringToObject(o, "scope", scope);
	/* as a request writes it: "0.99" is exact, 0.99 might not be */
	cJSON_AddStringToObject(o, "default", row->def);
	char range[512];
	cb_param_range(row, range, sizeof range);
	cJSON_AddStringToObject(o, "range", range);
	switch (row->kind) {
	case CB_PARAM_NUMBER:
	case CB_PARAM_INTEGER:
	case CB_PARAM_LIST:
		cJSON_AddNumberToObject(o, "min", row->min);
		cJSON_AddNumberToObject(o, "max", row->max);
		if (row->flags & CB_PARAM_ZERO_OK)
			cJSON_AddBoolToObject(o, "zero_ok", 1);
		if (row->flags & CB_PARAM_MIN_OPEN)
			cJSON_AddBoolToObject(o, "min_open", 1);
		if (row->kind == CB_PARAM_LIST)
			cJSON_AddNumberToObject(o, "count", row->count);
		break;
	case CB_PARAM_STRING:
		cJSON_AddNumberToObject(o, "max", row->max);
		break;
	case CB_PARAM_BOX:
	case CB_PARAM_PLANES:
		/* numbers (BOX) or planes (PLANES) */
		cJSON_AddNumberToObject(o, "count", row->count);
		cJSON_AddNumberToObject(o, "max", row->max);
		break;
	case CB_PARAM_ENUM:
	case CB_PARAM_FLAG:
		value_json(o, row);
		break;
	case CB_PARAM_PRESET:
		cJSON_AddStringToObject(o, "sets", row->preset);
		break;
	case CB_PARAM_TF:
		break;
	}
	cJSON_AddStringToObject(o, "help", row->help);
	return o;
}

/* GET /params: every parameter /render takes, walked from the tables. */
static int handle_params(http_reply *rep)
{
	cJSON *root = cJSON_CreateObject();
	cJSON *arr = cJSON_AddArrayToObject(root, "params");
	for (int i = 0; i < cb_param_count(); i++)
		cJSON_AddItemToArray(arr, param_json(cb_param_at(i), "render"));
	for (int i = 0; i < render_query_param_count(); i++)
		cJSON_AddItemToArray(
		    arr, param_json(render_query_param_at(i), "request"));
	cJSON *aliases = cJSON_AddArrayToObject(root, "aliases");
	for (int i = 0; i < cb_param_alias_count(); i++) {
		const cb_param_alias *a = cb_param_alias_at(i);
		cJSON *o = cJSON_CreateObject();
		cJSON_AddItemToArray(aliases, o);
		cJSON_AddStringToObject(o, "name", a->name);
		cJSON *sets = cJSON_AddArrayToObject(o, "sets");
		cJSON_AddItemToArray(sets, cJSON_CreateString(a->target));
		if (a->target2)
			cJSON_AddItemToArray(sets,
					     cJSON_CreateString(a->target2));
		if (a->on)
			cJSON_AddStringToObject(o, "on", a->on);
		char help[200];
		cb_param_alias_describe(a, help, sizeof help);
		cJSON_AddStringToObject(o, "help", help);
	}
	return server_reply_json(rep, 200, root, "public, max-age=300");
}

static void gauges(server *s, const http_request *req, stats_gauges *g)
{
	jobs_counts q;
	jobs_snapshot(s->jobs, &q);
	g->queue_depth = q.waiting;
	g->queue_capacity = jobs_capacity(s->jobs);
	g->running = q.running;
	g->started = q.started;
	g->workers = jobs_workers(s->jobs);
	g->threads = s->opt.threads;
	catalog_counts k;
	catalog_each(s->cat, NULL, NULL, &k);
	g->volumes_loaded = k.loaded;
	g->volumes_failed = k.failed;
	g->draining = atomic_load(&s->draining);
	/* Through the request, not s->http: that is assigned only after
	 * http_start() returns, when the polling threads already run. */
	http_counters c;
	http_get_counters(http_server_of(req), &c);
	g->conns_open = c.open;
	g->conns_refused = c.refused;
	g->conns_timed_out = c.timed_out;
	g->conns_slow_readers = c.slow_readers;
	admit_counts ac;
	admit_snapshot(s->admit, &ac);
	g->frame_bytes_held = ac.bytes_held;
	g->frame_bytes_limit = admit_get_limits(s->admit)->bytes;
	g->frames_held = ac.frames_held;
	g->refused_budget = ac.refused_bytes;
	g->refused_client_share = ac.refused_client;
}

static int handle_stats(server *s, const http_request *req, http_reply *rep,
			int prometheus)
{
	stats_gauges g;
	gauges(s, req, &g);
	const server_backend *be = s->opt.backend;
	stats_mpi *m = be && be->snapshot ? be->snapshot(be->self) : NULL;
	g.mpi = m;
	size_t len = 0;
	char *text = prometheus ? stats_prometheus(s->stats, &g, &len)
				: stats_json(s->stats, &g, &len);
	free(m);
	if (!text) {
		server_reply_error(rep, 500, "out of memory");
		return HTTP_REPLY_NOW;
	}
	http_reply_take(rep, 200,
			prometheus ? "text/plain; version=0.0.4; charset=utf-8"
				   : "application/json",
			text, len);
	http_reply_header(rep, "Cache-Control", "no-store");
	return HTTP_REPLY_NOW;
}

/* One failed file of /readyz (catalog_each callback). */
static void failed_json(void *ctx, const catalog_item *it)
{
	if (it->state != CATALOG_FAILED)
		return;
	cJSON *f = cJSON_CreateObject();
	cJSON_AddItemToArray(ctx, f);
	cJSON_AddStringToObject(f, "name", it->name);
	cJSON_AddStringToObject(f, "file", it->file);
	cJSON_AddStringToObject(f, "error", it->error);
}

static int handle_readyz(server *s, http_reply *rep)
{
	int draining = atomic_load(&s->draining);
	cJSON *o = cJSON_CreateObject();
	/* Which ones failed and why: a half-loaded catalog is ready (it
	 * serves what it has) but an operator should see what is missing. */
	cJSON *failed = cJSON_CreateArray();
	catalog_counts k;
	catalog_each(s->cat, failed_json, failed, &k);
	char why[256];
	int broken = server_broken(s, why, sizeof why);
	int ready = !draining && !broken && k.loaded > 0;
	cJSON_AddBoolToObject(o, "ready", ready);
	cJSON_AddNumberToObject(o, "volumes_loaded", k.loaded);
	cJSON_AddNumberToObject(o, "volumes_failed", k.failed);
	cJSON_AddItemToObject(o, "failed", failed);
	if (!ready)
		cJSON_AddStringToObject(o, "reason",
					broken	   ? why
					: draining ? "draining"
						   : "no volume loaded");
	return server_reply_json(rep, ready ? 200 : 503, o, "no-store");
}

/* Strong entity tag of a frame: the renderer build, the volume's identity
 * and the normalised parameters. */
static void frame_etag(const server *s, const catalog_entry *e,
		       const char *canon, char *out, size_t len)
{
	uint64_t h = s->build_id;
	h = catalog_hash(h, e->name, strlen(e->name) + 1);
	h = catalog_hash(h, &e->identity, sizeof e->identity);
	h = catalog_hash(h, canon, strlen(canon));
	snprintf(out, len, "\"f%016" PRIx64 "\"", h);
}

static int handle_render(server *s, const http_request *req, http_reply *rep)
{
	char err[600];
	query_list *q = malloc(sizeof *q);
	render_query *rq = malloc(sizeof *rq);
	if (!q || !rq) {
		free(q);
		free(rq);
		server_reply_error(rep, 503, "out of memory");
		return HTTP_REPLY_NOW;
	}
	int how = HTTP_REPLY_NOW;
	catalog_entry *e = NULL;
	int rc = query_split(req->raw_query, q, err, sizeof err);
	if (!rc)
		rc = render_query_parse(q, s->opt.max_pixels, rq, err,
					sizeof err);
	if (rc) {
		server_reply_error(rep, rc, "%s", err);
		goto out;
	}
	/* One reference, from here to the frame's end: a reload may swap
	 * the volume at any time, and this frame keeps the version it
	 * started with. */
	e = catalog_acquire(s->cat, rq->volume);
	if (!e) {
		if (rq->volume[0])
			server_reply_error(rep, 404,
					   "volume: no volume named '%.128s' "
					   "(see /volumes)",
					   rq->volume);
		else
			server_reply_error(rep, 404,
					   "volume: no volume is loaded");
		goto out;
	}
	cb_render_params p;
	render_query_params(rq, &p);
	cb_error cerr = {0};
	rc = cb_render_params_check(e->vol, &p, &cerr);
	if (rc) {
		server_reply_error(rep, rc == CB_E_TOO_LARGE ? 413 : 400, "%s",
				   cerr.message);
		goto out;
	}
	const server_backend *be = s->opt.backend;
	if (be && be->check &&
	    (rc = be->check(be->self, &p, cerr.message, sizeof cerr.message))) {
		server_reply_error(rep, rc, "%s", cerr.message);
		goto out;
	}
	/* room for a TF of CB_TF_MAX_POINTS points, 5 numbers of up to 16
	 * characters each, and every other parameter */
	char canon[8192], etag[40];
	if (render_query_canonical(rq, canon, sizeof canon) < 0) {
		server_reply_error(rep, 500, "parameters too long to hash");
		goto out;
	}
	frame_etag(s, e, canon, etag, sizeof etag);
	if (http_etag_match(req->if_none_match, etag)) {
		/* The frame is a pure function of what the tag hashes: the
		 * client's copy is current, no need to render. */
		http_reply_clear(rep);
		rep->status = 304;
		http_reply_header(rep, "ETag", "%s", etag);
		http_reply_header(rep, "Cache-Control", "public, max-age=3600");
		goto out;
	}
	how = frames_submit(s, e, rq, etag, req, rep);
	e = NULL; /* the frame's now */
out:
	catalog_release(e);
	free(q);
	free(rq);
	return how;
}

static int is_get(const char *method)
{
	return strcmp(method, "GET") == 0 || strcmp(method, "HEAD") == 0;
}

int server_handle(void *ctx, const http_request *req, http_reply *rep)
{
	server *s = ctx;
	const char *path = req->raw_path;
	int how = admin_handle(s, req, rep);
	if (how >= 0)
		return how;
	if (!is_get(req->method)) {
		server_reply_error(rep, 405, "method %.16s not allowed",
				   req->method);
		http_reply_header(rep, "Allow", "GET, HEAD");
		return HTTP_REPLY_NOW;
	}
	if (strcmp(path, "/render") == 0)
		return handle_render(s, req, rep);
	/* The other API routes take no parameters: say so rather than
	 * ignore them. */
	int api = strcmp(path, "/volumes") == 0 || strcmp(path, "/tf") == 0 ||
		  strcmp(path, "/params") == 0 || strcmp(path, "/stats") == 0 ||
		  strcmp(path, "/metrics") == 0 ||
		  strcmp(path, "/healthz") == 0 || strcmp(path, "/readyz") == 0;
	static const char volumes_prefix[] = "/volumes/";
	int volume_route =
	    strncmp(path, volumes_prefix, sizeof volumes_prefix - 1) == 0;
	if ((api || volume_route) && req->raw_query[0]) {
		server_reply_error(rep, 400, "%s takes no parameters", path);
		return HTTP_REPLY_NOW;
	}
	if (strcmp(path, "/volumes") == 0)
		return handle_volumes(s, rep);
	if (volume_route)
		return handle_volume_route(s, path + sizeof volumes_prefix - 1,
					   rep);
	if (strcmp(path, "/tf") == 0)
		return handle_tf(rep);
	if (strcmp(path, "/params") == 0)
		return handle_params(rep);
	if (strcmp(path, "/stats") == 0)
		return handle_stats(s, req, rep, 0);
	if (strcmp(path, "/metrics") == 0)
		return handle_stats(s, req, rep, 1);
	if (strcmp(path, "/healthz") == 0) {
		cJSON *o = cJSON_CreateObject();
		cJSON_AddStringToObject(o, "status", "ok");
		return server_reply_json(rep, 200, o, "no-store");
	}
	if (strcmp(path, "/readyz") == 0)
		return handle_readyz(s, rep);
	if (!s->web_real[0]) {
		server_reply_error(rep, 404, "not found (no web directory)");
		return HTTP_REPLY_NOW;
	}
	int st = webfiles_serve(s->web_real, path, req->if_none_match, rep);
	if (st == 500)
		server_reply_error(rep, 500, "cannot read file");
	return HTTP_REPLY_NOW;
}

void server_request_done(void *ctx, const http_done_info *info)
{
	server *s = ctx;
	stats_request(s->stats, info->status, info->bytes);
	if (s->opt.quiet)
		return;
	char line[2400], r[24] = "-", e[24] = "-", st[8] = "-";
	if (info->render_ms >= 0)
		snprintf(r, sizeof r, "%.2f", info->render_ms);
	if (info->encode_ms >= 0)
		snprintf(e, sizeof e, "%.2f", info->encode_ms);
	if (info->status)
		snprintf(st, sizeof st, "%d", info->status);
	/* The URI as it came off the wire is percent-encoded, but nothing
	 * stops a client from sending raw control bytes: a log line must
	 * stay one line, so they become '?'. The URI is cut, not the line. */
	char uri[2001];
	const char *u = info->uri ? info->uri : "-";
	size_t k = 0;
	for (; k < sizeof uri - 1 && u[k]; k++) {
		unsigned char c = (unsigned char)u[k];
		uri[k] = (c < 0x20 || c == 0x7f) ? '?' : (char)c;
	}
	uri[k] = '\0';
	/* One write() per line so lines from several threads never mix. */
	int n = snprintf(line, sizeof line,
			 "%s %s %s render_ms=%s encode_ms=%s bytes=%zu "
			 "total_ms=%.2f%s\n",
			 info->method, uri, st, r, e, info->bytes,
			 info->total_ms, info->aborted ? " aborted" : "");
	if (n > 0) {
		size_t len =
		    (size_t)n < sizeof line ? (size_t)n : sizeof line - 1;
		ssize_t w = write(STDERR_FILENO, line, len);
		(void)w;
	}
}
