/*
 * load_nifti.c - NIfTI-1 single files (.nii, .nii.gz): the header through
 * Debian's libniftiio, the voxels through zlib.
 *
 * Order of work, so that a lying header costs nothing:
 *   1. read the first 348 bytes ourselves (through zlib, which also reads
 *      plain files) for clear messages about corrupt gzip, truncation,
 *      NIfTI-2, bad magic and non-positive dimensions (libniftiio would
 *      quietly turn a 0 into 1, and print to stderr for a negative one);
 *   2. nifti_image_read(path, 0): the header only;
 *   3. check dimensions, datatype, budget, and for plain files the size;
 *   4. read the voxels with cb__read_data into a buffer from the
 *      caller's allocator and swap them to native order; then the shared
 *      conversion. (nifti_image_load would bypass the allocator, and
 *      zlib's gzread, which it uses, accepts a .gz whose CRC/length
 *      trailer is cut off; cb__read_data does not.) A slab
 *      (cb_load_options.slices_set) instead streams the voxels
 *      (cb__stream, load_slab): never the whole array in memory.
 * Orientation: the sform when sform_code > 0, else the qform when
 * qform_code > 0 (libniftiio's sto_xyz and qto_xyz, the voxel centres
 * in RAS+ mm), else none (NIfTI-1's "method 1", for ANALYZE files: no
 * orientation, taken as LPS as stored like a raw file). An sform that
 * cannot be used (sheared, singular, not finite) gives way to the qform
 * when there is one (ITK does so for a sheared one); otherwise such an
 * affine is refused (cb__load_source). With an affine the spacing is its
 * columns' lengths; without, pixdim[1..3] (absolute; 1 where missing or
 * invalid).
 */
#include "load_internal.h"
#include "orient.h"

#include <errno.h>
#include <math.h>
#include <nifti1_io.h>
#include <pthread.h>
#include <stdio.h>
#include <string.h>
#include <sys/stat.h>
#include <zlib.h>

#define NIFTI1_HDR 348

/* libniftiio keeps global options (debug level, ...) and is not
 * thread-safe; this lock serialises our calls into it. It guards the
 * library's state, not ours. */
static pthread_mutex_t nifti_lock = PTHREAD_MUTEX_INITIALIZER;

static uint32_t get_u32(const unsigned char *p, int swap)
{
	return swap ? (uint32_t)p[0] << 24 | (uint32_t)p[1] << 16 |
			  (uint32_t)p[2] << 8 | p[3]
		    : (uint32_t)p[3] << 24 | (uint32_t)p[2] << 16 |
			  (uint32_t)p[1] << 8 | p[0];
}

/* Step 1: the raw header, before libniftiio sees the file. */
static int check_header(const char *path, cb_error *err)
{
	gzFile g = gzopen(path, "rb");
	if (!g)
		return cb_error_set(err, CB_E_IO, "%s: cannot open: %s", path,
				    errno ? strerror(errno) : "out of memory");
	unsigned char h[NIFTI1_HDR];
	int got = gzread(g, h, sizeof h);
	int zerr = Z_OK;
	const char *zmsg = gzerror(g, &zerr);
	char zbuf[128];
	snprintf(zbuf, sizeof zbuf, "%s", zmsg ? zmsg : "");
	gzclose(g);
	if (got < 0 || (zerr != Z_OK && zerr != Z_BUF_ERROR))
		return cb_error_set(err, CB_E_FORMAT,
				    "%s: corrupt gzip data (%s)", path,
				    cb__zlib_reason(zbuf));
	if (got < NIFTI1_HDR)
		return cb_error_set(err, CB_E_FORMAT,
				    "%s: truncated header (%d of %d bytes%s%s)",
				    path, got, NIFTI1_HDR,
				    zerr != Z_OK ? ", " : "",
				    zerr != Z_OK ? zbuf : "");
	uint32_t le = get_u32(h, 0), be = get_u32(h, 1);
	if (le == 540 || be == 540)
		return cb_error_set(
		    err, CB_E_FORMAT,
		    "%s: NIfTI-2 is not supported (NIfTI-1 only)", path);
	if (le != NIFTI1_HDR && be != NIFTI1_HDR)
		return cb_error_set(err, CB_E_FORMAT,
				    "%s: not a NIfTI-1 file (header size field "
				    "%u, expected 348)",
				    path, (unsigned)le);
	if (memcmp(h + 344, "n+1", 4) != 0) {
		int ni1 = memcmp(h + 344, "ni1", 4) == 0;
		return cb_error_set(err, CB_E_FORMAT, "%s: %s", path,
				    ni1 ? "is a .hdr/.img header (magic ni1); "
					  "only single-file .nii is supported"
					: "not a NIfTI-1 file (bad magic; "
					  "ANALYZE 7.5 is not supported)");
	}
	/* dim[8] at offset 40, in the byte order sizeof_hdr revealed. */
	const int swap = le != NIFTI1_HDR;
	int dim[8];
	for (int i = 0; i < 8; i++) {
		const unsigned char *p = h + 40 + 2 * i;
		dim[i] = (int16_t)(swap ? p[0] << 8 | p[1] : p[1] << 8 | p[0]);
	}
	if (dim[0] < 1 || dim[0] > 7)
		return cb_error_set(err, CB_E_FORMAT,
				    "%s: dim[0] = %d is not 1..7", path,
				    dim[0]);
	for (int i = 1; i <= dim[0]; i++)
		if (dim[i] < 1)
			return cb_error_set(err, CB_E_INVALID,
					    "%s: dim[%d] = %d is not positive",
					    path, i, dim[i]);
	return CB_OK;
}

static int map_datatype(int dt, cb__stype *t)
{
	switch (dt) {
	case DT_UINT8:
		*t = CB__U8;
		return 1;
	case DT_INT8:
		*t = CB__I8;
		return 1;
	case DT_UINT16:
		*t = CB__U16;
		return 1;
	case DT_INT16:
		*t = CB__I16;
		return 1;
	case DT_FLOAT32:
		*t = CB__F32;
		return 1;
	case DT_INT32:
		*t = CB__I32;
		return 1;
	case DT_FLOAT64:
		*t = CB__F64;
		return 1;
	}
	return 0;
}

/* Step 3: everything the header promises, checked before any data;
 * the budget against the whole file's voxels when they are held at once
 * (whole; a streamed slab and a probe hold none of them, and the slab's
 * storage is budgeted when it is made). */
static int check_image(const char *path, const nifti_image *nim,
		       const cb_load_options *opt, int whole, cb__stype *type,
		       cb_error *err)
{
	int nd = nim->dim[0];
	if (nd < 3 || nd > 7)
		return cb_error_set(err, CB_E_INVALID,
				    "%s: image is %d-D; need a 3-D volume",
				    path, nd);
	for (int i = 4; i <= nd; i++)
		if (nim->dim[i] != 1)
			return cb_error_set(err, CB_E_INVALID,
					    "%s: image is %d-D (dim[%d] = %d); "
					    "only 3-D volumes are supported",
					    path, nd, i, nim->dim[i]);
	for (int a = 0; a < 3; a++) {
		int d = nim->dim[a + 1];
		if (d < 1)
			return cb_error_set(err, CB_E_INVALID,
					    "%s: dimension %c is %d", path,
					    "xyz"[a], d);
		if (d > CB_MAX_DIM)
			return cb_error_set(err, CB_E_TOO_LARGE,
					    "%s: dimension %c = %d exceeds the "
					    "limit %d",
					    path, "xyz"[a], d, CB_MAX_DIM);
	}
	if (!map_datatype(nim->datatype, type))
		return cb_error_set(
		    err, CB_E_INVALID, "%s: unsupported NIfTI datatype %s (%d)",
		    path, nifti_datatype_string(nim->datatype), nim->datatype);
	size_t elem = cb__stype_size(*type), bytes;
	if (nim->nbyper != (int)elem ||
	    cb__mul((size_t)nim->nx * (size_t)nim->ny, (size_t)nim->nz,
		    &bytes) ||
	    cb__mul(bytes, elem, &bytes))
		return cb_error_set(err, CB_E_TOO_LARGE,
				    "%s: %dx%dx%d overflows memory sizes", path,
				    nim->nx, nim->ny, nim->nz);
	size_t budget = cb__max_bytes(opt);
	if (whole && budget && bytes > budget)
		return cb_error_set(
		    err, CB_E_TOO_LARGE,
		    "%s: %dx%dx%d %s is %zu bytes, more than the "
		    "%zu allowed",
		    path, nim->nx, nim->ny, nim->nz,
		    nifti_datatype_string(nim->datatype), bytes, budget);
	const char *iname = nim->iname ? nim->iname : path;
	if (!nifti_is_gzfile(iname)) {
		struct stat st;
		if (stat(iname, &st) != 0)
			return cb_error_set(err, CB_E_IO, "%s: cannot open: %s",
					    iname, strerror(errno));
		unsigned long long need =
		    (unsigned long long)nim->iname_offset + bytes;
		if ((unsigned long long)st.st_size < need)
			return cb_error_set(
			    err, CB_E_FORMAT,
			    "%s: truncated: file is %lld bytes, header needs "
			    "%llu (%d-byte offset + %zu bytes of %dx%dx%d %s)",
			    path, (long long)st.st_size, need,
			    nim->iname_offset, bytes, nim->nx, nim->ny, nim->nz,
			    nifti_datatype_string(nim->datatype));
	}
	return CB_OK;
}

static double sane_spacing(float d)
{
	double s = fabs((double)d);
	return isfinite(s) && s > 0 && s < 1e30 ? s : 1.0;
}

static void mat44_to(const mat44 *m, double a[4][4])
{
	for (int r = 0; r < 4; r++)
		for (int c = 0; c < 4; c++)
			a[r][c] = m->m[r][c];
}

/* The source's orientation from the header (see the top of the file). */
static void orientation(const nifti_image *nim, cb__source *src)
{
	src->orientation_from = NULL;
	if (nim->sform_code > 0) {
		mat44_to(&nim->sto_xyz, src->affine);
		src->orientation_from = "sform";
		/* An sform we cannot use (sheared, singular, not finite)
		 * gives way to a qform: checked in turn by cb__load_source.
		 * Without a qform it is refused with its own message. */
		cb_error ignored;
		if (nim->qform_code <= 0 ||
		    cb__affine_check(src->affine, "", "sform", &ignored) ==
			CB_OK)
			return;
	}
	if (nim->qform_code > 0) {
		mat44_to(&nim->qto_xyz, src->affine);
		src->orientation_from = "qform";
	}
}

/* Step 4: opens the voxel file at its start; *gz says whether it is
 * compressed, told by the gzip magic, not by the name. */
static int open_voxels(const char *path, const nifti_image *nim, FILE **out,
		       int *gz, cb_error *err)
{
	const char *iname = nim->iname ? nim->iname : path;
	FILE *f = fopen(iname, "rb");
	if (!f)
		return cb_error_set(err, CB_E_IO, "%s: cannot open: %s", iname,
				    strerror(errno));
	unsigned char magic[2] = {0, 0};
	size_t got = fread(magic, 1, 2, f);
	*gz = got == 2 && magic[0] == 0x1f && magic[1] == 0x8b;
	if (fseeko(f, 0, SEEK_SET) != 0) {
		fclose(f);
		return cb_error_set(err, CB_E_IO, "%s: cannot seek: %s", iname,
				    strerror(errno));
	}
	*out = f;
	return CB_OK;
}

/* Step 4, a whole volume: `bytes` of voxel data at nim->iname_offset
 * into data, in native order. */
static int read_voxels(const char *path, const nifti_image *nim,
		       const cb_allocator *a, uint8_t *data, size_t bytes,
		       cb_error *err)
{
	FILE *f;
	int gz;
	int rc = open_voxels(path, nim, &f, &gz, err);
	if (rc)
		return rc;
	rc = cb__read_data(f, gz, (size_t)nim->iname_offset, data, bytes, a,
			   path, err);
	fclose(f);
	if (!rc && nim->byteorder != nifti_short_order() && nim->nbyper > 1)
		nifti_swap_Nbytes(bytes / (size_t)nim->nbyper, nim->nbyper,
				  data);
	return rc;
}

/* Step 4, a slab (cb_load_options.slices_set): the voxels streamed row
 * by row (cb__stream), so that only the slab's storage and a few rows
 * are ever held; then the shared conversion, which reads only the rows
 * of the slab's slices (and, for a window of its own, every row first),
 * and the end of a gzip stream checked as in read_voxels. */
static int load_slab(const char *path, const nifti_image *nim,
		     const cb_load_options *opt, const cb__source *whole,
		     cb_volume **out, cb_error *err)
{
	FILE *f;
	int gz;
	int rc = open_voxels(path, nim, &f, &gz, err);
	if (rc)
		return rc;
	cb__stream st;
	const size_t elem = cb__stype_size(whole->type);
	if ((rc = cb__stream_open(
		 &st, f, gz, (size_t)nim->iname_offset, (size_t)nim->nx * elem,
		 elem, nim->byteorder != nifti_short_order(), nim->ny,
		 (size_t)nim->ny * (size_t)nim->nz, opt->alloc, path, err))) {
		fclose(f);
		return rc;
	}
	cb__source src = *whole;
	src.row = cb__stream_row;
	src.ctx = &st;
	src.random_access = 1;
	rc = cb__load_source(&src, opt, out, err);
	if (!rc && (rc = cb__stream_finish(&st, err))) {
		cb_volume_free(*out);
		*out = NULL;
	}
	cb__stream_close(&st);
	fclose(f);
	return rc;
}

int cb__load_nifti(const char *path, const cb_load_options *opt, int *probe,
		   cb_volume **out, cb_error *err)
{
	*out = NULL;
	long long size;
	int rc = cb__file_check(path, &size, err);
	if (rc)
		return rc;
	if (size == 0)
		return cb_error_set(err, CB_E_FORMAT,
				    "%s: empty file (0 bytes)", path);
	if ((rc = check_header(path, err)))
		return rc;

	pthread_mutex_lock(&nifti_lock);
	nifti_set_debug_level(0); /* errors are ours to report */
	nifti_image *nim = nifti_image_read(path, 0);
	pthread_mutex_unlock(&nifti_lock);
	if (!nim)
		return cb_error_set(err, CB_E_FORMAT,
				    "%s: libniftiio rejects the header", path);
	cb__stype type = CB__U8;
	uint8_t *data = NULL;
	if ((rc = check_image(path, nim, opt, !probe && !opt->slices_set, &type,
			      err)))
		goto done;
	/* NIfTI: scl_slope 0 (or not finite) means "no scaling". */
	double slope = 1, inter = 0;
	if (isfinite(nim->scl_slope) && nim->scl_slope != 0) {
		slope = nim->scl_slope;
		inter = isfinite(nim->scl_inter) ? nim->scl_inter : 0;
	}
	char name[128];
	cb_volume_display_name(path, name, sizeof name);
	cb__source src = {.path = path,
			  .name = name,
			  .dims = {nim->nx, nim->ny, nim->nz},
			  .spacing = {sane_spacing(nim->dx),
				      sane_spacing(nim->dy),
				      sane_spacing(nim->dz)},
			  .type = type,
			  .slope = slope,
			  .inter = inter};
	orientation(nim, &src);
	if (probe) {
		rc = cb__source_dims(&src, probe, err);
		goto done;
	}
	if (opt->slices_set) {
		rc = load_slab(path, nim, opt, &src, out, err);
		goto done;
	}
	const size_t row_bytes = (size_t)nim->nx * cb__stype_size(type);
	/* check_image proved this product fits. */
	const size_t bytes = row_bytes * (size_t)nim->ny * (size_t)nim->nz;
	if (!(data = cb_alloc(opt->alloc, bytes, 64))) {
		rc = cb_error_set(err, CB_E_NOMEM,
				  "%s: out of memory for %zu bytes of voxels",
				  path, bytes);
		goto done;
	}
	if ((rc = read_voxels(path, nim, opt->alloc, data, bytes, err)))
		goto done;
	cb__mem_rows m = {.data = data, .row_bytes = row_bytes, .ny = nim->ny};
	src.row = cb__mem_row;
	src.ctx = &m;
	rc = cb__load_source(&src, opt, out, err);
done:
	cb_free(opt->alloc, data);
	nifti_image_free(nim);
	return rc;
}
