/*
 * catalog.c - load every volume of a directory (see catalog.h).
 */
#include "server/catalog.h"

#include <dirent.h>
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

static int ends_with_ci(const char *s, const char *suffix)
{
	size_t n = strlen(s), m = strlen(suffix);
	return n >= m && strcasecmp(s + n - m, suffix) == 0;
}

static int cmp_str(const void *a, const void *b)
{
	return strcmp(*(const char *const *)a, *(const char *const *)b);
}

/* 1 when file is the data file of a detached NRRD header in the same
 * directory: one whose stem (the name up to the first dot) names an
 * existing STEM.nhdr. The header is what gets loaded. */
static int is_nhdr_data(const char *dir, const char *file)
{
	if (ends_with_ci(file, ".nhdr"))
		return 0;
	const char *dot = strchr(file, '.');
	if (!dot || dot == file)
		return 0;
	char path[1024];
	int n = snprintf(path, sizeof path, "%s/%.*s.nhdr", dir,
			 (int)(dot - file), file);
	if (n < 0 || (size_t)n >= sizeof path)
		return 0;
	struct stat st;
	return stat(path, &st) == 0 && S_ISREG(st.st_mode);
}

/* 1 for names that are never volumes. */
static int skipped(const char *file)
{
	return file[0] == '.' || ends_with_ci(file, ".json") ||
	       ends_with_ci(file, ".md") || ends_with_ci(file, ".txt");
}

static uint64_t identity_of(const char *path, const struct stat *st,
			    const cb_volume *v)
{
	uint64_t h = CATALOG_HASH_SEED;
	h = catalog_hash(h, path, strlen(path));
	h = catalog_hash(h, v->name, strlen(v->name));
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

static int name_taken(const catalog *c, const char *name)
{
	for (int i = 0; i < c->count; i++)
		if (c->entries[i].vol && strcmp(c->entries[i].name, name) == 0)
			return i;
	return -1;
}

/* Loads file (or, with s, that series of the DICOM directory file) into
 * e. A series whose name is taken gets "-2", "-3", ...; a file whose
 * name is taken fails. */
static void load_one(catalog *c, catalog_entry *e, const char *file,
		     const cb_dicom_series *s, const cb_load_options *opt,
		     FILE *log)
{
	char path[1024];
	snprintf(e->file, sizeof e->file, "%s", file);
	if (s) {
		snprintf(e->series, sizeof e->series, "%s", s->uid);
		snprintf(e->name, sizeof e->name, "%s", s->name);
		for (int k = 2; name_taken(c, e->name) >= 0 && k < 1000; k++)
			snprintf(e->name, sizeof e->name, "%.100s-%d", s->name,
				 k);
	} else {
		cb_volume_display_name(file, e->name, sizeof e->name);
	}
	int n = snprintf(path, sizeof path, "%s/%s", c->dir, file);
	if (n < 0 || (size_t)n >= sizeof path) {
		snprintf(e->error, sizeof e->error, "%s: path too long", file);
		return;
	}
	int taken = name_taken(c, e->name);
	if (taken >= 0) {
		snprintf(e->error, sizeof e->error,
			 "%s: volume name '%s' is taken by %s", file, e->name,
			 c->entries[taken].file);
		return;
	}
	struct stat st;
	if (stat(path, &st) != 0) {
		snprintf(e->error, sizeof e->error, "%s: cannot stat", file);
		return;
	}
	struct timespec t0, t1;
	clock_gettime(CLOCK_MONOTONIC, &t0);
	cb_error err = {0};
	cb_volume *v = NULL;
	/* What the volumes before this one left of the budget (1, not 0,
	 * when nothing is left: 0 would mean "the library's default"). */
	cb_load_options lo = *opt;
	size_t left = c->budget > c->resident ? c->budget - c->resident : 1;
	lo.max_bytes = left;
	int rc = s ? cb_dicom_load(path, s->uid, e->name, &lo, &v, &err)
		   : cb_volume_load(path, &lo, &v, &err);
	clock_gettime(CLOCK_MONOTONIC, &t1);
	e->load_ms = (double)(t1.tv_sec - t0.tv_sec) * 1e3 +
		     (double)(t1.tv_nsec - t0.tv_nsec) / 1e6;
	if (rc != CB_OK || !v) {
		snprintf(e->error, sizeof e->error, "%s",
			 err.message[0] ? err.message : "cannot load");
		if (rc == CB_E_TOO_LARGE && strstr(err.message, "allowed")) {
			size_t n0 = strlen(e->error);
			snprintf(e->error + n0, sizeof e->error - n0,
				 " (volume memory: %zu of %zu bytes left; "
				 "--max-volume-bytes)",
				 left, c->budget);
		}
		if (log)
			fprintf(log, "cuboidd: volume %s FAILED: %s\n", file,
				e->error);
		return;
	}
	e->vol = v;
	e->identity = identity_of(path, &st, v);
	c->loaded++;
	c->resident += cb_volume_resident_bytes(v);
	if (log)
		fprintf(log,
			"cuboidd: volume %s loaded from %s: %dx%dx%d, %.1f MiB "
			"resident, %.0f ms\n",
			e->name, file, v->dims[0], v->dims[1], v->dims[2],
			(double)cb_volume_resident_bytes(v) / 1048576.0,
			e->load_ms);
}

/* Appends a copy of name to *v (*n of *cap); -1 when out of memory. */
static int add_name(char ***v, size_t *n, size_t *cap, const char *name)
{
	if (*n == *cap) {
		size_t ncap = *cap ? *cap * 2 : 16;
		char **nn = realloc(*v, ncap * sizeof *nn);
		if (!nn)
			return -1;
		*v = nn;
		*cap = ncap;
	}
	if (!((*v)[*n] = strdup(name)))
		return -1;
	(*n)++;
	return 0;
}

static void free_names(char **v, size_t n)
{
	for (size_t i = 0; i < n; i++)
		free(v[i]);
	free(v);
}

/* Most series of one DICOM directory the catalog loads. */
#define CATALOG_MAX_SERIES 64

/* Every series of the subdirectory sub as an entry of its own (docs/
 * SERVER.md, "DICOM"). A directory without DICOM images is skipped, as
 * other subdirectories always were; one that cannot be listed is a
 * failed entry. */
static void load_dicom_dir(catalog *c, const char *sub,
			   const cb_load_options *opt, FILE *log)
{
	char path[1024];
	int pn = snprintf(path, sizeof path, "%s/%s", c->dir, sub);
	cb_dicom_series s[CATALOG_MAX_SERIES];
	int count = 0;
	cb_error err = {0};
	int rc =
	    pn < 0 || (size_t)pn >= sizeof path
		? cb_error_set(&err, CB_E_INVALID, "%s: path too long", sub)
		: cb_dicom_list(path, s, CATALOG_MAX_SERIES, &count, &err);
	if (rc == CB_E_INVALID)
		return; /* no DICOM image */
	int entries = rc			   ? 1
		      : count < CATALOG_MAX_SERIES ? count
						   : CATALOG_MAX_SERIES;
	catalog_entry *ne = realloc(
	    c->entries, ((size_t)c->count + (size_t)entries) * sizeof *ne);
	if (!ne) {
		if (log)
			fprintf(log, "cuboidd: %s: out of memory\n", sub);
		return;
	}
	c->entries = ne;
	memset(ne + c->count, 0, (size_t)entries * sizeof *ne);
	if (rc) {
		catalog_entry *e = &c->entries[c->count++];
		snprintf(e->file, sizeof e->file, "%s", sub);
		cb_volume_display_name(sub, e->name, sizeof e->name);
		snprintf(e->error, sizeof e->error, "%s", err.message);
		if (log)
			fprintf(log, "cuboidd: volume %s FAILED: %s\n", sub,
				e->error);
		return;
	}
	if (count > CATALOG_MAX_SERIES && log)
		fprintf(log,
			"cuboidd: %s: %d DICOM series, the first %d loaded\n",
			sub, count, CATALOG_MAX_SERIES);
	for (int i = 0; i < entries; i++) {
		load_one(c, &c->entries[c->count], sub, &s[i], opt, log);
		c->count++;
	}
}

int catalog_load(catalog **out, const char *dir, const cb_load_options *opt,
		 FILE *log, char *err, size_t errlen)
{
	*out = NULL;
	DIR *d = opendir(dir);
	if (!d) {
		snprintf(err, errlen, "--volumes %s: cannot open directory",
			 dir);
		return -1;
	}
	char **names = NULL, **dirs = NULL;
	size_t n = 0, cap = 0, nd = 0, dcap = 0;
	int oom = 0;
	struct dirent *de;
	while ((de = readdir(d)) != NULL) {
		if (skipped(de->d_name))
			continue;
		char path[1024];
		struct stat st;
		int pn = snprintf(path, sizeof path, "%s/%s", dir, de->d_name);
		if (pn < 0 || (size_t)pn >= sizeof path || stat(path, &st) != 0)
			continue;
		if (S_ISDIR(st.st_mode)) {
			if (add_name(&dirs, &nd, &dcap, de->d_name)) {
				oom = 1;
				break;
			}
			continue;
		}
		if (!S_ISREG(st.st_mode))
			continue;
		if (is_nhdr_data(dir, de->d_name))
			continue;
		if (add_name(&names, &n, &cap, de->d_name)) {
			oom = 1;
			break;
		}
	}
	closedir(d);
	catalog *c = oom ? NULL : calloc(1, sizeof *c);
	if (c && n) {
		c->entries = calloc(n, sizeof *c->entries);
		if (!c->entries) {
			free(c);
			c = NULL;
		}
	}
	if (!c) {
		for (size_t i = 0; i < n; i++)
			free(names[i]);
		free(names);
		free_names(dirs, nd);
		snprintf(err, errlen, "out of memory listing %s", dir);
		return -1;
	}
	snprintf(c->dir, sizeof c->dir, "%s", dir);
	cb_load_options defaults;
	if (!opt) {
		cb_load_options_default(&defaults);
		opt = &defaults;
	}
	c->budget = opt->max_bytes ? opt->max_bytes : default_budget();
	/* Sorted, so that "the first volume" (the default) and the order of
	 * /volumes do not depend on the file system's directory order. */
	if (n)
		qsort(names, n, sizeof *names, cmp_str);
	for (size_t i = 0; i < n; i++) {
		load_one(c, &c->entries[c->count], names[i], NULL, opt, log);
		c->count++;
		free(names[i]);
	}
	free(names);
	if (nd)
		qsort(dirs, nd, sizeof *dirs, cmp_str);
	for (size_t i = 0; i < nd; i++)
		load_dicom_dir(c, dirs[i], opt, log);
	free_names(dirs, nd);
	*out = c;
	return 0;
}

const catalog_entry *catalog_find(const catalog *c, const char *name)
{
	for (int i = 0; i < c->count; i++)
		if (c->entries[i].vol && strcmp(c->entries[i].name, name) == 0)
			return &c->entries[i];
	return NULL;
}

const catalog_entry *catalog_default(const catalog *c)
{
	for (int i = 0; i < c->count; i++)
		if (c->entries[i].vol)
			return &c->entries[i];
	return NULL;
}

void catalog_free(catalog *c)
{
	if (!c)
		return;
	for (int i = 0; i < c->count; i++)
		cb_volume_free(c->entries[i].vol);
	free(c->entries);
	free(c);
}
