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

void cb__swap_bytes(uint8_t *p, size_t bytes, size_t elem)
{
	for (size_t i = 0; i + elem <= bytes; i += elem)
		for (size_t a = 0, b = elem - 1; a < b; a++, b--) {
			uint8_t t = p[i + a];
			p[i + a] = p[i + b];
			p[i + b] = t;
		}
}

/*
 * A gzip stream (several members allowed) being inflated from f: what
 * cb__read_data and cb__stream share. `skip` and `bytes` say where the
 * data lies in the uncompressed stream, for the messages only.
 */
struct cb__gz {
	FILE *f;
	const char *what;
	const cb_allocator *a;
	uint8_t *in;
	z_stream zs;
	int zinit;
	size_t pos; /* uncompressed bytes produced so far */
	size_t skip, bytes;
	int member_end; /* the last inflate ended a member */
};

static void gz_free(cb__gz *g)
{
	if (!g)
		return;
	const cb_allocator *a = g->a;
	if (g->zinit)
		inflateEnd(&g->zs);
	cb_free(a, g->in);
	cb_free(a, g);
}

static int gz_new(FILE *f, size_t skip, size_t bytes, const cb_allocator *a,
		  const char *what, cb__gz **out, cb_error *err)
{
	cb__gz *g = cb_alloc(a, sizeof *g, 64);
	if (g) {
		memset(g, 0, sizeof *g);
		g->f = f;
		g->what = what;
		g->a = a;
		g->skip = skip;
		g->bytes = bytes;
		g->zs.zalloc = z_alloc;
		g->zs.zfree = z_free;
		g->zs.opaque = (voidpf)a;
		g->in = cb_alloc(a, GZ_CHUNK, 64);
		g->zinit = g->in && inflateInit2(&g->zs, 15 + 16) == Z_OK;
	}
	if (!g || !g->zinit) {
		gz_free(g);
		return cb_error_set(err, CB_E_NOMEM,
				    "%s: out of memory for gzip decoding",
				    what);
	}
	*out = g;
	return CB_OK;
}

/* Bytes of the data produced so far (for messages). */
static size_t gz_data_done(const cb__gz *g)
{
	return g->pos < g->skip ? 0 : g->pos - g->skip;
}

/* Inflates the next n uncompressed bytes into out (n == 0 with `to_end`:
 * on to the end of the current member, into out as scratch of
 * `scratch` bytes, checking its CRC/length trailer). */
static int gz_inflate(cb__gz *g, uint8_t *out, size_t n, int to_end,
		      size_t scratch, cb_error *err)
{
	z_stream *zs = &g->zs;
	const size_t end = g->skip + g->bytes;
	size_t done = 0;
	if (to_end && g->member_end)
		return CB_OK;
	while (to_end || done < n) {
		if (zs->avail_in == 0) {
			size_t got = fread(g->in, 1, GZ_CHUNK, g->f);
			if (got == 0) {
				if (ferror(g->f))
					return cb_error_set(
					    err, CB_E_IO, "%s: read error: %s",
					    g->what, strerror(errno));
				return cb_error_set(
				    err, CB_E_FORMAT,
				    "%s: gzip data truncated (%zu of %zu "
				    "bytes, %s)",
				    g->what, gz_data_done(g), g->bytes,
				    g->pos >= end ? "no end of stream"
						  : "stream ends early");
			}
			zs->next_in = g->in;
			zs->avail_in = (uInt)got;
		}
		size_t room = to_end ? scratch : n - done;
		if (room > (1u << 30))
			room = 1u << 30;
		zs->next_out = out + (to_end ? 0 : done);
		zs->avail_out = (uInt)room;
		int ret = inflate(zs, Z_NO_FLUSH);
		const size_t made = room - zs->avail_out;
		g->pos += made;
		done += to_end ? 0 : made;
		g->member_end = ret == Z_STREAM_END;
		if (ret == Z_STREAM_END) {
			if (to_end || done == n)
				return CB_OK;
			/* Another member may follow (concatenated gzip). */
			if (zs->avail_in == 0) {
				size_t got = fread(g->in, 1, GZ_CHUNK, g->f);
				zs->next_in = g->in;
				zs->avail_in = (uInt)got;
				if (got == 0 && ferror(g->f))
					return cb_error_set(
					    err, CB_E_IO, "%s: read error: %s",
					    g->what, strerror(errno));
			}
			if (zs->avail_in == 0)
				return cb_error_set(err, CB_E_FORMAT,
						    "%s: gzip data ends early: "
						    "%zu of %zu bytes",
						    g->what, gz_data_done(g),
						    g->bytes);
			inflateReset(zs);
			g->member_end = 0;
			continue;
		}
		if (ret == Z_MEM_ERROR)
			return cb_error_set(err, CB_E_NOMEM,
					    "%s: out of memory for gzip "
					    "decoding",
					    g->what);
		if (ret != Z_OK && ret != Z_BUF_ERROR)
			return cb_error_set(
			    err, CB_E_FORMAT, "%s: corrupt gzip data (%s)",
			    g->what, zs->msg ? zs->msg : "inflate error");
	}
	return CB_OK;
}

/* Inflates and drops n bytes, through scratch (`scratch` bytes). */
static int gz_drop(cb__gz *g, uint8_t *scratch, size_t size, size_t n,
		   cb_error *err)
{
	while (n > 0) {
		size_t k = n < size ? n : size;
		int rc = gz_inflate(g, scratch, k, 0, 0, err);
		if (rc)
			return rc;
		n -= k;
	}
	return CB_OK;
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
	cb__gz *g = NULL;
	uint8_t *junk = cb_alloc(a, GZ_CHUNK, 64);
	int rc =
	    junk ? gz_new(f, skip, bytes, a, what, &g, err)
		 : cb_error_set(err, CB_E_NOMEM,
				"%s: out of memory for gzip decoding", what);
	/* the skipped head, the data, and the rest of its member */
	if (!rc)
		rc = gz_drop(g, junk, GZ_CHUNK, skip, err);
	if (!rc)
		rc = gz_inflate(g, buf, bytes, 0, 0, err);
	if (!rc)
		rc = gz_inflate(g, junk, 0, 1, GZ_CHUNK, err);
	gz_free(g);
	cb_free(a, junk);
	return rc;
}

/* ---- streaming rows ----------------------------------------------------- */

/* The row buffer of a cb__stream: this many bytes of whole rows (at least
 * one row). */
#define STREAM_BYTES (1 << 16)

int cb__stream_open(cb__stream *s, FILE *f, int gz, size_t skip,
		    size_t row_bytes, size_t elem, int swap, int ny,
		    size_t rows, const cb_allocator *a, const char *what,
		    cb_error *err)
{
	memset(s, 0, sizeof *s);
	s->f = f;
	s->skip = skip;
	s->row_bytes = row_bytes;
	s->elem = elem;
	s->swap = swap && elem > 1;
	s->ny = ny;
	s->rows = rows;
	s->a = a;
	s->what = what;
	const off_t here = ftello(f);
	if (here < 0)
		return cb_error_set(err, CB_E_IO, "%s: cannot seek: %s", what,
				    strerror(errno));
	s->start = (long long)here + (gz ? 0 : (long long)skip);
	if (!gz) {
		/* the size now: a slab that stops before the end still
		 * refuses a file cut short */
		struct stat st;
		if (fstat(fileno(f), &st) != 0)
			return cb_error_set(err, CB_E_IO, "%s: cannot stat: %s",
					    what, strerror(errno));
		const long long have = (long long)st.st_size - s->start;
		if (have < 0 || (unsigned long long)have < rows * row_bytes)
			return cb_error_set(
			    err, CB_E_FORMAT,
			    "%s: data ends early: %lld of %zu bytes", what,
			    have < 0 ? 0 : have, rows * row_bytes);
	}
	size_t cap = STREAM_BYTES / row_bytes;
	cap = cap < 1 ? 1 : cap > rows ? rows : cap;
	s->buf_rows = cap;
	int rc = CB_OK;
	if (!(s->buf = cb_alloc(a, cap * row_bytes, 64)))
		rc = cb_error_set(err, CB_E_NOMEM,
				  "%s: out of memory for a row buffer", what);
	else if (gz)
		rc = gz_new(f, skip, rows * row_bytes, a, what, &s->gz, err);
	if (!rc && fseeko(f, (off_t)s->start, SEEK_SET) != 0)
		rc = cb_error_set(err, CB_E_IO, "%s: cannot seek: %s", what,
				  strerror(errno));
	if (!rc && gz)
		rc = gz_drop(s->gz, s->buf, cap * row_bytes, skip, err);
	if (rc)
		cb__stream_close(s);
	return rc;
}

void cb__stream_close(cb__stream *s)
{
	gz_free(s->gz);
	cb_free(s->a, s->buf);
	s->gz = NULL;
	s->buf = NULL;
}

/* Back to the first data byte: a plain file seeks, a gzip stream starts
 * over (inflating the skipped head again). */
static int stream_rewind(cb__stream *s, cb_error *err)
{
	if (fseeko(s->f, (off_t)s->start, SEEK_SET) != 0)
		return cb_error_set(err, CB_E_IO, "%s: cannot seek: %s",
				    s->what, strerror(errno));
	s->next = 0;
	s->count = 0;
	if (!s->gz)
		return CB_OK;
	cb__gz *g = s->gz;
	inflateReset(&g->zs);
	g->zs.avail_in = 0;
	g->pos = 0;
	g->member_end = 0;
	return gz_drop(g, s->buf, s->buf_rows * s->row_bytes, s->skip, err);
}

/* Fills the buffer with up to buf_rows rows from row s->next on. */
static int stream_fill(cb__stream *s, cb_error *err)
{
	size_t k = s->rows - s->next;
	k = k < s->buf_rows ? k : s->buf_rows;
	const size_t bytes = k * s->row_bytes;
	if (s->gz) {
		int rc = gz_inflate(s->gz, s->buf, bytes, 0, 0, err);
		if (rc)
			return rc;
	} else {
		size_t got = fread(s->buf, 1, bytes, s->f);
		if (got != bytes)
			return cb_error_set(
			    err, ferror(s->f) ? CB_E_IO : CB_E_FORMAT,
			    "%s: data ends early at row %zu of %zu; did it "
			    "change while loading?",
			    s->what, s->next + got / s->row_bytes, s->rows);
	}
	if (s->swap)
		cb__swap_bytes(s->buf, bytes, s->elem);
	s->first = s->next;
	s->count = k;
	s->next += k;
	return CB_OK;
}

int cb__stream_row(void *ctx, int y, int z, const void **samples, cb_error *err)
{
	cb__stream *s = ctx;
	const size_t idx = (size_t)z * (size_t)s->ny + (size_t)y;
	int rc;
	if (idx >= s->first + s->count || idx < s->first) {
		s->count = 0; /* on error: nothing held */
		if (idx < s->next && (rc = stream_rewind(s, err)))
			return rc;
		if (!s->gz && idx != s->next) {
			/* a plain file seeks to the row */
			if (fseeko(s->f,
				   (off_t)(s->start +
					   (long long)(idx * s->row_bytes)),
				   SEEK_SET) != 0)
				return cb_error_set(err, CB_E_IO,
						    "%s: cannot seek: %s",
						    s->what, strerror(errno));
			s->next = idx;
		}
		/* a gzip stream inflates the rows between */
		const size_t gap = (idx - s->next) / s->buf_rows * s->buf_rows;
		if (gap &&
		    (rc = gz_drop(s->gz, s->buf, s->buf_rows * s->row_bytes,
				  gap * s->row_bytes, err)))
			return rc;
		s->next += gap;
		if ((rc = stream_fill(s, err)))
			return rc;
	}
	*samples = s->buf + (idx - s->first) * s->row_bytes;
	return CB_OK;
}

int cb__stream_finish(cb__stream *s, cb_error *err)
{
	if (!s->gz)
		return CB_OK; /* the size was checked at open */
	const size_t size = s->buf_rows * s->row_bytes;
	int rc = gz_drop(s->gz, s->buf, size,
			 (s->rows - s->next) * s->row_bytes, err);
	s->next = s->rows;
	s->count = 0;
	return rc ? rc : gz_inflate(s->gz, s->buf, 0, 1, size, err);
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
