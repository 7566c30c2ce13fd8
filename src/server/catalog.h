/*
 * catalog.h - the volumes cuboidd serves: every volume file of one
 * directory, loaded at start-up and rescanned while serving.
 *
 * Versions and references. A loaded volume is a catalog_entry: immutable
 * once loaded, reference counted, so any number of render workers share
 * it without locks. The catalog holds one reference to the version each
 * file serves now; whoever renders takes one more (catalog_acquire) and
 * drops it when done (catalog_release). Replacing a volume swaps the
 * catalog's pointer under its lock: a request sees the old version or the
 * new one, never a mix, and every request after the swap sees the new
 * one. The old version is freed when its last frame drops it, and its
 * bytes count against the budget until then (a volume in use is never
 * evicted to make room).
 *
 * Loading. catalog_load() loads synchronously (start-up). After
 * catalog_start(), rescans (catalog_rescan) and uploads (catalog_install)
 * run on one loader thread, never on the caller's: new files load,
 * changed files (inode, size, mtime) are reloaded, removed ones are
 * dropped. A changed file that fails to load keeps its previous version
 * serving, with the error shown.
 */
#ifndef CUBOIDD_CATALOG_H
#define CUBOIDD_CATALOG_H

#include "cuboid.h"

#include <stdatomic.h>
#include <stdint.h>
#include <stdio.h>

typedef struct catalog catalog;

/* One loaded version of a volume file (see the top). */
typedef struct catalog_entry {
	char name[128]; /* display name: the key clients use */
	char file[256]; /* file name within the directory */
	cb_volume *vol; /* never NULL */
	double load_ms;
	size_t bytes; /* resident bytes, counted in the budget */
	/* Hash of what the frames of this volume depend on: the file's
	 * identity (path, inode, size, mtime) and the loaded geometry. Goes
	 * into every ETag so a changed file invalidates cached frames. */
	uint64_t identity;
	atomic_int refs;
	catalog *cat;
} catalog_entry;

/* What a file's slot in the catalog is doing. */
enum { CATALOG_LOADING, CATALOG_LOADED, CATALOG_FAILED };

/* One file as catalog_each() shows it (valid during the call only). */
typedef struct catalog_item {
	const char *name, *file;
	int state;		   /* CATALOG_* */
	const char *error;	   /* "" unless FAILED */
	const catalog_entry *live; /* the version served now, or NULL */
	long long bytes_total;	   /* LOADING: the file's size */
	long long bytes_read;	   /* LOADING: read so far (approximate) */
} catalog_item;

/* Totals of the catalog, read under its lock. */
typedef struct catalog_counts {
	int files, loaded, failed, loading;
	size_t resident, budget;
	long long scans_requested, scans_done;
} catalog_counts;

/*
 * Loads every volume file of dir with opt (NULL = defaults). opt's
 * max_bytes is the memory budget of all volumes together (0 = 3/4 of
 * physical memory): each volume may take what the ones before it left,
 * and one that does not fit fails with CB_E_TOO_LARGE before its data is
 * read, so a directory of large volumes is refused with an error rather
 * than ending in the OOM killer. Skips
 * dotfiles, subdirectories, .json sidecars, documentation (.md, .txt)
 * and the data file of a detached NRRD header (X.raw beside X.nhdr).
 * A file that fails to load becomes a failed entry with its error; the
 * rest still load. Progress lines go to log (may be NULL).
 * Returns 0, or -1 with err set when dir cannot be read at all.
 */
int catalog_load(catalog **out, const char *dir, const cb_load_options *opt,
		 FILE *log, char *err, size_t errlen);

/*
 * How a catalog loads one volume: path (a file, or a DICOM directory with
 * series, a Series Instance UID, else ""), as name, with lo (max_bytes:
 * what the budget has left). cb_volume_load's contract: CB_OK with *out,
 * or a code with err set. cuboidd --mpi loads each rank's slab this way.
 */
typedef int (*catalog_loader)(void *ctx, const char *path, const char *series,
			      const char *name, const cb_load_options *lo,
			      cb_volume **out, cb_error *err);

/* catalog_load, each volume loaded by loader(ctx, ...) (NULL: the
 * library's loaders), at start-up and in every later load. */
int catalog_load_with(catalog **out, const char *dir,
		      const cb_load_options *opt, catalog_loader loader,
		      void *ctx, FILE *log, char *err, size_t errlen);

/* Starts the loader thread. 0, or -1 when it cannot be created (then
 * rescans and installs run on the caller's thread). */
int catalog_start(catalog *c);

/*
 * Takes a reference to the version of the volume named name served now
 * (NULL or "": the default volume, the first loaded file), or NULL when
 * there is none. Release it with catalog_release(). Any thread.
 */
catalog_entry *catalog_acquire(catalog *c, const char *name);

/* Drops a reference (NULL allowed); the last one frees the volume and
 * gives its bytes back to the budget. Any thread. */
void catalog_release(catalog_entry *e);

/*
 * Asks for a rescan of the directory (see the top). Returns the number of
 * the scan that will include this request: catalog_counts.scans_done
 * reaches it once that scan is over. Without a loader thread, scans
 * before returning. Any thread; never blocks on a load.
 */
long long catalog_rescan(catalog *c);

/* Calls fn on every file, in file order, under the catalog's lock (fn must
 * not call back into the catalog), and fills *counts (may be NULL). */
void catalog_each(catalog *c, void (*fn)(void *ctx, const catalog_item *it),
		  void *ctx, catalog_counts *counts);

/*
 * What catalog_install reports: status 201 (a new volume) or 200 (a
 * replaced one) when installed; else 409 (the name is another file's),
 * 413 (over the memory budget), 422 (the file does not load), 500 (it
 * cannot be moved into place) or 503 (shutting down), with message set.
 */
typedef void (*catalog_install_fn)(void *cls, int status, const char *message,
				   const catalog_entry *e);

/*
 * Checks the file staged/file (an absolute or directory-relative path to a
 * directory that holds one file named file, on the catalog directory's
 * file system) by loading it, then renames it to the catalog's dir/file
 * and serves it in place of that file's current version. staged and its
 * file are removed in every case. done is called exactly once, on the
 * loader thread (or the caller's, without one or when stopping); e is the
 * installed version (valid during the call) or NULL.
 */
void catalog_install(catalog *c, const char *staged, const char *file,
		     catalog_install_fn done, void *cls);

/* Stops the loader thread after its current job; uploads still waiting
 * are answered 503. Idempotent. */
void catalog_stop(catalog *c);

/* The directory (as given). */
const char *catalog_dir(const catalog *c);

/* Stops the loader, drops every version and frees c (NULL is allowed).
 * Every reference taken with catalog_acquire must have been released. */
void catalog_free(catalog *c);

/* 64-bit FNV-1a of n bytes continuing from h (start with
 * CATALOG_HASH_SEED). Shared with the ETag code. */
#define CATALOG_HASH_SEED 0xcbf29ce484222325ull
uint64_t catalog_hash(uint64_t h, const void *data, size_t n);

/* 1 when file is a name catalog_load would consider (not a dotfile,
 * sidecar or document; no '/'). For uploads. */
int catalog_file_name_ok(const char *file);

#endif /* CUBOIDD_CATALOG_H */
