/*
 * catalog_list.h - what a scan of the volume directory finds (the
 * catalog's listing, apart from its slots and loads: catalog.c).
 */
#ifndef CUBOIDD_CATALOG_LIST_H
#define CUBOIDD_CATALOG_LIST_H

#include <stddef.h>
#include <stdio.h>

/* The longest file name the catalog keeps, its NUL included. */
#define CATALOG_FILE_MAX 256

/* One volume a scan found: a file, a directory of one DICOM series, or
 * one series of a directory of several. */
typedef struct catalog_scan_item {
	char file[CATALOG_FILE_MAX];
	char series[65];
	char name[128];
	long long size; /* a regular file's size; 0 for a directory */
} catalog_scan_item;

/*
 * The volumes of dir, sorted by file, then series, in *out (malloc'd;
 * *count of them): regular files whose names catalog_file_name_ok
 * takes, but the data files of detached NRRD headers; directories with
 * DICOM images, one item per series when there are several (at most 64,
 * the rest logged). Entries skipped for a reason (a broken link, control
 * characters) are logged to log (NULL: silent). 0, or -1 with err set
 * (the directory cannot be read, or out of memory) and nothing in *out.
 */
int catalog_list_files(const char *dir, catalog_scan_item **out, size_t *count,
		       FILE *log, char *err, size_t errlen);

#endif
