/*
 * load_util.c - the toolbox the format loaders (load_raw.c, load_nifti.c,
 * load_nrrd.c, phantom.c) and the conversion pipeline (load_convert.c)
 * share: sample types, the storage budget, error wrapping, file checks,
 * in-memory row sources, default options, and strict reading of
 * (possibly gzip-compressed) data into the caller's allocator.
 *
 * It sits below every loader and calls none of them, nor the dispatcher
 * (load.c): a new loader takes what it needs from here without a cycle
 * (docs/DESIGN.md, "Layering").
 */
#include "load_internal.h"

#include <assert.h>
#include <errno.h>
#include <fcntl.h>
#include <stdio.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>
#include <zlib.h>

/* ---- small shared helpers --------------------------------------------- */

size_t cb__stype_size(cb__stype t)
{
	switch (t) {
	case CB__U8:
	case CB__I8:
		return 1;
	case CB__U16:
	case CB__I16:
		return 2;
	case CB__F32:
	case CB__I32:
		return 4;
	case CB__F64:
		return 8;
	}
	assert(0 && "unknown sample type");
	return 1;
}

cb_type cb__stype_public(cb__stype t)
{
	switch (t) {
	case CB__U8:
		return CB_TYPE_UINT8;
	case CB__I8:
		return CB_TYPE_INT8;
	case CB__U16:
		return CB_TYPE_UINT16;
	case CB__I16:
		return CB_TYPE_INT16;
	case CB__F32:
	case CB__I32:
	case CB__F64:
		break;
	}
	return CB_TYPE_FLOAT32;
}

cb__stype cb__stype_of(cb_type t)
{
	switch (t) {
	case CB_TYPE_UINT8:
		return CB__U8;
	case CB_TYPE_INT8:
		return CB__I8;
	case CB_TYPE_UINT16:
		return CB__U16;
	case CB_TYPE_INT16:
		return CB__I16;
	case CB_TYPE_FLOAT32:
		break;
	}
	return CB__F32;
}

size_t cb__max_bytes(const cb_load_options *opt)
{
	if (opt && opt->max_bytes)
		return opt->max_bytes;
	long pages = sysconf(_SC_PHYS_PAGES);
	long page = sysconf(_SC_PAGESIZE);
	size_t total;
	if (pages <= 0 || page <= 0)
		return 0; /* unknown: only the overflow checks remain */
	if (cb__mul((size_t)pages, (size_t)page, &total))
		return SIZE_MAX;
	return total / 4 * 3;
}

int cb__error_wrap(cb_error *err, const char *path, const cb_error *inner)
{
	return cb_error_set(err, inner->code, "%s: %s", path, inner->message);
}

int cb__file_check(const char *path, long long *size, cb_error *err)
{
	struct stat st;
	if (stat(path, &st) != 0)
		return cb_error_set(err, CB_E_IO, "%s: cannot open: %s", path,
				    strerror(errno));
	if (!S_ISREG(st.st_mode))
		return cb_error_set(err, CB_E_IO, "%s: not a regular file",
				    path);
	int fd = open(path, O_RDONLY | O_CLOEXEC);
	if (fd < 0)
		return cb_error_set(err, CB_E_IO, "%s: cannot open: %s", path,
				    strerror(errno));
	close(fd);
	*size = (long long)st.st_size;
	return CB_OK;
}

int cb__mem_row(void *ctx, int y, int z, const void **samples, cb_error *err)
{
	(void)err;
	const cb__mem_rows *m = ctx;
	*samples =
	    m->data + ((size_t)z * (size_t)m->ny + (size_t)y) * m->row_bytes;
	return CB_OK;
}

/* ---- reading (possibly gzip-compressed) data --------------------------- */

/* Input chunk and discard buffer of cb__read_data. */
#define GZ_CHUNK (1 << 17)

static voidpf z_alloc(voidpf ctx, uInt items, uInt size)
{
	size_t n;
	if (cb__mul(items, size, &n))
		return Z_NULL;
	return cb_alloc(ctx, n, 16);
}

static void z_free(voidpf ctx, voidpf p)
{
	cb_free(ctx, p);
}

static int read_plain(FILE *f, size_t skip, uint8_t *buf, size_t bytes,
		      const char *what, cb_error *err)
{
	if (skip && fseeko(f, (off_t)skip, SEEK_CUR) != 0)
		return cb_error_set(err, CB_E_IO, "%s: cannot seek: %s", what,
				    strerror(errno));
	size_t got = fread(buf, 1, bytes, f);
	if (got != bytes)
		return cb_error_set(err, ferror(f) ? CB_E_IO : CB_E_FORMAT,
				    "%s: data ends early: %zu of %zu bytes",
				    what, got, bytes);
	return CB_OK;
}

int cb__read_data(FILE *f, int gz, size_t skip, uint8_t *buf, size_t bytes,
		  const cb_allocator *a, const char *what, cb_error *err)
{
	if (!gz)
		return read_plain(f, skip, buf, bytes, what, err);

	uint8_t *in = cb_alloc(a, GZ_CHUNK, 64);
	uint8_t *junk = cb_alloc(a, GZ_CHUNK, 64);
	z_stream zs;
	memset(&zs, 0, sizeof zs);
	zs.zalloc = z_alloc;
	zs.zfree = z_free;
	zs.opaque = (voidpf)a;
	int zinit = in && junk ? inflateInit2(&zs, 15 + 16) : Z_MEM_ERROR;
	int rc = CB_OK;
	if (zinit != Z_OK) {
		rc = cb_error_set(err, CB_E_NOMEM,
				  "%s: out of memory for gzip decoding", what);
		goto done;
	}
	/* Output goes to junk (the skipped head and whatever follows the
	 * data in the last member) or to buf. */
	size_t pos = 0; /* uncompressed bytes produced so far */
	const size_t end = skip + bytes;
	for (;;) {
		if (zs.avail_in == 0) {
			size_t n = fread(in, 1, GZ_CHUNK, f);
			if (n == 0) {
				if (ferror(f))
					rc = cb_error_set(
					    err, CB_E_IO, "%s: read error: %s",
					    what, strerror(errno));
				else
					rc = cb_error_set(
					    err, CB_E_FORMAT,
					    "%s: gzip data truncated (%zu "
					    "of %zu bytes, %s)",
					    what, pos < skip ? 0 : pos - skip,
					    bytes,
					    pos >= end ? "no end of stream"
						       : "stream ends early");
				goto done;
			}
			zs.next_in = in;
			zs.avail_in = (uInt)n;
		}
		size_t room;
		if (pos < skip || pos >= end) {
			room = pos < skip && skip - pos < GZ_CHUNK ? skip - pos
								   : GZ_CHUNK;
			zs.next_out = junk;
		} else {
			room = end - pos;
			zs.next_out = buf + (pos - skip);
		}
		if (room > (1u << 30))
			room = 1u << 30;
		zs.avail_out = (uInt)room;
		int ret = inflate(&zs, Z_NO_FLUSH);
		pos += room - zs.avail_out;
		if (ret == Z_STREAM_END) {
			if (pos >= end)
				break; /* the data and a whole stream */
			/* Another member may follow (concatenated gzip). */
			if (zs.avail_in == 0) {
				size_t n = fread(in, 1, GZ_CHUNK, f);
				zs.next_in = in;
				zs.avail_in = (uInt)n;
			}
			if (zs.avail_in == 0) {
				rc = cb_error_set(
				    err, CB_E_FORMAT,
				    "%s: gzip data ends early: "
				    "%zu of %zu bytes",
				    what, pos < skip ? 0 : pos - skip, bytes);
				goto done;
			}
			inflateReset(&zs);
			continue;
		}
		if (ret == Z_MEM_ERROR) {
			rc = cb_error_set(err, CB_E_NOMEM,
					  "%s: out of memory for gzip decoding",
					  what);
			goto done;
		}
		if (ret != Z_OK && ret != Z_BUF_ERROR) {
			rc = cb_error_set(err, CB_E_FORMAT,
					  "%s: corrupt gzip data (%s)", what,
					  zs.msg ? zs.msg : "inflate error");
			goto done;
		}
	}
done:
	if (zinit == Z_OK)
		inflateEnd(&zs);
	cb_free(a, in);
	cb_free(a, junk);
	return rc;
}

/* ---- options ----------------------------------------------------------- */

void cb_load_options_default(cb_load_options *o)
{
	memset(o, 0, sizeof *o);
	o->window_set = 0;
	o->window_lo = 0;
	o->window_hi = 0;
	o->max_bytes = 0;
	o->alloc = NULL;
}
