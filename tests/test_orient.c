/*
 * test_orient.c - volumes placed in the world from their metadata.
 *
 * One asymmetric head (LPS storage order, anisotropic spacing) is written
 * in several axis orders and flips, each with the affine that puts it at
 * the same place in the world: NIfTI with an sform (right-anterior-
 * superior, x flipped, axes permuted), NIfTI with a qform only, NRRD in
 * left-posterior-superior and permuted right-anterior-superior spaces,
 * all with nifticlib's and teem's own writers. Every one must load to
 * the same voxel bytes, the same spacing and the same affine as the head
 * built in memory, and render the same image bytes. An oblique file (20
 * degrees about the superior axis) renders as the upright head seen 20
 * degrees further round; broken affines are refused.
 */
#include <stdarg.h>
#include <stddef.h>
#include <setjmp.h>
#include <stdint.h>
#include <cmocka.h>

#include "cuboid.h"
#include "head.h"
#include "tmpdir.h"

#include <math.h>
#include <nifti1_io.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>
#include <teem/nrrd.h>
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

/* Writes name as NRRD with teem, in the given space (LPS or RAS), its
 * directions and origin from f (which is RAS). */
static void write_nrrd(const char *name, const layout *l, double f[4][4],
		       int space)
{
	int fd[3];
	uint8_t *d = file_voxels(l, fd);
	Nrrd *n = nrrdNew();
	assert_int_equal(nrrdWrap_va(n, d, nrrdTypeUChar, 3, (size_t)fd[0],
				     (size_t)fd[1], (size_t)fd[2]),
			 0);
	assert_int_equal(nrrdSpaceSet(n, space), 0);
	const double sx = space == nrrdSpaceLeftPosteriorSuperior ? -1 : 1;
	double dir[3][NRRD_SPACE_DIM_MAX], org[NRRD_SPACE_DIM_MAX];
	for (int w = 0; w < 3; w++) {
		double s = w < 2 ? sx : 1;
		for (int c = 0; c < 3; c++)
			dir[c][w] = s * f[w][c];
		org[w] = s * f[w][3];
	}
	nrrdAxisInfoSet_va(n, nrrdAxisInfoSpaceDirection, dir[0], dir[1],
			   dir[2]);
	assert_int_equal(nrrdSpaceOriginSet(n, org), 0);
	NrrdIoState *nio = nrrdIoStateNew();
	nio->encoding = nrrdEncodingRaw;
	assert_int_equal(nrrdSave(tpath(name), n, nio), 0);
	nrrdIoStateNix(nio);
	nrrdNix(n);
	free(d);
}

static cb_volume *load(const char *name)
{
	cb_volume *v = NULL;
	cb_error err = {0};
	int rc = cb_volume_load(tpath(name), NULL, &v, &err);
	if (rc)
		print_error("%s: %s\n", name, err.message);
	assert_int_equal(rc, 0);
	return v;
}

static void load_refused(const char *name, const char *words)
{
	cb_volume *v = NULL;
	cb_error err = {0};
	int rc = cb_volume_load(tpath(name), NULL, &v, &err);
	if (rc == 0 || !strstr(err.message, words))
		print_error("%s: rc %d, '%s'; want '%s'\n", name, rc,
			    err.message, words);
	assert_int_equal(rc, CB_E_FORMAT);
	assert_null(v);
	assert_non_null(strstr(err.message, words));
	assert_non_null(strstr(err.message, name));
}

/* Loads name, which must hold the head placed by `from`. */
static cb_volume *load_head(const char *name, const char *from)
{
	cb_volume *v = load(name);
	assert_string_equal(v->orientation_from, from);
	assert_head_voxels(v);
	return v;
}

static const double VIEWS[][2] = {
    {0, 0}, {90, 0}, {35, 20}, {200, -40}, {0, 90}};

/* Every layout loads to the head's bytes, affine and images. */
static void test_same_head_every_layout(void **state)
{
	(void)state;
	double f[4][4], a[4][4];
	storage_affine(a);
	struct {
		const char *name, *file_axes, *from;
	} files[] = {
	    {"ras.nii", "RAS", "sform"},      {"las.nii.gz", "LAS", "sform"},
	    {"sra.nii", "SRA", "sform"},      {"sra-q.nii", "SRA", "qform"},
	    {"las-q.nii", "LAS", "qform"},    {"lps.nrrd", "LPS", "space"},
	    {"sra-ras.nrrd", "SRA", "space"},
	};
	file_affine(&RAS, 0, f);
	write_nifti(tpath("ras.nii"), &RAS, f, NULL);
	file_affine(&LAS, 0, f);
	write_nifti(tpath("las.nii.gz"), &LAS, f, NULL);
	write_nifti(tpath("las-q.nii"), &LAS, NULL, f);
	file_affine(&SRA, 0, f);
	write_nifti(tpath("sra.nii"), &SRA, f, NULL);
	write_nifti(tpath("sra-q.nii"), &SRA, NULL, f);
	write_nrrd("sra-ras.nrrd", &SRA, f, nrrdSpaceRightAnteriorSuperior);
	file_affine(&LPS, 0, f);
	write_nrrd("lps.nrrd", &LPS, f, nrrdSpaceLeftPosteriorSuperior);

	cb_volume *plain = head_volume();
	assert_string_equal(plain->axes, "LPS");
	assert_string_equal(plain->orientation_from, "none");
	uint8_t *want[5][2];
	for (int k = 0; k < 5; k++)
		for (int i = 0; i < 2; i++)
			want[k][i] =
			    render(plain, VIEWS[k][0], VIEWS[k][1],
				   i ? CB_INTERP_LINEAR : CB_INTERP_NEAREST);
	for (size_t fi = 0; fi < sizeof files / sizeof files[0]; fi++) {
		cb_volume *v = load(files[fi].name);
		assert_head_voxels(v);
		assert_string_equal(v->axes, "LPS");
		assert_string_equal(v->file_axes, files[fi].file_axes);
		assert_string_equal(v->orientation_from, files[fi].from);
		/* the same place in the world (floats in NIfTI headers) */
		assert_affine(v, a, 1e-5);
		for (int k = 0; k < 5; k++)
			for (int i = 0; i < 2; i++) {
				uint8_t *img = render(
				    v, VIEWS[k][0], VIEWS[k][1],
				    i ? CB_INTERP_LINEAR : CB_INTERP_NEAREST);
				if (memcmp(img, want[k][i],
					   (size_t)W * H * 3) != 0) {
					print_error("%s: view %d differs\n",
						    files[fi].name, k);
					fail();
				}
				free(img);
			}
		cb_volume_free(v);
	}
	for (int k = 0; k < 5; k++)
		for (int i = 0; i < 2; i++)
			free(want[k][i]);
	cb_volume_free(plain);
}

/* Centre of the pixels an isosurface at iso lights, in pixels from the
 * image centre (x right, y up), the samples cropped to storage y in
 * [y0, y1). */
static void lit_centre(const cb_volume *v, double az, double el, double iso,
		       int y0, int y1, double *cx, double *cy)
{
	cb_render_params p = view(az, el);
	p.blend = CB_BLEND_ISO;
	p.iso = iso;
	const int crop[6] = {0, NX, y0, y1, 0, NZ};
	memcpy(p.crop, crop, sizeof crop);
	static uint8_t rgb[W * H * 3];
	assert_int_equal(cb_render(v, &p, NULL, rgb, NULL, NULL), 0);
	double sx = 0, sy = 0;
	int n = 0;
	for (int y = 0; y < H; y++)
		for (int x = 0; x < W; x++)
			if (rgb[(y * W + x) * 3] || rgb[(y * W + x) * 3 + 1]) {
				sx += x + 0.5 - 0.5 * W;
				sy += 0.5 * H - (y + 0.5);
				n++;
			}
	assert_true(n > 10);
	*cx = sx / n;
	*cy = sy / n;
}

/* The documented convention, through a right-anterior-superior NIfTI
 * file: az 0 is the anterior view (the patient's left ear on the image's
 * right, above the middle), 180 the posterior (the ear on the left), 90
 * the patient's left (the nose, anterior, on the image's left), 270 the
 * right (the nose on the right), el 90 from above (the nose at the
 * bottom, the ear on the right). */
static void test_camera_convention(void **state)
{
	(void)state;
	double f[4][4];
	file_affine(&RAS, 0, f);
	write_nifti(tpath("conv.nii"), &RAS, f, NULL);
	cb_volume *v = load("conv.nii");
	double cx, cy;
	lit_centre(v, 0, 0, 245, 0, NY, &cx, &cy); /* the ear alone */
	assert_true(cx > 5 && cy > 1);
	lit_centre(v, 180, 0, 245, 0, NY, &cx, &cy);
	assert_true(cx < -5 && cy > 1);
	lit_centre(v, 0, 90, 245, 0, NY, &cx, &cy);
	assert_true(cx > 5);
	lit_centre(v, 90, 0, 195, 0, 5, &cx, &cy); /* the nose alone */
	assert_true(cx < -5);
	lit_centre(v, 270, 0, 195, 0, 5, &cx, &cy);
	assert_true(cx > 5);
	lit_centre(v, 0, 90, 195, 0, 5, &cx, &cy);
	assert_true(cy < -5 && fabs(cx) < 2);
	cb_volume_free(v);
}

/* Oblique: the head turned 20 degrees about the superior axis, seen from
 * az a, is the upright head seen from az a - 20 (within the rounding of
 * a float header and of another orbit's trigonometry), and not the
 * upright head from az a. */
static void test_oblique(void **state)
{
	(void)state;
	double f[4][4];
	file_affine(&RAS, 20, f);
	write_nifti(tpath("oblique.nii"), &RAS, f, NULL);
	cb_volume *v = load("oblique.nii");
	assert_head_voxels(v); /* 20 degrees: still closest to LPS */
	assert_string_equal(v->axes, "LPS");
	double a[4][4];
	file_affine(&LPS, 20, a); /* the storage affine, turned */
	assert_affine(v, a, 1e-5);
	cb_volume *plain = head_volume();
	const double azs[] = {0, 50, 110, 250};
	for (size_t k = 0; k < sizeof azs / sizeof azs[0]; k++) {
		uint8_t *img = render(v, azs[k], 15, CB_INTERP_LINEAR);
		uint8_t *turned =
		    render(plain, azs[k] - 20, 15, CB_INTERP_LINEAR);
		uint8_t *upright = render(plain, azs[k], 15, CB_INTERP_LINEAR);
		long sum = 0, sum_up = 0;
		int worst = 0, off = 0;
		for (int i = 0; i < W * H * 3; i++) {
			int d = abs(img[i] - turned[i]);
			sum += d;
			worst = d > worst ? d : worst;
			off += d > 1;
			sum_up += abs(img[i] - upright[i]);
		}
		const double n = W * H * 3;
		print_message("oblique az %g: mean %.4f max %d off %d; "
			      "unturned mean %.3f\n",
			      azs[k], sum / n, worst, off, sum_up / n);
		assert_true(sum / n < 0.05);
		assert_true(worst <= 8);
		assert_true(off <= W * H * 3 / 200);
		assert_true(sum_up / n > 1.0);
		free(img);
		free(turned);
		free(upright);
	}
	cb_volume_free(plain);
	cb_volume_free(v);
}

/* Broken affines are refused, saying so; a sheared sform gives way to
 * the qform. */
static void test_refused(void **state)
{
	(void)state;
	double f[4][4];
	file_affine(&RAS, 0, f);
	f[1][2] = NAN;
	write_nifti(tpath("nan.nii"), &RAS, f, NULL);
	load_refused("nan.nii", "sform affine is not finite");

	file_affine(&RAS, 0, f);
	for (int r = 0; r < 3; r++)
		f[r][2] = 2 * f[r][0]; /* k along i */
	write_nifti(tpath("singular.nii"), &RAS, f, NULL);
	load_refused("singular.nii", "sform affine is singular");

	file_affine(&RAS, 0, f);
	f[0][1] = 0.3; /* j leans toward x */
	write_nifti(tpath("sheared.nii"), &RAS, f, NULL);
	load_refused("sheared.nii", "sform affine is sheared");

	/* ... unless a qform says where the head is. */
	double q[4][4];
	file_affine(&RAS, 0, q);
	write_nifti(tpath("sheared-q.nii"), &RAS, f, q);
	cb_volume_free(load_head("sheared-q.nii", "qform"));

	file_affine(&LPS, 0, f);
	for (int r = 0; r < 3; r++)
		f[r][1] = f[r][0]; /* j along i */
	write_nrrd("singular.nrrd", &LPS, f, nrrdSpaceLeftPosteriorSuperior);
	load_refused("singular.nrrd", "space directions affine is singular");

	file_affine(&LPS, 0, f);
	f[2][0] = INFINITY;
	write_nrrd("inf.nrrd", &LPS, f, nrrdSpaceLeftPosteriorSuperior);
	cb_volume *w = NULL;
	cb_error err = {0};
	/* teem itself may refuse to read an infinite direction back */
	assert_int_not_equal(cb_volume_load(tpath("inf.nrrd"), NULL, &w, &err),
			     0);
	assert_null(w);
}

/* The sform wins over a qform that says otherwise; a file with neither
 * has no orientation: LPS as stored, its voxels in the file's order. */
static void test_precedence(void **state)
{
	(void)state;
	double f[4][4], q[4][4], a[4][4];
	file_affine(&RAS, 0, f);
	file_affine(&RAS, 90, q);
	write_nifti(tpath("both.nii"), &RAS, f, q);
	cb_volume *v = load_head("both.nii", "sform");
	storage_affine(a);
	assert_affine(v, a, 1e-5);
	cb_volume_free(v);

	/* no codes: the LPS head's own order, pixdim's spacing */
	file_affine(&LPS, 0, f);
	write_nifti(tpath("nocodes.nii"), &LPS, f, NULL);
	nifti_image *nim = nifti_image_read(tpath("nocodes.nii"), 1);
	assert_non_null(nim);
	nim->sform_code = 0;
	nifti_image_write(nim);
	nifti_image_free(nim);
	v = load_head("nocodes.nii", "none");
	assert_string_equal(v->file_axes, "LPS");
	cb_volume_free(v);
}

static int group_setup(void **state)
{
	(void)state;
	return test_tmpdir_make(tmpdir, sizeof tmpdir, "orient");
}

static int group_teardown(void **state)
{
	(void)state;
	return test_tmpdir_remove(tmpdir);
}

int main(void)
{
	const struct CMUnitTest tests[] = {
	    cmocka_unit_test(test_same_head_every_layout),
	    cmocka_unit_test(test_camera_convention),
	    cmocka_unit_test(test_oblique),
	    cmocka_unit_test(test_refused),
	    cmocka_unit_test(test_precedence),
	};
	return cmocka_run_group_tests(tests, group_setup, group_teardown);
}
