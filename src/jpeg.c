/*
 * jpeg.c - RGB8 to JPEG with libturbojpeg.
 *
 * Speed first, as for PNG: 4:2:0 chroma subsampling and the fast integer
 * DCT. TurboJPEG allocates its own output (with malloc); it is copied into
 * a buffer from the caller's allocator so that every encoder's output is
 * freed the same way, with cb_free(alloc, out). The copy is cheap next to
 * the compression (a frame is tens of KiB).
 */
#include "cuboid.h"

#include <turbojpeg.h>

#include <string.h>

/* The JPEG header stores dimensions in 16 bits. */
#define JPEG_MAX_DIM 65535

int cb_jpeg_encode(const uint8_t *rgb, int width, int height, int quality,
		   const cb_allocator *alloc, uint8_t **out, size_t *out_size,
		   cb_error *err)
{
	if (!out || !out_size)
		return cb_error_set(err, CB_E_INVALID,
				    "jpeg: NULL output argument");
	*out = NULL;
	*out_size = 0;
	if (!rgb)
		return cb_error_set(err, CB_E_INVALID, "jpeg: NULL image");
	if (width <= 0 || height <= 0)
		return cb_error_set(err, CB_E_INVALID,
				    "jpeg: image size %dx%d must be positive",
				    width, height);
	if (width > JPEG_MAX_DIM || height > JPEG_MAX_DIM)
		return cb_error_set(err, CB_E_TOO_LARGE,
				    "jpeg: image size %dx%d exceeds %d along a"
				    " side",
				    width, height, JPEG_MAX_DIM);
	if ((long long)width * height > CB_MAX_PIXELS)
		return cb_error_set(err, CB_E_TOO_LARGE,
				    "jpeg: image size %dx%d exceeds %ld pixels",
				    width, height, (long)CB_MAX_PIXELS);
	if (quality < 1 || quality > 100)
		return cb_error_set(err, CB_E_INVALID,
				    "jpeg: quality %d not in 1..100", quality);

	tjhandle tj = tjInitCompress();
	if (!tj)
		return cb_error_set(err, CB_E_NOMEM,
				    "jpeg: cannot create the encoder: %s",
				    tjGetErrorStr2(NULL));
	unsigned char *jpg = NULL;
	unsigned long jpg_size = 0;
	/* width * 3 <= 196605: the pitch fits an int. */
	if (tjCompress2(tj, rgb, width, width * 3, height, TJPF_RGB, &jpg,
			&jpg_size, TJSAMP_420, quality, TJFLAG_FASTDCT) != 0) {
		int rc = cb_error_set(err, CB_E_INVALID,
				      "jpeg: encoding %dx%d failed: %s", width,
				      height, tjGetErrorStr2(tj));
		tjFree(jpg); /* tjCompress2 may have allocated it */
		tjDestroy(tj);
		return rc;
	}
	tjDestroy(tj);

	uint8_t *copy = cb_alloc(alloc, jpg_size, 16);
	if (!copy) {
		tjFree(jpg);
		return cb_error_set(err, CB_E_NOMEM,
				    "jpeg: out of memory for %lu bytes of"
				    " output",
				    jpg_size);
	}
	memcpy(copy, jpg, jpg_size);
	tjFree(jpg);
	*out = copy;
	*out_size = jpg_size;
	return 0;
}
