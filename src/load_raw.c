/*
 * load_raw.c - Open SciVis raw files: name_XxYxZ_type.raw, x fastest,
 * little-endian, no header, plus an optional sidecar name.json in the same
 * directory giving {"spacing": [sx, sy, sz]}.
 *
 * With no header to cross-check, the file size is the only evidence that
 * the name tells the truth, so it must equal the product exactly. The
 * data is streamed row by row (one row buffer), never held whole: a
 * 16-bit volume needs only its 8-bit result in memory.
 */
#include "load_internal.h"

#include <cjson/cJSON.h>
#include <errno.h>
#include <math.h>
#include <stdio.h>
#include <string.h>
#include <sys/stat.h>

/* Sidecars are a few lines; anything bigger is not one. */
#define SIDECAR_MAX (1 << 20)

typedef struct raw_reader {
	FILE *f;
	const char *path;
	uint8_t *buf;
	size_t row_bytes, elem;
	int ny;
	size_t next; /* index of the row the file position is at */
} raw_reader;

static void swap_to_native(uint8_t *p, size_t bytes, size_t elem)
{
#if defined(__BYTE_ORDER__) && __BYTE_ORDER__ == __ORDER_BIG_ENDIAN__
	for (size_t i = 0; i + elem <= bytes; i += elem)
		for (size_t a = 0, b = elem - 1; a < b; a++, b--) {
			uint8_t t = p[i + a];
			p[i + a] = p[i + b];
			p[i + b] = t;
		}
#else
	(void)p; /* the file order is the native order */
	(void)bytes;
	(void)elem;
#endif
}

static int raw_row(void *ctx, int y, int z, const void **samples, cb_error *err)
{
	raw_reader *r = ctx;
	size_t idx = (size_t)z * (size_t)r->ny + (size_t)y;
	if (idx != r->next) {
		/* A new pass: the size check bounds the offset. */
		if (fseeko(r->f, (off_t)(idx * r->row_bytes), SEEK_SET) != 0)
			return cb_error_set(err, CB_E_IO, "%s: cannot seek: %s",
					    r->path, strerror(errno));
	}
	size_t got = fread(r->buf, 1, r->row_bytes, r->f);
	if (got != r->row_bytes) {
		r->next = (size_t)-1; /* position unknown: seek next time */
		if (ferror(r->f))
			return cb_error_set(err, CB_E_IO, "%s: read error: %s",
					    r->path, strerror(errno));
		return cb_error_set(
		    err, CB_E_FORMAT,
		    "%s: file ended early (row %d of slice %d); "
		    "did it change while loading?",
		    r->path, y, z);
	}
	r->next = idx + 1;
	swap_to_native(r->buf, r->row_bytes, r->elem);
	*samples = r->buf;
	return CB_OK;
}

/* Reads spacing from the sidecar of path (base-name prefix of name_len
 * bytes + ".json"), if there is one; otherwise leaves spacing alone. */
static int read_sidecar(const char *path, size_t name_len,
			const cb_allocator *a, double spacing[3], cb_error *err)
{
	const char *slash = strrchr(path, '/');
	size_t dir_len = slash ? (size_t)(slash + 1 - path) : 0;
	size_t plen = dir_len + name_len + sizeof ".json";
	char *side = cb_alloc(a, plen, 8);
	if (!side)
		return cb_error_set(err, CB_E_NOMEM,
				    "%s: out of memory for the sidecar name",
				    path);
	snprintf(side, plen, "%.*s%.*s.json", (int)dir_len, path, (int)name_len,
		 path + dir_len);

	int rc = CB_OK;
	char *text = NULL;
	cJSON *root = NULL;
	FILE *f = NULL;
	struct stat st;
	if (stat(side, &st) != 0) {
		if (errno != ENOENT)
			rc = cb_error_set(err, CB_E_IO,
					  "%s: sidecar %s: cannot open: %s",
					  path, side, strerror(errno));
		goto done; /* no sidecar: spacing stays 1,1,1 */
	}
	if (!S_ISREG(st.st_mode) || st.st_size > SIDECAR_MAX) {
		rc = cb_error_set(err, CB_E_FORMAT,
				  "%s: sidecar %s is not a small JSON file",
				  path, side);
		goto done;
	}
	if (!(f = fopen(side, "rb"))) {
		rc = cb_error_set(err, CB_E_IO,
				  "%s: sidecar %s: cannot open: %s", path, side,
				  strerror(errno));
		goto done;
	}
	size_t size = (size_t)st.st_size;
	if (!(text = cb_alloc(a, size + 1, 8))) {
		rc = cb_error_set(err, CB_E_NOMEM,
				  "%s: out of memory for sidecar %s", path,
				  side);
		goto done;
	}
	size_t got = fread(text, 1, size, f);
	text[got] = '\0';
	if (got != size) {
		rc = cb_error_set(err, CB_E_IO, "%s: sidecar %s: read error",
				  path, side);
		goto done;
	}
	/* The _Opts form reports the error position without cJSON's global
	 * error pointer, which other threads may be using. */
	const char *end = NULL;
	root = cJSON_ParseWithLengthOpts(text, got, &end, 0);
	if (!root) {
		rc = cb_error_set(err, CB_E_FORMAT,
				  "%s: sidecar %s is not valid JSON (at byte "
				  "%ld)",
				  path, side, end ? (long)(end - text) : 0L);
		goto done;
	}
	if (!cJSON_IsObject(root)) {
		rc = cb_error_set(err, CB_E_FORMAT,
				  "%s: sidecar %s must be a JSON object", path,
				  side);
		goto done;
	}
	const cJSON *sp = cJSON_GetObjectItemCaseSensitive(root, "spacing");
	if (!sp)
		goto done; /* other keys are someone else's business */
	double s[3];
	int ok = cJSON_IsArray(sp) && cJSON_GetArraySize(sp) == 3;
	for (int i = 0; ok && i < 3; i++) {
		const cJSON *e = cJSON_GetArrayItem(sp, i);
		ok = cJSON_IsNumber(e) && isfinite(e->valuedouble) &&
		     e->valuedouble > 0 && e->valuedouble < 1e30;
		if (ok)
			s[i] = e->valuedouble;
	}
	if (!ok) {
		rc = cb_error_set(err, CB_E_FORMAT,
				  "%s: sidecar %s: \"spacing\" must be "
				  "[sx, sy, sz] of positive numbers",
				  path, side);
		goto done;
	}
	memcpy(spacing, s, sizeof s);
done:
	cJSON_Delete(root);
	if (f)
		fclose(f);
	cb_free(a, text);
	cb_free(a, side);
	return rc;
}

int cb__load_raw(const char *path, const cb_load_options *opt, int *probe,
		 cb_volume **out, cb_error *err)
{
	*out = NULL;
	cb_raw_name rn;
	size_t name_len;
	int rc = cb__raw_name_split(path, &rn, &name_len, err);
	if (rc)
		return rc;
	const cb__stype type = cb__stype_of(rn.type);
	const size_t elem = cb__stype_size(type);

	long long size;
	if ((rc = cb__file_check(path, &size, err)))
		return rc;
	if (probe) { /* the name is the header */
		memcpy(probe, rn.dims, sizeof rn.dims);
		return CB_OK;
	}
	size_t expect, row_bytes;
	/* Dimensions are <= CB_MAX_DIM, so only a 32-bit size_t can
	 * overflow here; check anyway. */
	if (cb__mul((size_t)rn.dims[0], elem, &row_bytes) ||
	    cb__mul(row_bytes, (size_t)rn.dims[1], &expect) ||
	    cb__mul(expect, (size_t)rn.dims[2], &expect))
		return cb_error_set(err, CB_E_TOO_LARGE,
				    "%s: %dx%dx%d %s overflows memory sizes",
				    path, rn.dims[0], rn.dims[1], rn.dims[2],
				    cb_type_name(rn.type));
	if ((unsigned long long)size != (unsigned long long)expect)
		return cb_error_set(
		    err, CB_E_FORMAT,
		    "%s: file is %lld bytes, expected %zu for %dx%dx%d %s "
		    "(%s)",
		    path, size, expect, rn.dims[0], rn.dims[1], rn.dims[2],
		    cb_type_name(rn.type),
		    (unsigned long long)size < expect ? "truncated"
						      : "too long");

	double spacing[3] = {1, 1, 1};
	if ((rc = read_sidecar(path, name_len, opt->alloc, spacing, err)))
		return rc;

	raw_reader r = {.path = path,
			.row_bytes = row_bytes,
			.elem = elem,
			.ny = rn.dims[1],
			.next = 0};
	if (!(r.f = fopen(path, "rb")))
		return cb_error_set(err, CB_E_IO, "%s: cannot open: %s", path,
				    strerror(errno));
	/* Rows are often a few hundred bytes: stdio's default 4 KiB buffer
	 * makes a 1 GiB file a quarter of a million read() calls; with 4 MiB
	 * (glibc ignores the size unless it is given the buffer), 256. */
	const size_t stdio_bytes = (size_t)4 << 20;
	char *stdio_buf = cb_alloc(opt->alloc, stdio_bytes, 64);
	if (stdio_buf)
		setvbuf(r.f, stdio_buf, _IOFBF, stdio_bytes);
	if (!(r.buf = cb_alloc(opt->alloc, row_bytes, 64))) {
		fclose(r.f);
		cb_free(opt->alloc, stdio_buf);
		return cb_error_set(err, CB_E_NOMEM,
				    "%s: out of memory for a row buffer", path);
	}
	cb__source src = {.path = path,
			  .name = rn.name,
			  .type = type,
			  .slope = 1,
			  .inter = 0,
			  .row = raw_row,
			  .random_access = 1,
			  .ctx = &r};
	memcpy(src.dims, rn.dims, sizeof src.dims);
	memcpy(src.spacing, spacing, sizeof src.spacing);
	rc = cb__load_source(&src, opt, out, err);
	cb_free(opt->alloc, r.buf);
	fclose(r.f);
	cb_free(opt->alloc, stdio_buf); /* after fclose, which last used it */
	return rc;
}
