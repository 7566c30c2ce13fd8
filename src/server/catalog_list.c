/*
 * catalog_list.c - the listing of the volume directory (catalog_list.h):
 * which entries are volumes, and a DICOM directory's series.
 */
#include "server/catalog_list.h"
#include "server/catalog.h"

#include <dirent.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <sys/stat.h>

static int ends_with_ci(const char *s, const char *suffix)
{
	size_t n = strlen(s), m = strlen(suffix);
	return n >= m && strcasecmp(s + n - m, suffix) == 0;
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

static int item_cmp(const void *a, const void *b)
{
	const catalog_scan_item *x = a, *y = b;
	int d = strcmp(x->file, y->file);
	return d ? d : strcmp(x->series, y->series);
}

/* Most series of one DICOM directory the catalog serves. */
#define CATALOG_MAX_SERIES 64

/* Room for add more items in *v (*n of *cap); -1 when out of memory. */
static int items_room(catalog_scan_item **v, size_t n, size_t *cap, size_t add)
{
	if (n + add <= *cap)
		return 0;
	size_t ncap = *cap ? *cap * 2 : 16;
	while (ncap < n + add)
		ncap *= 2;
	catalog_scan_item *nv = realloc(*v, ncap * sizeof *nv);
	if (!nv)
		return -1;
	*v = nv;
	*cap = ncap;
	return 0;
}

/* Appends the item of file, series uid ("" for a whole file or
 * directory) named name (NULL: the file's display name). */
static void add_item(catalog_scan_item *v, size_t *n, const char *file,
		     const char *uid, const char *name)
{
	catalog_scan_item *it = &v[(*n)++];
	memset(it, 0, sizeof *it);
	snprintf(it->file, sizeof it->file, "%s", file);
	snprintf(it->series, sizeof it->series, "%.64s", uid);
	if (name)
		snprintf(it->name, sizeof it->name, "%.127s", name);
	else
		cb_volume_display_name(file, it->name, sizeof it->name);
}

/* Appends the volumes of directory file (at path): none without DICOM
 * images, one with one series or that cannot be listed (its load says
 * why), one per series with several (named by cb_dicom_list). -1 when
 * out of memory. */
static int add_dicom_items(catalog_scan_item **v, size_t *n, size_t *cap,
			   const char *path, const char *file, FILE *log)
{
	cb_dicom_series series[CATALOG_MAX_SERIES]; /* ~21 KB */
	int count = 0;
	cb_error err = {0};
	int rc = cb_dicom_list(path, series, CATALOG_MAX_SERIES, &count, &err);
	if (rc == CB_E_INVALID)
		return 0; /* no DICOM image: not a volume */
	if (rc != CB_OK || count <= 1) {
		if (items_room(v, *n, cap, 1))
			return -1;
		add_item(*v, n, file, "", NULL);
		return 0;
	}
	if (count > CATALOG_MAX_SERIES) {
		if (log)
			fprintf(log,
				"cuboidd: %s: %d DICOM series, the first %d "
				"served\n",
				file, count, CATALOG_MAX_SERIES);
		count = CATALOG_MAX_SERIES;
	}
	if (items_room(v, *n, cap, (size_t)count))
		return -1;
	for (int k = 0; k < count; k++)
		add_item(*v, n, file, series[k].uid, series[k].name);
	return 0;
}

/* Appends the volumes of directory entry file (path, st): a regular file
 * is one; a directory, see add_dicom_items. -1 when out of memory. */
static int add_items(catalog_scan_item **v, size_t *n, size_t *cap,
		     const char *path, const char *file, const struct stat *st,
		     FILE *log)
{
	if (S_ISDIR(st->st_mode))
		return add_dicom_items(v, n, cap, path, file, log);
	if (!S_ISREG(st->st_mode))
		return 0;
	if (items_room(v, *n, cap, 1))
		return -1;
	add_item(*v, n, file, "", NULL);
	(*v)[*n - 1].size = (long long)st->st_size;
	return 0;
}

int catalog_list_files(const char *dir, catalog_scan_item **out, size_t *count,
		       FILE *log, char *err, size_t errlen)
{
	*out = NULL;
	*count = 0;
	DIR *d = opendir(dir);
	if (!d) {
		snprintf(err, errlen, "--volumes %s: cannot open directory",
			 dir);
		return -1;
	}
	catalog_scan_item *items = NULL;
	size_t n = 0, cap = 0;
	int oom = 0;
	struct dirent *de;
	while ((de = readdir(d)) != NULL && !oom) {
		if (skipped(de->d_name))
			continue;
		char path[1024];
		struct stat st;
		int pn = snprintf(path, sizeof path, "%s/%s", dir, de->d_name);
		const char *why =
		    pn < 0 || (size_t)pn >= sizeof path ? "path too long"
		    : strlen(de->d_name) >= 256		? "name too long"
		    : !catalog_file_name_ok(de->d_name)
			? "control characters in its name"
		    : stat(path, &st) != 0 ? "cannot stat (a broken link?)"
		    : !S_ISREG(st.st_mode) && !S_ISDIR(st.st_mode)
			? "not a regular file or directory"
			: NULL;
		if (why) {
			/* said, not silent; the name shown as a volume
			 * name is (printable), never raw */
			char shown[128];
			cb_volume_display_name(de->d_name, shown, sizeof shown);
			if (log)
				fprintf(log,
					"cuboidd: a file named like '%s' "
					"skipped: %s\n",
					shown, why);
			continue;
		}
		if (S_ISREG(st.st_mode) && is_nhdr_data(dir, de->d_name))
			continue;
		oom = add_items(&items, &n, &cap, path, de->d_name, &st, log);
	}
	closedir(d);
	if (oom) {
		free(items);
		snprintf(err, errlen, "out of memory listing %s", dir);
		return -1;
	}
	/* Sorted, so that "the first volume" (the default) and the order of
	 * /volumes do not depend on the file system's directory order. */
	if (n)
		qsort(items, n, sizeof *items, item_cmp);
	*out = items;
	*count = n;
	return 0;
}

int catalog_file_name_ok(const char *file)
{
	size_t n = strlen(file);
	if (n == 0 || n >= CATALOG_FILE_MAX || skipped(file))
		return 0;
	for (size_t i = 0; i < n; i++)
		if (file[i] == '/' || (unsigned char)file[i] < 0x20 ||
		    file[i] == 0x7f)
			return 0;
	return 1;
}
