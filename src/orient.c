/*
 * orient.c - where a volume lies: a file's voxel -> world affine (RAS+
 * millimetres) checked, its axis codes, and the plan that reorders its
 * voxels to the storage order closest to LPS. Beside load_util.c, below
 * load_convert.c; calls only alloc.c.
 *
 * Why LPS storage: the camera's orbit was defined in storage axes before
 * volumes had an orientation (az 0 = camera on the -y side, 90 = on +x,
 * z up). Read as LPS axes, that is exactly the documented world
 * convention (az 0 = the anterior view, 90 = the patient's left, el 90 =
 * from above), so volumes without orientation (raw files and phantoms,
 * taken as LPS as stored, ITK's identity direction) render as they always
 * did, bit for bit, and a file in any axis order and flips is reordered
 * to the same voxel bytes. Reordering is a permutation and flips only:
 * exact, no resampling. What is left of the affine (an oblique rotation,
 * the spacing) stays in cb_volume.affine and the camera maps world rays
 * through it (camera.c).
 */
#include "orient.h"

#include <math.h>
#include <string.h>

/* Sheared axes: the cosine of the angle between two axes' directions
 * beyond which they are not taken as perpendicular (0.006 degrees off a
 * right angle; float headers round to about 1e-7). */
#define SHEAR_COS 1e-4

void cb__axis_codes(const double a[4][4], char out[4])
{
	static const char pos[] = "RAS", neg[] = "LPI";
	for (int c = 0; c < 3; c++) {
		int k = 0;
		for (int r = 1; r < 3; r++)
			if (fabs(a[r][c]) > fabs(a[k][c]))
				k = r;
		out[c] = a[k][c] < 0 ? neg[k] : pos[k];
	}
	out[3] = '\0';
}

static double det3(const double m[3][3])
{
	return m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1]) -
	       m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0]) +
	       m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
}

static double column_norm(const double a[4][4], int c)
{
	return sqrt(a[0][c] * a[0][c] + a[1][c] * a[1][c] + a[2][c] * a[2][c]);
}

int cb__affine_check(const double a[4][4], const char *path, const char *what,
		     cb_error *err)
{
	for (int r = 0; r < 3; r++)
		for (int c = 0; c < 4; c++)
			if (!isfinite(a[r][c]))
				return cb_error_set(
				    err, CB_E_FORMAT,
				    "%s: the %s affine is not finite (row %d, "
				    "column %d is %g): no orientation to place "
				    "the volume by",
				    path, what, r, c, a[r][c]);
	double n[3];
	for (int c = 0; c < 3; c++)
		n[c] = column_norm(a, c);
	double m[3][3];
	for (int r = 0; r < 3; r++)
		for (int c = 0; c < 3; c++)
			m[r][c] = a[r][c];
	const double det = det3(m);
	if (!(n[0] > 0 && n[1] > 0 && n[2] > 0) ||
	    !(fabs(det) > 1e-9 * n[0] * n[1] * n[2]))
		return cb_error_set(err, CB_E_FORMAT,
				    "%s: the %s affine is singular "
				    "(determinant %g; voxel axis lengths %g, "
				    "%g, %g): no orientation to place the "
				    "volume by",
				    path, what, det, n[0], n[1], n[2]);
	for (int i = 0; i < 3; i++)
		for (int j = i + 1; j < 3; j++) {
			double d = a[0][i] * a[0][j] + a[1][i] * a[1][j] +
				   a[2][i] * a[2][j];
			double cosine = d / (n[i] * n[j]);
			if (fabs(cosine) > SHEAR_COS)
				return cb_error_set(
				    err, CB_E_FORMAT,
				    "%s: the %s affine is sheared (voxel axes "
				    "%c and %c meet at %.4g degrees, not 90); "
				    "only rotations, flips and spacing are "
				    "supported",
				    path, what, "ijk"[i], "ijk"[j],
				    acos(cosine) * 180.0 / 3.14159265358979);
		}
	return CB_OK;
}

/* The six orders of three axes; the identity first, so that ties keep
 * the file's order. */
static const int PERMS[6][3] = {{0, 1, 2}, {0, 2, 1}, {1, 0, 2},
				{1, 2, 0}, {2, 0, 1}, {2, 1, 0}};

int cb__orient_plan(const double a[4][4], const int dims[3], const char *path,
		    const char *what, cb__orient *o, cb_error *err)
{
	int rc = cb__affine_check(a, path, what, err);
	if (rc)
		return rc;
	memset(o, 0, sizeof *o);
	double n[3], u[3][3]; /* u[r][c]: file axis c's unit direction */
	for (int c = 0; c < 3; c++) {
		n[c] = column_norm(a, c);
		for (int r = 0; r < 3; r++)
			u[r][c] = a[r][c] / n[c];
	}
	/* Storage axis r (L, P, S) takes the file axis most nearly along
	 * world axis r: the order with the largest sum of |cosines|. */
	int best = 0;
	double best_sum = -1;
	for (int p = 0; p < 6; p++) {
		double sum = 0;
		for (int r = 0; r < 3; r++)
			sum += fabs(u[r][PERMS[p][r]]);
		if (sum > best_sum) {
			best_sum = sum;
			best = p;
		}
	}
	static const double lps[3] = {-1, -1, 1};
	for (int r = 0; r < 3; r++) {
		const int c = PERMS[best][r];
		o->perm[r] = c;
		o->flip[r] = u[r][c] * lps[r] < 0;
		o->dims[r] = dims[c];
		o->spacing[r] = n[c];
	}
	/* The storage affine: column r is file column perm[r], negated
	 * when flipped, and a flipped axis starts at the file's far end. */
	for (int w = 0; w < 3; w++) {
		o->affine[w][3] = a[w][3];
		for (int r = 0; r < 3; r++) {
			const int c = o->perm[r];
			o->affine[w][r] = o->flip[r] ? -a[w][c] : a[w][c];
			if (o->flip[r])
				o->affine[w][3] += (dims[c] - 1) * a[w][c];
		}
	}
	o->affine[3][3] = 1.0;
	/* The camera turns by the rotation left, q = diag(-1, -1, 1) times
	 * the storage directions, and a mirror cannot be a turn. Flips
	 * toward L, P, S leave q's diagonal positive and its trace the
	 * largest of its axis orders, and no improper q came out of 200000
	 * random orientations: a guard, so that one is refused rather than
	 * drawn mirrored. */
	double q[3][3];
	for (int r = 0; r < 3; r++)
		for (int c = 0; c < 3; c++)
			q[r][c] = lps[r] * o->affine[r][c];
	const double det_q = det3(q);
	if (!(det_q > 0))
		return cb_error_set(err, CB_E_FORMAT,
				    "%s: the %s affine leaves a mirror after "
				    "reordering its axes; not supported",
				    path, what);
	cb__axis_codes(a, o->file_axes);
	cb__axis_codes(o->affine, o->axes);
	return CB_OK;
}

int cb__orient_is_identity(const cb__orient *o)
{
	for (int r = 0; r < 3; r++)
		if (o->perm[r] != r || o->flip[r])
			return 0;
	return 1;
}
