/*
 * catalog.h - the volumes cuboidd serves: every volume file of one
 * directory, loaded once at start-up and read-only afterwards, so any
 * number of render workers share them without locks.
 */
#ifndef CUBOIDD_CATALOG_H
#define CUBOIDD_CATALOG_H

#include "cuboid.h"

#include <stdint.h>
#include <stdio.h>

typedef struct catalog_entry {
	char name[128];	 /* display name: the key clients use */
	char file[256];	 /* file name within the directory (a DICOM
			    directory's name) */
	char series[65]; /* the DICOM Series Instance UID, "" for files */
	cb_volume *vol;	 /* NULL when loading failed */
	char error[512]; /* why it failed ("" when loaded) */
	double load_ms;
	/* Hash of what the frames of this volume depend on: the file's
	 * identity (path, inode, size, mtime) and the loaded geometry. Goes
	 * into every ETag so a changed file invalidates cached frames. */
	uint64_t identity;
} catalog_entry;

typedef struct catalog {
	int count;  /* entries, loaded and failed, sorted by file */
	int loaded; /* entries with vol != NULL */
	catalog_entry *entries;
	char dir[512];
	size_t budget;	 /* bytes all volumes may hold together */
	size_t resident; /* bytes they hold */
} catalog;

/*
 * Loads every volume file of dir with opt (NULL = defaults). opt's
 * max_bytes is the memory budget of all volumes together (0 = 3/4 of
 * physical memory): each volume may take what the ones before it left,
 * and one that does not fit fails with CB_E_TOO_LARGE before its data is
 * read, so a directory of large volumes is refused with an error rather
 * than ending in the OOM killer. Skips
 * dotfiles, .json sidecars, documentation (.md, .txt) and the data file
 * of a detached NRRD header (X.raw beside X.nhdr). A subdirectory holding
 * DICOM images gives one entry per series (cb_dicom_list's names, made
 * unique with "-2", ...; after the files, sorted by directory); other
 * subdirectories are skipped.
 * A file that fails to load becomes a failed entry with its error; the
 * rest still load. Progress lines go to log (may be NULL).
 * Returns 0, or -1 with err set when dir cannot be read at all.
 */
int catalog_load(catalog **out, const char *dir, const cb_load_options *opt,
		 FILE *log, char *err, size_t errlen);

/* The loaded entry named name, or NULL (failed entries are not found). */
const catalog_entry *catalog_find(const catalog *c, const char *name);

/* The first loaded entry (the default volume), or NULL when none. */
const catalog_entry *catalog_default(const catalog *c);

/* Frees every volume and c (NULL is allowed). */
void catalog_free(catalog *c);

/* 64-bit FNV-1a of n bytes continuing from h (start with
 * CATALOG_HASH_SEED). Shared with the ETag code. */
#define CATALOG_HASH_SEED 0xcbf29ce484222325ull
uint64_t catalog_hash(uint64_t h, const void *data, size_t n);

#endif /* CUBOIDD_CATALOG_H */
