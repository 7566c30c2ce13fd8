/*
 * load_dicom_walk.c - step 1 of the DICOM loader (load_dicom.cpp, above
 * it): the files of a directory tree, in plain C, before GDCM reads any
 * of them. Subdirectories to a depth of MAX_DEPTH, no symlinked
 * directories (a link to a file counts), dotfiles skipped, at most
 * CB_DICOM_MAX_FILES files.
 */
#include "load_dicom.h"

#include <dirent.h>
#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

enum { MAX_DEPTH = 8 };

/* A growing array of paths, each malloc'ed. */
typedef struct paths {
	char **v;
	size_t n, cap;
} paths;

static void paths_free(paths *p)
{
	cb__dicom_walk_free(p->v, p->n);
	p->v = NULL;
	p->n = p->cap = 0;
}

/* Appends s (taken: freed here if it cannot be held); 0 or -1. */
static int push(paths *p, char *s)
{
	if (p->n == p->cap) {
		size_t cap = p->cap ? 2 * p->cap : 64;
		char **v = (char **)realloc(p->v, cap * sizeof *v);
		if (!v) {
			free(s);
			return -1;
		}
		p->v = v;
		p->cap = cap;
	}
	p->v[p->n++] = s;
	return 0;
}

static int by_name(const void *a, const void *b)
{
	return strcmp(*(char *const *)a, *(char *const *)b);
}

/* The same words as an allocation that fails in load_dicom.cpp. */
static int no_memory(const char *top, cb_error *err)
{
	return cb_error_set(err, CB_E_NOMEM, "%s: out of memory reading DICOM",
			    top);
}

/* The files under dir into out; CB_E_IO / CB_E_TOO_LARGE. */
static int walk(const char *dir, int depth, paths *out, const char *top,
		cb_error *err)
{
	DIR *d = opendir(dir);
	if (!d)
		return cb_error_set(err, CB_E_IO,
				    "%s: cannot open directory "
				    "%s: %s",
				    top, dir, strerror(errno));
	paths sub = {0};
	const size_t first = out->n;
	int rc = CB_OK;
	const struct dirent *de;
	while ((de = readdir(d))) {
		if (de->d_name[0] == '.')
			continue;
		const size_t len = strlen(dir) + 1 + strlen(de->d_name) + 1;
		char *p = (char *)malloc(len);
		if (!p) {
			rc = no_memory(top, err);
			break;
		}
		snprintf(p, len, "%s/%s", dir, de->d_name);
		struct stat st;
		if (lstat(p, &st) != 0) {
			free(p);
			continue;
		}
		if (S_ISDIR(st.st_mode)) {
			if (depth >= MAX_DEPTH)
				free(p);
			else if (push(&sub, p)) {
				rc = no_memory(top, err);
				break;
			}
			continue;
		}
		if (S_ISLNK(st.st_mode) &&
		    (stat(p, &st) != 0 || !S_ISREG(st.st_mode))) {
			free(p); /* links to files only, never to dirs */
			continue;
		}
		if (!S_ISREG(st.st_mode)) {
			free(p);
			continue;
		}
		if (out->n >= CB_DICOM_MAX_FILES) {
			free(p);
			rc = cb_error_set(err, CB_E_TOO_LARGE,
					  "%s: more than %d files", top,
					  CB_DICOM_MAX_FILES);
			break;
		}
		if (push(out, p)) {
			rc = no_memory(top, err);
			break;
		}
	}
	closedir(d);
	/* in name order, not readdir's: the first file gives the series'
	 * reference geometry (within the tolerances), and every process
	 * that reads the series must derive the same (cuboidd --mpi's
	 * ranks, a copy of the directory) */
	if (out->n > first)
		qsort(out->v + first, out->n - first, sizeof *out->v, by_name);
	if (sub.n)
		qsort(sub.v, sub.n, sizeof *sub.v, by_name);
	for (size_t i = 0; !rc && i < sub.n; i++)
		rc = walk(sub.v[i], depth + 1, out, top, err);
	paths_free(&sub);
	return rc;
}

int cb__dicom_walk(const char *dir, char ***files, size_t *count, cb_error *err)
{
	paths out = {0};
	int rc = walk(dir, 0, &out, dir, err);
	if (rc) {
		paths_free(&out);
		return rc;
	}
	*files = out.v;
	*count = out.n;
	return CB_OK;
}

void cb__dicom_walk_free(char **files, size_t count)
{
	for (size_t i = 0; i < count; i++)
		free(files[i]);
	free(files);
}
