/*
 * load_nrrd.c - NRRD (.nrrd attached, .nhdr detached) through Debian's
 * teem libnrrd: 3-D scalar volumes.
 *
 * Teem parses the header alone first (nio->skipData; it still opens the
 * data file and, with keepNrrdDataFileOpen, leaves it positioned at the
 * first data byte, after any line or byte skip), so the dimensions, type
 * and budget are checked before anything is allocated for the voxels.
 * For the raw and gzip encodings of a single data file we then read the
 * voxels ourselves (cb__read_data), into a buffer from the caller's
 * allocator: the exact byte count is enforced, a gzip stream must end
 * with a valid CRC, and nothing leaks (teem 1.12's gzip reader leaks its
 * stream state on a corrupt file). A slab (cb_load_options.slices_set)
 * of those encodings streams them instead (cb__stream), with the same
 * checks, and never holds the whole voxel array. Other encodings (ascii,
 * hex, bzip2) and multi-file data fall back to teem's own full read,
 * whole on every rank, cut by cb_volume_load.
 *
 * Orientation: `space` with `space directions` (and `space origin`, 0
 * where not given) is the affine, in RAS+ (left-posterior-superior and
 * scanner-xyz negate x and y, left-anterior-superior x; 3D-right-handed,
 * 3D-left-handed and a bare `space dimension: 3` have no anatomy and are
 * taken as LPS, the convention of files without orientation). A space of
 * other than 3 dimensions, or a direction "none", is refused; so is a
 * singular or sheared one (cb__load_source). Without a space, spacing
 * comes from nrrdSpacingCalculate (axis spacings); 1 where not given,
 * and the volume has no orientation (LPS as stored).
 */
#include "load_internal.h"

#include <errno.h>
#include <limits.h>
#include <math.h>
#include <pthread.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <sys/stat.h>
#include <teem/nrrd.h>

/* biff (teem's error stack) is process-global and not thread-safe; this
 * lock serialises our teem calls. It guards the library's state, not
 * ours. */
static pthread_mutex_t teem_lock = PTHREAD_MUTEX_INITIALIZER;

/* Turns teem's error stack (outermost first, one "[nrrd] fn: text" per
 * line) into one error: the innermost line says what went wrong. */
static int teem_error(const char *path, const char *stage, cb_error *err)
{
	char *all = biffGetDone(NRRD); /* caller holds teem_lock */
	const char *msg = "unknown teem error";
	char *last = NULL;
	if (all) {
		char *save = NULL;
		for (char *line = strtok_r(all, "\n", &save); line;
		     line = strtok_r(NULL, "\n", &save))
			if (*line)
				last = line;
		if (last) {
			/* Drop "[nrrd] " and the function name. */
			char *p = strstr(last, "] ");
			p = p ? p + 2 : last;
			char *colon = strstr(p, ": ");
			msg = colon ? colon + 2 : p;
		}
	}
	int code = CB_E_FORMAT;
	if (strstr(msg, "couldn't open") || strstr(msg, "fopen"))
		code = CB_E_IO; /* e.g. a missing detached data file */
	else if (strstr(msg, "too large"))
		code = CB_E_TOO_LARGE;
	cb_error_set(err, code, "%s: %s: %s", path, stage, msg);
	free(all);
	return code;
}

static int map_type(int t, cb__stype *out)
{
	switch (t) {
	case nrrdTypeUChar:
		*out = CB__U8;
		return 1;
	case nrrdTypeChar:
		*out = CB__I8;
		return 1;
	case nrrdTypeUShort:
		*out = CB__U16;
		return 1;
	case nrrdTypeShort:
		*out = CB__I16;
		return 1;
	case nrrdTypeFloat:
		*out = CB__F32;
		return 1;
	case nrrdTypeInt:
		*out = CB__I32;
		return 1;
	case nrrdTypeDouble:
		*out = CB__F64;
		return 1;
	}
	return 0;
}

/* Dimensions, type and budget of a header: the budget against the whole
 * file's voxels when they are held at once (whole; a streamed slab and a
 * probe hold none of them, and the slab's storage is budgeted when it is
 * made). */
static int check_nrrd(const char *path, const Nrrd *n,
		      const cb_load_options *opt, int whole, int dims[3],
		      cb__stype *type, cb_error *err)
{
	if (n->dim != 3)
		return cb_error_set(
		    err, CB_E_INVALID,
		    "%s: NRRD is %u-D; need a 3-D scalar volume", path, n->dim);
	for (int a = 0; a < 3; a++) {
		size_t s = n->axis[a].size;
		if (s < 1)
			return cb_error_set(err, CB_E_INVALID,
					    "%s: axis %d has size 0", path, a);
		if (s > CB_MAX_DIM)
			return cb_error_set(err, CB_E_TOO_LARGE,
					    "%s: axis %d size %zu exceeds the "
					    "limit %d",
					    path, a, s, CB_MAX_DIM);
		dims[a] = (int)s;
	}
	if (!map_type(n->type, type))
		return cb_error_set(err, CB_E_INVALID,
				    "%s: unsupported NRRD type %s", path,
				    airEnumStr(nrrdType, n->type));
	size_t bytes;
	if (cb__mul((size_t)dims[0] * (size_t)dims[1], (size_t)dims[2],
		    &bytes) ||
	    cb__mul(bytes, cb__stype_size(*type), &bytes))
		return cb_error_set(err, CB_E_TOO_LARGE,
				    "%s: %dx%dx%d overflows memory sizes", path,
				    dims[0], dims[1], dims[2]);
	size_t budget = cb__max_bytes(opt);
	if (whole && budget && bytes > budget)
		return cb_error_set(
		    err, CB_E_TOO_LARGE,
		    "%s: %dx%dx%d %s is %zu bytes, more than the "
		    "%zu allowed",
		    path, dims[0], dims[1], dims[2],
		    airEnumStr(nrrdType, n->type), bytes, budget);
	return CB_OK;
}

/* What the header-only read leaves us. */
typedef struct nrrd_header {
	Nrrd *nrrd;
	FILE *data;  /* the single data file at its first byte, or NULL */
	int raw, gz; /* encoding, when data is not NULL */
	int endian;  /* airEndian* of the data */
	char data_name[256]; /* detached data file, "" when attached */
} nrrd_header;

/* Header-only (skip_data) or full read into a new Nrrd; for the header
 * read also keeps the data file open (see nrrd_header). */
static int read_nrrd(const char *path, int skip_data, nrrd_header *h,
		     cb_error *err)
{
	int rc = CB_OK;
	memset(h, 0, sizeof *h);
	pthread_mutex_lock(&teem_lock);
	Nrrd *n = nrrdNew();
	NrrdIoState *nio = nrrdIoStateNew();
	if (!n || !nio) {
		rc = cb_error_set(err, CB_E_NOMEM, "%s: out of memory in teem",
				  path);
	} else {
		nio->skipData = skip_data ? AIR_TRUE : AIR_FALSE;
		nio->keepNrrdDataFileOpen = skip_data ? AIR_TRUE : AIR_FALSE;
		if (nrrdLoad(n, path, nio) != 0)
			rc = teem_error(path,
					skip_data ? "cannot read the header"
						  : "cannot read the data",
					err);
	}
	if (nio && nio->dataFile) {
		if (!rc) {
			h->data = nio->dataFile;
			h->raw = nio->encoding == nrrdEncodingRaw;
			h->gz = nio->encoding == nrrdEncodingGzip;
			h->endian = nio->endian;
			if (nio->dataFNArr && nio->dataFNArr->len > 0 &&
			    nio->dataFN[0])
				snprintf(h->data_name, sizeof h->data_name,
					 "%s", nio->dataFN[0]);
		} else {
			fclose(nio->dataFile);
		}
		nio->dataFile = NULL; /* ours now */
	}
	nrrdIoStateNix(nio);
	if (rc)
		nrrdNuke(n);
	pthread_mutex_unlock(&teem_lock);
	if (!rc)
		h->nrrd = n;
	return rc;
}

static void header_free(nrrd_header *h)
{
	if (h->data)
		fclose(h->data);
	pthread_mutex_lock(&teem_lock);
	nrrdNuke(h->nrrd);
	pthread_mutex_unlock(&teem_lock);
	memset(h, 0, sizeof *h);
}

/* How much of a file prescan_header reads: NRRD headers are a few
 * hundred bytes. A header that does not end (blank line) within this is
 * refused: its data-file lines could not all be checked. */
#define PRESCAN_BYTES 65536

/* True if name, a relative path, has a ".." component. */
static int has_dotdot(const char *name)
{
	for (const char *p = name; *p;) {
		const char *end = strchr(p, '/');
		size_t len = end ? (size_t)(end - p) : strlen(p);
		if (len == 2 && p[0] == '.' && p[1] == '.')
			return 1;
		p += len + (end ? 1 : 0);
	}
	return 0;
}

/* Checks a "data file:" value before teem sees it: one file, relative to
 * the header's directory and (after resolving symlinks) inside it, and a
 * regular file. Teem opens whatever the header names (a FIFO would block
 * start-up for ever, /dev/zero would load as a volume, "-" is stdin) and
 * leaks on multi-file forms it cannot use (finding F3); cuboid only needs
 * single data files. */
static int check_data_file(const char *path, const char *value, size_t len,
			   cb_error *err)
{
	char name[256];
	if (len == 0)
		return cb_error_set(err, CB_E_INVALID,
				    "%s: empty data file name", path);
	if (len >= sizeof name)
		return cb_error_set(err, CB_E_INVALID,
				    "%s: data file name longer than %zu bytes",
				    path, sizeof name - 1);
	memcpy(name, value, len);
	name[len] = '\0';
	/* Teem's other forms: LIST..., a %d pattern with min max step (or
	 * without), and any blank inside or after the name. */
	if (strncasecmp(name, "LIST", 4) == 0 || strchr(name, '%') ||
	    strpbrk(name, " \t"))
		return cb_error_set(err, CB_E_INVALID,
				    "%s: multi-file data (data file: %s) is "
				    "not supported; use one data file",
				    path, name);
	if (name[0] == '/' || has_dotdot(name) || strcmp(name, "-") == 0 ||
	    (name[0] && name[1] == ':'))
		return cb_error_set(err, CB_E_INVALID,
				    "%s: data file %s must lie in the header's "
				    "directory (no absolute path, no .., no "
				    "stdin)",
				    path, name);
	const char *slash = strrchr(path, '/');
	char dir[4096], full[4096 + 256];
	snprintf(dir, sizeof dir, "%.*s", slash ? (int)(slash - path) : 1,
		 slash ? path : ".");
	if (slash == path)
		snprintf(dir, sizeof dir, "/");
	snprintf(full, sizeof full, "%s/%s", dir, name);
	char real_dir[PATH_MAX], real_full[PATH_MAX];
	if (!realpath(dir, real_dir) || !realpath(full, real_full))
		return cb_error_set(err, CB_E_IO, "%s: data file %s: %s", path,
				    name, strerror(errno));
	size_t dl = strlen(real_dir);
	if (strncmp(real_full, real_dir, dl) != 0 ||
	    (real_full[dl] != '/' && real_full[dl] != '\0' &&
	     !(dl == 1 && real_dir[0] == '/')))
		return cb_error_set(err, CB_E_INVALID,
				    "%s: data file %s leads out of the "
				    "header's directory (a symlink)",
				    path, name);
	struct stat st;
	if (stat(real_full, &st) != 0)
		return cb_error_set(err, CB_E_IO, "%s: data file %s: %s", path,
				    name, strerror(errno));
	if (!S_ISREG(st.st_mode))
		return cb_error_set(err, CB_E_INVALID,
				    "%s: data file %s is not a regular file",
				    path, name);
	return CB_OK;
}

/* End of the line that starts at i (at n at most), and where the next one
 * starts: teem ends a line at "\n", "\r" or "\r\n". */
static size_t line_end(const char *buf, size_t i, size_t n, size_t *next)
{
	size_t e = i;
	while (e < n && buf[e] != '\n' && buf[e] != '\r')
		e++;
	size_t k = e;
	if (k < n && buf[k] == '\r')
		k++;
	if (k < n && buf[k] == '\n' && (k == e || buf[e] == '\r'))
		k++;
	*next = k;
	return e;
}

/* Reads the start of the file and refuses, before teem parses it, what
 * teem would mishandle: a first line other than exactly the magic
 * NRRD000N (teem would also try PNG, PNM, VTK and text, and leaks on
 * "NRRD0004pi", F3), a data file that check_data_file refuses (field
 * names in any case, as teem reads them), and a header too long to
 * check. */
static int prescan_header(const char *path, const cb_allocator *alloc,
			  cb_error *err)
{
	FILE *f = fopen(path, "rb");
	if (!f)
		return cb_error_set(err, CB_E_IO, "%s: cannot open: %s", path,
				    strerror(errno));
	char *buf = cb_alloc(alloc, PRESCAN_BYTES + 1, 64);
	if (!buf) {
		fclose(f);
		return cb_error_set(err, CB_E_NOMEM,
				    "%s: out of memory reading the header",
				    path);
	}
	size_t n = fread(buf, 1, PRESCAN_BYTES, f);
	fclose(f);
	buf[n] = '\0';
	int rc = CB_OK;
	size_t next;
	size_t eol = line_end(buf, 0, n, &next);
	if (eol != 8 || memcmp(buf, "NRRD000", 7) != 0 || buf[7] < '0' ||
	    buf[7] > '9' || eol >= n) {
		rc = cb_error_set(err, CB_E_FORMAT,
				  "%s: not an NRRD file (the first line must "
				  "be the magic NRRD000N)",
				  path);
		goto done;
	}
	int ended = 0;
	for (size_t i = next; i < n; i = next) {
		const size_t e = line_end(buf, i, n, &next);
		const char *line = buf + i;
		const size_t len = e - i;
		if (len == 0 && e < n) {
			ended = 1; /* the blank line that ends the header */
			break;
		}
		size_t key = 0;
		if (len >= 10 && strncasecmp(line, "data file:", 10) == 0)
			key = 10;
		else if (len >= 9 && strncasecmp(line, "datafile:", 9) == 0)
			key = 9;
		if (key) {
			size_t v = key;
			while (v < len && (line[v] == ' ' || line[v] == '\t'))
				v++;
			/* Trailing blanks stay: teem keeps them in the name,
			 * and check_data_file refuses them. */
			if ((rc =
				 check_data_file(path, line + v, len - v, err)))
				goto done;
		}
	}
	if (!ended && n == PRESCAN_BYTES)
		rc = cb_error_set(err, CB_E_FORMAT,
				  "%s: NRRD header longer than %d bytes", path,
				  PRESCAN_BYTES);
done:
	cb_free(alloc, buf);
	return rc;
}

/* The affine of n's space (see the top of the file) into src, or no
 * orientation (src->orientation_from NULL) when n has no space. */
static int orientation(const char *path, const Nrrd *n, cb__source *src,
		       cb_error *err)
{
	src->orientation_from = NULL;
	if (n->spaceDim == 0)
		return CB_OK;
	if (n->spaceDim != 3)
		return cb_error_set(err, CB_E_FORMAT,
				    "%s: space of %u dimensions; a 3-D volume "
				    "needs a 3-D space",
				    path, n->spaceDim);
	/* world x and y signs from the file's space to RAS */
	double sx = -1, sy = -1;
	if (n->space == nrrdSpaceRightAnteriorSuperior)
		sx = sy = 1;
	else if (n->space == nrrdSpaceLeftAnteriorSuperior)
		sy = 1;
	const double sign[3] = {sx, sy, 1};
	for (int w = 0; w < 3; w++) {
		for (int a = 0; a < 3; a++)
			src->affine[w][a] =
			    sign[w] * n->axis[a].spaceDirection[w];
		double o = n->spaceOrigin[w];
		src->affine[w][3] = isnan(o) ? 0.0 : sign[w] * o;
		src->affine[3][w] = 0.0;
	}
	src->affine[3][3] = 1.0;
	src->orientation_from = "space";
	return CB_OK;
}

int cb__load_nrrd(const char *path, const cb_load_options *opt, int *probe,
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
	if ((rc = prescan_header(path, opt->alloc, err)))
		return rc;

	nrrd_header h;
	if ((rc = read_nrrd(path, 1, &h, err)))
		return rc;
	int dims[3];
	cb__stype type = CB__U8;
	uint8_t *buf = NULL;
	const uint8_t *data;
	cb__source src = {0};
	/* a slab streams the voxels (see stream below) */
	const int stream = opt->slices_set && h.data && (h.raw || h.gz);
	if ((rc = check_nrrd(path, h.nrrd, opt, !probe && !stream, dims, &type,
			     err)))
		goto done;
	if (probe) {
		src.path = path;
		memcpy(src.dims, dims, sizeof src.dims);
		if (!(rc = orientation(path, h.nrrd, &src, err)))
			rc = cb__source_dims(&src, probe, err);
		goto done;
	}
	const size_t elem = cb__stype_size(type);
	const size_t row_bytes = (size_t)dims[0] * elem;
	/* check_nrrd proved this product fits. */
	const size_t bytes = row_bytes * (size_t)dims[1] * (size_t)dims[2];
	const int swap = elem > 1 && h.endian != airEndianUnknown &&
			 h.endian != airMyEndian();
	char what[600];
	snprintf(what, sizeof what, "%s%s%s", path,
		 h.data_name[0] ? ": data file " : "", h.data_name);
	cb__stream st;
	if (stream) {
		if ((rc = cb__stream_open(&st, h.data, h.gz, 0, row_bytes, elem,
					  swap, dims[1],
					  (size_t)dims[1] * (size_t)dims[2],
					  opt->alloc, what, err)))
			goto done;
		data = NULL;
	} else if (h.data && (h.raw || h.gz)) {
		if (!(buf = cb_alloc(opt->alloc, bytes, 64))) {
			rc = cb_error_set(err, CB_E_NOMEM,
					  "%s: out of memory for %zu bytes of "
					  "voxels",
					  path, bytes);
			goto done;
		}
		if ((rc = cb__read_data(h.data, h.gz, 0, buf, bytes, opt->alloc,
					what, err)))
			goto done;
		if (swap)
			cb__swap_bytes(buf, bytes, elem);
		data = buf;
	} else {
		/* Teem reads the rest; the file may have changed since the
		 * header read, so check the new header too. */
		nrrd_header full;
		if ((rc = read_nrrd(path, 0, &full, err)))
			goto done;
		int dims2[3];
		cb__stype type2 = CB__U8;
		rc = check_nrrd(path, full.nrrd, opt, 1, dims2, &type2, err);
		if (!rc && (memcmp(dims, dims2, sizeof dims) != 0 ||
			    type != type2 || !full.nrrd->data))
			rc = cb_error_set(err, CB_E_IO,
					  "%s: file changed while loading",
					  path);
		if (rc) {
			header_free(&full);
			goto done;
		}
		header_free(&h);
		h = full;
		data = h.nrrd->data;
	}

	if ((rc = orientation(path, h.nrrd, &src, err)))
		goto close;
	double spacing[3];
	for (int a = 0; a < 3; a++) {
		double s = NAN, vec[NRRD_SPACE_DIM_MAX];
		pthread_mutex_lock(&teem_lock); /* it may report through biff */
		nrrdSpacingCalculate(h.nrrd, (unsigned)a, &s, vec);
		pthread_mutex_unlock(&teem_lock);
		s = fabs(s);
		spacing[a] = isfinite(s) && s > 0 && s < 1e30 ? s : 1.0;
	}
	char name[128];
	cb_volume_display_name(path, name, sizeof name);
	cb__mem_rows m = {.data = data, .row_bytes = row_bytes, .ny = dims[1]};
	src.path = path;
	src.name = name;
	memcpy(src.dims, dims, sizeof src.dims);
	memcpy(src.spacing, spacing, sizeof src.spacing);
	src.type = type;
	src.slope = 1;
	src.inter = 0;
	src.row = stream ? cb__stream_row : cb__mem_row;
	src.ctx = stream ? (void *)&st : (void *)&m;
	src.random_access = stream;
	rc = cb__load_source(&src, opt, out, err);
	if (!rc && stream && (rc = cb__stream_finish(&st, err))) {
		cb_volume_free(*out);
		*out = NULL;
	}
close:
	if (stream)
		cb__stream_close(&st);
done:
	cb_free(opt->alloc, buf);
	header_free(&h);
	return rc;
}
