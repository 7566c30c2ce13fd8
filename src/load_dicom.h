/*
 * load_dicom.h - what load_dicom.cpp (the DICOM loader, GDCM's one user)
 * calls in the C files below it, grouped by the file that defines it:
 * load_dicom_child.c, the reader process its GDCM work runs in.
 * Plain C, so that the plumbing needs neither GDCM nor C++.
 */
#ifndef CUBOID_LOAD_DICOM_H
#define CUBOID_LOAD_DICOM_H

#include "load_internal.h"

#include <stddef.h>

#ifdef __cplusplus
extern "C" { /* load_dicom.cpp is C++ */
#endif

/* ---- load_dicom_child.c: the reader process ------------------------------ */

/* What the reader process hands back, in a shared anonymous mapping:
 * plain data only. */
typedef struct cb__dicom_shared {
	int rc;
	cb_error err;
	char current[512]; /* the file GDCM is reading: a crash's culprit */
	int count;	   /* cb_dicom_list: the series found */
	/* cb_dicom_load: the source, less its pointers (the voxels are in
	 * the memfd) */
	int dims[3];
	double spacing[3];
	int type;
	double slope, inter;
	double affine[4][4];
	int window_set;
	double window_lo, window_hi;
	char name[128];
	size_t bytes;
	int z0, z1; /* the sorted slices in the memfd: a slab's, or all */
} cb__dicom_shared;

/* The reader's work: the GDCM part of a list, load or probe of dir. It
 * runs in the child, writes its verdict into sh (its error into
 * sh->err), and the voxels, if any, into memfd (-1 when there is none);
 * returns 0 or a CB_E_* code. It must not throw (load_dicom.cpp catches
 * every C++ exception before it returns here). */
typedef int (*cb__dicom_work)(void *ctx, cb__dicom_shared *sh, int memfd);

/* A shared anonymous mapping of bytes (at least sizeof(cb__dicom_shared)),
 * zeroed, or NULL; cb__dicom_shared_unmap(sh, bytes) releases it. */
cb__dicom_shared *cb__dicom_shared_map(size_t bytes);
void cb__dicom_shared_unmap(cb__dicom_shared *sh, size_t bytes);

/*
 * Runs work(ctx, sh, keep_fd) in a child process, the reader, and waits
 * for it (at most half an hour). The child closes every descriptor but
 * stdin, stdout, stderr and keep_fd (-1: none), dumps no core, stores
 * work's return in sh->rc and leaves by _exit. Returns sh->rc (with
 * *err = sh->err when it failed), or the reader's own failure: CB_E_NOMEM
 * when it cannot start, CB_E_IO when it is lost or stopped for taking
 * too long, CB_E_FORMAT when it was killed by a signal (GDCM's abort on a
 * malformed file) naming sh->current, the file it was reading.
 */
int cb__dicom_isolated(const char *dir, cb__dicom_shared *sh, int keep_fd,
		       cb__dicom_work work, void *ctx, cb_error *err);

/* The source sh describes, less its rows (the child plans a slab with it;
 * the parent converts it): path dir, name name or else sh->name. */
cb__source cb__dicom_source(const cb__dicom_shared *sh, const char *dir,
			    const char *name);

/*
 * cb_dicom_load's process side: runs work in the reader with a fresh
 * shared mapping and memfd, maps the voxels the child left in the memfd
 * read-only and converts them (cb__load_source, with o, resolved, and
 * its allocator) into *out, named name or else the series' name. The
 * memfd holds the sorted slices [sh->z0, sh->z1) of the series; only
 * their rows are served. *decoded (when not NULL) is the bytes the child
 * decoded, 0 when the load fails.
 */
int cb__dicom_load_child(const char *dir, const char *name,
			 const cb_load_options *o, size_t *decoded,
			 cb__dicom_work work, void *ctx, cb_volume **out,
			 cb_error *err);

#ifdef __cplusplus
}
#endif

#endif /* CUBOID_LOAD_DICOM_H */
