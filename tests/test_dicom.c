/*
 * test_dicom.c - DICOM series through GDCM (src/load_dicom.cpp).
 *
 * Every series is made here, from the synthetic head of head.h (or the
 * real MRI ch2 when volumes/ch2.nii.gz is present), with GDCM's own
 * writer (dicom_write.cpp) and transcoded with GDCM's gdcmconv: nothing
 * is checked in. A series must load to the same voxel bytes, affine and
 * images as the head written as NIfTI, in any file order and any
 * transfer syntax GDCM decodes; Rescale Slope/Intercept give the source
 * values (HU); Window Center/Width the default window; and the hostile
 * corpus (a missing slice, mixed sizes and orientations, truncated pixel
 * data, a 2^31-pixel claim) is refused before any voxel buffer exists,
 * each with a message that says what is wrong. A slab load decodes only
 * the slab's slices (the reader's memfd measured) and gives the whole
 * load's bytes cut; cb_volume_probe gives a directory's dims.
 */
#include <stdarg.h>
#include <stddef.h>
#include <setjmp.h>
#include <stdint.h>
#include <cmocka.h>

#include "cuboid.h"
#include "dicom_write.h"
#include "failing_alloc.h"
#include "head.h"
#include "slab_check.h"
#include "server/catalog.h"
#include "tmpdir.h"

#include <math.h>
#include <nifti1_io.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <unistd.h>

static char tmpdir[256];

static const char *tpath(const char *name)
{
	static char buf[4][512];
	static int next;
	char *b = buf[next++ % 4];
	snprintf(b, 512, "%s/%s", tmpdir, name);
	return b;
}

static void mkdir_p(const char *path)
{
	assert_true(mkdir(path, 0755) == 0 || access(path, F_OK) == 0);
}

/* How a series is written: stored = value * mul + add, with this
 * Rescale Slope/Intercept (scale[k] per slice when scale is set). */
typedef struct series_opts {
	int bits, sign;
	double mul, add, slope, intercept;
	double wc, ww; /* ww 0: no window */
	const char *uid, *description;
	int number;
	int shuffle;	  /* write the files in a scrambled order */
	int alt_scale;	  /* odd slices: half the multiplier, twice the slope */
	int skip;	  /* a slice index to leave out, or -1 */
	int cols_of_last; /* 0, or a different width for the last slice */
	int tilt_last;	  /* the last slice's orientation turned */
} series_opts;

static series_opts plain8(void)
{
	series_opts o = {.bits = 8,
			 .mul = 1,
			 .slope = 1,
			 .uid = "1.2.3.4.1",
			 .description = "head",
			 .number = 1,
			 .skip = -1};
	return o;
}

/* The LPS direction of RAS affine column c (unit) and the LPS point of
 * f * (0, 0, k, 1). */
static void lps_dir(double f[4][4], int c, double out[3])
{
	double n =
	    sqrt(f[0][c] * f[0][c] + f[1][c] * f[1][c] + f[2][c] * f[2][c]);
	out[0] = -f[0][c] / n;
	out[1] = -f[1][c] / n;
	out[2] = f[2][c] / n;
}

/* Writes the head in layout l (turned deg about S) as a series in
 * directory dir (created), file k of the file's axis 2 as one slice. */
static void write_series(const char *dir, const layout *l, double deg,
			 const series_opts *o)
{
	mkdir_p(dir);
	int fd[3];
	uint8_t *d = file_voxels(l, fd);
	double f[4][4];
	file_affine(l, deg, f);
	double r[3], c[3];
	lps_dir(f, 0, r);
	lps_dir(f, 1, c);
	const size_t plane = (size_t)fd[0] * fd[1];
	const int wide = o->cols_of_last ? o->cols_of_last : fd[0];
	void *px = malloc((size_t)wide * fd[1] * 2);
	assert_non_null(px);
	for (int k = 0; k < fd[2]; k++) {
		if (k == o->skip)
			continue;
		const int last = k == fd[2] - 1;
		const int cols = last && o->cols_of_last ? wide : fd[0];
		const int half = o->alt_scale && (k & 1);
		const double mul = half ? o->mul / 2 : o->mul;
		for (int y = 0; y < fd[1]; y++)
			for (int x = 0; x < cols; x++) {
				double v =
				    x < fd[0]
					? d[k * plane + (size_t)y * fd[0] + x]
					: 0;
				long s = lround(v * mul + o->add);
				size_t i = (size_t)y * cols + x;
				if (o->bits == 8)
					((uint8_t *)px)[i] = (uint8_t)s;
				else
					((uint16_t *)px)[i] = (uint16_t)s;
			}
		dicom_slice s = {
		    .cols = cols,
		    .rows = fd[1],
		    .bits = o->bits,
		    .sign = o->sign,
		    .pixels = px,
		    .ipp = {-(f[0][3] + k * f[0][2]), -(f[1][3] + k * f[1][2]),
			    f[2][3] + k * f[2][2]},
		    .iop = {r[0], r[1], r[2], c[0], c[1], c[2]},
		    .spacing = {SP[l->src[1]], SP[l->src[0]]},
		    .slope = half ? o->slope * 2 : o->slope,
		    .intercept = o->intercept,
		    .series_uid = o->uid,
		    .description = o->description,
		    .series_number = o->number,
		    .instance = k + 1,
		    .window_center = o->wc,
		    .window_width = o->ww,
		};
		if (last && o->tilt_last) {
			/* 10 degrees about the normal */
			const double t = 10 * 3.14159265358979 / 180;
			for (int a = 0; a < 3; a++) {
				s.iop[a] = cos(t) * r[a] + sin(t) * c[a];
				s.iop[3 + a] = -sin(t) * r[a] + cos(t) * c[a];
			}
		}
		char path[600];
		/* Scrambled: the file names run in another order than the
		 * positions (and the listing order is the name order). */
		int n = o->shuffle ? (k * 7 + 3) % fd[2] : k;
		snprintf(path, sizeof path, "%s/%c%03d.dcm", dir,
			 o->uid[strlen(o->uid) - 1], n);
		assert_int_equal(dicom_write(path, &s), 0);
	}
	free(px);
	free(d);
}

static cb_volume *load_dir(const char *dir, const cb_load_options *opt)
{
	cb_volume *v = NULL;
	cb_error err = {0};
	int rc = cb_volume_load(dir, opt, &v, &err);
	if (rc)
		print_error("%s: %s\n", dir, err.message);
	assert_int_equal(rc, 0);
	return v;
}

static void refused(const char *dir, int code, const char *words,
		    const cb_load_options *opt)
{
	cb_volume *v = NULL;
	cb_error err = {0};
	int rc = cb_volume_load(dir, opt, &v, &err);
	if (rc != code || !strstr(err.message, words))
		print_error("%s: rc %d, '%s'; want %d '%s'\n", dir, rc,
			    err.message, code, words);
	assert_int_equal(rc, code);
	assert_null(v);
	assert_non_null(strstr(err.message, words));
	assert_non_null(strstr(err.message, dir));
}

static void assert_same_voxels(const cb_volume *a, const cb_volume *b)
{
	for (int i = 0; i < 3; i++)
		assert_int_equal(a->dims[i], b->dims[i]);
	for (int z = 0; z < a->dims[2]; z++)
		for (int y = 0; y < a->dims[1]; y++)
			assert_memory_equal(cb_volume_row((cb_volume *)a, y, z),
					    cb_volume_row((cb_volume *)b, y, z),
					    (size_t)a->dims[0]);
}

static void assert_same_render(const cb_volume *a, const cb_volume *b,
			       double az, double el)
{
	for (int i = 0; i < 2; i++) {
		cb_interp in = i ? CB_INTERP_LINEAR : CB_INTERP_NEAREST;
		uint8_t *x = render(a, az, el, in), *y = render(b, az, el, in);
		assert_memory_equal(x, y, (size_t)W * H * 3);
		free(x);
		free(y);
	}
}

/* The head as an axial (LPS), a sagittal-like permuted (SRA) and an
 * oblique series: the same bytes, affine, axes and images as the same
 * layout written as NIfTI. */
static void test_same_as_nifti(void **state)
{
	(void)state;
	struct {
		const layout *l;
		double deg;
		const char *dir, *nii, *file_axes;
	} cases[] = {
	    {&LPS, 0, "lps", "lps.nii", "LPS"},
	    {&SRA, 0, "sra", "sra.nii", "SRA"},
	    {&RAS, 20, "oblique", "oblique.nii", NULL},
	};
	double a[4][4];
	storage_affine(a);
	for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
		series_opts o = plain8();
		write_series(tpath(cases[i].dir), cases[i].l, cases[i].deg, &o);
		double f[4][4];
		file_affine(cases[i].l, cases[i].deg, f);
		write_nifti(tpath(cases[i].nii), cases[i].l, f, NULL);
		cb_volume *d = load_dir(tpath(cases[i].dir), NULL);
		cb_volume *n = load_dir(tpath(cases[i].nii), NULL);
		assert_string_equal(d->orientation_from, "dicom");
		assert_string_equal(d->name, cases[i].dir);
		assert_string_equal(d->axes, n->axes);
		assert_string_equal(d->file_axes, n->file_axes);
		if (cases[i].file_axes) {
			assert_string_equal(d->file_axes, cases[i].file_axes);
			assert_head_voxels(d);
			assert_affine(d, a, 1e-9);
		}
		assert_same_voxels(d, n);
		/* NIfTI headers hold floats */
		assert_affine(d, n->affine, 1e-4);
		assert_true(d->window_lo == 0 && d->window_hi == 255);
		assert_same_render(d, n, 0, 0);
		assert_same_render(d, n, 35, 20);
		cb_volume_free(d);
		cb_volume_free(n);
	}
}

/* Files named in another order than their positions load the same. */
static void test_shuffled(void **state)
{
	(void)state;
	series_opts o = plain8();
	o.shuffle = 1;
	write_series(tpath("shuffled"), &LPS, 0, &o);
	cb_volume *v = load_dir(tpath("shuffled"), NULL);
	assert_head_voxels(v);
	double a[4][4];
	storage_affine(a);
	assert_affine(v, a, 1e-9);
	cb_volume_free(v);
}

/* Rescale Slope/Intercept give the source values: stored 4 v with slope
 * 2, intercept -1024 is HU 8 v - 1024, so the window -1024..1016 (given,
 * or as Window Center/Width) maps the head back to its own bytes; slices
 * scaled differently (float path) give the same. */
static void test_rescale_hu(void **state)
{
	(void)state;
	series_opts o = plain8();
	o.bits = 16;
	o.sign = 1;
	o.mul = 4;
	o.slope = 2;
	o.intercept = -1024;
	write_series(tpath("hu"), &LPS, 0, &o);
	cb_load_options opt;
	cb_load_options_default(&opt);
	opt.window_set = 1;
	opt.window_lo = -1024;
	opt.window_hi = 1016;
	cb_volume *v = load_dir(tpath("hu"), &opt);
	assert_head_voxels(v);
	assert_int_equal(v->source_type, CB_TYPE_INT16);
	assert_true(v->window_lo == -1024 && v->window_hi == 1016);
	cb_volume_free(v);
	/* No window: the percentiles, in HU (the noise outside is 0..4,
	 * HU -1024..-992; the brightest voxel 250, HU 976). */
	v = load_dir(tpath("hu"), NULL);
	assert_true(v->window_lo >= -1024 && v->window_lo <= -992);
	assert_true(v->window_hi > 0 && v->window_hi <= 976);
	cb_volume_free(v);

	o.uid = "1.2.3.4.2";
	o.wc = -4;
	o.ww = 2040;
	write_series(tpath("hu-window"), &LPS, 0, &o);
	v = load_dir(tpath("hu-window"), NULL);
	assert_head_voxels(v);
	assert_true(v->window_lo == -1024 && v->window_hi == 1016);
	cb_volume_free(v);
	/* The caller's window wins over the file's. */
	opt.window_lo = -1024;
	opt.window_hi = 2 * 1016 + 1024;
	v = load_dir(tpath("hu-window"), &opt);
	assert_true(v->window_hi == 2 * 1016 + 1024);
	cb_volume_free(v);

	o.uid = "1.2.3.4.3";
	o.alt_scale = 1;
	write_series(tpath("hu-mixed"), &LPS, 0, &o);
	v = load_dir(tpath("hu-mixed"), NULL);
	assert_head_voxels(v);
	assert_int_equal(v->source_type, CB_TYPE_FLOAT32);
	cb_volume_free(v);
}

/* Each compressed copy (gdcmconv) loads to the raw series' bytes. */
static void test_transcoded(void **state)
{
	(void)state;
	if (system("gdcmconv --version >/dev/null 2>&1") != 0) {
		print_message("gdcmconv missing (libgdcm-tools): skipped\n");
		skip();
	}
	series_opts o = plain8();
	o.bits = 16;
	o.mul = 4;
	o.slope = 2;
	o.intercept = -1024;
	o.wc = -4;
	o.ww = 2040;
	write_series(tpath("raw"), &LPS, 0, &o);
	/* gdcmconv's option, and the transfer syntax it must give (all
	 * lossless by default). */
	const char *codecs[][2] = {
	    {"--jpeg", "1.2.840.10008.1.2.4.70"},
	    {"--rle", "1.2.840.10008.1.2.5"},
	    {"--jpegls", "1.2.840.10008.1.2.4.80"},
	    {"--j2k", "1.2.840.10008.1.2.4.90"},
	};
	for (size_t c = 0; c < sizeof codecs / sizeof codecs[0]; c++) {
		char dir[600], cmd[2048];
		snprintf(dir, sizeof dir, "%s/codec%zu", tmpdir, c);
		mkdir_p(dir);
		snprintf(cmd, sizeof cmd,
			 "cd %s/raw && for f in *.dcm; do gdcmconv %s $f %s/$f "
			 "|| exit 1; done && gdcmdump %s/1000.dcm | grep -q "
			 "'^(0002,0010) UI \\[%s'",
			 tmpdir, codecs[c][0], dir, dir, codecs[c][1]);
		if (system(cmd) != 0)
			print_error("%s: %s\n", codecs[c][0], cmd);
		assert_int_equal(system(cmd), 0);
		cb_volume *v = load_dir(dir, NULL);
		assert_head_voxels(v);
		assert_true(v->window_lo == -1024 && v->window_hi == 1016);
		cb_volume_free(v);
	}
	/* A compressed slice cut short: refused by the decoder. */
	char dir[600], cmd[2048];
	snprintf(dir, sizeof dir, "%s/codec1", tmpdir);
	snprintf(cmd, sizeof cmd, "truncate -s -200 %s/1008.dcm", dir);
	assert_int_equal(system(cmd), 0);
	refused(dir, CB_E_FORMAT, "1008.dcm", NULL);
}

/* The hostile corpus: each refused with what is wrong. */
static void test_hostile(void **state)
{
	(void)state;
	series_opts o = plain8();
	o.skip = 7;
	write_series(tpath("missing"), &LPS, 0, &o);
	refused(tpath("missing"), CB_E_FORMAT, "uneven slice gaps", NULL);
	refused(tpath("missing"), CB_E_FORMAT, "missing slice", NULL);

	o = plain8();
	o.cols_of_last = NX + 3;
	write_series(tpath("sizes"), &LPS, 0, &o);
	refused(tpath("sizes"), CB_E_FORMAT, "mixed sizes", NULL);

	o = plain8();
	o.tilt_last = 1;
	write_series(tpath("orient"), &LPS, 0, &o);
	refused(tpath("orient"), CB_E_FORMAT, "mixed orientations", NULL);

	o = plain8();
	write_series(tpath("dup"), &LPS, 0, &o);
	char cmd[2048];
	snprintf(cmd, sizeof cmd, "cp %s/dup/1003.dcm %s/dup/1003b.dcm", tmpdir,
		 tmpdir);
	assert_int_equal(system(cmd), 0);
	refused(tpath("dup"), CB_E_FORMAT, "same position", NULL);

	o = plain8();
	o.bits = 16;
	write_series(tpath("trunc"), &LPS, 0, &o);
	snprintf(cmd, sizeof cmd, "truncate -s -100 %s/trunc/1005.dcm", tmpdir);
	assert_int_equal(system(cmd), 0);
	refused(tpath("trunc"), CB_E_FORMAT, "truncated pixel data", NULL);
	refused(tpath("trunc"), CB_E_FORMAT, "1005.dcm", NULL);

	/* Cut inside its file meta header, a file makes GDCM (built with
	 * its assertions, as Debian's is) abort: the reader process dies,
	 * the loader reports it with the file, and lives on. */
	o = plain8();
	write_series(tpath("abort"), &LPS, 0, &o);
	snprintf(cmd, sizeof cmd, "truncate -s 150 %s/abort/1003.dcm", tmpdir);
	assert_int_equal(system(cmd), 0);
	refused(tpath("abort"), CB_E_FORMAT, "GDCM crashed", NULL);
	refused(tpath("abort"), CB_E_FORMAT, "reading 1003.dcm", NULL);
	cb_dicom_series ls[1];
	int nls = -1;
	cb_error lerr = {0};
	assert_int_equal(cb_dicom_list(tpath("abort"), ls, 1, &nls, &lerr),
			 CB_E_FORMAT);
	assert_non_null(strstr(lerr.message, "GDCM crashed"));

	/* 2^31 pixels claimed by 8 small files: 16384 x 16384 x 8. Refused
	 * from the headers: nothing is allocated through the allocator. */
	mkdir_p(tpath("huge"));
	uint16_t px[16] = {0};
	for (int k = 0; k < 8; k++) {
		dicom_slice s = {.cols = 4,
				 .rows = 4,
				 .bits = 16,
				 .pixels = px,
				 .ipp = {0, 0, k},
				 .iop = {1, 0, 0, 0, 1, 0},
				 .spacing = {1, 1},
				 .slope = 1,
				 .series_uid = "1.2.3.9",
				 .series_number = 9,
				 .instance = k};
		char path[600];
		snprintf(path, sizeof path, "%s/huge/h%d.dcm", tmpdir, k);
		assert_int_equal(dicom_write(path, &s), 0);
		assert_int_equal(dicom_set_us(path, 0x0028, 0x0010, 16384), 0);
		assert_int_equal(dicom_set_us(path, 0x0028, 0x0011, 16384), 0);
	}
	failing_allocator fa = {
	    {failing_allocator_alloc, failing_allocator_free, &fa}, 0, -1, 0};
	cb_load_options opt;
	cb_load_options_default(&opt);
	opt.alloc = &fa.base;
	refused(tpath("huge"), CB_E_FORMAT, "truncated pixel data", &opt);
	refused(tpath("huge"), CB_E_FORMAT, "16384 x 16384", &opt);
	assert_int_equal(fa.count, 0);
	/* ... and past the budget when one is set, before the files. */
	opt.max_bytes = 1 << 30;
	refused(tpath("huge"), CB_E_TOO_LARGE, "more than the", &opt);
	assert_int_equal(fa.count, 0);
	/* Past the per-axis limit. */
	for (int k = 0; k < 8; k++) {
		char path[600];
		snprintf(path, sizeof path, "%s/huge/h%d.dcm", tmpdir, k);
		assert_int_equal(dicom_set_us(path, 0x0028, 0x0010, 65535), 0);
	}
	refused(tpath("huge"), CB_E_TOO_LARGE, "over the limit", &opt);
	assert_int_equal(fa.count, 0);

	/* No DICOM at all. */
	mkdir_p(tpath("none"));
	FILE *f = fopen(tpath("none/readme"), "w");
	assert_non_null(f);
	fputs("not an image\n", f);
	fclose(f);
	refused(tpath("none"), CB_E_INVALID, "no DICOM image", NULL);
}

/* A DICOMDIR (gdcmgendir) beside its DICOM/ tree: the tree is the one
 * series, the DICOMDIR itself skipped. */
static void test_dicomdir(void **state)
{
	(void)state;
	if (system("gdcmgendir --version >/dev/null 2>&1") != 0) {
		print_message("gdcmgendir missing (libgdcm-tools): skipped\n");
		skip();
	}
	mkdir_p(tpath("cd"));
	mkdir_p(tpath("cd/DICOM"));
	series_opts o = plain8();
	write_series(tpath("cd/DICOM/ST1"), &LPS, 0, &o);
	/* gdcmgendir takes explicit VR files only, with 8.3 names */
	char cmd[2048];
	snprintf(cmd, sizeof cmd,
		 "cd %s/cd/DICOM/ST1 && for f in *.dcm; do gdcmconv -X $f "
		 "IM${f%%.dcm} && rm $f || exit 1; done && cd %s/cd && "
		 "gdcmgendir -i DICOM -o DICOMDIR -r >/dev/null 2>&1 && "
		 "gdcmdump DICOMDIR | grep -q 'Referenced File ID'",
		 tmpdir, tmpdir);
	assert_int_equal(system(cmd), 0);
	cb_volume *v = load_dir(tpath("cd"), NULL);
	assert_head_voxels(v);
	assert_string_equal(v->name, "cd");
	cb_volume_free(v);
}

/* Two series in one directory: two volumes, named by their
 * descriptions (a clash gets a suffix, none: the number); the directory
 * alone is ambiguous. The server's catalog lists both. */
static void test_two_series(void **state)
{
	(void)state;
	series_opts o = plain8();
	mkdir_p(tpath("vols"));
	o.uid = "1.2.3.5.1";
	o.description = "T1 axial (fast)";
	o.number = 3;
	write_series(tpath("vols/two"), &LPS, 0, &o);
	o.uid = "1.2.3.5.2";
	o.number = 4;
	write_series(tpath("vols/two"), &SRA, 0, &o);
	o.uid = "1.2.3.5.3";
	o.description = NULL;
	o.number = 7;
	write_series(tpath("vols/two"), &LPS, 20, &o);

	cb_dicom_series s[4];
	int n = 0;
	cb_error err = {0};
	assert_int_equal(cb_dicom_list(tpath("vols/two"), s, 4, &n, &err), 0);
	assert_int_equal(n, 3);
	assert_string_equal(s[0].name, "T1_axial_fast");
	assert_string_equal(s[1].name, "T1_axial_fast-2");
	assert_string_equal(s[2].name, "series-7");
	assert_string_equal(s[0].uid, "1.2.3.5.1");
	assert_int_equal(s[1].number, 4);
	assert_int_equal(s[0].files, NZ);
	refused(tpath("vols/two"), CB_E_INVALID, "3 DICOM series", NULL);
	for (int i = 0; i < 2; i++) {
		cb_volume *v = NULL;
		assert_int_equal(cb_dicom_load(tpath("vols/two"), s[i].uid,
					       NULL, NULL, &v, &err),
				 0);
		assert_string_equal(v->name, s[i].name);
		assert_head_voxels(v);
		cb_volume_free(v);
	}

	/* The catalog: a NIfTI beside the directory, and the three
	 * series. */
	double f[4][4];
	file_affine(&RAS, 0, f);
	write_nifti(tpath("vols/head.nii"), &RAS, f, NULL);
	catalog *c = NULL;
	char e[256];
	assert_int_equal(
	    catalog_load(&c, tpath("vols"), NULL, NULL, e, sizeof e), 0);
	catalog_counts cn;
	catalog_each(c, NULL, NULL, &cn);
	assert_int_equal(cn.files, 4);
	assert_int_equal(cn.loaded, 4);
	const char *names[] = {"head", "T1_axial_fast", "T1_axial_fast-2",
			       "series-7"};
	for (int i = 0; i < 4; i++) {
		catalog_entry *ce = catalog_acquire(c, names[i]);
		if (!ce)
			print_error("no volume %s\n", names[i]);
		assert_non_null(ce);
		if (i < 3)
			assert_head_voxels(ce->vol);
		catalog_release(ce);
	}
	catalog_free(c);
}

/* The real MRI ch2 (volumes/ch2.nii.gz, when there) written as an axial
 * series from its own voxels and sform: the same bytes and the same
 * image at az 0 as the NIfTI. */
static void test_ch2(void **state)
{
	(void)state;
	const char *src = getenv("CUBOID_CH2");
	if (!src)
		src = "volumes/ch2.nii.gz";
	if (access(src, R_OK) != 0) {
		print_message("%s missing: skipped\n", src);
		skip();
	}
	nifti_image *nim = nifti_image_read(src, 1);
	assert_non_null(nim);
	assert_int_equal(nim->datatype, DT_UINT8);
	const int nx = nim->nx, ny = nim->ny, nz = nim->nz;
	double f[4][4];
	for (int r = 0; r < 4; r++)
		for (int c = 0; c < 4; c++)
			f[r][c] = nim->sform_code > 0 ? nim->sto_xyz.m[r][c]
						      : nim->qto_xyz.m[r][c];
	double r[3], c[3];
	lps_dir(f, 0, r);
	lps_dir(f, 1, c);
	mkdir_p(tpath("ch2"));
	for (int k = 0; k < nz; k++) {
		dicom_slice s = {
		    .cols = nx,
		    .rows = ny,
		    .bits = 8,
		    .pixels = (uint8_t *)nim->data + (size_t)k * nx * ny,
		    .ipp = {-(f[0][3] + k * f[0][2]), -(f[1][3] + k * f[1][2]),
			    f[2][3] + k * f[2][2]},
		    .iop = {r[0], r[1], r[2], c[0], c[1], c[2]},
		    .spacing = {sqrt(f[0][1] * f[0][1] + f[1][1] * f[1][1] +
				     f[2][1] * f[2][1]),
				sqrt(f[0][0] * f[0][0] + f[1][0] * f[1][0] +
				     f[2][0] * f[2][0])},
		    .slope = 1,
		    .series_uid = "1.2.3.6",
		    .description = "ch2",
		    .series_number = 1,
		    .instance = k + 1,
		};
		char path[600];
		snprintf(path, sizeof path, "%s/ch2/%03d.dcm", tmpdir, k);
		assert_int_equal(dicom_write(path, &s), 0);
	}
	nifti_image_free(nim);
	cb_volume *n = load_dir(src, NULL);
	cb_volume *d = load_dir(tpath("ch2"), NULL);
	assert_same_voxels(d, n);
	assert_string_equal(d->axes, n->axes);
	assert_affine(d, n->affine, 1e-4);
	assert_same_render(d, n, 0, 0);
	cb_volume_free(d);
	cb_volume_free(n);
}

/* The slices are written superior first along the normal of LAS's IOP
 * (L x A points inferior): sorted by position, storage z is the slice
 * axis flipped. */

/* A slab load of [lo, hi) against the whole load cut by
 * cb_volume_keep_slices: the same slices held, window, affine, axes and
 * bytes in every row held (borders included); the memfd of the slab held
 * `want` slices of `slice` bytes (0: not checked). */
static void check_dicom_slab(const char *dir, const cb_load_options *base,
			     int lo, int hi, size_t slice, int want)
{
	cb_load_options o = base ? *base : (cb_load_options){0};
	if (!base)
		cb_load_options_default(&o);
	size_t whole = 0, held = 0;
	o.slices_set = 0;
	o.decoded_bytes = &whole;
	cb_volume *c = load_dir(dir, &o);
	o.slices_set = 1;
	o.slice_lo = lo;
	o.slice_hi = hi;
	o.decoded_bytes = &held;
	cb_volume *v = load_dir(dir, &o);
	cb_error err = {0};
	assert_int_equal(cb_volume_keep_slices(c, lo, hi, &err), CB_OK);
	assert_int_equal(v->slab, 1);
	assert_same_slab(v, c, dir, lo, hi);
	assert_int_equal(v->source_type, c->source_type);
	/* The memory claim: the reader decoded the slab's slices alone
	 * (whole: every slice, for an in-plane storage z). */
	assert_int_equal(whole, slice * (size_t)NZ);
	if (want) {
		/* want of NZ slices: a slab of 1 holds 1/18 of the whole */
		assert_int_equal(held, slice * (size_t)want);
		assert_true(held * (size_t)NZ <= whole * (size_t)want);
		assert_true(held < whole);
	} else {
		assert_int_equal(held, whole);
	}
	int dims[3];
	assert_int_equal(cb_volume_probe(dir, &o, dims, &err), CB_OK);
	cb_volume *w = load_dir(dir, NULL);
	assert_memory_equal(dims, w->dims, sizeof dims);
	cb_volume_free(w);
	cb_volume_free(v);
	cb_volume_free(c);
}

/* Slab loads (cb_load_options.slices_set) of a series decode only the
 * slices that hold the slab: uint8, int16 with Rescale Slope/Intercept
 * and without a window (the whole series' percentiles, computed slice
 * by slice), with Window Center/Width, slices scaled differently
 * (float32), files in scrambled order, the slice axis straight (LPS) or
 * flipped (LAS); the first, a middle and the last slab of a 3-way split
 * with a halo of 2, one slice, the first slice: the whole load's bytes.
 * SRA (storage z from an in-plane axis) decodes every slice and gives
 * the same bytes. Errors stay those of a whole load. */
static void test_slab(void **state)
{
	(void)state;
	static const struct {
		int lo, hi, want; /* want: the slices decoded */
	} ranges[] = {
	    {-2, 8, 8}, {4, 14, 10}, {10, 20, 8}, {9, 10, 1}, {0, 1, 1}};
	struct {
		const char *dir;
		const layout *l;
		int bits, wc, alt, shuffle;
	} cases[] = {
	    {"slab-u8", &LPS, 8, 0, 0, 1},
	    {"slab-u8-flip", &LAS, 8, 0, 0, 0},
	    {"slab-hu", &LPS, 16, 0, 0, 1},
	    {"slab-hu-flip", &LAS, 16, 0, 0, 1},
	    {"slab-hu-wc", &LAS, 16, 1, 0, 0},
	    {"slab-hu-mixed", &LPS, 16, 0, 1, 1},
	    {"slab-sra", &SRA, 16, 0, 0, 0},
	};
	for (size_t i = 0; i < sizeof cases / sizeof cases[0]; i++) {
		series_opts o = plain8();
		char uid[32];
		snprintf(uid, sizeof uid, "1.2.3.9.%zu", i + 1);
		o.uid = uid;
		o.shuffle = cases[i].shuffle;
		size_t slice = (size_t)NX * NY;
		if (cases[i].bits == 16) {
			o.bits = 16;
			o.sign = 1;
			o.mul = 4;
			o.slope = 2;
			o.intercept = -1024;
			o.alt_scale = cases[i].alt;
			slice *= cases[i].alt ? 4 : 2;
		}
		if (cases[i].wc) {
			o.wc = -4;
			o.ww = 1000;
		}
		write_series(tpath(cases[i].dir), cases[i].l, 0, &o);
		const int sra = cases[i].l == &SRA;
		for (size_t r = 0; r < sizeof ranges / sizeof ranges[0]; r++)
			check_dicom_slab(tpath(cases[i].dir), NULL,
					 ranges[r].lo, ranges[r].hi, slice,
					 sra ? 0 : ranges[r].want);
		/* the caller's window */
		cb_load_options w;
		cb_load_options_default(&w);
		w.window_set = 1;
		w.window_lo = -900;
		w.window_hi = 300;
		check_dicom_slab(tpath(cases[i].dir), &w, 4, 14, slice,
				 sra ? 0 : 10);
	}
	/* a slab refuses a broken series as the whole load does */
	cb_load_options so;
	cb_load_options_default(&so);
	so.slices_set = 1;
	so.slice_lo = 0;
	so.slice_hi = 3;
	series_opts o = plain8();
	o.uid = "1.2.3.9.20";
	o.skip = 12;
	write_series(tpath("slab-missing"), &LPS, 0, &o);
	refused(tpath("slab-missing"), CB_E_FORMAT, "missing slice", &so);
	int dims[3];
	cb_error err = {0};
	assert_int_equal(
	    cb_volume_probe(tpath("slab-missing"), &so, dims, &err),
	    CB_E_FORMAT);
	assert_non_null(strstr(err.message, "missing slice"));
	o = plain8();
	o.uid = "1.2.3.9.21";
	o.cols_of_last = NX + 3;
	write_series(tpath("slab-sizes"), &LPS, 0, &o);
	refused(tpath("slab-sizes"), CB_E_FORMAT, "mixed sizes", &so);
	assert_int_equal(cb_volume_probe(tpath("slab-sizes"), &so, dims, &err),
			 CB_E_FORMAT);
	assert_non_null(strstr(err.message, "mixed sizes"));
}

static int group_setup(void **state)
{
	(void)state;
	return test_tmpdir_make(tmpdir, sizeof tmpdir, "dicom");
}

static int group_teardown(void **state)
{
	(void)state;
	return test_tmpdir_remove(tmpdir);
}

int main(void)
{
	const struct CMUnitTest tests[] = {
	    cmocka_unit_test(test_same_as_nifti),
	    cmocka_unit_test(test_shuffled),
	    cmocka_unit_test(test_rescale_hu),
	    cmocka_unit_test(test_transcoded),
	    cmocka_unit_test(test_hostile),
	    cmocka_unit_test(test_dicomdir),
	    cmocka_unit_test(test_two_series),
	    cmocka_unit_test(test_slab),
	    cmocka_unit_test(test_ch2),
	};
	return cmocka_run_group_tests(tests, group_setup, group_teardown);
}
