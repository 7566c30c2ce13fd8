/*
 * load_internal.h - what the volume loaders (load*.c, phantom.c,
 * rawname.c) share: a row-wise sample source and the one conversion
 * pipeline that turns any source into a finished 8-bit cb_volume.
 *
 * Every format decodes to a cb__source; cb__load_source() then does the
 * windowing, the mapping to 8 bits and the volume bookkeeping, so the
 * window rules (percentiles, NaN, constant volumes, scaling) live in one
 * place and behave the same for raw, NIfTI and NRRD.
 *
 * Layers, each calling only those below it (docs/DESIGN.md, "Layering"):
 *   load.c             cb_volume_load: picks the loader by spec
 *   load_raw.c, load_nifti.c, load_nrrd.c, phantom.c: the formats
 *   load_convert.c     cb__load_source: window, map to 8 bits, finish
 *   load_util.c        types, budget, errors, file and gzip reading,
 *                      options; rawname.c: what file names say
 * The declarations below are grouped by the file that defines them.
 */
#ifndef CUBOID_LOAD_INTERNAL_H
#define CUBOID_LOAD_INTERNAL_H

#include "cuboid.h"

#include <stdio.h>

#ifdef __cplusplus
extern "C" { /* load_dicom.cpp is C++ */
#endif

/* Sample types a loader can deliver: cb_type plus the wider types that
 * NIfTI and NRRD files commonly hold. The wider ones are windowed like
 * float32 and recorded as CB_TYPE_FLOAT32 (cb_type has no value for them). */
typedef enum cb__stype {
	CB__U8,
	CB__I8,
	CB__U16,
	CB__I16,
	CB__F32,
	CB__I32,
	CB__F64
} cb__stype;

/*
 * A volume to convert, delivered one row of x at a time.
 *
 * row(ctx, y, z, &samples, err) makes *samples point at dims[0] samples of
 * row (y, z) in native byte order, aligned for their type, valid until the
 * next call. Rows are requested z-major, y-minor, in one or more complete
 * passes; a loader reading a file must therefore handle a jump back to row
 * (0, 0). Returns 0 or a CB_E_* code with err set (naming the file).
 */
typedef struct cb__source {
	const char *path; /* file or spec: error messages and v->source */
	const char *name; /* display name */
	int dims[3];
	double spacing[3]; /* positive and finite */
	cb__stype type;
	/* Physical value = stored * slope + inter (NIfTI scl_*); 1 and 0
	 * for formats without scaling. */
	double slope, inter;
	int (*row)(void *ctx, int y, int z, const void **samples,
		   cb_error *err);
	void *ctx;
	/* row may be asked for any row in any order (a raw file seeks, a
	 * cb__stream skips forward or rewinds): a slab load
	 * (cb_load_options.slices_set) then creates a slab volume and reads
	 * only the rows that hold its slices, in any orientation */
	int random_access;
	/* Orientation (cb_volume.affine): NULL when the file has none (LPS
	 * as stored, with spacing above); else what gave it ("sform",
	 * "qform", "space"), and affine maps the file's voxel indices to
	 * world (RAS+ mm). cb__load_source then checks it, reorders the
	 * voxels to the order closest to LPS and takes the spacing from
	 * its columns. */
	const char *orientation_from;
	double affine[4][4];
	/* The file's own default window (DICOM Window Center/Width), in
	 * physical values: used when the caller gives none (opt's
	 * window_set 0) instead of the percentiles. */
	int window_set;
	double window_lo, window_hi;
} cb__source;

/* A source already decoded into memory (x fastest, native order):
 * ctx = &(cb__mem_rows){data, row_bytes, ny}, row = cb__mem_row. */
typedef struct cb__mem_rows {
	const uint8_t *data;
	size_t row_bytes; /* dims[0] * sample size */
	int ny;
} cb__mem_rows;

/* ---- load_util.c: below every loader ------------------------------------- */

/* A gzip stream being inflated (load_util.c). */
typedef struct cb__gz cb__gz;

/*
 * A source's rows read from a file as they are asked for, never the whole
 * voxel array: the data (plain, or a gzip stream: cb__gz) is read in file
 * order into a buffer of a few rows (64 KiB, at least one row). A row
 * ahead of the buffer is reached by seeking (plain) or by inflating the
 * rows between; a row behind it (a new pass) by starting over from the
 * first data byte. ctx = the stream, row = cb__stream_row.
 */
typedef struct cb__stream {
	FILE *f; /* not owned */
	cb__gz *gz;
	long long start; /* file offset: plain, the first data byte; gzip,
			    the stream's first byte */
	size_t skip;	 /* gzip: uncompressed bytes before the data */
	size_t row_bytes, elem;
	int swap, ny;
	size_t rows; /* ny * nz */
	const cb_allocator *a;
	const char *what; /* names the file in errors */
	uint8_t *buf;
	size_t buf_rows;     /* rows buf holds */
	size_t first, count; /* rows first .. first + count - 1 are in buf */
	size_t next;	     /* the row the file or stream is at */
} cb__stream;

/* Opens a stream on the data of f from its current position: `skip`
 * bytes (uncompressed, for gzip) before the first row, then rows rows of
 * row_bytes, of elem-byte samples swapped when swap. A plain file must
 * hold all the data (checked now, so a slab that stops early still
 * refuses a short file). CB_E_FORMAT, CB_E_IO or CB_E_NOMEM; on error
 * nothing remains to close. */
int cb__stream_open(cb__stream *s, FILE *f, int gz, size_t skip,
		    size_t row_bytes, size_t elem, int swap, int ny,
		    size_t rows, const cb_allocator *a, const char *what,
		    cb_error *err);
/* cb__source.row for a cb__stream. */
int cb__stream_row(void *ctx, int y, int z, const void **samples,
		   cb_error *err);
/* After the last pass: a gzip stream inflates what the passes left
 * unread and checks that its member ends with a valid CRC/length trailer
 * (what cb__read_data checks), so a slab that stops before the last
 * slice refuses a truncated or corrupt file as the whole load does, at
 * the cost of inflating the rest (no memory). A plain file: nothing
 * (cb__stream_open checked its size). */
int cb__stream_finish(cb__stream *s, cb_error *err);
void cb__stream_close(cb__stream *s);

/* Reverses the bytes of each elem-byte sample in p. */
void cb__swap_bytes(uint8_t *p, size_t bytes, size_t elem);

/* Bytes per sample of t. */
size_t cb__stype_size(cb__stype t);
/* The public type recorded in cb_volume.source_type for t. */
cb_type cb__stype_public(cb__stype t);
/* The sample type of a public type. */
cb__stype cb__stype_of(cb_type t);

/* cb__source.row for a cb__mem_rows source. */
int cb__mem_row(void *ctx, int y, int z, const void **samples, cb_error *err);

/* The storage budget for opt: opt->max_bytes, or 3/4 of physical memory
 * when that is 0 (or opt is NULL). */
size_t cb__max_bytes(const cb_load_options *opt);

/* Copies a failed inner error into err, prefixed by "path: ". Returns the
 * inner code. */
int cb__error_wrap(cb_error *err, const char *path, const cb_error *inner);

/* Checks that path is a regular file we can open; returns its size in
 * *size (which may be 0: each format words that error itself). CB_E_IO
 * otherwise. */
int cb__file_check(const char *path, long long *size, cb_error *err);

/*
 * Reads the data of a file from f's current position: skips `skip` bytes,
 * then reads exactly `bytes` into buf. With gz the data is a gzip stream
 * (several members allowed) that must also end properly: zlib's gzread
 * accepts a stream whose CRC/length trailer is cut off, this does not.
 * zlib's state comes from allocator a. `what` names the file in errors.
 * CB_E_FORMAT (short, corrupt), CB_E_IO or CB_E_NOMEM.
 */
int cb__read_data(FILE *f, int gz, size_t skip, uint8_t *buf, size_t bytes,
		  const cb_allocator *a, const char *what, cb_error *err);

/* zlib's gzerror() text is "name: reason"; the reason alone. */
static inline const char *cb__zlib_reason(const char *msg)
{
	if (!msg || !*msg)
		return "corrupt data";
	for (const char *p = msg; *p; p++)
		if (p[0] == ':' && p[1] == ' ')
			msg = p + 2;
	return msg;
}

/* Multiplies with overflow detection: 0 on success, -1 on overflow. */
static inline int cb__mul(size_t a, size_t b, size_t *out)
{
	return __builtin_mul_overflow(a, b, out) ? -1 : 0;
}

/* ---- load_convert.c: above load_util.c ----------------------------------- */

/*
 * Creates the volume for src (reordered by its orientation; budget
 * cb__max_bytes(opt), opt's cuboid and allocator), computes the window (opt's,
 * or the 0.5..99.5 percentile range), maps every sample to 0..255, finishes the
 * volume and records name, source, source type and window. opt is resolved (not
 * NULL). On error *out is NULL and nothing allocated here remains.
 */
int cb__load_source(const cb__source *src, const cb_load_options *opt,
		    cb_volume **out, cb_error *err);

/* The dims of the volume cb__load_source would make of src (its
 * orientation planned and checked; src->row is not called). */
int cb__source_dims(const cb__source *src, int dims[3], cb_error *err);

/* The file slices (z of src, [*z_lo, *z_hi)) that hold the storage
 * slices [slice_lo, slice_hi) of the volume cb__load_source would make
 * (clamped to the volume; place() in load_convert.c): a range of them
 * when storage z comes from file z, flipped or not; every file slice when
 * it comes from an in-plane file axis or the range holds no slice.
 * src->row is not called. What a loader that decodes whole slices
 * (DICOM) decodes for a slab. */
int cb__source_slab_rows(const cb__source *src, int slice_lo, int slice_hi,
			 int *z_lo, int *z_hi, cb_error *err);

/* The window cb__load_source computes for src when neither the caller
 * nor the file gives one (the 0.5..99.5 percentiles, physical values):
 * one or two passes over every row of src, buffers from a. For a loader
 * that holds only a slab's rows but can produce every row once (DICOM
 * decodes each slice and drops it), so a slab gets the whole window. */
int cb__source_window(const cb__source *s, const cb_allocator *a, double *lo,
		      double *hi, cb_error *err);

/* DICOM (load_dicom.cpp): cb_volume_probe of a directory, from the
 * headers of its one series. */
int cb__dicom_probe(const char *dir, const cb_load_options *opt, int dims[3],
		    cb_error *err);

/* ---- rawname.c ----------------------------------------------------------- */

/*
 * Splits the base name of path as name_XxYxZ_type.raw. On success fills
 * *out (name truncated to fit) and *name_len, the length of the name part
 * in the base name (for the sidecar, which must not be truncated). Returns
 * CB_E_INVALID (no match, zero dimension, unknown type) or CB_E_TOO_LARGE
 * (a dimension over CB_MAX_DIM) with err naming path.
 */
int cb__raw_name_split(const char *path, cb_raw_name *out, size_t *name_len,
		       cb_error *err);

/* ---- the formats: load_raw.c, load_nifti.c, load_nrrd.c ------------------ */

/* Format loaders, dispatched by cb_volume_load (load.c); opt is resolved.
 * With probe not NULL (cb_volume_probe) they read the header alone and
 * store the volume's dims there instead of loading (*out stays NULL). */
int cb__load_raw(const char *path, const cb_load_options *opt, int *probe,
		 cb_volume **out, cb_error *err);
int cb__load_nifti(const char *path, const cb_load_options *opt, int *probe,
		   cb_volume **out, cb_error *err);
int cb__load_nrrd(const char *path, const cb_load_options *opt, int *probe,
		  cb_volume **out, cb_error *err);

#ifdef __cplusplus
}
#endif

#endif /* CUBOID_LOAD_INTERNAL_H */
