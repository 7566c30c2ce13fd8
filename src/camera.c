/*
 * camera.c - orbit camera -> the frame's eye, basis and pixel size.
 *
 * World coordinates are voxel coordinates times spacing; voxel i covers
 * [i, i+1) along its axis, so the volume is the box [0, dims*spacing).
 * The camera orbits the box centre at `distance` bounding-sphere radii.
 */
#include "camera.h"

#include <math.h>

static const double DEG = 3.14159265358979323846 / 180.0;

double cb__camera_fit_distance(double fov_deg)
{
	return 1.0 / sin(0.5 * fov_deg * DEG);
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
	/* From the centre toward the eye. */
	const double out[3] = {cos(el) * sin(az), -cos(el) * cos(az), sin(el)};
	const double fit = cb__camera_fit_distance(cam->fov_deg);
	const double dist = cam->distance > 0 ? cam->distance : fit;
	for (int a = 0; a < 3; a++) {
		f->eye[a] = centre[a] + dist * radius * out[a];
		f->fwd[a] = -out[a];
	}
	/* right is the azimuth tangent: defined at every elevation, so the
	 * orbit passes over the poles without a flip. */
	f->right[0] = cos(az);
	f->right[1] = sin(az);
	f->right[2] = 0.0;
	/* up = right x fwd */
	f->up[0] = f->right[1] * f->fwd[2] - f->right[2] * f->fwd[1];
	f->up[1] = f->right[2] * f->fwd[0] - f->right[0] * f->fwd[2];
	f->up[2] = f->right[0] * f->fwd[1] - f->right[1] * f->fwd[0];

	f->width = cam->width;
	f->height = cam->height;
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
	*sy = 0.5 * f->height - y / scale;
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
	*sy = 0.5 * f->height - v[1] / scale;
}
