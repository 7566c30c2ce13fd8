/*
 * test_load.c - volume loading: raw (+ sidecar), NIfTI-1 (.nii, .nii.gz),
 * NRRD (attached, gzip, detached), windowing, phantoms, allocation
 * failures, and the malformed-file corpus in tests/bad/volumes.
 *
 * Every good file is written here, into a fresh mkdtemp directory, with
 * known values; the expected 8-bit voxels are computed independently
 * (sorted percentiles, round()) and compared voxel by voxel.
 */
#include <stdarg.h>
#include <stddef.h>
#include <setjmp.h>
#include <stdint.h>
#include <cmocka.h>

#include "cuboid.h"
#include "cuboid_slab.h"
#include "failing_alloc.h"
#include "slab_check.h"
#include "tmpdir.h"

#include <dirent.h>
#include <errno.h>
#include <math.h>
#include <nifti1_io.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>
#include <zlib.h>

static char tmpdir[256];

/* ---- helpers ------------------------------------------------------------ */

static const char *tpath(const char *name)
{
	static char buf[4][512];
	static int next;
	char *p = buf[next++ % 4];
	snprintf(p, sizeof buf[0], "%s/%s", tmpdir, name);
	return p;
}

static void write_file(const char *path, const void *data, size_t n)
{
	FILE *f = fopen(path, "wb");
	assert_non_null(f);
	assert_int_equal(fwrite(data, 1, n, f), n);
	assert_int_equal(fclose(f), 0);
}

static void write_text(const char *path, const char *text)
{
	write_file(path, text, strlen(text));
}

static void append_gzip(const char *path, const void *data, size_t n)
{
	gzFile g = gzopen(path, "ab");
	assert_non_null(g);
	assert_int_equal(gzwrite(g, data, (unsigned)n), (int)n);
	assert_int_equal(gzclose(g), Z_OK);
}

/* Stores v (a value of type t) at p in little- or big-endian order. */
static size_t put(uint8_t *p, cb_type t, double v, int big)
{
	uint8_t b[4];
	size_t n;
	uint32_t u;
	switch (t) {
	case CB_TYPE_UINT8:
	case CB_TYPE_INT8:
		p[0] = (uint8_t)(int)v;
		return 1;
	case CB_TYPE_UINT16:
	case CB_TYPE_INT16:
		u = (uint16_t)(int32_t)v;
		n = 2;
		break;
	case CB_TYPE_FLOAT32:
	default: {
		float f = (float)v;
		memcpy(&u, &f, 4);
		n = 4;
		break;
	}
	}
	for (size_t i = 0; i < n; i++)
		b[i] = (uint8_t)(u >> (8 * i));
	for (size_t i = 0; i < n; i++)
		p[i] = big ? b[n - 1 - i] : b[i];
	return n;
}

static size_t type_size(cb_type t)
{
	return t == CB_TYPE_FLOAT32			     ? 4
	       : (t == CB_TYPE_UINT16 || t == CB_TYPE_INT16) ? 2
							     : 1;
}

/* The mapping rule, written independently of src/load_convert.c. */
static uint8_t ref_map(double v, double lo, double hi)
{
	if (isnan(v))
		return 0;
	if (hi == lo)
		return v > lo ? 255 : 0;
	double t = (v - lo) / (hi - lo);
	t = t < 0 ? 0 : t > 1 ? 1 : t;
	return (uint8_t)round(t * 255.0);
}

static int cmp_double(const void *a, const void *b)
{
	double x = *(const double *)a, y = *(const double *)b;
	return x < y ? -1 : x > y;
}

/* 0.5 / 99.5 percentiles of the finite values by sorting (nearest rank,
 * rounded outward). */
static void ref_percentiles(const double *vals, size_t n, double *lo,
			    double *hi)
{
	double *s = malloc(n * sizeof *s);
	assert_non_null(s);
	size_t m = 0;
	for (size_t i = 0; i < n; i++)
		if (isfinite(vals[i]))
			s[m++] = vals[i];
	assert_true(m > 0);
	qsort(s, m, sizeof *s, cmp_double);
	*lo = s[(size_t)floor(0.005 * (double)(m - 1))];
	*hi = s[(size_t)ceil(0.995 * (double)(m - 1))];
	free(s);
}

/* Loads spec expecting success. */
static cb_volume *load_ok(const char *spec, const cb_load_options *opt)
{
	cb_volume *v = NULL;
	cb_error err = {0};
	int rc = cb_volume_load(spec, opt, &v, &err);
	if (rc != CB_OK)
		print_error("load %s: %d %s\n", spec, rc, err.message);
	assert_int_equal(rc, CB_OK);
	assert_non_null(v);
	return v;
}

/* Loads spec expecting failure with code, a NULL volume and a message
 * naming the file (its base name at least). */
static void load_fails(const char *spec, const cb_load_options *opt, int code,
		       const char *words)
{
	cb_volume *v = (cb_volume *)&v; /* must be overwritten */
	cb_error err = {0};
	int rc = cb_volume_load(spec, opt, &v, &err);
	if (rc != code)
		print_error("load %s: got %d (%s), want %d\n", spec, rc,
			    err.message, code);
	assert_int_equal(rc, code);
	assert_int_equal(err.code, code);
	assert_null(v);
	const char *slash = strrchr(spec, '/');
	assert_non_null(strstr(err.message, slash ? slash + 1 : spec));
	if (words && !strstr(err.message, words))
		print_error("message '%s' lacks '%s'\n", err.message, words);
	if (words)
		assert_non_null(strstr(err.message, words));
}

/* Checks every voxel of v against want (x fastest). */
static void check_voxels(const cb_volume *v, const uint8_t *want)
{
	size_t i = 0;
	for (int z = 0; z < v->dims[2]; z++)
		for (int y = 0; y < v->dims[1]; y++)
			for (int x = 0; x < v->dims[0]; x++, i++)
				if (cb_volume_voxel(v, x, y, z) != want[i]) {
					print_error("voxel %d,%d,%d: %d want "
						    "%d\n",
						    x, y, z,
						    cb_volume_voxel(v, x, y, z),
						    want[i]);
					fail();
				}
}

/* A scrambled but deterministic order of 0..n-1 (n not a multiple of
 * 7919), so that position and value are unrelated. */
static size_t scramble(size_t i, size_t n)
{
	return (i * 7919u + 13u) % n;
}

/* ---- raw names and display names --------------------------------------- */

static void test_raw_name_parse(void **state)
{
	(void)state;
	cb_raw_name rn;
	cb_error err = {0};
	assert_int_equal(
	    cb_raw_name_parse("/data/skull_256x255x128_uint8.raw", &rn, &err),
	    CB_OK);
	assert_string_equal(rn.name, "skull");
	assert_int_equal(rn.dims[0], 256);
	assert_int_equal(rn.dims[1], 255);
	assert_int_equal(rn.dims[2], 128);
	assert_int_equal(rn.type, CB_TYPE_UINT8);

	/* Underscores in the name, upper case type, X separators. */
	assert_int_equal(
	    cb_raw_name_parse("my_head_ct_2X3x4_FLOAT32.RAW", &rn, &err),
	    CB_OK);
	assert_string_equal(rn.name, "my_head_ct");
	assert_int_equal(rn.dims[2], 4);
	assert_int_equal(rn.type, CB_TYPE_FLOAT32);
	assert_int_equal(cb_raw_name_parse("a_1x1x1_Int16.raw", &rn, NULL),
			 CB_OK);
	assert_int_equal(rn.type, CB_TYPE_INT16);
	assert_int_equal(cb_raw_name_parse("a_1x1x1_int8.raw", &rn, NULL),
			 CB_OK);
	assert_int_equal(rn.type, CB_TYPE_INT8);
	assert_int_equal(cb_raw_name_parse("a_1x1x1_uint16.raw", &rn, NULL),
			 CB_OK);
	assert_int_equal(rn.type, CB_TYPE_UINT16);
	assert_int_equal(cb_raw_name_parse("a_16384x1x1_uint8.raw", &rn, NULL),
			 CB_OK);

	static const struct {
		const char *name;
		int code;
	} bad[] = {
	    {"skull.raw", CB_E_INVALID},
	    {"skull_256x256x256_uint8.bin", CB_E_INVALID},
	    {"_2x2x2_uint8.raw", CB_E_INVALID},
	    {"a_2x2_uint8.raw", CB_E_INVALID},
	    {"a_2x2x2x2_uint8.raw", CB_E_INVALID},
	    {"a_2x-2x2_uint8.raw", CB_E_INVALID},
	    {"a_2x2x_uint8.raw", CB_E_INVALID},
	    {"a_0x2x2_uint8.raw", CB_E_INVALID},
	    {"a_2x2x2_uint32.raw", CB_E_INVALID},
	    {"a_2x2x2_.raw", CB_E_INVALID},
	    {"a_16385x1x1_uint8.raw", CB_E_TOO_LARGE},
	    {"a_1x99999999999999999999999x1_uint8.raw", CB_E_TOO_LARGE},
	};
	for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
		memset(&err, 0, sizeof err);
		int rc = cb_raw_name_parse(bad[i].name, &rn, &err);
		if (rc != bad[i].code)
			print_error("%s: %d\n", bad[i].name, rc);
		assert_int_equal(rc, bad[i].code);
		assert_non_null(strstr(err.message, bad[i].name));
	}

	assert_string_equal(cb_type_name(CB_TYPE_UINT8), "uint8");
	assert_string_equal(cb_type_name(CB_TYPE_INT8), "int8");
	assert_string_equal(cb_type_name(CB_TYPE_UINT16), "uint16");
	assert_string_equal(cb_type_name(CB_TYPE_INT16), "int16");
	assert_string_equal(cb_type_name(CB_TYPE_FLOAT32), "float32");
}

static void test_display_name(void **state)
{
	(void)state;
	static const char *const cases[][2] = {
	    {"ch2.nii.gz", "ch2"},
	    {"skull_256x256x256_uint8.raw", "skull"},
	    {"/a/b/head.nhdr", "head"},
	    {"/a/b/head.nrrd", "head"},
	    {"brain.NII", "brain"},
	    {"dir.v2/my_ct_2x2x2_int16.raw", "my_ct"},
	    {"odd_2x2x2_uint32.raw", "odd"},
	    {"scan.v2.nii.gz", "scan.v2"},
	    {"noext", "noext"},
	    {".hidden", ".hidden"},
	    {"phantom:shells:128", "shells"},
	    /* bytes that would break JSON, a log line or a header */
	    {"a\nb.nii", "a_b"},
	    {"\x1b[31mred.nii", "_[31mred"},
	    {"bad\xff\xfe.nii", "bad__"},
	    {"over\xc0\xae.nii", "over__"},
	    {"c1\xc2\x85.nii", "c1__"},
	    {"sur\xed\xa0\x80.nii", "sur___"},
	    {"del\x7f.nii", "del_"},
	    /* printable UTF-8 is kept */
	    {"Kopf_M\xc3\xbcller.nii.gz", "Kopf_M\xc3\xbcller"},
	    {"\xe8\x84\x91.nii", "\xe8\x84\x91"},
	    {"\xf0\x9f\xa7\xa0.nii", "\xf0\x9f\xa7\xa0"},
	};
	char out[128];
	for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
		cb_volume_display_name(cases[i][0], out, sizeof out);
		assert_string_equal(out, cases[i][1]);
	}
	/* Truncation and a zero-size buffer. */
	cb_volume_display_name("abcdefgh.nii", out, 4);
	assert_string_equal(out, "abc");
	/* a character cut in two by the size is not left half there */
	cb_volume_display_name("ab\xc3\xbc.nii", out, 4);
	assert_string_equal(out, "ab_");
	out[0] = 'x';
	cb_volume_display_name("a.nii", out, 0);
	assert_int_equal(out[0], 'x');
}

/* ---- raw files ---------------------------------------------------------- */

static void test_raw_uint8(void **state)
{
	(void)state;
	const int nx = 5, ny = 3, nz = 2;
	uint8_t data[30];
	for (int i = 0; i < 30; i++)
		data[i] = (uint8_t)(i * 37 % 256);
	const char *path = tpath("tiny_5x3x2_uint8.raw");
	write_file(path, data, sizeof data);
	cb_volume *v = load_ok(path, NULL);
	assert_int_equal(v->dims[0], nx);
	assert_int_equal(v->dims[1], ny);
	assert_int_equal(v->dims[2], nz);
	check_voxels(v, data);
	/* The replicated border is there. */
	assert_int_equal(cb_volume_voxel(v, -1, 1, 1), data[15 + 5]);
	assert_int_equal(cb_volume_voxel(v, nx, 2, 0), data[14]);
	assert_string_equal(v->name, "tiny");
	assert_string_equal(v->source, path);
	assert_int_equal(v->source_type, CB_TYPE_UINT8);
	assert_true(v->window_lo == 0 && v->window_hi == 255);
	for (int a = 0; a < 3; a++)
		assert_true(v->spacing[a] == 1.0);
	cb_volume_free(v);

	/* A uint8 source ignores a window: it is already 8-bit. */
	cb_load_options o;
	cb_load_options_default(&o);
	o.window_set = 1;
	o.window_lo = 10;
	o.window_hi = 20;
	v = load_ok(path, &o);
	check_voxels(v, data);
	cb_volume_free(v);
}

/* Writes a raw file of type t (nx*ny*nz values vals), loads it and checks
 * type, window and every voxel. Returns the volume for more checks. */
static cb_volume *raw_roundtrip(const char *name, cb_type t, int nx, int ny,
				int nz, const double *vals,
				const cb_load_options *opt)
{
	size_t n = (size_t)nx * ny * nz, es = type_size(t);
	uint8_t *bytes = malloc(n * es);
	uint8_t *want = malloc(n);
	assert_true(bytes && want);
	for (size_t i = 0; i < n; i++)
		put(bytes + i * es, t, vals[i], 0);
	write_file(tpath(name), bytes, n * es);
	cb_volume *v = load_ok(tpath(name), opt);
	assert_int_equal(v->source_type, t);
	if (!opt || !opt->window_set)
		assert_true(v->window_lo <= v->window_hi);
	for (size_t i = 0; i < n; i++) {
		/* The file holds float32: compare against what it holds. */
		double s =
		    t == CB_TYPE_FLOAT32 ? (double)(float)vals[i] : vals[i];
		want[i] = ref_map(s, v->window_lo, v->window_hi);
	}
	check_voxels(v, want);
	free(bytes);
	free(want);
	return v;
}

static void test_raw_types_window(void **state)
{
	(void)state;
	enum { NX = 10, NY = 10, NZ = 10, N = NX * NY * NZ };
	static double vals[N];
	static const struct {
		const char *name;
		cb_type type;
		double base, step;
	} cases[] = {
	    {"i8_10x10x10_int8.raw", CB_TYPE_INT8, -128, 0.25},
	    {"u16_10x10x10_uint16.raw", CB_TYPE_UINT16, 1000, 37},
	    {"i16_10x10x10_int16.raw", CB_TYPE_INT16, -20000, 40},
	    {"f32_10x10x10_float32.raw", CB_TYPE_FLOAT32, -5, 0.01},
	};
	for (size_t c = 0; c < sizeof cases / sizeof cases[0]; c++) {
		for (size_t i = 0; i < N; i++) {
			double v = cases[c].base +
				   cases[c].step * (double)scramble(i, N);
			vals[i] =
			    cases[c].type == CB_TYPE_FLOAT32 ? v : floor(v);
		}
		double lo, hi;
		ref_percentiles(vals, N, &lo, &hi);
		cb_volume *v = raw_roundtrip(cases[c].name, cases[c].type, NX,
					     NY, NZ, vals, NULL);
		if (cases[c].type == CB_TYPE_FLOAT32) {
			/* 65536 bins: lower / upper bin edges. */
			double tol = (9.99 / 65536) * 1.01;
			assert_true(v->window_lo <= lo + 1e-6 &&
				    v->window_lo >= lo - tol);
			assert_true(v->window_hi >= hi - 1e-6 &&
				    v->window_hi <= hi + tol);
		} else {
			assert_true(v->window_lo == lo);
			assert_true(v->window_hi == hi);
		}
		/* The window is not the full range: the percentiles cut. */
		assert_true(v->window_lo > cases[c].base);
		cb_volume_free(v);
	}

	/* An explicit window replaces the percentiles. */
	cb_load_options o;
	cb_load_options_default(&o);
	o.window_set = 1;
	o.window_lo = 5000;
	o.window_hi = 20000;
	for (size_t i = 0; i < N; i++)
		vals[i] = 1000 + 37.0 * (double)scramble(i, N);
	cb_volume *v = raw_roundtrip("win_10x10x10_uint16.raw", CB_TYPE_UINT16,
				     NX, NY, NZ, vals, &o);
	assert_true(v->window_lo == 5000 && v->window_hi == 20000);
	int zeros = 0, full = 0;
	for (int z = 0; z < NZ; z++)
		for (int y = 0; y < NY; y++)
			for (int x = 0; x < NX; x++) {
				zeros += cb_volume_voxel(v, x, y, z) == 0;
				full += cb_volume_voxel(v, x, y, z) == 255;
			}
	/* 0 up to 5000 + 15000 * 0.5 / 255 = 5029.4, i.e. 1000 + 37 k for
	 * k <= 108; 255 from 5000 + 15000 * 254.5 / 255 = 19970.6 on, i.e.
	 * k >= 513 (one below the k >= 514 that reach the window's top). */
	assert_int_equal(zeros, 109);
	assert_int_equal(full, N - 513);
	cb_volume_free(v);

	/* An inverted window (lo > hi) inverts. */
	o.window_lo = 20000;
	o.window_hi = 5000;
	v = raw_roundtrip("inv_10x10x10_uint16.raw", CB_TYPE_UINT16, NX, NY, NZ,
			  vals, &o);
	assert_true(v->window_lo == 20000 && v->window_hi == 5000);
	/* Voxel i = 0 holds 1000 + 37 * 13 (scramble(0) = 13): below lo. */
	assert_int_equal(cb_volume_voxel(v, 0, 0, 0), 255);
	cb_volume_free(v);

	/* A window that is not finite is refused. */
	o.window_lo = NAN;
	load_fails(tpath("inv_10x10x10_uint16.raw"), &o, CB_E_INVALID,
		   "window");
}

static void test_raw_float_specials(void **state)
{
	(void)state;
	enum { N = 200 };
	double vals[N];
	for (int i = 0; i < N; i++)
		vals[i] = (double)scramble((size_t)i, N) / 10.0;
	vals[3] = NAN;
	vals[50] = INFINITY;
	vals[51] = -INFINITY;
	vals[52] = NAN;
	cb_volume *v = raw_roundtrip("sp_10x20x1_float32.raw", CB_TYPE_FLOAT32,
				     10, 20, 1, vals, NULL);
	/* Infinities stay out of the window, NaN maps to 0. */
	assert_true(isfinite(v->window_lo) && isfinite(v->window_hi));
	assert_int_equal(cb_volume_voxel(v, 3, 0, 0), 0);
	assert_int_equal(cb_volume_voxel(v, 2, 5, 0), 0);
	assert_int_equal(cb_volume_voxel(v, 0, 5, 0), 255);
	assert_int_equal(cb_volume_voxel(v, 1, 5, 0), 0);
	cb_volume_free(v);

	/* All NaN: no window to find; everything maps to 0. */
	for (int i = 0; i < N; i++)
		vals[i] = NAN;
	v = raw_roundtrip("nan_10x20x1_float32.raw", CB_TYPE_FLOAT32, 10, 20, 1,
			  vals, NULL);
	assert_int_equal(cb_volume_voxel(v, 7, 7, 0), 0);
	cb_volume_free(v);
}

static void test_raw_constant_and_mask(void **state)
{
	(void)state;
	enum { N = 1000 };
	static double vals[N];
	/* A constant volume: lo == hi, no division by zero, a threshold. */
	for (int i = 0; i < N; i++)
		vals[i] = 1000;
	cb_volume *v = raw_roundtrip("const_10x10x10_uint16.raw",
				     CB_TYPE_UINT16, 10, 10, 10, vals, NULL);
	assert_true(v->window_lo == 1000 && v->window_hi == 1000);
	assert_int_equal(cb_volume_voxel(v, 4, 4, 4), 0);
	cb_volume_free(v);

	for (int i = 0; i < N; i++)
		vals[i] = 2.5f;
	v = raw_roundtrip("constf_10x10x10_float32.raw", CB_TYPE_FLOAT32, 10,
			  10, 10, vals, NULL);
	assert_true(v->window_lo == 2.5 && v->window_hi == 2.5);
	cb_volume_free(v);

	/* A sparse mask: both percentiles are 0, so the window widens to
	 * min..max and the rare voxels show at full value. */
	for (int i = 0; i < N; i++)
		vals[i] = (i % 250 == 7) ? 500 : 0;
	v = raw_roundtrip("mask_10x10x10_int16.raw", CB_TYPE_INT16, 10, 10, 10,
			  vals, NULL);
	assert_true(v->window_lo == 0 && v->window_hi == 500);
	assert_int_equal(cb_volume_voxel(v, 7, 0, 0), 255);
	assert_int_equal(cb_volume_voxel(v, 8, 0, 0), 0);
	cb_volume_free(v);
}

static void test_raw_sidecar(void **state)
{
	(void)state;
	uint8_t data[6] = {1, 2, 3, 4, 5, 6};
	write_file(tpath("with_side_3x2x1_uint8.raw"), data, sizeof data);
	write_text(tpath("with_side.json"),
		   "{\"comment\": \"x\", \"spacing\": [0.5, 1.25, 3]}\n");
	cb_volume *v = load_ok(tpath("with_side_3x2x1_uint8.raw"), NULL);
	assert_true(v->spacing[0] == 0.5);
	assert_true(v->spacing[1] == 1.25);
	assert_true(v->spacing[2] == 3.0);
	assert_string_equal(v->name, "with_side");
	cb_volume_free(v);

	/* No sidecar, or one without "spacing": 1, 1, 1. */
	write_file(tpath("no_side_3x2x1_uint8.raw"), data, sizeof data);
	v = load_ok(tpath("no_side_3x2x1_uint8.raw"), NULL);
	assert_true(v->spacing[0] == 1 && v->spacing[2] == 1);
	cb_volume_free(v);
	write_file(tpath("other_side_3x2x1_uint8.raw"), data, sizeof data);
	write_text(tpath("other_side.json"), "{\"title\": \"t\"}");
	v = load_ok(tpath("other_side_3x2x1_uint8.raw"), NULL);
	assert_true(v->spacing[1] == 1);
	cb_volume_free(v);

	/* A bad sidecar fails the load and names both files. */
	write_file(tpath("bad_side_3x2x1_uint8.raw"), data, sizeof data);
	write_text(tpath("bad_side.json"), "{\"spacing\": [1, 2, \"3\"]}");
	load_fails(tpath("bad_side_3x2x1_uint8.raw"), NULL, CB_E_FORMAT,
		   "bad_side.json");
}

static void test_raw_size_and_budget(void **state)
{
	(void)state;
	uint8_t data[130] = {0};
	write_file(tpath("short_4x4x4_uint16.raw"), data, 127);
	load_fails(tpath("short_4x4x4_uint16.raw"), NULL, CB_E_FORMAT,
		   "127 bytes, expected 128");
	write_file(tpath("long_4x4x4_uint16.raw"), data, 129);
	load_fails(tpath("long_4x4x4_uint16.raw"), NULL, CB_E_FORMAT,
		   "129 bytes, expected 128");
	load_fails(tpath("absent_4x4x4_uint8.raw"), NULL, CB_E_IO,
		   "cannot open");

	/* Over the budget: refused before any voxel is read. */
	write_file(tpath("fits_4x4x4_uint16.raw"), data, 128);
	cb_load_options o;
	cb_load_options_default(&o);
	o.max_bytes = 1000;
	load_fails(tpath("fits_4x4x4_uint16.raw"), &o, CB_E_TOO_LARGE, NULL);
	o.max_bytes = 0; /* the default budget is big enough */
	cb_volume *v = load_ok(tpath("fits_4x4x4_uint16.raw"), &o);
	assert_true(cb_volume_resident_bytes(v) > 64);
	cb_volume_free(v);
}

/* ---- allocation failures ---------------------------------------------- */

/* Runs a load with allocation k failing, for every k until it succeeds:
 * each failure must be CB_E_NOMEM with nothing left allocated. Returns
 * the number of allocations of a successful load. */
static long walk_failures(const char *spec, const cb_load_options *base)
{
	cb_load_options o;
	if (base)
		o = *base;
	else
		cb_load_options_default(&o);
	failing_allocator fa;
	failing_allocator_init(&fa, -1);
	o.alloc = &fa.base;
	cb_volume *v = load_ok(spec, &o);
	long total = fa.count;
	assert_true(fa.live > 0); /* the volume came from our allocator */
	cb_volume_free(v);
	assert_int_equal(fa.live, 0);
	for (long k = 0; k < total; k++) {
		failing_allocator_init(&fa, k);
		o.alloc = &fa.base;
		cb_error err = {0};
		v = (cb_volume *)&v;
		int rc = cb_volume_load(spec, &o, &v, &err);
		if (rc != CB_E_NOMEM)
			print_error("%s, allocation %ld failing: %d %s\n", spec,
				    k, rc, err.message);
		assert_int_equal(rc, CB_E_NOMEM);
		assert_null(v);
		assert_int_equal(fa.live, 0);
		const char *slash = strrchr(spec, '/');
		assert_non_null(strstr(err.message, slash ? slash + 1 : spec));
	}
	return total;
}

static void test_alloc_failures(void **state)
{
	(void)state;
	enum { N = 4 * 4 * 4 };
	uint8_t bytes[N * 4];
	for (int i = 0; i < N; i++) {
		put(bytes + 2 * i, CB_TYPE_INT16, i * 100 - 3000, 0);
	}
	write_file(tpath("oom_4x4x4_int16.raw"), bytes, N * 2);
	write_text(tpath("oom.json"), "{\"spacing\": [1, 2, 3]}");
	/* sidecar name + text, row, volume (3), histogram, table */
	assert_true(walk_failures(tpath("oom_4x4x4_int16.raw"), NULL) >= 8);

	for (int i = 0; i < N; i++)
		put(bytes + 4 * i, CB_TYPE_FLOAT32, i * 0.5, 0);
	write_file(tpath("oomf_4x4x4_float32.raw"), bytes, N * 4);
	assert_true(walk_failures(tpath("oomf_4x4x4_float32.raw"), NULL) >= 6);
	write_file(tpath("oom8_4x4x4_uint8.raw"), bytes, N);
	assert_true(walk_failures(tpath("oom8_4x4x4_uint8.raw"), NULL) >= 4);

	cb_load_options o;
	cb_load_options_default(&o);
	o.window_set = 1;
	o.window_lo = 0;
	o.window_hi = 10;
	assert_true(walk_failures(tpath("oomf_4x4x4_float32.raw"), &o) >= 5);

	assert_true(walk_failures("phantom:shells:20", NULL) >= 4);
	assert_true(walk_failures("phantom:ml:20", NULL) >= 5);
}

/* ---- NIfTI-1 ------------------------------------------------------------ */

static void put16(uint8_t *h, size_t off, int v, int big)
{
	put(h + off, CB_TYPE_INT16, v, big);
}

static void putf(uint8_t *h, size_t off, double v, int big)
{
	put(h + off, CB_TYPE_FLOAT32, v, big);
}

/* A 352-byte NIfTI-1 header (+ empty extension flag) in either byte
 * order, built from the field offsets of the standard. */
static void nifti_header(uint8_t h[352], const int dim[8], int datatype,
			 int bitpix, const double pixdim[3], double slope,
			 double inter, int big)
{
	memset(h, 0, 352);
	uint8_t sz[4] = {0x5c, 0x01, 0, 0}; /* 348 */
	for (int i = 0; i < 4; i++)
		h[i] = big ? sz[3 - i] : sz[i];
	for (int i = 0; i < 8; i++)
		put16(h, 40 + 2 * (size_t)i, dim[i], big);
	put16(h, 70, datatype, big);
	put16(h, 72, bitpix, big);
	putf(h, 76, 1, big);
	for (int i = 0; i < 3; i++)
		putf(h, 80 + 4 * (size_t)i, pixdim[i], big);
	putf(h, 108, 352, big); /* vox_offset */
	putf(h, 112, slope, big);
	putf(h, 116, inter, big);
	memcpy(h + 344, "n+1", 4);
}

/* Writes a NIfTI file (gz: gzip-compressed) of type t and values. */
static void write_nifti(const char *path, int gz, int big, const int dim[8],
			cb_type t, const double *vals, const double pix[3],
			double slope, double inter)
{
	static const int dt[] = {[CB_TYPE_UINT8] = DT_UINT8,
				 [CB_TYPE_INT8] = DT_INT8,
				 [CB_TYPE_UINT16] = DT_UINT16,
				 [CB_TYPE_INT16] = DT_INT16,
				 [CB_TYPE_FLOAT32] = DT_FLOAT32};
	size_t n = (size_t)dim[1] * dim[2] * dim[3], es = type_size(t);
	uint8_t *buf = malloc(352 + n * es);
	assert_non_null(buf);
	nifti_header(buf, dim, dt[t], (int)(8 * es), pix, slope, inter, big);
	for (size_t i = 0; i < n; i++)
		put(buf + 352 + i * es, t, vals[i], big);
	if (gz) {
		unlink(path);
		append_gzip(path, buf, 352 + n * es);
	} else {
		write_file(path, buf, 352 + n * es);
	}
	free(buf);
}

static void test_nifti(void **state)
{
	(void)state;
	const int dim[8] = {3, 4, 3, 2, 1, 1, 1, 1};
	enum { N = 24 };
	double vals[N];
	for (int i = 0; i < N; i++)
		vals[i] = (double)scramble((size_t)i, N) * 100 - 1000;
	const double pix[3] = {0.5, 1.5, 2.0};
	uint8_t want[N];

	/* int16 with scl_slope 2, scl_inter -10, plain and gzip, both byte
	 * orders: physical = 2 s - 10. */
	const char *names[] = {"s16.nii", "s16.nii.gz", "s16be.nii",
			       "s16be.nii.gz"};
	for (int k = 0; k < 4; k++) {
		write_nifti(tpath(names[k]), k & 1, k >= 2, dim, CB_TYPE_INT16,
			    vals, pix, 2.0, -10.0);
		cb_volume *v = load_ok(tpath(names[k]), NULL);
		assert_int_equal(v->dims[0], 4);
		assert_int_equal(v->dims[1], 3);
		assert_int_equal(v->dims[2], 2);
		assert_true(v->spacing[0] == 0.5 && v->spacing[1] == 1.5 &&
			    v->spacing[2] == 2.0);
		assert_int_equal(v->source_type, CB_TYPE_INT16);
		/* 24 samples: the percentiles are the extremes. */
		assert_true(v->window_lo == 2 * -1000.0 - 10);
		assert_true(v->window_hi == 2 * 1300.0 - 10);
		for (int i = 0; i < N; i++)
			want[i] = ref_map(2 * vals[i] - 10, v->window_lo,
					  v->window_hi);
		check_voxels(v, want);
		assert_string_equal(v->name, k >= 2 ? "s16be" : "s16");
		cb_volume_free(v);
	}

	/* A negative slope swaps the window ends. */
	write_nifti(tpath("neg.nii"), 0, 0, dim, CB_TYPE_INT16, vals, pix, -1.0,
		    0.0);
	cb_volume *v = load_ok(tpath("neg.nii"), NULL);
	assert_true(v->window_lo == -1300 && v->window_hi == 1000);
	for (int i = 0; i < N; i++)
		want[i] = ref_map(-vals[i], -1300, 1000);
	check_voxels(v, want);
	cb_volume_free(v);

	/* float32, slope 0 = no scaling, a 4-D header with dim[4] = 1 and
	 * zero pixdim (spacing falls back to 1). */
	const int dim4[8] = {4, 4, 3, 2, 1, 1, 1, 1};
	const double nopix[3] = {0, 2, 0};
	write_nifti(tpath("f32.nii.gz"), 1, 0, dim4, CB_TYPE_FLOAT32, vals,
		    nopix, 0.0, 99.0);
	cb_load_options o;
	cb_load_options_default(&o);
	o.window_set = 1;
	o.window_lo = -500;
	o.window_hi = 500;
	v = load_ok(tpath("f32.nii.gz"), &o);
	assert_true(v->spacing[0] == 1 && v->spacing[1] == 2 &&
		    v->spacing[2] == 1);
	for (int i = 0; i < N; i++)
		want[i] = ref_map(vals[i], -500, 500);
	check_voxels(v, want);
	assert_int_equal(v->source_type, CB_TYPE_FLOAT32);
	cb_volume_free(v);

	/* uint8 is copied; its window is the scaled 0..255. */
	for (int i = 0; i < N; i++)
		vals[i] = (double)(i * 10);
	write_nifti(tpath("u8.nii"), 0, 0, dim, CB_TYPE_UINT8, vals, pix, 0.5,
		    1.0);
	v = load_ok(tpath("u8.nii"), NULL);
	for (int i = 0; i < N; i++)
		want[i] = (uint8_t)vals[i];
	check_voxels(v, want);
	assert_true(v->window_lo == 1.0 && v->window_hi == 128.5);
	cb_volume_free(v);

	/* The NOMEM walk covers the NIfTI path (its voxel buffer is ours). */
	assert_true(walk_failures(tpath("s16.nii.gz"), NULL) >= 5);

	/* Truncated data and a gzip stream with a broken CRC. */
	uint8_t buf[352 + 2 * N];
	write_nifti(tpath("trunc.nii"), 0, 0, dim, CB_TYPE_INT16, vals, pix, 1,
		    0);
	FILE *f = fopen(tpath("trunc.nii"), "rb");
	assert_non_null(f);
	assert_int_equal(fread(buf, 1, sizeof buf, f), sizeof buf);
	fclose(f);
	write_file(tpath("trunc.nii"), buf, sizeof buf - 1);
	load_fails(tpath("trunc.nii"), NULL, CB_E_FORMAT, "truncated");

	/* A broken CRC: with more data than zlib buffers while reading the
	 * header (> 16 KiB), the error can only surface with the voxels. */
	enum { BIG = 64 * 64 * 16 };
	static double noise[BIG];
	uint32_t x = 1;
	for (int i = 0; i < BIG; i++) {
		x = x * 1103515245u + 12345u;
		noise[i] = (double)(x >> 24);
	}
	const int bigdim[8] = {3, 64, 64, 16, 1, 1, 1, 1};
	write_nifti(tpath("crc.nii.gz"), 1, 0, bigdim, CB_TYPE_UINT8, noise,
		    pix, 1, 0);
	v = load_ok(tpath("crc.nii.gz"), NULL); /* intact, it loads */
	cb_volume_free(v);
	static uint8_t gz[2 * BIG];
	f = fopen(tpath("crc.nii.gz"), "rb");
	assert_non_null(f);
	size_t gn = fread(gz, 1, sizeof gz, f);
	fclose(f);
	assert_true(gn > 16384 && gn < sizeof gz);
	gz[gn - 8] ^= 0x55; /* CRC32 of the trailer */
	write_file(tpath("crc.nii.gz"), gz, gn);
	load_fails(tpath("crc.nii.gz"), NULL, CB_E_FORMAT,
		   "incorrect data check");

	/* A stream cut in its 8-byte trailer: every voxel arrives intact
	 * (zlib's gzread, and so nifti_image_load, would accept it), but
	 * the stream has no end, so the CRC was never checked. 1 MiB of
	 * data: more than any buffer, so nothing reaches the trailer
	 * early. */
	enum { HUGE = 128 * 128 * 64 };
	double *hnoise = malloc(HUGE * sizeof *hnoise);
	uint8_t *hgz = malloc(2 * HUGE);
	assert_true(hnoise && hgz);
	for (int i = 0; i < HUGE; i++) {
		x = x * 1103515245u + 12345u;
		hnoise[i] = (double)(x >> 24);
	}
	const int hugedim[8] = {3, 128, 128, 64, 1, 1, 1, 1};
	write_nifti(tpath("cut.nii.gz"), 1, 0, hugedim, CB_TYPE_UINT8, hnoise,
		    pix, 1, 0);
	f = fopen(tpath("cut.nii.gz"), "rb");
	assert_non_null(f);
	gn = fread(hgz, 1, 2 * HUGE, f);
	fclose(f);
	assert_true(gn > HUGE && gn < 2 * HUGE);
	write_file(tpath("cut.nii.gz"), hgz, gn - 4);
	free(hnoise);
	free(hgz);
	load_fails(tpath("cut.nii.gz"), NULL, CB_E_FORMAT, "truncated");
}

/* A file from libniftiio's own writer loads too. */
static void test_nifti_library_writer(void **state)
{
	(void)state;
	int dims[8] = {3, 6, 5, 4, 1, 1, 1, 1};
	nifti_image *nim = nifti_make_new_nim(dims, DT_UINT16, 1);
	assert_non_null(nim);
	nim->dx = nim->pixdim[1] = 0.75f;
	nim->dy = nim->pixdim[2] = 0.75f;
	nim->dz = nim->pixdim[3] = 3.0f;
	uint16_t *d = nim->data;
	for (int i = 0; i < 120; i++)
		d[i] = (uint16_t)(i * 500);
	char prefix[512];
	snprintf(prefix, sizeof prefix, "%s/libwritten.nii.gz", tmpdir);
	assert_int_equal(nifti_set_filenames(nim, prefix, 0, 1), 0);
	nifti_image_write(nim);
	nifti_image_free(nim);

	cb_volume *v = load_ok(tpath("libwritten.nii.gz"), NULL);
	assert_int_equal(v->dims[0], 6);
	assert_int_equal(v->dims[2], 4);
	assert_true(v->spacing[0] == 0.75 && v->spacing[2] == 3.0);
	assert_int_equal(v->source_type, CB_TYPE_UINT16);
	/* floor(0.005 * 119) = 0, ceil(0.995 * 119) = 119: the extremes. */
	assert_true(v->window_lo == 0 && v->window_hi == 59500);
	assert_int_equal(cb_volume_voxel(v, 0, 0, 0), 0);
	assert_int_equal(cb_volume_voxel(v, 5, 4, 3), 255);
	assert_int_equal(cb_volume_voxel(v, 1, 2, 2),
			 ref_map((1 + 6 * 2 + 30 * 2) * 500, 0, 59500));
	assert_string_equal(v->name, "libwritten");
	cb_volume_free(v);
}

/* ---- NRRD --------------------------------------------------------------- */

/* Writes tpath(name): a detached NRRD header of uchar 3x4x5 whose data
 * file is data_file. */
static void write_det_header(const char *name, const char *data_file)
{
	char text[512];
	snprintf(text, sizeof text,
		 "NRRD0004\ntype: uchar\ndimension: 3\nsizes: 3 4 5\n"
		 "encoding: raw\ndata file: %s\n",
		 data_file);
	write_text(tpath(name), text);
}

static void test_nrrd(void **state)
{
	(void)state;
	enum { N = 3 * 4 * 5 };
	double vals[N];
	uint8_t bytes[N * 4], want[N];
	char hdr[512];

	/* Attached raw, big-endian int16, "spacings". */
	for (int i = 0; i < N; i++) {
		vals[i] = (double)scramble((size_t)i, N) * 11 - 300;
		put(bytes + 2 * i, CB_TYPE_INT16, vals[i], 1);
	}
	snprintf(hdr, sizeof hdr,
		 "NRRD0004\n# a comment\ntype: short\ndimension: 3\n"
		 "sizes: 3 4 5\nspacings: 0.5 1 2\nendian: big\n"
		 "encoding: raw\n\n");
	write_text(tpath("att.nrrd"), hdr);
	FILE *f = fopen(tpath("att.nrrd"), "ab");
	assert_non_null(f);
	assert_int_equal(fwrite(bytes, 1, 2 * N, f), 2 * N);
	fclose(f);
	cb_volume *v = load_ok(tpath("att.nrrd"), NULL);
	assert_int_equal(v->dims[0], 3);
	assert_int_equal(v->dims[1], 4);
	assert_int_equal(v->dims[2], 5);
	assert_true(v->spacing[0] == 0.5 && v->spacing[1] == 1 &&
		    v->spacing[2] == 2);
	assert_int_equal(v->source_type, CB_TYPE_INT16);
	assert_true(v->window_lo == -300 && v->window_hi == 59 * 11 - 300);
	for (int i = 0; i < N; i++)
		want[i] = ref_map(vals[i], v->window_lo, v->window_hi);
	check_voxels(v, want);
	assert_string_equal(v->name, "att");
	cb_volume_free(v);

	/* Attached gzip, float, space directions give the spacing. */
	for (int i = 0; i < N; i++) {
		vals[i] = (double)(float)((double)scramble((size_t)i, N) / 7.0);
		put(bytes + 4 * i, CB_TYPE_FLOAT32, vals[i], 0);
	}
	snprintf(hdr, sizeof hdr,
		 "NRRD0005\ntype: float\ndimension: 3\nsizes: 3 4 5\n"
		 "space: right-anterior-superior\n"
		 "space directions: (0.25,0,0) (0,3,0) (0,0,1.5)\n"
		 "endian: little\nencoding: gzip\n\n");
	write_text(tpath("gz.nrrd"), hdr);
	append_gzip(tpath("gz.nrrd"), bytes, 4 * N);
	v = load_ok(tpath("gz.nrrd"), NULL);
	assert_true(fabs(v->spacing[0] - 0.25) < 1e-12 &&
		    fabs(v->spacing[1] - 3) < 1e-12 &&
		    fabs(v->spacing[2] - 1.5) < 1e-12);
	assert_int_equal(v->source_type, CB_TYPE_FLOAT32);
	/* Right-anterior-superior axes are stored in the order closest to
	 * LPS: x and y reversed (the file's voxel (x, y, z) is storage
	 * voxel (2 - x, 3 - y, z)). */
	for (int i = 0; i < N; i++) {
		int x = i % 3, y = i / 3 % 4, z = i / 12;
		want[(2 - x) + 3 * (3 - y) + 12 * z] =
		    ref_map(vals[i], v->window_lo, v->window_hi);
	}
	check_voxels(v, want);
	assert_string_equal(v->file_axes, "RAS");
	assert_string_equal(v->axes, "LPS");
	assert_string_equal(v->orientation_from, "space");
	assert_true(v->window_lo == 0);
	cb_volume_free(v);

	/* The same data as two concatenated gzip members (as from
	 * `cat a.gz b.gz`): one stream to a reader. */
	write_text(tpath("gz2.nrrd"), hdr);
	append_gzip(tpath("gz2.nrrd"), bytes, 4 * 25);
	append_gzip(tpath("gz2.nrrd"), bytes + 4 * 25, 4 * (N - 25));
	v = load_ok(tpath("gz2.nrrd"), NULL);
	check_voxels(v, want);
	cb_volume_free(v);

	/* Detached header with a relative data file, uint8. */
	for (int i = 0; i < N; i++)
		bytes[i] = (uint8_t)(i * 4);
	write_file(tpath("det.raw"), bytes, N);
	write_det_header("det.nhdr", "det.raw");
	v = load_ok(tpath("det.nhdr"), NULL);
	check_voxels(v, bytes);
	assert_true(v->spacing[0] == 1);
	assert_string_equal(v->name, "det");
	cb_volume_free(v);

	/* A data file in a subdirectory of the header's is fine. */
	char sub[300];
	snprintf(sub, sizeof sub, "%s", tpath("sub"));
	assert_int_equal(mkdir(sub, 0700), 0);
	write_file(tpath("sub/det.raw"), bytes, N);
	write_det_header("subdet.nhdr", "sub/det.raw");
	v = load_ok(tpath("subdet.nhdr"), NULL);
	check_voxels(v, bytes);
	cb_volume_free(v);

	/* A FIFO as the data file: refused before anything opens it (an
	 * open would block start-up for ever; the alarm turns such a hang
	 * into a failure). */
	assert_int_equal(mkfifo(tpath("fifo.raw"), 0600), 0);
	write_det_header("fifo.nhdr", "fifo.raw");
	alarm(10);
	load_fails(tpath("fifo.nhdr"), NULL, CB_E_INVALID,
		   "not a regular file");
	alarm(0);

	/* A symlink out of the header's directory is refused, one inside it
	 * is fine. */
	char outside[300];
	snprintf(outside, sizeof outside, "%s-outside.raw", tmpdir);
	write_file(outside, bytes, N);
	assert_int_equal(symlink(outside, tpath("out.raw")), 0);
	write_det_header("out.nhdr", "out.raw");
	load_fails(tpath("out.nhdr"), NULL, CB_E_INVALID, "leads out");
	assert_int_equal(unlink(outside), 0);
	assert_int_equal(symlink("det.raw", tpath("in.raw")), 0);
	write_det_header("in.nhdr", "in.raw");
	v = load_ok(tpath("in.nhdr"), NULL);
	check_voxels(v, bytes);
	cb_volume_free(v);

	/* Detached gzip data, signed char, explicit window. */
	for (int i = 0; i < N; i++)
		bytes[i] = (uint8_t)(int8_t)(i * 4 - 120);
	unlink(tpath("det8.raw.gz"));
	append_gzip(tpath("det8.raw.gz"), bytes, N);
	write_text(tpath("det8.nhdr"),
		   "NRRD0004\ntype: signed char\ndimension: 3\n"
		   "sizes: 3 4 5\nencoding: gzip\ndata file: det8.raw.gz\n");
	cb_load_options o;
	cb_load_options_default(&o);
	o.window_set = 1;
	o.window_lo = -100;
	o.window_hi = 100;
	v = load_ok(tpath("det8.nhdr"), &o);
	assert_int_equal(v->source_type, CB_TYPE_INT8);
	for (int i = 0; i < N; i++)
		want[i] = ref_map(i * 4 - 120, -100, 100);
	check_voxels(v, want);
	cb_volume_free(v);

	/* Line and byte skips before detached data, little-endian int16. */
	memcpy(bytes, "junk line\nXYZ", 13);
	for (int i = 0; i < N; i++)
		put(bytes + 13 + 2 * i, CB_TYPE_INT16, i * 3 - 90, 0);
	write_file(tpath("skip.dat"), bytes, 13 + 2 * N);
	write_text(tpath("skip.nhdr"),
		   "NRRD0004\ntype: int16\ndimension: 3\nsizes: 3 4 5\n"
		   "endian: little\nencoding: raw\nline skip: 1\n"
		   "byte skip: 3\ndata file: ./skip.dat\n");
	v = load_ok(tpath("skip.nhdr"), NULL);
	assert_true(v->window_lo == -90 && v->window_hi == (N - 1) * 3 - 90);
	for (int i = 0; i < N; i++)
		want[i] = ref_map(i * 3 - 90, v->window_lo, v->window_hi);
	check_voxels(v, want);
	cb_volume_free(v);

	/* Our allocations on the NRRD paths fail cleanly too. */
	assert_true(walk_failures(tpath("att.nrrd"), NULL) >= 5);
	assert_true(walk_failures(tpath("gz.nrrd"), NULL) >= 5);

	/* Over the budget: refused from the header alone. */
	o.max_bytes = 30;
	load_fails(tpath("det.nhdr"), &o, CB_E_TOO_LARGE, NULL);
	/* A detached data file that vanished. */
	unlink(tpath("det.raw"));
	load_fails(tpath("det.nhdr"), NULL, CB_E_IO, "det.raw");
}

/* ---- phantoms ----------------------------------------------------------- */

/* Checks that v (n^3) is invariant under all 48 symmetries of the cube. */
static void check_cube_symmetry(const cb_volume *v)
{
	const int n = v->dims[0];
	static const int perms[6][3] = {{0, 1, 2}, {0, 2, 1}, {1, 0, 2},
					{1, 2, 0}, {2, 0, 1}, {2, 1, 0}};
	for (int p = 0; p < 6; p++)
		for (int flip = 0; flip < 8; flip++)
			for (int z = 0; z < n; z++)
				for (int y = 0; y < n; y++)
					for (int x = 0; x < n; x++) {
						int c[3] = {x, y, z}, d[3];
						for (int a = 0; a < 3; a++) {
							d[a] = c[perms[p][a]];
							if (flip >> a & 1)
								d[a] = n - 1 -
								       d[a];
						}
						if (cb_volume_voxel(v, x, y,
								    z) !=
						    cb_volume_voxel(v, d[0],
								    d[1], d[2]))
							fail();
					}
}

static void test_phantom_shells(void **state)
{
	(void)state;
	cb_load_options o;
	cb_load_options_default(&o);
	for (int n = 31; n <= 32; n++) {
		cb_volume *v;
		cb_error err = {0};
		assert_int_equal(cb_phantom_create("shells", n, &o, &v, &err),
				 CB_OK);
		assert_int_equal(v->dims[0], n);
		assert_int_equal(v->dims[1], n);
		assert_int_equal(v->dims[2], n);
		assert_string_equal(v->name, "shells");
		assert_int_equal(v->source_type, CB_TYPE_UINT8);
		check_cube_symmetry(v);
		/* Solid core, empty corners. */
		assert_int_equal(cb_volume_voxel(v, n / 2, n / 2, n / 2), 250);
		assert_int_equal(cb_volume_voxel(v, 0, 0, 0), 0);
		assert_int_equal(cb_volume_voxel(v, n - 1, 0, n - 1), 0);
		/* Along the x axis from the centre out: the core, then each
		 * shell with an empty gap before it, values falling. */
		static const int runs_want[] = {250, 0,	  200, 0,  150,
						0,   100, 0,   50, 0};
		int runs[16], nruns = 0;
		for (int x = n / 2; x < n; x++) {
			int val = cb_volume_voxel(v, x, n / 2, n / 2);
			if (nruns == 0 || runs[nruns - 1] != val) {
				assert_true(nruns < 16);
				runs[nruns++] = val;
			}
		}
		assert_int_equal(nruns, 10);
		for (int i = 0; i < nruns; i++)
			assert_int_equal(runs[i], runs_want[i]);
		/* Empty-space skipping has work: some bricks are empty, and
		 * some are not. */
		int empty = 0, full = 0;
		size_t nb =
		    (size_t)v->nbricks[0] * v->nbricks[1] * v->nbricks[2];
		for (size_t b = 0; b < nb; b++) {
			empty += v->brick_ranges[b].hi == 0;
			full += v->brick_ranges[b].hi > 0;
		}
		assert_true(empty > 0 && full > 0);
		cb_volume_free(v);
	}

	/* Every band value appears; nothing else does. */
	cb_volume *v = load_ok("phantom:shells:64", NULL);
	int seen[256] = {0};
	for (int z = 0; z < 64; z++)
		for (int y = 0; y < 64; y++)
			for (int x = 0; x < 64; x++)
				seen[cb_volume_voxel(v, x, y, z)]++;
	for (int val = 0; val < 256; val++)
		assert_int_equal(seen[val] > 0,
				 val % 50 == 0 && val <= 250 ? 1 : 0);
	/* Mostly empty: a renderer can skip a lot. */
	assert_true(seen[0] > 64 * 64 * 64 / 2);
	assert_string_equal(v->name, "shells");
	assert_string_equal(v->source, "phantom:shells:64");
	cb_volume_free(v);

	/* Tiny sizes work. */
	v = load_ok("phantom:shells:1", NULL);
	assert_int_equal(cb_volume_voxel(v, 0, 0, 0), 250);
	cb_volume_free(v);
	v = load_ok("phantom:shells:2", NULL);
	check_cube_symmetry(v);
	cb_volume_free(v);
}

static double ml_ref(double x, double y, double z)
{
	const double fm = 6, alpha = 0.25;
	double r = sqrt(x * x + y * y);
	double rho_r = cos(2 * M_PI * fm * cos(M_PI * r / 2));
	return (1 - sin(M_PI * z / 2) + alpha * (1 + rho_r)) /
	       (2 * (1 + alpha));
}

static void test_phantom_ml(void **state)
{
	(void)state;
	const int n = 41;
	cb_volume *v = load_ok("phantom:ml:41", NULL);
	assert_string_equal(v->name, "ml");
	assert_string_equal(v->source, "phantom:ml:41");
	int off = 0;
	for (int z = 0; z < n; z++)
		for (int y = 0; y < n; y++)
			for (int x = 0; x < n; x++) {
				double c[3] = {x, y, z};
				for (int a = 0; a < 3; a++)
					c[a] = -1 + 2 * c[a] / (n - 1);
				long want =
				    lround(ml_ref(c[0], c[1], c[2]) * 255);
				int got = cb_volume_voxel(v, x, y, z);
				assert_true(labs(got - want) <= 1);
				off += got != want;
				/* Symmetric in x, y and x <-> y. */
				assert_int_equal(
				    got, cb_volume_voxel(v, n - 1 - x, y, z));
				assert_int_equal(got,
						 cb_volume_voxel(v, y, x, z));
			}
	assert_true(off < n * n * n / 100); /* rounding ties only */
	/* Centre (0,0,0): (1 + 0.25 * 2) / 2.5 = 0.6; bottom centre: 1. */
	assert_int_equal(cb_volume_voxel(v, 20, 20, 20), 153);
	assert_int_equal(cb_volume_voxel(v, 20, 20, 0), 255);
	/* The signal spans most of 0..255. */
	int lo = 255, hi = 0;
	for (int z = 0; z < n; z++)
		for (int x = 0; x < n; x++) {
			int s = cb_volume_voxel(v, x, 7, z);
			lo = s < lo ? s : lo;
			hi = s > hi ? s : hi;
		}
	assert_true(lo < 20 && hi > 235);
	cb_volume_free(v);
}

static void test_phantom_specs(void **state)
{
	(void)state;
	load_fails("phantom:foo:16", NULL, CB_E_INVALID, "foo");
	load_fails("phantom:shells:0", NULL, CB_E_INVALID, NULL);
	load_fails("phantom:shells:", NULL, CB_E_INVALID, NULL);
	load_fails("phantom:shells", NULL, CB_E_INVALID, NULL);
	load_fails("phantom:shells:12x", NULL, CB_E_INVALID, NULL);
	load_fails("phantom:shells:-3", NULL, CB_E_INVALID, NULL);
	load_fails("phantom:ml:16385", NULL, CB_E_TOO_LARGE, NULL);
	load_fails("phantom:ml:99999999999999999999", NULL, CB_E_TOO_LARGE,
		   NULL);
	cb_load_options o;
	cb_load_options_default(&o);
	o.max_bytes = 100000;
	load_fails("phantom:shells:64", &o, CB_E_TOO_LARGE, NULL);

	cb_volume *v = (cb_volume *)&v;
	cb_error err = {0};
	assert_int_equal(cb_phantom_create("ml", 0, NULL, &v, &err),
			 CB_E_INVALID);
	assert_null(v);
	assert_int_equal(cb_phantom_create(NULL, 4, NULL, &v, &err),
			 CB_E_INVALID);
	assert_int_equal(cb_phantom_create("ml", 4, NULL, NULL, &err),
			 CB_E_INVALID);
	assert_int_equal(cb_phantom_create("ml", 3, NULL, &v, NULL), CB_OK);
	assert_string_equal(v->source, "phantom:ml:3");
	cb_volume_free(v);
}

static void test_load_arguments(void **state)
{
	(void)state;
	cb_volume *v = (cb_volume *)&v;
	cb_error err = {0};
	assert_int_equal(cb_volume_load(NULL, NULL, &v, &err), CB_E_INVALID);
	assert_null(v);
	assert_int_equal(cb_volume_load("", NULL, &v, &err), CB_E_INVALID);
	assert_int_equal(cb_volume_load("a.nii", NULL, NULL, &err),
			 CB_E_INVALID);
	load_fails(tpath("volume.vtk"), NULL, CB_E_INVALID,
		   "unknown volume format");
	load_fails(tpath("missing.nii.gz"), NULL, CB_E_IO, NULL);
	load_fails(tpath("missing.nrrd"), NULL, CB_E_IO, NULL);
	load_fails(tmpdir, NULL, CB_E_INVALID, NULL); /* no extension */

	cb_load_options o;
	memset(&o, 0x5a, sizeof o);
	cb_load_options_default(&o);
	assert_int_equal(o.window_set, 0);
	assert_int_equal(o.max_bytes, 0);
	assert_null(o.alloc);
}

/* ---- the malformed-file corpus ----------------------------------------- */

/* Every file in tests/bad/volumes and what loading it must give; code 0
 * marks a helper (a sidecar or detached data file) that is not loaded
 * directly. The README lists the same files for people. */
static const struct bad_case {
	const char *file;
	int code;
	const char *words; /* must appear in the message */
} bad_cases[] = {
    {"truncated_4x4x4_uint8.raw", CB_E_FORMAT, "63 bytes, expected 64"},
    {"toolong_4x4x4_uint8.raw", CB_E_FORMAT, "65 bytes, expected 64"},
    {"empty_4x4x4_uint16.raw", CB_E_FORMAT, "0 bytes, expected 128"},
    {"oddsize_3x3x3_uint16.raw", CB_E_FORMAT, "53 bytes, expected 54"},
    {"lying_16384x16384x16384_float32.raw", CB_E_FORMAT,
     "expected 17592186044416"},
    {"toobig_16385x1x1_uint8.raw", CB_E_TOO_LARGE, "16384"},
    {"overflow_99999999999999999999x2x2_uint8.raw", CB_E_TOO_LARGE, "limit"},
    {"zerodim_0x4x4_uint8.raw", CB_E_INVALID, "is 0"},
    {"badtype_2x2x2_uint32.raw", CB_E_INVALID, "uint32"},
    {"twodims_4x4_uint8.raw", CB_E_INVALID, "XxYxZ"},
    {"badjson_2x2x2_uint8.raw", CB_E_FORMAT, "badjson.json"},
    {"badjson.json", 0, NULL},
    {"badspacing_2x2x2_uint8.raw", CB_E_FORMAT, "spacing"},
    {"badspacing.json", 0, NULL},
    {"farspacing_2x2x2_uint8.raw", CB_E_INVALID, "times the smallest"},
    {"farspacing.json", 0, NULL},
    {"shortspacing_2x2x2_uint8.raw", CB_E_FORMAT, "spacing"},
    {"shortspacing.json", 0, NULL},
    {"notobject_2x2x2_uint8.raw", CB_E_FORMAT, "object"},
    {"notobject.json", 0, NULL},
    {"empty.nii", CB_E_FORMAT, "empty"},
    {"shortheader.nii", CB_E_FORMAT, "header"},
    {"badmagic.nii", CB_E_FORMAT, "magic"},
    {"truncated.nii", CB_E_FORMAT, "truncated"},
    {"fourd.nii", CB_E_INVALID, "4-D"},
    {"twod.nii", CB_E_INVALID, "2-D"},
    {"bigdim.nii", CB_E_TOO_LARGE, "20000"},
    {"complex.nii", CB_E_INVALID, "datatype"},
    {"zerodim.nii", CB_E_INVALID, "dim[2] = 0"},
    {"negdim.nii", CB_E_INVALID, "dim[1] = -5"},
    {"nifti2.nii", CB_E_FORMAT, "NIfTI-2"},
    {"corrupt.nii.gz", CB_E_FORMAT, "gzip"},
    {"truncated.nii.gz", CB_E_FORMAT, "truncated"},
    {"truncdata.nii.gz", CB_E_FORMAT, "truncated"},
    {"badcrc.nii.gz", CB_E_FORMAT, "incorrect data check"},
    {"empty.nrrd", CB_E_FORMAT, "empty"},
    {"badmagic.nrrd", CB_E_FORMAT, "magic"},
    {"truncated.nrrd", CB_E_FORMAT, "data"},
    {"corruptgz.nrrd", CB_E_FORMAT, "data"},
    {"twod.nrrd", CB_E_INVALID, "2-D"},
    {"vector.nrrd", CB_E_INVALID, "4-D"},
    {"hugesizes.nrrd", CB_E_TOO_LARGE, "100000"},
    {"overflow.nrrd", CB_E_TOO_LARGE, "too large"},
    {"uint64.nrrd", CB_E_INVALID, "type"},
    {"badheader.nrrd", CB_E_FORMAT, "foo"},
    {"missingdata.nhdr", CB_E_IO, "missingdata.raw"},
    {"shortdata.nhdr", CB_E_FORMAT, "data"},
    {"shortdata.raw", 0, NULL},
    {"magicline.nrrd", CB_E_FORMAT, "magic"},
    {"multifile.nhdr", CB_E_INVALID, "multi-file"},
    {"pattern.nhdr", CB_E_INVALID, "multi-file"},
    {"absdata.nhdr", CB_E_INVALID, "header's directory"},
    {"escape.nhdr", CB_E_INVALID, "header's directory"},
    {"dirdata.nhdr", CB_E_INVALID, "not a regular file"},
    {"upperkey.nhdr", CB_E_INVALID, "header's directory"},
    {"crline.nhdr", CB_E_INVALID, "header's directory"},
    {"longheader.nhdr", CB_E_FORMAT, "longer than"},
    {"trailblank.nhdr", CB_E_INVALID, "multi-file"},
    {"stdin.nhdr", CB_E_INVALID, "stdin"},
    {"unknown.xyz", CB_E_INVALID, "unknown volume format"},
};

static const char *bad_dir(void)
{
	static char dir[1024];
	const char *env = getenv("CUBOID_BAD_VOLUMES");
	if (env)
		return env;
	/* Next to this source file: __FILE__ is relative to the directory
	 * make ran in (the repository root), or absolute. */
	const char *file = __FILE__;
	const char *slash = strrchr(file, '/');
	snprintf(dir, sizeof dir, "%.*s/bad/volumes",
		 slash ? (int)(slash - file) : 1, slash ? file : ".");
	return dir;
}

static void test_bad_corpus(void **state)
{
	(void)state;
	const char *dir = bad_dir();
	const size_t ncases = sizeof bad_cases / sizeof bad_cases[0];
	assert_true(ncases >= 20);

	/* Every file is covered, and the README names every one. */
	char readme_path[1200];
	snprintf(readme_path, sizeof readme_path, "%s/README.md", dir);
	FILE *f = fopen(readme_path, "rb");
	if (!f)
		print_error("cannot open %s: %s\n", readme_path,
			    strerror(errno));
	assert_non_null(f);
	static char readme[65536];
	size_t rn = fread(readme, 1, sizeof readme - 1, f);
	readme[rn] = '\0';
	fclose(f);
	DIR *d = opendir(dir);
	assert_non_null(d);
	struct dirent *e;
	size_t nfiles = 0;
	while ((e = readdir(d))) {
		if (e->d_name[0] == '.' || strcmp(e->d_name, "README.md") == 0)
			continue;
		nfiles++;
		int found = 0;
		for (size_t i = 0; i < ncases; i++)
			found += strcmp(bad_cases[i].file, e->d_name) == 0;
		if (found != 1)
			print_error("%s/%s is not in bad_cases\n", dir,
				    e->d_name);
		assert_int_equal(found, 1);
	}
	closedir(d);
	assert_int_equal(nfiles, ncases);

	for (size_t i = 0; i < ncases; i++) {
		const struct bad_case *c = &bad_cases[i];
		const char *listed = strstr(readme, c->file);
		if (!listed)
			print_error("README.md does not list entry %zu\n", i);
		assert_non_null(listed);
		if (c->code == 0)
			continue;
		char path[1200];
		snprintf(path, sizeof path, "%s/%s", dir, c->file);
		/* Count our allocations: an error must leave none behind. */
		failing_allocator fa;
		failing_allocator_init(&fa, -1);
		cb_load_options o;
		cb_load_options_default(&o);
		o.alloc = &fa.base;
		load_fails(path, &o, c->code, c->words);
		assert_int_equal(fa.live, 0);
	}
}

/* ---- slab loads (cb_load_options.slices_set) ---------------------------- */

/* File formats of the slab tests. */
enum { SF_NII, SF_NIIGZ, SF_NRRD, SF_NRRDGZ, SF_COUNT };
static const char *const SF_EXT[SF_COUNT] = {"nii", "nii.gz", "nrrd",
					     "nrrd.gz"};

/* Orientations: the file's voxel axes as RAS directions (columns of the
 * affine, spacing 1, 1.5, 2); NULL: none (LPS as stored). */
enum { SO_NONE, SO_ZFLIP, SO_X, SO_YFLIP, SO_COUNT };
static const double SO_DIR[SO_COUNT][3][3] = {
    [SO_NONE] = {{0}},
    /* L P I: storage z is file z reversed */
    [SO_ZFLIP] = {{-1, 0, 0}, {0, -1.5, 0}, {0, 0, -2}},
    /* S P L: storage z is file x, storage x file z */
    [SO_X] = {{0, 0, 1}, {0, -1.5, 0}, {-2, 0, 0}},
    /* L I P: storage z is file y reversed, storage y file z */
    [SO_YFLIP] = {{-1, 0, 0}, {0, 0, -1.5}, {0, -2, 0}},
};

/* Writes path in format sf: fd[0] x fd[1] x fd[2] samples vals of type t
 * (big-endian when big), NIfTI scaled by slope / inter, oriented by so. */
static void write_slab_file(const char *path, int sf, cb_type t, int big,
			    const int fd[3], const double *vals, double slope,
			    double inter, int so)
{
	const size_t n = (size_t)fd[0] * fd[1] * fd[2], es = type_size(t);
	uint8_t *data = malloc(n * es);
	assert_non_null(data);
	for (size_t i = 0; i < n; i++)
		put(data + i * es, t, vals[i], big);
	unlink(path);
	if (sf == SF_NII || sf == SF_NIIGZ) {
		static const int dt[] = {[CB_TYPE_UINT8] = DT_UINT8,
					 [CB_TYPE_INT16] = DT_INT16,
					 [CB_TYPE_FLOAT32] = DT_FLOAT32};
		const int dim[8] = {3, fd[0], fd[1], fd[2], 1, 1, 1, 1};
		const double pix[3] = {1, 1.5, 2};
		uint8_t h[352];
		nifti_header(h, dim, dt[t], (int)(8 * es), pix, slope, inter,
			     big);
		if (so != SO_NONE) {
			put16(h, 254, 1, big); /* sform_code: scanner */
			for (int w = 0; w < 3; w++)
				for (int c = 0; c < 4; c++)
					putf(h,
					     280 + 16 * (size_t)w +
						 4 * (size_t)c,
					     c < 3 ? SO_DIR[so][c][w] : 0, big);
		}
		uint8_t *all = malloc(352 + n * es);
		assert_non_null(all);
		memcpy(all, h, 352);
		memcpy(all + 352, data, n * es);
		if (sf == SF_NIIGZ)
			append_gzip(path, all, 352 + n * es);
		else
			write_file(path, all, 352 + n * es);
		free(all);
	} else {
		char hdr[512], space[256] = "spacings: 1 1.5 2\n";
		const double(*d)[3] = SO_DIR[so];
		if (so != SO_NONE)
			snprintf(space, sizeof space,
				 "space: right-anterior-superior\n"
				 "space directions: (%g,%g,%g) (%g,%g,%g) "
				 "(%g,%g,%g)\n",
				 d[0][0], d[0][1], d[0][2], d[1][0], d[1][1],
				 d[1][2], d[2][0], d[2][1], d[2][2]);
		snprintf(hdr, sizeof hdr,
			 "NRRD0004\ntype: %s\ndimension: 3\nsizes: %d %d %d\n"
			 "%sendian: %s\nencoding: %s\n\n",
			 t == CB_TYPE_UINT8   ? "uchar"
			 : t == CB_TYPE_INT16 ? "short"
					      : "float",
			 fd[0], fd[1], fd[2], space, big ? "big" : "little",
			 sf == SF_NRRDGZ ? "gzip" : "raw");
		write_text(path, hdr);
		if (sf == SF_NRRDGZ) {
			append_gzip(path, data, n * es);
		} else {
			FILE *f = fopen(path, "ab");
			assert_non_null(f);
			assert_int_equal(fwrite(data, 1, n * es, f), n * es);
			fclose(f);
		}
	}
	free(data);
}

/* cb_volume_load's slab of [lo, hi), read as a slab, against the whole
 * volume cut with cb_volume_keep_slices: the same slices held, window,
 * orientation and bytes in every slice held (border rows and columns
 * included). */
static void check_slab_load(const char *path, const cb_load_options *base,
			    int lo, int hi)
{
	cb_load_options o = *base;
	o.slices_set = 1;
	o.slice_lo = lo;
	o.slice_hi = hi;
	cb_volume *v = load_ok(path, &o);
	o.slices_set = 0;
	cb_volume *c = load_ok(path, &o);
	cb_error err = {0};
	assert_int_equal(cb_volume_keep_slices(c, lo, hi, &err), CB_OK);
	assert_same_slab(v, c, path, lo, hi);
	cb_volume_free(v);
	cb_volume_free(c);
}

/* Every format, uint8 / int16 (NIfTI: scaled, big-endian) / float, with
 * and without a window given, every orientation: slabs read as slabs are
 * the whole volume's slices byte for byte, for the slabs of a 3-way split
 * with a halo of 2 (the first and the last with their border slice), one
 * slice, and all slices; cb_volume_probe gives the loaded dims. Also a
 * detached NRRD header with raw and gzip data files. */
static void test_slab_load_exact(void **state)
{
	(void)state;
	const int fd[3] = {61, 47, 53};
	const size_t n = (size_t)fd[0] * fd[1] * fd[2];
	double *vals = malloc(n * sizeof *vals);
	assert_non_null(vals);
	static const struct {
		cb_type t;
		int window; /* a window given */
	} kinds[] = {{CB_TYPE_UINT8, 0},
		     {CB_TYPE_INT16, 0},
		     {CB_TYPE_INT16, 1},
		     {CB_TYPE_FLOAT32, 0}};
	for (size_t k = 0; k < sizeof kinds / sizeof kinds[0]; k++) {
		const cb_type t = kinds[k].t;
		for (size_t i = 0; i < n; i++) {
			double s = (double)scramble(i, n);
			vals[i] = t == CB_TYPE_UINT8   ? (double)((i * 7) % 256)
				  : t == CB_TYPE_INT16 ? s * 3 - 2000
						       : s / 7.0 - 100;
		}
		cb_load_options base;
		cb_load_options_default(&base);
		if (kinds[k].window) {
			base.window_set = 1;
			base.window_lo = -1000;
			base.window_hi = 4000;
		}
		for (int sf = 0; sf < SF_COUNT; sf++)
			for (int so = 0; so < SO_COUNT; so++) {
				char name[64];
				snprintf(name, sizeof name, "slab_%zu_%d.%s", k,
					 so, SF_EXT[sf]);
				/* .nrrd.gz is an attached gzip .nrrd */
				if (sf == SF_NRRDGZ)
					snprintf(name, sizeof name,
						 "slab_%zu_%d_gz.nrrd", k, so);
				const char *path = tpath(name);
				const int nifti = sf <= SF_NIIGZ;
				const int scaled = nifti && t == CB_TYPE_INT16;
				write_slab_file(path, sf, t, t == CB_TYPE_INT16,
						fd, vals, scaled ? 2 : 0,
						scaled ? -10 : 0, so);
				cb_volume *w = load_ok(path, &base);
				const int nz = w->dims[2];
				/* the header alone tells a rank its slab */
				int dims[3] = {0};
				cb_error err = {0};
				assert_int_equal(
				    cb_volume_probe(path, &base, dims, &err),
				    CB_OK);
				assert_memory_equal(dims, w->dims, sizeof dims);
				cb_volume_free(w);
				for (int s = 0; s < 3; s++) {
					int z0, z1;
					cb_slab_bounds(nz, 3, s, &z0, &z1);
					check_slab_load(path, &base, z0 - 2,
							z1 + 2);
				}
				check_slab_load(path, &base, 5, 6);
				check_slab_load(path, &base, 0, nz);
				check_slab_load(path, &base, -1, nz + 1);
				remove(path);
			}
	}
	/* a detached header (.nhdr) and its raw and gzip data files,
	 * big-endian int16 */
	for (int gz = 0; gz < 2; gz++) {
		char hdr[256];
		snprintf(hdr, sizeof hdr,
			 "NRRD0004\ntype: short\ndimension: 3\nsizes: %d %d "
			 "%d\nendian: big\nencoding: %s\ndata file: %s\n",
			 fd[0], fd[1], fd[2], gz ? "gzip" : "raw",
			 gz ? "det.raw.gz" : "det.raw");
		write_text(tpath("det.nhdr"), hdr);
		uint8_t *d = malloc(2 * n);
		assert_non_null(d);
		for (size_t i = 0; i < n; i++)
			put(d + 2 * i, CB_TYPE_INT16, vals[i] * 100, 1);
		unlink(tpath("det.raw.gz"));
		if (gz)
			append_gzip(tpath("det.raw.gz"), d, 2 * n);
		else
			write_file(tpath("det.raw"), d, 2 * n);
		free(d);
		cb_load_options base;
		cb_load_options_default(&base);
		check_slab_load(tpath("det.nhdr"), &base, -1, 9);
		check_slab_load(tpath("det.nhdr"), &base, 30, fd[2] + 1);
	}
	remove(tpath("det.nhdr"));
	remove(tpath("det.raw"));
	remove(tpath("det.raw.gz"));
	free(vals);
	/* no header to probe: a directory (DICOM) and a phantom */
	int dims[3];
	cb_error err = {0};
	assert_int_equal(cb_volume_probe(tmpdir, NULL, dims, &err),
			 CB_E_INVALID);
	assert_int_equal(cb_volume_probe("phantom:ml:8", NULL, dims, &err),
			 CB_E_INVALID);
	assert_int_equal(cb_volume_probe("x.png", NULL, dims, &err),
			 CB_E_INVALID);
}

/* A counting allocator that also knows the bytes live and their peak. */
#define PEAK_SLOTS 512
typedef struct peak_allocator {
	cb_allocator base;
	size_t live, peak;
	void *ptr[PEAK_SLOTS];
	size_t size[PEAK_SLOTS];
} peak_allocator;

static void *peak_alloc(void *ctx, size_t size, size_t align)
{
	peak_allocator *pa = ctx;
	void *p = NULL;
	if (align < sizeof(void *))
		align = sizeof(void *);
	if (posix_memalign(&p, align, size ? size : 1) != 0)
		return NULL;
	int i = 0;
	while (i < PEAK_SLOTS && pa->ptr[i])
		i++;
	if (i >= PEAK_SLOTS) { /* the load fails: more slots needed */
		free(p);
		return NULL;
	}
	pa->ptr[i] = p;
	pa->size[i] = size;
	pa->live += size;
	pa->peak = pa->live > pa->peak ? pa->live : pa->peak;
	return p;
}

static void peak_free(void *ctx, void *p)
{
	peak_allocator *pa = ctx;
	for (int i = 0; i < PEAK_SLOTS; i++)
		if (pa->ptr[i] == p) {
			pa->live -= pa->size[i];
			pa->ptr[i] = NULL;
			free(p);
			return;
		}
	fail_msg("freeing %p, not allocated here", p);
}

/* The peak of the bytes allocated while loading path with o. */
static size_t load_peak(const char *path, cb_load_options o, size_t *resident)
{
	peak_allocator *pa = calloc(1, sizeof *pa);
	assert_non_null(pa);
	pa->base.alloc = peak_alloc;
	pa->base.free = peak_free;
	pa->base.ctx = pa;
	o.alloc = &pa->base;
	cb_volume *v = load_ok(path, &o);
	*resident = cb_volume_resident_bytes(v);
	cb_volume_free(v);
	assert_int_equal(pa->live, 0);
	size_t peak = pa->peak;
	free(pa);
	return peak;
}

/* A slab of a 64x64x256 int16 volume (2 MiB of voxels, no window given,
 * so every row is read twice) holds at most the slab's storage (not from
 * the allocator: a reserved mapping, cb_volume_resident_bytes) plus fixed
 * buffers under 1 MiB, less than half the voxels; the whole load holds
 * them all. */
static void test_slab_load_memory(void **state)
{
	(void)state;
	const int fd[3] = {64, 64, 256};
	const size_t n = (size_t)fd[0] * fd[1] * fd[2], voxels = 2 * n;
	double *vals = malloc(n * sizeof *vals);
	assert_non_null(vals);
	for (size_t i = 0; i < n; i++)
		vals[i] = (double)(i % 4093) - 1000;
	for (int sf = 0; sf < SF_COUNT; sf++) {
		char name[64];
		snprintf(name, sizeof name, "big%d.%s", sf,
			 sf == SF_NRRDGZ ? "nrrd" : SF_EXT[sf]);
		const char *path = tpath(name);
		write_slab_file(path, sf, CB_TYPE_INT16, 0, fd, vals, 0, 0,
				sf == SF_NIIGZ ? SO_X : SO_NONE);
		cb_load_options o;
		cb_load_options_default(&o);
		size_t whole_res, slab_res;
		const size_t whole = load_peak(path, o, &whole_res);
		/* an eighth of the storage slices (64 when storage z is
		 * file x), with a halo of 2 */
		const int nz = sf == SF_NIIGZ ? fd[0] : fd[2];
		o.slices_set = 1;
		o.slice_lo = nz * 3 / 8 - 2;
		o.slice_hi = nz / 2 + 2;
		const size_t slab = load_peak(path, o, &slab_res);
		print_message("%s: peak allocated whole %zu, slab %zu "
			      "(resident %zu / %zu; voxels %zu)\n",
			      name, whole, slab, whole_res, slab_res, voxels);
		assert_true(whole > voxels);
		assert_true(slab < ((size_t)1 << 20));
		assert_true(slab < voxels / 2);
		assert_true(slab_res < whole_res / 4);
		/* a budget below the file's voxels but above the slab's
		 * storage: the whole load is refused, the probe and the
		 * slab (what a rank of cuboidd --mpi does) are not */
		cb_load_options b;
		cb_load_options_default(&b);
		b.max_bytes = voxels / 2;
		assert_true(slab_res < b.max_bytes);
		cb_volume *v = NULL;
		cb_error err = {0};
		assert_int_equal(cb_volume_load(path, &b, &v, &err),
				 CB_E_TOO_LARGE);
		int dims[3];
		assert_int_equal(cb_volume_probe(path, &b, dims, &err), CB_OK);
		assert_int_equal(dims[2], nz);
		b.slices_set = 1;
		b.slice_lo = o.slice_lo;
		b.slice_hi = o.slice_hi;
		if (cb_volume_load(path, &b, &v, &err) != CB_OK)
			fail_msg("%s: a slab within the budget: %s", name,
				 err.message);
		cb_volume_free(v);
		remove(path);
	}
	free(vals);
}

/* A slab that stops before the end still refuses a cut or corrupt gzip
 * stream (its end and trailer are read: cb__stream_finish) and a short
 * plain file, naming the file; out of memory anywhere is CB_E_NOMEM with
 * nothing leaked. */
static void test_slab_load_errors(void **state)
{
	(void)state;
	const int fd[3] = {16, 16, 32};
	const size_t n = (size_t)fd[0] * fd[1] * fd[2];
	double *vals = malloc(n * sizeof *vals);
	assert_non_null(vals);
	for (size_t i = 0; i < n; i++)
		vals[i] = (double)scramble(i, n);
	cb_load_options o;
	cb_load_options_default(&o);
	o.slices_set = 1;
	o.slice_lo = -1;
	o.slice_hi = 4;
	for (int sf = 0; sf < SF_COUNT; sf++) {
		const char *path = tpath(sf == SF_NRRDGZ ? "err_gz.nrrd"
					 : sf == SF_NRRD ? "err.nrrd"
					 : sf == SF_NII	 ? "err.nii"
							 : "err.nii.gz");
		const int gz = sf == SF_NIIGZ || sf == SF_NRRDGZ;
		for (int cut = 0; cut < (gz ? 3 : 1); cut++) {
			write_slab_file(path, sf, CB_TYPE_UINT8, 0, fd, vals, 0,
					0, SO_NONE);
			FILE *f = fopen(path, "rb");
			assert_non_null(f);
			uint8_t *b = malloc(1 << 20);
			size_t len = fread(b, 1, 1 << 20, f);
			fclose(f);
			if (cut == 0) /* half the data, or the trailer */
				len = gz ? len - 4 : len - n / 2;
			else if (cut == 1)
				len = len * 2 / 3; /* mid-stream */
			else
				b[len * 2 / 3] ^= 0x55; /* corrupt */
			write_file(path, b, len);
			free(b);
			load_fails(path, &o, CB_E_FORMAT, NULL);
			cb_volume *v = (cb_volume *)&v;
			cb_error err = {0};
			assert_int_not_equal(cb_volume_load(path, &o, &v, &err),
					     CB_OK);
			if (!(strstr(err.message, "truncated") ||
			      strstr(err.message, "ends early") ||
			      strstr(err.message, "corrupt")))
				fail_msg("%s: %s", path, err.message);
		}
		remove(path);
	}
	/* Every allocation of a streamed slab load failing in turn:
	 * CB_E_NOMEM naming the file, nothing leaked (int16 without a
	 * window: two passes, a rewind). */
	for (int sf = SF_NIIGZ; sf <= SF_NRRDGZ; sf++) {
		const char *path = tpath(sf == SF_NIIGZ	 ? "oom.nii.gz"
					 : sf == SF_NRRD ? "oom.nrrd"
							 : "oom_gz.nrrd");
		write_slab_file(path, sf, CB_TYPE_INT16, 0, fd, vals, 0, 0,
				SO_ZFLIP);
		o.slice_lo = 10;
		o.slice_hi = 20;
		assert_true(walk_failures(path, &o) >= 5);
		remove(path);
	}
	free(vals);
}

/* ---- fixture ------------------------------------------------------------ */

static int group_setup(void **state)
{
	(void)state;
	return test_tmpdir_make(tmpdir, sizeof tmpdir, "load");
}

static int group_teardown(void **state)
{
	(void)state;
	return test_tmpdir_remove(tmpdir);
}

int main(void)
{
	const struct CMUnitTest tests[] = {
	    cmocka_unit_test(test_raw_name_parse),
	    cmocka_unit_test(test_display_name),
	    cmocka_unit_test(test_raw_uint8),
	    cmocka_unit_test(test_raw_types_window),
	    cmocka_unit_test(test_raw_float_specials),
	    cmocka_unit_test(test_raw_constant_and_mask),
	    cmocka_unit_test(test_raw_sidecar),
	    cmocka_unit_test(test_raw_size_and_budget),
	    cmocka_unit_test(test_alloc_failures),
	    cmocka_unit_test(test_nifti),
	    cmocka_unit_test(test_nifti_library_writer),
	    cmocka_unit_test(test_nrrd),
	    cmocka_unit_test(test_slab_load_exact),
	    cmocka_unit_test(test_slab_load_memory),
	    cmocka_unit_test(test_slab_load_errors),
	    cmocka_unit_test(test_phantom_shells),
	    cmocka_unit_test(test_phantom_ml),
	    cmocka_unit_test(test_phantom_specs),
	    cmocka_unit_test(test_load_arguments),
	    cmocka_unit_test(test_bad_corpus),
	};
	return cmocka_run_group_tests(tests, group_setup, group_teardown);
}
