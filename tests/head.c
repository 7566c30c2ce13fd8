/*
 * head.c - the synthetic head of head.h.
 */
#include <stdarg.h>
#include <stddef.h>
#include <setjmp.h>
#include <stdint.h>
#include <cmocka.h>

#include "head.h"

#include <math.h>
#include <nifti1_io.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* The head: storage order LPS (x toward the patient's left, y
 * posterior, z superior). */
const int N[3] = {NX, NY, NZ};
const double SP[3] = {1.0, 1.5, 2.0};
/* Where the head lies: world (RAS+ mm) = A * (x, y, z, 1). */
const double T[3] = {12.5, -30.0, 7.0};

uint8_t head(int x, int y, int z)
{
	double dx = (x - 9.5) / 9.0, dy = (y - 11.5) / 11.0,
	       dz = (z - 8.5) / 8.0;
	double r2 = dx * dx + dy * dy + dz * dz;
	if (r2 > 1.0)
		return (uint8_t)((x * 7 + y * 3 + z) % 5); /* noise outside */
	int v = 60 + 5 * z + 2 * x;
	if (y < 5 && x >= 8 && x <= 11 && z > 6 && z < 12)
		return 200; /* the nose: anterior, middle */
	if (x > 15 && y > 9 && y < 14 && z > 8 && z < 13)
		return 250; /* the left ear: left, upper */
	return (uint8_t)(v > 190 ? 190 : v);
}

/* A = diag(-sx, -sy, sz) with origin T: the storage affine. */
void storage_affine(double a[4][4])
{
	memset(a, 0, 16 * sizeof a[0][0]);
	a[0][0] = -SP[0];
	a[1][1] = -SP[1];
	a[2][2] = SP[2];
	for (int r = 0; r < 3; r++)
		a[r][3] = T[r];
	a[3][3] = 1;
}

const layout RAS = {{0, 1, 2}, {1, 1, 0}};
const layout LAS = {{0, 1, 2}, {0, 1, 0}};
const layout SRA = {{2, 0, 1}, {0, 1, 1}};
const layout LPS = {{0, 1, 2}, {0, 0, 0}};

/* The file's voxels (x fastest) and dims. */
uint8_t *file_voxels(const layout *l, int fd[3])
{
	for (int c = 0; c < 3; c++)
		fd[c] = N[l->src[c]];
	uint8_t *d = malloc((size_t)NX * NY * NZ);
	assert_non_null(d);
	size_t n = 0;
	int i[3];
	for (i[2] = 0; i[2] < fd[2]; i[2]++)
		for (i[1] = 0; i[1] < fd[1]; i[1]++)
			for (i[0] = 0; i[0] < fd[0]; i[0]++) {
				int s[3];
				for (int c = 0; c < 3; c++)
					s[l->src[c]] =
					    l->rev[c] ? fd[c] - 1 - i[c] : i[c];
				d[n++] = head(s[0], s[1], s[2]);
			}
	return d;
}

/* The file's affine: the same world place as storage_affine, turned by
 * deg degrees about the superior axis (counter-clockwise seen from
 * above). */
void file_affine(const layout *l, double deg, double f[4][4])
{
	double a[4][4];
	storage_affine(a);
	memset(f, 0, 16 * sizeof f[0][0]);
	for (int r = 0; r < 3; r++) {
		f[r][3] = a[r][3];
		for (int c = 0; c < 3; c++) {
			double col = a[r][l->src[c]];
			f[r][c] = l->rev[c] ? -col : col;
			if (l->rev[c])
				f[r][3] += (N[l->src[c]] - 1) * col;
		}
	}
	f[3][3] = 1;
	const double t = deg * 3.14159265358979323846 / 180.0;
	const double ct = cos(t), st = sin(t);
	for (int c = 0; c < 4; c++) {
		double x = f[0][c], y = f[1][c];
		f[0][c] = ct * x - st * y;
		f[1][c] = st * x + ct * y;
	}
}

/* The head as the library's plain volume: no orientation (LPS). */
cb_volume *head_volume(void)
{
	cb_volume *v;
	assert_int_equal(cb_volume_create(&v, N, SP, 0, NULL, NULL), 0);
	for (int z = 0; z < NZ; z++)
		for (int y = 0; y < NY; y++) {
			uint8_t *row = cb_volume_row(v, y, z);
			for (int x = 0; x < NX; x++)
				row[x] = head(x, y, z);
		}
	assert_int_equal(cb_volume_finish(v, NULL), 0);
	return v;
}

/* Same dims, spacing and voxel bytes as the head. */
void assert_head_voxels(const cb_volume *v)
{
	for (int a = 0; a < 3; a++) {
		assert_int_equal(v->dims[a], N[a]);
		assert_true(fabs(v->spacing[a] - SP[a]) < 1e-6);
	}
	for (int z = 0; z < NZ; z++)
		for (int y = 0; y < NY; y++)
			for (int x = 0; x < NX; x++)
				if (cb_volume_voxel(v, x, y, z) !=
				    head(x, y, z)) {
					print_error("voxel %d,%d,%d\n", x, y,
						    z);
					fail();
				}
}

void assert_affine(const cb_volume *v, double want[4][4], double tol)
{
	for (int r = 0; r < 4; r++)
		for (int c = 0; c < 4; c++)
			if (!(fabs(v->affine[r][c] - want[r][c]) <= tol)) {
				print_error(
				    "affine[%d][%d] = %.9g, want %.9g\n", r, c,
				    v->affine[r][c], want[r][c]);
				fail();
			}
}

/* The defaults, W x H, from az, el. */
cb_render_params view(double az, double el)
{
	cb_render_params p;
	cb_render_params_default(&p);
	p.camera.azimuth_deg = az;
	p.camera.elevation_deg = el;
	p.camera.width = W;
	p.camera.height = H;
	return p;
}

uint8_t *render(const cb_volume *v, double az, double el, cb_interp interp)
{
	cb_render_params p = view(az, el);
	p.interp = interp;
	static cb_tf tf;
	assert_int_equal(cb_tf_parse("0:0,0,0,0;50:0.2,0.3,0.8,0.05;"
				     "190:0.9,0.6,0.3,0.3;255:1,1,1,0.9",
				     &tf, NULL),
			 0);
	p.tf = &tf;
	uint8_t *rgb = malloc((size_t)W * H * 3);
	assert_non_null(rgb);
	cb_error err = {0};
	int rc = cb_render(v, &p, NULL, rgb, NULL, &err);
	if (rc)
		print_error("render: %s\n", err.message);
	assert_int_equal(rc, 0);
	return rgb;
}

static mat44 to_mat44(double f[4][4])
{
	mat44 m;
	for (int r = 0; r < 4; r++)
		for (int c = 0; c < 4; c++)
			m.m[r][c] = (float)f[r][c];
	return m;
}

/* Writes path as NIfTI with libniftiio: an sform from sf and a qform
 * from qf where not NULL (the codes 0 where NULL). */
void write_nifti(const char *path, const layout *l, double sf[4][4],
		 double qf[4][4])
{
	int fd[3];
	uint8_t *d = file_voxels(l, fd);
	int dims[8] = {3, fd[0], fd[1], fd[2], 1, 1, 1, 1};
	nifti_image *nim = nifti_make_new_nim(dims, DT_UINT8, 0);
	assert_non_null(nim);
	nim->data = d;
	nim->sform_code = sf ? NIFTI_XFORM_SCANNER_ANAT : 0;
	if (sf)
		nim->sto_xyz = to_mat44(sf);
	nim->qform_code = qf ? NIFTI_XFORM_SCANNER_ANAT : 0;
	float dx = 1, dy = 1, dz = 1, qfac = 1;
	if (qf)
		nifti_mat44_to_quatern(to_mat44(qf), &nim->quatern_b,
				       &nim->quatern_c, &nim->quatern_d,
				       &nim->qoffset_x, &nim->qoffset_y,
				       &nim->qoffset_z, &dx, &dy, &dz, &qfac);
	else if (sf) { /* pixdim still gives the spacing */
		float *pix[3] = {&dx, &dy, &dz};
		for (int c = 0; c < 3; c++)
			*pix[c] = (float)sqrt(sf[0][c] * sf[0][c] +
					      sf[1][c] * sf[1][c] +
					      sf[2][c] * sf[2][c]);
	}
	nim->qfac = nim->pixdim[0] = qfac;
	nim->dx = nim->pixdim[1] = dx;
	nim->dy = nim->pixdim[2] = dy;
	nim->dz = nim->pixdim[3] = dz;
	assert_int_equal(nifti_set_filenames(nim, path, 0, 1), 0);
	nifti_image_write(nim);
	nifti_image_free(nim); /* frees d too */
}
