/* test_encode.c - PNG and JPEG encoding: round trips, bad arguments,
 * allocation failure at every allocation. */
#include <stdarg.h>
#include <stddef.h>
#include <setjmp.h>
#include <stdint.h>
#include <cmocka.h>

#include "cuboid.h"
#include "failing_alloc.h"

#include <png.h>
#include <turbojpeg.h>

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <unistd.h>

/* A rendered-looking frame: a shaded sphere on black, plus a little
 * per-pixel pattern so rows differ. */
static uint8_t *make_image(int w, int h)
{
	uint8_t *rgb = malloc((size_t)w * h * 3);
	assert_non_null(rgb);
	double cx = w / 2.0, cy = h / 2.0, r = (w < h ? w : h) * 0.4;
	for (int y = 0; y < h; y++) {
		for (int x = 0; x < w; x++) {
			uint8_t *p = rgb + ((size_t)y * w + x) * 3;
			double dx = (x - cx) / r, dy = (y - cy) / r;
			double d2 = dx * dx + dy * dy;
			if (d2 >= 1) {
				p[0] = p[1] = p[2] = 0;
				continue;
			}
			double s = sqrt(1 - d2) * 0.8 + 0.2 * (1 - dx);
			p[0] = (uint8_t)(fmin(s, 1) * 255);
			p[1] = (uint8_t)(fmin(s, 1) * 200);
			p[2] = (uint8_t)((x * 7 + y * 3) & 0xff);
		}
	}
	return rgb;
}

/* ---- PNG decoding from memory ---------------------------------------- */

typedef struct mem_reader {
	const uint8_t *data;
	size_t size, pos;
} mem_reader;

static void mem_read(png_structp png, png_bytep out, size_t len)
{
	mem_reader *r = png_get_io_ptr(png);
	if (len > r->size - r->pos)
		png_error(png, "read past the end");
	memcpy(out, r->data + r->pos, len);
	r->pos += len;
}

/* Decodes an RGB8 PNG; returns the pixels (malloc) or NULL. The locals
 * that change after setjmp are volatile. */
static uint8_t *png_decode(const uint8_t *data, size_t size, int *w, int *h)
{
	mem_reader r = {data, size, 0};
	png_structp png =
	    png_create_read_struct(PNG_LIBPNG_VER_STRING, NULL, NULL, NULL);
	assert_non_null(png);
	png_infop info = png_create_info_struct(png);
	assert_non_null(info);
	uint8_t *volatile pixels = NULL;
	if (setjmp(png_jmpbuf(png))) {
		png_destroy_read_struct(&png, &info, NULL);
		free(pixels);
		return NULL;
	}
	png_set_read_fn(png, &r, mem_read);
	png_read_info(png, info);
	png_uint_32 pw = png_get_image_width(png, info);
	png_uint_32 ph = png_get_image_height(png, info);
	if (png_get_color_type(png, info) != PNG_COLOR_TYPE_RGB ||
	    png_get_bit_depth(png, info) != 8 ||
	    png_get_interlace_type(png, info) != PNG_INTERLACE_NONE)
		png_error(png, "not RGB8");
	pixels = malloc((size_t)pw * ph * 3);
	assert_non_null(pixels);
	for (png_uint_32 y = 0; y < ph; y++)
		png_read_row(png, pixels + (size_t)y * pw * 3, NULL);
	png_read_end(png, NULL);
	png_destroy_read_struct(&png, &info, NULL);
	*w = (int)pw;
	*h = (int)ph;
	return pixels;
}

static void test_png_round_trip(void **state)
{
	(void)state;
	static const int sizes[][2] = {{1, 1},	 {2, 1},     {1, 7},
				       {3, 5},	 {17, 13},   {511, 3},
				       {64, 64}, {333, 257}, {512, 512}};
	for (size_t i = 0; i < sizeof sizes / sizeof sizes[0]; i++) {
		int w = sizes[i][0], h = sizes[i][1];
		uint8_t *rgb = make_image(w, h);
		uint8_t *out = NULL;
		size_t size = 0;
		cb_error err = {0};
		failing_allocator fa;
		failing_allocator_init(&fa, -1);
		assert_int_equal(
		    cb_png_encode(rgb, w, h, &fa.base, &out, &size, &err), 0);
		assert_non_null(out);
		assert_true(size > 8);
		assert_memory_equal(out, "\x89PNG\r\n\x1a\n", 8);
		int dw = 0, dh = 0;
		uint8_t *back = png_decode(out, size, &dw, &dh);
		if (!back)
			fail_msg("%dx%d: PNG does not decode", w, h);
		assert_int_equal(dw, w);
		assert_int_equal(dh, h);
		assert_memory_equal(back, rgb, (size_t)w * h * 3);
		free(back);
		cb_free(&fa.base, out);
		/* Only the output was live, and libpng freed its own. */
		assert_int_equal(fa.live, 0);
		free(rgb);
	}
}

static void test_png_compresses(void **state)
{
	(void)state;
	/* All black compresses to almost nothing: the settings do compress. */
	uint8_t *black = calloc(512 * 512, 3);
	assert_non_null(black);
	uint8_t *out;
	size_t size;
	assert_int_equal(
	    cb_png_encode(black, 512, 512, NULL, &out, &size, NULL), 0);
	assert_true(size < 10000);
	cb_free(NULL, out);
	free(black);
}

static void test_png_bad_args(void **state)
{
	(void)state;
	uint8_t px[3] = {1, 2, 3};
	uint8_t *out = (uint8_t *)1;
	size_t size = 99;
	cb_error err = {0};
	assert_int_equal(cb_png_encode(px, 0, 1, NULL, &out, &size, &err),
			 CB_E_INVALID);
	assert_null(out);
	assert_int_equal(size, 0);
	assert_non_null(strstr(err.message, "0x1"));
	assert_int_equal(cb_png_encode(px, 1, -1, NULL, &out, &size, &err),
			 CB_E_INVALID);
	assert_int_equal(cb_png_encode(px, -3, -3, NULL, &out, &size, &err),
			 CB_E_INVALID);
	assert_int_equal(cb_png_encode(NULL, 1, 1, NULL, &out, &size, &err),
			 CB_E_INVALID);
	assert_int_equal(cb_png_encode(px, 1, 1, NULL, NULL, &size, &err),
			 CB_E_INVALID);
	assert_int_equal(cb_png_encode(px, 1, 1, NULL, &out, NULL, &err),
			 CB_E_INVALID);
	/* Over CB_MAX_PIXELS: rejected before touching rgb. */
	assert_int_equal(
	    cb_png_encode(px, 16384, 16385, NULL, &out, &size, &err),
	    CB_E_TOO_LARGE);
	assert_non_null(strstr(err.message, "16384x16385"));
	assert_int_equal(
	    cb_png_encode(px, 2147483647, 2147483647, NULL, &out, &size, &err),
	    CB_E_TOO_LARGE);
	assert_null(out);
	/* NULL err is allowed. */
	assert_int_equal(cb_png_encode(px, 0, 0, NULL, &out, &size, NULL),
			 CB_E_INVALID);
}

/* Walks fail_at over every allocation an encode makes: each must fail
 * with CB_E_NOMEM, set no output, and leave nothing allocated. */
typedef int (*encode_fn)(const uint8_t *rgb, int w, int h,
			 const cb_allocator *a, uint8_t **out, size_t *size,
			 cb_error *err);

static int png_enc(const uint8_t *rgb, int w, int h, const cb_allocator *a,
		   uint8_t **out, size_t *size, cb_error *err)
{
	return cb_png_encode(rgb, w, h, a, out, size, err);
}

static int jpeg_enc(const uint8_t *rgb, int w, int h, const cb_allocator *a,
		    uint8_t **out, size_t *size, cb_error *err)
{
	return cb_jpeg_encode(rgb, w, h, 80, a, out, size, err);
}

static long walk_failures(encode_fn enc, int w, int h)
{
	uint8_t *rgb = make_image(w, h);
	failing_allocator fa;
	failing_allocator_init(&fa, -1);
	uint8_t *out = NULL;
	size_t size = 0;
	assert_int_equal(enc(rgb, w, h, &fa.base, &out, &size, NULL), 0);
	long total = fa.count;
	assert_true(total >= 1);
	cb_free(&fa.base, out);
	assert_int_equal(fa.live, 0);

	for (long k = 0; k < total; k++) {
		failing_allocator_init(&fa, k);
		cb_error err = {0};
		out = (uint8_t *)1;
		int rc = enc(rgb, w, h, &fa.base, &out, &size, &err);
		if (rc != CB_E_NOMEM || fa.live != 0 || out != NULL)
			fail_msg("%dx%d, fail at %ld of %ld: rc %d, live %ld,"
				 " '%s'",
				 w, h, k, total, rc, fa.live, err.message);
		assert_int_equal(err.code, CB_E_NOMEM);
		assert_true(err.message[0] != '\0');
	}
	free(rgb);
	return total;
}

static void test_png_alloc_failure(void **state)
{
	(void)state;
	/* libpng and zlib allocate through the allocator too: many. */
	assert_true(walk_failures(png_enc, 1, 1) > 1);
	walk_failures(png_enc, 37, 11);
	/* Big enough that the output buffer has to grow. */
	walk_failures(png_enc, 700, 300);
}

static void test_png_write_file(void **state)
{
	(void)state;
	char path[] = "/tmp/cuboid-test-png-XXXXXX";
	int fd = mkstemp(path);
	assert_true(fd >= 0);
	close(fd);
	uint8_t *rgb = make_image(40, 30);
	cb_error err = {0};
	assert_int_equal(cb_png_write_file(path, rgb, 40, 30, &err), 0);

	FILE *f = fopen(path, "rb");
	assert_non_null(f);
	uint8_t buf[65536];
	size_t n = fread(buf, 1, sizeof buf, f);
	fclose(f);
	unlink(path);
	int w, h;
	uint8_t *back = png_decode(buf, n, &w, &h);
	assert_non_null(back);
	assert_int_equal(w, 40);
	assert_int_equal(h, 30);
	assert_memory_equal(back, rgb, 40 * 30 * 3);
	free(back);

	/* Errors name the path. */
	const char *bad = "/nonexistent-dir/x.png";
	assert_int_equal(cb_png_write_file(bad, rgb, 40, 30, &err), CB_E_IO);
	assert_non_null(strstr(err.message, bad));
	assert_int_equal(cb_png_write_file(bad, rgb, 0, 30, &err),
			 CB_E_INVALID);
	assert_non_null(strstr(err.message, bad));
	assert_int_equal(cb_png_write_file(NULL, rgb, 40, 30, &err),
			 CB_E_INVALID);
	free(rgb);
}

/* ---- JPEG -------------------------------------------------------------- */

static void test_jpeg_round_trip(void **state)
{
	(void)state;
	static const int sizes[][2] = {{1, 1},	 {3, 5},     {17, 13},
				       {16, 16}, {333, 257}, {512, 512}};
	for (size_t i = 0; i < sizeof sizes / sizeof sizes[0]; i++) {
		int w = sizes[i][0], h = sizes[i][1];
		/* A smooth image (no per-pixel pattern, a slope of at most
		 * 4 per pixel, so 4:2:0 chroma loses little): JPEG keeps it
		 * close. */
		uint8_t *rgb = malloc((size_t)w * h * 3);
		assert_non_null(rgb);
		for (int y = 0; y < h; y++)
			for (int x = 0; x < w; x++) {
				uint8_t *p = rgb + ((size_t)y * w + x) * 3;
				p[0] = (uint8_t)(x * 255 / (w > 64 ? w : 64));
				p[1] = (uint8_t)(y * 255 / (h > 64 ? h : 64));
				p[2] = (uint8_t)(128 + (x + y) % 32);
			}
		failing_allocator fa;
		failing_allocator_init(&fa, -1);
		uint8_t *out = NULL;
		size_t size = 0;
		cb_error err = {0};
		assert_int_equal(
		    cb_jpeg_encode(rgb, w, h, 95, &fa.base, &out, &size, &err),
		    0);
		assert_true(size > 2);
		assert_true(out[0] == 0xff && out[1] == 0xd8);

		tjhandle tj = tjInitDecompress();
		assert_non_null(tj);
		int jw, jh, sub, cs;
		assert_int_equal(
		    tjDecompressHeader3(tj, out, size, &jw, &jh, &sub, &cs), 0);
		assert_int_equal(jw, w);
		assert_int_equal(jh, h);
		assert_int_equal(sub, TJSAMP_420);
		uint8_t *back = malloc((size_t)w * h * 3);
		assert_non_null(back);
		assert_int_equal(tjDecompress2(tj, out, size, back, w, w * 3, h,
					       TJPF_RGB, 0),
				 0);
		tjDestroy(tj);
		long sum = 0;
		int worst = 0;
		for (size_t k = 0; k < (size_t)w * h * 3; k++) {
			int d = abs((int)back[k] - (int)rgb[k]);
			sum += d;
			if (d > worst)
				worst = d;
		}
		double mean = (double)sum / ((double)w * h * 3);
		if (mean > 3.0 || worst > 40)
			fail_msg("%dx%d: mean error %.2f, worst %d", w, h, mean,
				 worst);
		free(back);
		cb_free(&fa.base, out);
		assert_int_equal(fa.live, 0);
		free(rgb);
	}
}

static void test_jpeg_quality_matters(void **state)
{
	(void)state;
	uint8_t *rgb = make_image(256, 256);
	uint8_t *lo, *hi;
	size_t nlo, nhi;
	assert_int_equal(
	    cb_jpeg_encode(rgb, 256, 256, 10, NULL, &lo, &nlo, NULL), 0);
	assert_int_equal(
	    cb_jpeg_encode(rgb, 256, 256, 100, NULL, &hi, &nhi, NULL), 0);
	assert_true(nlo < nhi);
	cb_free(NULL, lo);
	cb_free(NULL, hi);
	free(rgb);
}

static void test_jpeg_bad_args(void **state)
{
	(void)state;
	uint8_t px[3] = {1, 2, 3};
	uint8_t *out = (uint8_t *)1;
	size_t size = 5;
	cb_error err = {0};
	const int bad_q[] = {0, -1, 101, 1000};
	for (size_t i = 0; i < sizeof bad_q / sizeof bad_q[0]; i++) {
		assert_int_equal(
		    cb_jpeg_encode(px, 1, 1, bad_q[i], NULL, &out, &size, &err),
		    CB_E_INVALID);
		assert_non_null(strstr(err.message, "quality"));
		assert_null(out);
	}
	assert_int_equal(cb_jpeg_encode(px, 0, 1, 80, NULL, &out, &size, &err),
			 CB_E_INVALID);
	assert_int_equal(cb_jpeg_encode(px, 1, -2, 80, NULL, &out, &size, &err),
			 CB_E_INVALID);
	assert_int_equal(
	    cb_jpeg_encode(NULL, 1, 1, 80, NULL, &out, &size, &err),
	    CB_E_INVALID);
	assert_int_equal(cb_jpeg_encode(px, 1, 1, 80, NULL, NULL, &size, &err),
			 CB_E_INVALID);
	assert_int_equal(
	    cb_jpeg_encode(px, 65536, 1, 80, NULL, &out, &size, &err),
	    CB_E_TOO_LARGE);
	assert_int_equal(
	    cb_jpeg_encode(px, 16384, 16385, 80, NULL, &out, &size, &err),
	    CB_E_TOO_LARGE);
	/* Quality limits themselves are fine. */
	uint8_t *ok;
	assert_int_equal(cb_jpeg_encode(px, 1, 1, 1, NULL, &ok, &size, NULL),
			 0);
	cb_free(NULL, ok);
	assert_int_equal(cb_jpeg_encode(px, 1, 1, 100, NULL, &ok, &size, NULL),
			 0);
	cb_free(NULL, ok);
}

static void test_jpeg_alloc_failure(void **state)
{
	(void)state;
	walk_failures(jpeg_enc, 1, 1);
	walk_failures(jpeg_enc, 300, 200);
}

int main(void)
{
	const struct CMUnitTest tests[] = {
	    cmocka_unit_test(test_png_round_trip),
	    cmocka_unit_test(test_png_compresses),
	    cmocka_unit_test(test_png_bad_args),
	    cmocka_unit_test(test_png_alloc_failure),
	    cmocka_unit_test(test_png_write_file),
	    cmocka_unit_test(test_jpeg_round_trip),
	    cmocka_unit_test(test_jpeg_quality_matters),
	    cmocka_unit_test(test_jpeg_bad_args),
	    cmocka_unit_test(test_jpeg_alloc_failure),
	};
	return cmocka_run_group_tests(tests, NULL, NULL);
}
