/*
 * load_dicom.h - what load_dicom.cpp (the DICOM loader, GDCM's one user)
 * calls in the C files below it, grouped by the file that defines it:
 * load_dicom_walk.c, the files of a directory tree (step 1);
 * load_dicom_slices.c, what the header values and slices it reads mean;
 * load_dicom_child.c, the reader process its GDCM work runs in. Plain C:
 * none of them needs GDCM or C++.
 */
#ifndef CUBOID_LOAD_DICOM_H
#define CUBOID_LOAD_DICOM_H

#include "load_internal.h"

#include <stddef.h>

#ifdef __cplusplus
extern "C" { /* load_dicom.cpp is C++ */
#endif

/* What the reader process hands back, in a shared anonymous mapping:
 * plain data only (load_dicom_child.c maps it; load_dicom.cpp and
 * load_dicom_slices.c fill it in the child). */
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

/* ---- load_dicom_walk.c: the files of a directory ------------------------- */

/*
 * The files under dir (subdirectories to a depth of 8, no symlinked
 * directories, dotfiles skipped), each directory's files in name order
 * and before its subdirectories', into *files (*count of them, each and
 * the array malloc'ed: cb__dicom_walk_free). CB_E_IO when a directory
 * cannot be opened, CB_E_TOO_LARGE past CB_DICOM_MAX_FILES files,
 * CB_E_NOMEM; on error nothing is left allocated.
 */
int cb__dicom_walk(const char *dir, char ***files, size_t *count,
		   cb_error *err);
void cb__dicom_walk_free(char **files, size_t count);

/* ---- load_dicom_slices.c: header values and slices ----------------------- */

/* What every slice of the series must share. */
typedef struct cb__dicom_geometry {
	long rows, cols, bits, stored, pixrep;
	double iop[6], pix[2];
} cb__dicom_geometry;

/* One slice's header (step 3): file is the series' own copy of its
 * path, which outlives the slice. */
typedef struct cb__dicom_slice {
	const char *file;
	double ipp[3];
	double pos; /* along the normal */
	double slope, inter;
} cb__dicom_slice;

/* One file's header values as read, before they are judged: its
 * geometry (Pixel Spacing already 1 mm when missing), Samples per Pixel
 * and Number of Frames (1 when missing), and how many of the 6 and 3
 * decimals of Image Orientation and Image Position (Patient) were read. */
typedef struct cb__dicom_header {
	cb__dicom_geometry g;
	long spp, frames;
	int iop_read, ipp_read;
} cb__dicom_header;

/* Up to n backslash-separated decimals of v into d; how many were read
 * (stopping at the first that is not a finite number). */
int cb__dicom_decimals(const char *v, double *d, int n);

/* An integer value, or def when missing or not a number. */
long cb__dicom_integer(const char *v, long def);

/* The base name of path (what messages name a file by). */
const char *cb__dicom_base(const char *path);

/*
 * Judges the header h of file b (a base name, for messages) in dir: a
 * greyscale single frame of a supported size and pixel format with an
 * orientation and a position, else CB_E_INVALID (what cuboid does not
 * read), CB_E_TOO_LARGE or CB_E_FORMAT. The first slice's geometry goes
 * into *g; every later one must match it (file0's, the first file):
 * size, pixel format, orientation and pixel spacing (CB_E_FORMAT).
 */
int cb__dicom_slice_check(const cb__dicom_header *h, int first,
			  cb__dicom_geometry *g, const char *dir, const char *b,
			  const char *file0, cb_error *err);

/* Unit row and column directions and normal of g's IOP (file0's, for
 * messages); CB_E_FORMAT when they are not two perpendicular directions. */
int cb__dicom_directions(const cb__dicom_geometry *g, double r[3], double c[3],
			 double n[3], const char *dir, const char *file0,
			 cb_error *err);

/* Checks the gaps of the k slices sl, sorted by pos along the normal n
 * (step 4): distinct positions, even gaps (1 % of their mean), no
 * in-plane drift (a gantry tilt); CB_E_FORMAT naming the files if not.
 * The spacing between slices into *step; thick (Slice Thickness) for a
 * single slice, or 1 mm. */
int cb__dicom_gaps(const cb__dicom_slice *sl, size_t k, const double n[3],
		   double thick, double *step, const char *dir, cb_error *err);

/* The place of a stack of k slices in the world into sh: dims (columns,
 * rows, slices), spacing (columns, rows, step) and the RAS+ affine of
 * voxel indices (DICOM's LPS with x and y negated): columns along r,
 * rows along c (g's pixel spacing), slices along n by step from ipp0,
 * the first slice's position. */
void cb__dicom_frame(cb__dicom_shared *sh, const cb__dicom_geometry *g,
		     const double r[3], const double c[3], const double n[3],
		     double step, const double ipp0[3], size_t k);

/* Clears the unused high bits (unsigned) or extends the sign from bit
 * `stored` (signed) of n samples of width bits. */
void cb__dicom_fix_bits(void *p, size_t n, long bits, long stored, int sign);

/* The stored sample type of g's pixel format. */
cb__stype cb__dicom_stype(const cb__dicom_geometry *g);

/* The n stored samples p of type t as physical values in float32,
 * stored * slope + inter (Rescale Slope/Intercept), into out: a slice of
 * a series whose slices are scaled differently. */
void cb__dicom_rescale(const void *p, cb__stype t, size_t n, double slope,
		       double inter, float *out);

/* ---- load_dicom_child.c: the reader process ------------------------------ */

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

/* In the child: sizes memfd to bytes and maps it writable into *mem
 * (cb__dicom_voxels_unmap(*mem, bytes) when written), for the voxels
 * the parent maps; CB_E_NOMEM when it cannot. */
int cb__dicom_voxels_map(int memfd, size_t bytes, const char *dir, void **mem,
			 cb_error *err);
void cb__dicom_voxels_unmap(void *mem, size_t bytes);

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
