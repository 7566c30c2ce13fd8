/*
 * png.c - RGB8 to PNG, in memory.
 *
 * One function does the work (cb_png_encode, encode to a memory buffer);
 * the file writer is a thin wrapper. Settings favour speed over size: a
 * server frame must encode in a few milliseconds, so zlib runs at level 1
 * with the RLE strategy, and every row uses one fixed filter (UP; see
 * PNG_ROW_FILTER) instead of libpng's adaptive per-row choice, which tries
 * all five filters.
 *
 * Every allocation, libpng's and zlib's included, goes through the caller's
 * cb_allocator, so a failing allocator can make any of them fail and the
 * tests can check that each failure is reported as CB_E_NOMEM and leaks
 * nothing.
 *
 * libpng reports errors by longjmp. The setjmp lives in png_encode_rows(),
 * which keeps no state of its own in locals: everything that must survive
 * a longjmp (the output buffer, the error flags) is in a png_sink owned by
 * the caller's frame and reached through a pointer, so no local modified
 * between setjmp and longjmp is read afterwards (C11 7.13.2.1p3).
 */
#include "cuboid.h"

#include <png.h>
#include <zlib.h>

#include <assert.h>
#include <errno.h>
#include <setjmp.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>
#include <unistd.h>

/*
 * One row filter and zlib strategy for every frame: rows of a rendering
 * repeat the row above (vertical smoothness, black margins), so UP leaves
 * long runs of zeros that RLE codes cheaply and without a hash-chain
 * search. On rendered frames UP beat SUB in both size and time, and Z_RLE
 * beat libpng's default Z_FILTERED (docs/BENCHMARKS.md, section 9, "PNG
 * encoding").
 */
#define PNG_ROW_FILTER PNG_FILTER_UP
#define PNG_ZLIB_STRATEGY Z_RLE

/* Output buffer and error state shared with the libpng callbacks. */
typedef struct png_sink {
	const cb_allocator *alloc;
	uint8_t *data;
	size_t size, cap;
	int nomem;	   /* an allocation failed */
	char message[200]; /* libpng's error message */
} png_sink;

/* libpng memory callbacks: route libpng and zlib through cb_allocator. */
static png_voidp sink_malloc(png_structp png, png_alloc_size_t size)
{
	png_sink *s = png_get_mem_ptr(png);
	/* 16: what malloc would guarantee; libpng stores doubles and zlib
	 * state structures in these blocks. */
	void *p = cb_alloc(s->alloc, size, 16);
	if (!p)
		s->nomem = 1;
	return p;
}

static void sink_free(png_structp png, png_voidp ptr)
{
	png_sink *s = png_get_mem_ptr(png);
	cb_free(s->alloc, ptr);
}

static void sink_error(png_structp png, png_const_charp msg)
{
	png_sink *s = png_get_error_ptr(png);
	snprintf(s->message, sizeof s->message, "%s", msg);
	png_longjmp(png, 1);
}

static void sink_warning(png_structp png, png_const_charp msg)
{
	/* libpng warns about nothing we can act on while writing; the
	 * library prints nothing. */
	(void)png;
	(void)msg;
}

/* Appends len bytes, doubling the buffer as needed. The allocator has no
 * realloc, so growth is allocate, copy, free. */
static void sink_write(png_structp png, png_bytep bytes, size_t len)
{
	png_sink *s = png_get_io_ptr(png);
	assert(s->size <= s->cap);
	if (len > s->cap - s->size) {
		size_t cap = s->cap ? s->cap : 4096;
		while (cap - s->size < len) {
			if (cap > SIZE_MAX / 2) {
				s->nomem = 1;
				png_error(png, "output too large");
			}
			cap *= 2;
		}
		uint8_t *data = cb_alloc(s->alloc, cap, 16);
		if (!data) {
			s->nomem = 1;
			png_error(png, "out of memory for the output");
		}
		if (s->size)
			memcpy(data, s->data, s->size);
		cb_free(s->alloc, s->data);
		s->data = data;
		s->cap = cap;
	}
	memcpy(s->data + s->size, bytes, len);
	s->size += len;
}

static void sink_flush(png_structp png)
{
	(void)png;
}

/* Writes the whole image; returns 0, or 1 after a libpng error (longjmp).
 * png and info are set before setjmp and never modified here. */
static int png_encode_rows(png_structp png, png_infop info, const uint8_t *rgb,
			   int width, int height)
{
	if (setjmp(png_jmpbuf(png)))
		return 1;

	/* The defaults (1,000,000) would reject wide images that
	 * CB_MAX_PIXELS allows; the caller has validated the size. */
	png_set_user_limits(png, PNG_UINT_31_MAX, PNG_UINT_31_MAX);
	png_set_compression_level(png, 1);
	png_set_compression_strategy(png, PNG_ZLIB_STRATEGY);
	png_set_filter(png, PNG_FILTER_TYPE_BASE, PNG_ROW_FILTER);
	/* Fewer, larger chunks and sink_write calls than the default 8 KiB. */
	png_set_compression_buffer_size(png, 64 * 1024);
	png_set_IHDR(png, info, (png_uint_32)width, (png_uint_32)height, 8,
		     PNG_COLOR_TYPE_RGB, PNG_INTERLACE_NONE,
		     PNG_COMPRESSION_TYPE_BASE, PNG_FILTER_TYPE_BASE);
	png_write_info(png, info);
	size_t stride = (size_t)width * 3;
	for (int y = 0; y < height; y++)
		png_write_row(png, rgb + (size_t)y * stride);
	png_write_end(png, info);
	return 0;
}

static int check_size(const char *who, int width, int height, cb_error *err)
{
	if (width <= 0 || height <= 0)
		return cb_error_set(err, CB_E_INVALID,
				    "%s: image size %dx%d must be positive",
				    who, width, height);
	if ((long long)width * height > CB_MAX_PIXELS)
		return cb_error_set(err, CB_E_TOO_LARGE,
				    "%s: image size %dx%d exceeds %ld pixels",
				    who, width, height, (long)CB_MAX_PIXELS);
	if ((size_t)width > SIZE_MAX / 3 / (size_t)height)
		return cb_error_set(err, CB_E_TOO_LARGE,
				    "%s: image size %dx%d overflows", who,
				    width, height);
	return 0;
}

int cb_png_encode(const uint8_t *rgb, int width, int height,
		  const cb_allocator *alloc, uint8_t **out, size_t *out_size,
		  cb_error *err)
{
	if (!out || !out_size)
		return cb_error_set(err, CB_E_INVALID,
				    "png: NULL output argument");
	*out = NULL;
	*out_size = 0;
	if (!rgb)
		return cb_error_set(err, CB_E_INVALID, "png: NULL image");
	int rc = check_size("png", width, height, err);
	if (rc)
		return rc;

	png_sink sink = {.alloc = alloc};
	/* Start near a typical compressed size (a rendered frame compresses
	 * to roughly a tenth) so a frame needs few buffer doublings. */
	sink.cap = (size_t)width * (size_t)height * 3 / 8 + 1024;
	if (sink.cap > (size_t)4 << 20)
		sink.cap = (size_t)4 << 20; /* huge images: grow instead */
	sink.data = cb_alloc(alloc, sink.cap, 16);
	if (!sink.data)
		return cb_error_set(err, CB_E_NOMEM,
				    "png: out of memory for %dx%d output",
				    width, height);

	png_structp png = png_create_write_struct_2(
	    PNG_LIBPNG_VER_STRING, &sink, sink_error, sink_warning, &sink,
	    sink_malloc, sink_free);
	png_infop info = png ? png_create_info_struct(png) : NULL;
	if (!info) {
		png_destroy_write_struct(png ? &png : NULL, NULL);
		cb_free(alloc, sink.data);
		return cb_error_set(err, CB_E_NOMEM,
				    "png: out of memory creating the encoder");
	}
	/* The io pointer is set here, not after setjmp, so png_encode_rows
	 * needs nothing but png and info. */
	png_set_write_fn(png, &sink, sink_write, sink_flush);

	int failed = png_encode_rows(png, info, rgb, width, height);
	png_destroy_write_struct(&png, &info);
	if (failed) {
		cb_free(alloc, sink.data);
		if (sink.nomem)
			return cb_error_set(err, CB_E_NOMEM,
					    "png: out of memory encoding %dx%d"
					    " (%s)",
					    width, height, sink.message);
		return cb_error_set(err, CB_E_INVALID,
				    "png: libpng error encoding %dx%d: %s",
				    width, height, sink.message);
	}
	*out = sink.data;
	*out_size = sink.size;
	return 0;
}

int cb_png_write_file(const char *path, const uint8_t *rgb, int width,
		      int height, cb_error *err)
{
	if (!path)
		return cb_error_set(err, CB_E_INVALID, "png: NULL path");
	uint8_t *data;
	size_t size;
	int rc = cb_png_encode(rgb, width, height, NULL, &data, &size, err);
	if (rc) {
		if (err) {
			/* Prefix the path so the caller knows which file. */
			char msg[sizeof err->message];
			snprintf(msg, sizeof msg, "%s", err->message);
			cb_error_set(err, rc, "%s: %s", path, msg);
		}
		return rc;
	}
	FILE *f = fopen(path, "wb");
	if (!f) {
		rc = cb_error_set(err, CB_E_IO, "%s: cannot create: %s", path,
				  strerror(errno));
		cb_free(NULL, data);
		return rc;
	}
	size_t wrote = fwrite(data, 1, size, f);
	int werr = wrote == size ? 0 : errno;
	cb_free(NULL, data);
	if (fclose(f) != 0 && !werr)
		werr = errno ? errno : EIO;
	if (wrote != size || werr) {
		/* Do not leave a truncated PNG behind. */
		unlink(path);
		return cb_error_set(err, CB_E_IO, "%s: write failed: %s", path,
				    strerror(werr ? werr : EIO));
	}
	return 0;
}
