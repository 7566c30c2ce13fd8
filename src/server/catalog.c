/*
 * catalog.c - the volumes of a directory, loaded at start and rescanned
 * while serving (see catalog.h).
 *
 * Locks. `mu` guards the slots, the counters and the job list, and is
 * held only for short reads and pointer swaps, never across a load.
 * `work` serialises what changes the slot array (scans, installs): the
 * loader thread holds it while it loads, so the slot array and a slot's
 * index stay put during a load and only `mu` is needed to change a slot's
 * fields.
 */
#include "server/catalog.h"
#include "server/catalog_list.h"

#include <dirent.h>
#include <errno.h>
#include <pthread.h>
#include <sys/syscall.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <sys/stat.h>
#include <time.h>
#include <unistd.h>

uint64_t catalog_hash(uint64_t h, const void *data, size_t n)
{
	const unsigned char *p = data;
	for (size_t i = 0; i < n; i++) {
		h ^= p[i];
		h *= 0x100000001b3ull;
	}
	return h;
}

static uint64_t identity_of(const char *path, const struct stat *st,
			    const cb_volume *v)
{
	uint64_t h = CATALOG_HASH_SEED;
	h = catalog_hash(h, path, strlen(path));
	uint64_t f[5] = {(uint64_t)st->st_dev, (uint64_t)st->st_ino,
			 (uint64_t)st->st_size, (uint64_t)st->st_mtim.tv_sec,
			 (uint64_t)st->st_mtim.tv_nsec};
	h = catalog_hash(h, f, sizeof f);
	h = catalog_hash(h, v->dims, sizeof v->dims);
	h = catalog_hash(h, v->spacing, sizeof v->spacing);
	h = catalog_hash(h, v->affine, sizeof v->affine);
	h = catalog_hash(h, &v->window_lo, sizeof v->window_lo);
	h = catalog_hash(h, &v->window_hi, sizeof v->window_hi);
	return h;
}

/* The library's default for one volume, 3/4 of physical memory, as the
 * budget of all of them: several volumes each under it could still add
 * up past the machine. */
static size_t default_budget(void)
{
	long pages = sysconf(_SC_PHYS_PAGES);
	long page = sysconf(_SC_PAGESIZE);
	if (pages <= 0 || page <= 0)
		return SIZE_MAX;
	if ((size_t)pages > SIZE_MAX / (size_t)page)
		return SIZE_MAX;
	return (size_t)pages * (size_t)page / 4 * 3;
}

/* What identifies a file's contents without reading them. */
typedef struct fstamp {
	unsigned long long dev, ino, size, sec, nsec;
} fstamp;

static fstamp stamp_of(const struct stat *st)
{
	return (fstamp){(unsigned long long)st->st_dev,
			(unsigned long long)st->st_ino,
			(unsigned long long)st->st_size,
			(unsigned long long)st->st_mtim.tv_sec,
			(unsigned long long)st->st_mtim.tv_nsec};
}

static int stamp_equal(const fstamp *a, const fstamp *b)
{
	return a->dev == b->dev && a->ino == b->ino && a->size == b->size &&
	       a->sec == b->sec && a->nsec == b->nsec;
}

/* One file of the directory. */
typedef struct slot {
	char file[CATALOG_FILE_MAX];
	char series[65]; /* a DICOM Series Instance UID when file is a
			    directory of several series; "" otherwise */
	char name[128];
	int state; /* CATALOG_* */
	char error[512];
	catalog_entry *live; /* the catalog's reference, or NULL */
	fstamp seen;	     /* the file when last loaded or tried */
	int tried;	     /* seen is set */
	int retry;	     /* failed for the budget or its name: try
				at each scan */
	long long total;     /* LOADING: file size */
} slot;

typedef struct install_job {
	struct install_job *next;
	char staged[1024];
	char file[256];
	catalog_install_fn done;
	void *cls;
} install_job;

struct catalog {
	pthread_mutex_t mu;   /* see the top */
	pthread_mutex_t work; /* see the top */
	pthread_cond_t cv;    /* the loader's wake-up */
	slot *slots;	      /* sorted by file */
	int nslots;
	char dir[512];
	size_t budget, resident;
	cb_load_options opt;
	catalog_loader loader; /* NULL: cb_volume_load, cb_dicom_load */
	void *loader_ctx;
	FILE *log;
	long long scans_req, scans_started, scans_done;
	install_job *head, *tail;
	int stop, started;
	pthread_t thread;
	/* the load in progress, for its progress: slot, thread, that
	 * thread's bytes read when it began, and a number per load */
	int loading_slot;
	pid_t loading_tid;
	long long rchar0, load_seq;
};

/* Bytes the thread tid has read (its /proc rchar: every read() of any
 * file, so a loader's file read is most of it), or -1. */
static long long thread_rchar(pid_t tid)
{
	char path[64], line[128];
	snprintf(path, sizeof path, "/proc/self/task/%d/io", (int)tid);
	FILE *f = fopen(path, "r");
	if (!f)
		return -1;
	long long v = -1;
	while (fgets(line, sizeof line, f))
		if (sscanf(line, "rchar: %lld", &v) == 1)
			break;
	fclose(f);
	return v;
}

static void entry_free(catalog_entry *e)
{
	cb_volume_free(e->vol);
	free(e);
}

void catalog_release(catalog_entry *e)
{
	if (!e || atomic_fetch_sub(&e->refs, 1) != 1)
		return;
	catalog *c = e->cat;
	pthread_mutex_lock(&c->mu);
	c->resident -= e->bytes;
	pthread_mutex_unlock(&c->mu);
	if (c->log)
		fprintf(c->log, "cuboidd: volume %s (%s): a version freed\n",
			e->name, e->file);
	entry_free(e);
}

/* Loads path (identity from ident_path and st) within left bytes.
 * CB_OK with *out (one reference), or the loader's code with err set. */
static int load_file(catalog *c, const char *path, const char *file,
		     const char *series, const char *name,
		     const char *ident_path, const struct stat *st, size_t left,
		     catalog_entry **out, char *err, size_t errlen)
{
	*out = NULL;
	struct timespec t0, t1;
	clock_gettime(CLOCK_MONOTONIC, &t0);
	cb_error cerr = {0};
	cb_volume *v = NULL;
	/* What the other volumes left of the budget (1, not 0, when
	 * nothing is left: 0 would mean "the library's default"). */
	cb_load_options lo = c->opt;
	lo.max_bytes = left;
	int rc = c->loader
		     ? c->loader(c->loader_ctx, path, series ? series : "",
				 name, &lo, &v, &cerr)
		 : series && series[0]
		     ? cb_dicom_load(path, series, name, &lo, &v, &cerr)
		     : cb_volume_load(path, &lo, &v, &cerr);
	clock_gettime(CLOCK_MONOTONIC, &t1);
	catalog_entry *e = rc == CB_OK && v ? calloc(1, sizeof *e) : NULL;
	if (!e) {
		if (rc == CB_OK) {
			cb_volume_free(v);
			rc = CB_E_NOMEM;
			snprintf(cerr.message, sizeof cerr.message,
				 "out of memory");
		}
		snprintf(err, errlen, "%s",
			 cerr.message[0] ? cerr.message : "cannot load");
		if (rc == CB_E_TOO_LARGE && strstr(cerr.message, "allowed")) {
			size_t n0 = strlen(err);
			snprintf(err + n0, errlen - n0,
				 " (volume memory: %zu of %zu bytes left; "
				 "--max-volume-bytes)",
				 left, c->budget);
		}
		if (c->log)
			fprintf(c->log, "cuboidd: volume %s FAILED: %s\n", file,
				err);
		return rc;
	}
	snprintf(e->file, sizeof e->file, "%s", file);
	snprintf(e->name, sizeof e->name, "%s", name);
	e->vol = v;
	e->load_ms = (double)(t1.tv_sec - t0.tv_sec) * 1e3 +
		     (double)(t1.tv_nsec - t0.tv_nsec) / 1e6;
	e->bytes = cb_volume_resident_bytes(v);
	e->identity = identity_of(ident_path, st, v);
	/* two series of one directory share its path and stat: the UID
	 * tells their versions (and so their frames' ETags) apart */
	if (series && series[0])
		e->identity = catalog_hash(e->identity, series, strlen(series));
	e->cat = c;
	atomic_init(&e->refs, 1);
	if (c->log)
		fprintf(c->log,
			"cuboidd: volume %s loaded from %s: %dx%dx%d, %.1f MiB "
			"resident, %.0f ms\n",
			e->name, file, v->dims[0], v->dims[1], v->dims[2],
			(double)e->bytes / 1048576.0, e->load_ms);
	*out = e;
	return CB_OK;
}

/* The file of the slot, other than skip, whose served version is named
 * name, or NULL. Under mu. */
static const char *name_taken(const catalog *c, const char *name,
			      const char *skip, const char *skip_series)
{
	for (int j = 0; j < c->nslots; j++) {
		const slot *o = &c->slots[j];
		if (o->live &&
		    (strcmp(o->file, skip) != 0 ||
		     strcmp(o->series, skip_series) != 0) &&
		    strcmp(o->live->name, name) == 0)
			return o->file;
	}
	return NULL;
}

static pid_t self_tid(void)
{
	return (pid_t)syscall(SYS_gettid);
}

/* (Re)loads slot i from its file. Under work, not mu. */
static void load_slot(catalog *c, int i, const struct stat *st)
{
	slot *sl = &c->slots[i];
	char path[1024], err[512] = "";
	int n = snprintf(path, sizeof path, "%s/%s", c->dir, sl->file);
	pid_t tid = self_tid();
	long long r0 = thread_rchar(tid);
	pthread_mutex_lock(&c->mu);
	sl->state = CATALOG_LOADING;
	sl->total = S_ISREG(st->st_mode) ? (long long)st->st_size : 0;
	c->loading_slot = i;
	c->loading_tid = tid;
	c->rchar0 = r0;
	c->load_seq++;
	const char *taken = name_taken(c, sl->name, sl->file, sl->series);
	if (taken)
		snprintf(err, sizeof err, "%s: volume name '%s' is taken by %s",
			 sl->file, sl->name, taken);
	size_t left = c->budget > c->resident ? c->budget - c->resident : 1;
	pthread_mutex_unlock(&c->mu);
	catalog_entry *e = NULL;
	int rc = CB_E_INVALID;
	if (n < 0 || (size_t)n >= sizeof path)
		snprintf(err, sizeof err, "%s: path too long", sl->file);
	else if (!err[0])
		rc = load_file(c, path, sl->file, sl->series, sl->name, path,
			       st, left, &e, err, sizeof err);
	else if (c->log)
		fprintf(c->log, "cuboidd: volume %s FAILED: %s\n", sl->file,
			err);
	catalog_entry *old = NULL;
	pthread_mutex_lock(&c->mu);
	c->loading_slot = -1;
	sl->seen = stamp_of(st);
	sl->tried = 1;
	if (e) {
		old = sl->live;
		sl->live = e;
		sl->state = CATALOG_LOADED;
		sl->error[0] = '\0';
		sl->retry = 0;
		c->resident += e->bytes;
	} else {
		/* a previous version, if any, goes on serving */
		sl->state = CATALOG_FAILED;
		snprintf(sl->error, sizeof sl->error, "%s", err);
		/* over the budget, or the name is another file's: either
		 * may change without this file changing */
		sl->retry = rc == CB_E_TOO_LARGE || taken;
	}
	pthread_mutex_unlock(&c->mu);
	catalog_release(old);
}

/* Marks the scans asked for up to target as done. */
static void scan_done(catalog *c, long long target)
{
	pthread_mutex_lock(&c->mu);
	if (c->scans_done < target)
		c->scans_done = target;
	pthread_cond_broadcast(&c->cv);
	pthread_mutex_unlock(&c->mu);
}

/* One rescan (see catalog.h). Under work. 0, or -1 with err set when the
 * directory cannot be read (then nothing changes). */
/* Orders a slot against a scanned item: by file, then series. */
static int slot_cmp(const slot *a, const catalog_scan_item *b)
{
	int d = strcmp(a->file, b->file);
	return d ? d : strcmp(a->series, b->series);
}

static int do_scan(catalog *c, char *err, size_t errlen)
{
	pthread_mutex_lock(&c->mu);
	long long target = c->scans_req;
	c->scans_started = target;
	pthread_mutex_unlock(&c->mu);
	catalog_scan_item *names = NULL;
	size_t n = 0;
	if (catalog_list_files(c->dir, &names, &n, c->log, err, errlen) != 0) {
		if (c->log)
			fprintf(c->log,
				"cuboidd: rescan: %s; nothing changed\n", err);
		scan_done(c, target);
		return -1;
	}
	slot *ns = calloc(n ? n : 1, sizeof *ns);
	catalog_entry **gone = calloc((size_t)c->nslots + 1, sizeof *gone);
	if (!ns || !gone) {
		free(ns);
		free(gone);
		free(names);
		snprintf(err, errlen, "out of memory rescanning %s", c->dir);
		scan_done(c, target);
		return -1;
	}
	/* The new slot array: kept slots as they are, new files loading,
	 * removed files' versions dropped (a frame that holds one keeps
	 * it). Both lists are sorted: a merge. */
	int ngone = 0;
	pthread_mutex_lock(&c->mu);
	int j = 0;
	for (size_t i = 0; i < n; i++) {
		while (j < c->nslots && slot_cmp(&c->slots[j], &names[i]) < 0)
			gone[ngone++] = c->slots[j++].live;
		if (j < c->nslots && slot_cmp(&c->slots[j], &names[i]) == 0) {
			ns[i] = c->slots[j++];
		} else {
			snprintf(ns[i].file, sizeof ns[i].file, "%s",
				 names[i].file);
			snprintf(ns[i].series, sizeof ns[i].series, "%s",
				 names[i].series);
			snprintf(ns[i].name, sizeof ns[i].name, "%s",
				 names[i].name);
			ns[i].state = CATALOG_LOADING;
			/* waiting its turn, /volumes already says how
			 * much it will read */
			ns[i].total = names[i].size;
		}
	}
	while (j < c->nslots)
		gone[ngone++] = c->slots[j++].live;
	free(c->slots);
	c->slots = ns;
	c->nslots = (int)n;
	pthread_mutex_unlock(&c->mu);
	for (int k = 0; k < ngone; k++) {
		if (gone[k] && c->log)
			fprintf(c->log, "cuboidd: volume %s: %s removed\n",
				gone[k]->name, gone[k]->file);
		catalog_release(gone[k]);
	}
	free(gone);
	for (size_t i = 0; i < n; i++) {
		slot *sl = &c->slots[i];
		char path[1024];
		struct stat st;
		int pn =
		    snprintf(path, sizeof path, "%s/%s", c->dir, names[i].file);
		if (pn < 0 || (size_t)pn >= sizeof path ||
		    stat(path, &st) != 0) {
			pthread_mutex_lock(&c->mu);
			sl->state = CATALOG_FAILED;
			snprintf(sl->error, sizeof sl->error, "%s: cannot stat",
				 sl->file);
			pthread_mutex_unlock(&c->mu);
			continue;
		}
		fstamp now = stamp_of(&st);
		if (!sl->tried || !stamp_equal(&now, &sl->seen) || sl->retry)
			load_slot(c, (int)i, &st);
	}
	free(names);
	scan_done(c, target);
	return 0;
}

/* Removes staged/file and staged. */
static void unstage(const char *staged, const char *file)
{
	char path[1400];
	snprintf(path, sizeof path, "%s/%s", staged, file);
	unlink(path);
	rmdir(staged);
}

/* The slot of file, inserted (loading, empty) when there is none; -1 when
 * out of memory. Under work and mu. */
static int slot_for(catalog *c, const char *file)
{
	int i = 0;
	while (i < c->nslots && strcmp(c->slots[i].file, file) < 0)
		i++;
	if (i < c->nslots && strcmp(c->slots[i].file, file) == 0)
		return i;
	slot *ns = realloc(c->slots, ((size_t)c->nslots + 1) * sizeof *ns);
	if (!ns)
		return -1;
	c->slots = ns;
	memmove(&ns[i + 1], &ns[i], (size_t)(c->nslots - i) * sizeof *ns);
	memset(&ns[i], 0, sizeof ns[i]);
	snprintf(ns[i].file, sizeof ns[i].file, "%s", file);
	cb_volume_display_name(file, ns[i].name, sizeof ns[i].name);
	ns[i].state = CATALOG_LOADING;
	c->nslots++;
	return i;
}

/* One upload (catalog_install). Under work. */
static void do_install(catalog *c, const install_job *job)
{
	char src[1400], dst[1024], name[128], msg[600] = "";
	const char *file = job->file;
	int status = 0;
	catalog_entry *e = NULL, *old = NULL;
	snprintf(src, sizeof src, "%s/%s", job->staged, file);
	int dn = snprintf(dst, sizeof dst, "%s/%s", c->dir, file);
	cb_volume_display_name(file, name, sizeof name);
	struct stat st;
	if (!catalog_file_name_ok(file) || dn < 0 || (size_t)dn >= sizeof dst) {
		status = 422;
		snprintf(msg, sizeof msg, "%s: not a volume file name", file);
	} else if (stat(src, &st) != 0) {
		status = 500;
		snprintf(msg, sizeof msg, "%s: the upload is gone", file);
	}
	size_t left = 1;
	if (!status) {
		pthread_mutex_lock(&c->mu);
		const char *taken = name_taken(c, name, file, "");
		if (taken) {
			status = 409;
			snprintf(msg, sizeof msg,
				 "%s: volume name '%s' is taken by %s", file,
				 name, taken);
		}
		left = c->budget > c->resident ? c->budget - c->resident : 1;
		pthread_mutex_unlock(&c->mu);
	}
	if (!status) {
		int rc = load_file(c, src, file, "", name, dst, &st, left, &e,
				   msg, sizeof msg);
		if (rc != CB_OK)
			status = rc == CB_E_TOO_LARGE ? 413 : 422;
	}
	if (!status && rename(src, dst) != 0) {
		status = 500;
		snprintf(msg, sizeof msg,
			 "%s: cannot move the upload into "
			 "place: %s",
			 file, strerror(errno));
	}
	if (!status && stat(dst, &st) == 0)
		e->identity = identity_of(dst, &st, e->vol);
	if (!status) {
		pthread_mutex_lock(&c->mu);
		int i = slot_for(c, file);
		if (i >= 0) {
			slot *sl = &c->slots[i];
			old = sl->live;
			sl->live = e;
			sl->state = CATALOG_LOADED;
			sl->error[0] = '\0';
			sl->retry = 0;
			sl->seen = stamp_of(&st);
			sl->tried = 1;
			c->resident += e->bytes;
		}
		pthread_mutex_unlock(&c->mu);
		if (i < 0) {
			/* in place on disk; the next rescan serves it */
			status = 500;
			snprintf(msg, sizeof msg, "out of memory");
			entry_free(e); /* never installed, never counted */
			e = NULL;
		} else {
			status = old ? 200 : 201;
			snprintf(msg, sizeof msg, "%s %s from %s",
				 old ? "replaced" : "added", e->name, file);
		}
	} else if (e) {
		/* loaded but not installed (the rename failed): not in
		 * c->resident, so not catalog_release, which takes it off */
		entry_free(e);
		e = NULL;
	}
	unstage(job->staged, file);
	if (c->log)
		fprintf(c->log, "cuboidd: upload %s: %d %s\n", file, status,
			msg);
	job->done(job->cls, status, msg, e);
	catalog_release(old);
}

static void *loader_main(void *arg)
{
	catalog *c = arg;
	pthread_mutex_lock(&c->mu);
	for (;;) {
		while (!c->stop && !c->head && c->scans_started >= c->scans_req)
			pthread_cond_wait(&c->cv, &c->mu);
		if (c->stop)
			break;
		install_job *job = c->head;
		if (job) {
			c->head = job->next;
			if (!c->head)
				c->tail = NULL;
		}
		pthread_mutex_unlock(&c->mu);
		pthread_mutex_lock(&c->work);
		if (job) {
			do_install(c, job);
			free(job);
		} else {
			char err[600];
			do_scan(c, err, sizeof err);
		}
		pthread_mutex_unlock(&c->work);
		pthread_mutex_lock(&c->mu);
	}
	pthread_mutex_unlock(&c->mu);
	return NULL;
}

int catalog_load(catalog **out, const char *dir, const cb_load_options *opt,
		 FILE *log, char *err, size_t errlen)
{
	return catalog_load_with(out, dir, opt, NULL, NULL, log, err, errlen);
}

int catalog_load_with(catalog **out, const char *dir,
		      const cb_load_options *opt, catalog_loader loader,
		      void *ctx, FILE *log, char *err, size_t errlen)
{
	*out = NULL;
	DIR *d = opendir(dir);
	if (!d) {
		snprintf(err, errlen, "--volumes %s: cannot open directory",
			 dir);
		return -1;
	}
	closedir(d);
	catalog *c = calloc(1, sizeof *c);
	if (!c) {
		snprintf(err, errlen, "out of memory");
		return -1;
	}
	pthread_mutex_init(&c->mu, NULL);
	pthread_mutex_init(&c->work, NULL);
	pthread_cond_init(&c->cv, NULL);
	snprintf(c->dir, sizeof c->dir, "%s", dir);
	if (opt)
		c->opt = *opt;
	else
		cb_load_options_default(&c->opt);
	c->budget = c->opt.max_bytes ? c->opt.max_bytes : default_budget();
	c->log = log;
	c->loader = loader;
	c->loader_ctx = ctx;
	c->loading_slot = -1;
	pthread_mutex_lock(&c->work);
	int rc = do_scan(c, err, errlen);
	pthread_mutex_unlock(&c->work);
	if (rc != 0) {
		catalog_free(c);
		return -1;
	}
	*out = c;
	return 0;
}

int catalog_start(catalog *c)
{
	pthread_mutex_lock(&c->mu);
	int ok = !c->started && !c->stop &&
		 pthread_create(&c->thread, NULL, loader_main, c) == 0;
	if (ok)
		c->started = 1;
	int started = c->started;
	pthread_mutex_unlock(&c->mu);
	return started ? 0 : -1;
}

catalog_entry *catalog_acquire(catalog *c, const char *name)
{
	catalog_entry *e = NULL;
	pthread_mutex_lock(&c->mu);
	for (int i = 0; i < c->nslots && !e; i++) {
		catalog_entry *v = c->slots[i].live;
		if (v && (!name || !name[0] || strcmp(v->name, name) == 0))
			e = v;
	}
	if (e)
		atomic_fetch_add(&e->refs, 1);
	pthread_mutex_unlock(&c->mu);
	return e;
}

long long catalog_rescan(catalog *c)
{
	pthread_mutex_lock(&c->mu);
	long long n = ++c->scans_req;
	int threaded = c->started, stopped = c->stop;
	pthread_cond_broadcast(&c->cv);
	pthread_mutex_unlock(&c->mu);
	if (!threaded && !stopped) {
		char err[600];
		pthread_mutex_lock(&c->work);
		do_scan(c, err, sizeof err);
		pthread_mutex_unlock(&c->work);
	}
	return n;
}

void catalog_install(catalog *c, const char *staged, const char *file,
		     catalog_install_fn done, void *cls)
{
	install_job *job = calloc(1, sizeof *job);
	if (job) {
		snprintf(job->staged, sizeof job->staged, "%s", staged);
		snprintf(job->file, sizeof job->file, "%s", file);
		job->done = done;
		job->cls = cls;
	}
	pthread_mutex_lock(&c->mu);
	int queued = 0, stopped = c->stop;
	if (job && c->started && !c->stop) {
		if (c->tail)
			c->tail->next = job;
		else
			c->head = job;
		c->tail = job;
		queued = 1;
		pthread_cond_broadcast(&c->cv);
	}
	pthread_mutex_unlock(&c->mu);
	if (queued)
		return;
	if (job && !stopped) {
		pthread_mutex_lock(&c->work);
		do_install(c, job);
		pthread_mutex_unlock(&c->work);
	} else {
		unstage(staged, file);
		done(cls, 503,
		     job ? "server is shutting down" : "out of memory", NULL);
	}
	free(job);
}

void catalog_stop(catalog *c)
{
	if (!c)
		return;
	pthread_mutex_lock(&c->mu);
	c->stop = 1;
	int started = c->started;
	c->started = 0;
	pthread_cond_broadcast(&c->cv);
	pthread_mutex_unlock(&c->mu);
	if (started)
		pthread_join(c->thread, NULL);
	/* the loader is gone: answer what still waits */
	pthread_mutex_lock(&c->mu);
	install_job *job = c->head;
	c->head = c->tail = NULL;
	pthread_mutex_unlock(&c->mu);
	while (job) {
		install_job *next = job->next;
		unstage(job->staged, job->file);
		job->done(job->cls, 503, "server is shutting down", NULL);
		free(job);
		job = next;
	}
}

void catalog_each(catalog *c, void (*fn)(void *ctx, const catalog_item *it),
		  void *ctx, catalog_counts *counts)
{
	pthread_mutex_lock(&c->mu);
	int ls = c->loading_slot;
	pid_t tid = c->loading_tid;
	long long seq = c->load_seq;
	pthread_mutex_unlock(&c->mu);
	/* outside the lock: a /proc read */
	long long rnow = ls >= 0 ? thread_rchar(tid) : -1;
	catalog_counts k = {0};
	pthread_mutex_lock(&c->mu);
	for (int i = 0; i < c->nslots; i++) {
		const slot *sl = &c->slots[i];
		catalog_item it = {
		    sl->name,  sl->file,
		    sl->state, sl->state == CATALOG_FAILED ? sl->error : "",
		    sl->live,  0,
		    0};
		if (sl->state == CATALOG_LOADING) {
			it.bytes_total = sl->total;
			if (i == c->loading_slot && seq == c->load_seq &&
			    rnow >= 0 && c->rchar0 >= 0) {
				long long r = rnow - c->rchar0;
				it.bytes_read = r < 0		? 0
						: r > sl->total ? sl->total
								: r;
			}
			k.loading++;
		}
		k.files++;
		k.loaded += sl->live != NULL;
		k.failed += sl->state == CATALOG_FAILED;
		if (fn)
			fn(ctx, &it);
	}
	k.resident = c->resident;
	k.budget = c->budget;
	k.scans_requested = c->scans_req;
	k.scans_done = c->scans_done;
	pthread_mutex_unlock(&c->mu);
	if (counts)
		*counts = k;
}

const char *catalog_dir(const catalog *c)
{
	return c->dir;
}

void catalog_free(catalog *c)
{
	if (!c)
		return;
	catalog_stop(c);
	for (int i = 0; i < c->nslots; i++) {
		catalog_entry *e = c->slots[i].live;
		if (e && atomic_fetch_sub(&e->refs, 1) == 1)
			entry_free(e);
		else if (e)
			fprintf(stderr,
				"cuboidd: volume %s still referenced at exit\n",
				e->name);
	}
	free(c->slots);
	pthread_cond_destroy(&c->cv);
	pthread_mutex_destroy(&c->work);
	pthread_mutex_destroy(&c->mu);
	free(c);
}
