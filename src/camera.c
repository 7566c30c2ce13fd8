/*
 * camera.c - orbit camera -> the frame's eye, basis and pixel size.
 *
 * The frame's coordinates are voxel coordinates times spacing; voxel i
 * covers [i, i+1) along its axis, so the volume is the box
 * [0, dims*spacing). The camera orbits the box centre at `distance`
 * bounding-sphere radii, in the world convention of cuboid.h (RAS+; az 0
 * = the anterior view). The loaders store every volume in the axis order
 * closest to LPS, so the orbit is defined in LPS axes (az 0 = camera on
 * -y, 90 = on +x, z up) and turned into the volume's axes by the
 * rotation left in its affine (orbit_rotation): the identity for an
 * axis-aligned volume, which then takes no arithmetic at all, so such
 * frames are those from before volumes had an orientation, bit for bit.
 * An orthonormal rotation keeps lengths and angles, so everything
 * downstream (steps, pixel sizes, shading) is unchanged.
 */
#include "camera.h"

#include <math.h>

static const double DEG = 3.14159265358979323846 / 180.0;

double cb__camera_fit_distance(double fov_deg)
{
	return 1.0 / sin(0.5 * fov_deg * DEG);
}

/*
 * The rotation q from the volume's scaled voxel axes to LPS world axes:
 * q = diag(-1, -1, 1) affine diag(1 / spacing), its columns the voxel
 * axes' directions. Returns 0 (q the identity: no turn) when that is
 * exactly the identity, or when the affine is not a rotation of those
 * lengths at all (a cb_volume filled by hand, its affine zero: the
 * volume is then taken as LPS, as cb_volume_create's default says).
 */
static int orbit_rotation(const cb_volume *vol, double q[3][3])
{
	static const double lps[3] = {-1, -1, 1};
	int identity = 1;
	for (int r = 0; r < 3; r++)
		for (int c = 0; c < 3; c++) {
			q[r][c] = lps[r] * vol->affine[r][c] / vol->spacing[c];
			identity &= q[r][c] == (r == c ? 1.0 : 0.0);
		}
	if (identity)
		return 0;
	for (int i = 0; i < 3; i++)
		for (int j = 0; j < 3; j++) {
			double d = 0;
			for (int r = 0; r < 3; r++)
				d += q[r][i] * q[r][j];
			if (!(fabs(d - (i == j)) < 1e-6))
				return 0;
		}
	return 1;
}

/* v = q^T v: an LPS world direction in the volume's axes. */
static void to_volume_axes(const double q[3][3], double v[3])
{
	double t[3];
	for (int c = 0; c < 3; c++)
		t[c] = q[0][c] * v[0] + q[1][c] * v[1] + q[2][c] * v[2];
	for (int c = 0; c < 3; c++)
		v[c] = t[c];
}

void cb__camera_setup(const cb_camera *cam, const cb_volume *vol,
		      double sample_distance, cb__frame *f)
{
	double centre[3], radius2 = 0.0;
	for (int a = 0; a < 3; a++) {
		double extent = vol->dims[a] * vol->spacing[a];
		centre[a] = 0.5 * extent;
		radius2 += 0.25 * extent * extent;
	}
	const double radius = sqrt(radius2);
	const double az = cam->azimuth_deg * DEG, el = cam->elevation_deg * DEG;
	/* From the centre toward the eye, in LPS world axes. */
	double out[3] = {cos(el) * sin(az), -cos(el) * cos(az), sin(el)};
	/* right is the azimuth tangent: defined at every elevation, so the
	 * orbit passes over the poles without a flip. */
	double right[3] = {cos(az), sin(az), 0.0};
	double q[3][3];
	if (orbit_rotation(vol, q)) {
		to_volume_axes(q, out);
		to_volume_axes(q, right);
	}
	const double fit = cb__camera_fit_distance(cam->fov_deg);
	const double dist = cam->distance > 0 ? cam->distance : fit;
	for (int a = 0; a < 3; a++) {
		f->eye[a] = centre[a] + dist * radius * out[a];
		f->fwd[a] = -out[a];
		f->right[a] = right[a];
	}
	/* up = right x fwd */
	f->up[0] = f->right[1] * f->fwd[2] - f->right[2] * f->fwd[1];
	f->up[1] = f->right[2] * f->fwd[0] - f->right[0] * f->fwd[2];
	f->up[2] = f->right[0] * f->fwd[1] - f->right[1] * f->fwd[0];

	f->width = cam->width;
	f->height = f->image_height = cam->height;
	f->row0 = 0;
	f->ortho = cam->orthographic != 0;
	const int short_side =
	    cam->width < cam->height ? cam->width : cam->height;
	if (f->ortho)
		f->pixel_size = 2.0 * radius * (dist / fit) / short_side;
	else
		f->pixel_size =
		    2.0 * tan(0.5 * cam->fov_deg * DEG) / short_side;

	double min_spacing = vol->spacing[0];
	for (int a = 1; a < 3; a++)
		if (vol->spacing[a] < min_spacing)
			min_spacing = vol->spacing[a];
	f->step = sample_distance * min_spacing;
	for (int a = 0; a < 3; a++) {
		f->dims[a] = vol->dims[a];
		/* samples lie in the whole volume until a crop says */
		f->box_lo[a] = 0.0f;
		f->box_hi[a] = (float)vol->dims[a];
		f->spacing[a] = vol->spacing[a];
		f->inv_spacing[a] = 1.0 / vol->spacing[a];
		f->step_voxels[a] = f->step / vol->spacing[a];
		f->eye_voxel[a] = (float)(f->eye[a] / vol->spacing[a]);
	}
	f->origin = vol->origin;
	f->pitch_y = (ptrdiff_t)vol->pitch_y;
	f->pitch_z = (ptrdiff_t)vol->pitch_z;
}

void cb__camera_project(const cb__frame *f, const double p[3], double *depth,
			double *sx, double *sy)
{
	double rel[3] = {p[0] - f->eye[0], p[1] - f->eye[1], p[2] - f->eye[2]};
	double z = rel[0] * f->fwd[0] + rel[1] * f->fwd[1] + rel[2] * f->fwd[2];
	double x =
	    rel[0] * f->right[0] + rel[1] * f->right[1] + rel[2] * f->right[2];
	double y = rel[0] * f->up[0] + rel[1] * f->up[1] + rel[2] * f->up[2];
	*depth = z;
	double scale = f->ortho ? f->pixel_size : z * f->pixel_size;
	*sx = 0.5 * f->width + x / scale;
	*sy = 0.5 * f->image_height - y / scale;
	if (f->row0) /* a band of rows (cb_slab): its own rows count */
		*sy -= f->row0;
}

void cb__camera_to_view(const cb__frame *f, const double p[3], double v[3])
{
	double rel[3] = {p[0] - f->eye[0], p[1] - f->eye[1], p[2] - f->eye[2]};
	v[0] =
	    rel[0] * f->right[0] + rel[1] * f->right[1] + rel[2] * f->right[2];
	v[1] = rel[0] * f->up[0] + rel[1] * f->up[1] + rel[2] * f->up[2];
	v[2] = rel[0] * f->fwd[0] + rel[1] * f->fwd[1] + rel[2] * f->fwd[2];
}

void cb__camera_view_to_screen(const cb__frame *f, const double v[3],
			       double *sx, double *sy)
{
	double scale = f->ortho ? f->pixel_size : v[2] * f->pixel_size;
	*sx = 0.5 * f->width + v[0] / scale;
	*sy = 0.5 * f->image_height - v[1] / scale;
	if (f->row0)
		*sy -= f->row0;
}
