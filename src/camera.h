/* camera.h - camera setup and projection (internal). */
#ifndef CUBOID_CAMERA_H
#define CUBOID_CAMERA_H

#include "frame.h"

/* Distance (in bounding-sphere radii) at which the sphere just fills the
 * shorter image side for a field of view of fov_deg. */
double cb__camera_fit_distance(double fov_deg);

/* Fills the camera, volume and step fields of f (not the table); the
 * sampled box is the whole volume. */
void cb__camera_setup(const cb_camera *cam, const cb_volume *vol,
		      double sample_distance, cb__frame *f);

/* World point p -> depth along the view axis and continuous pixel
 * coordinates (pixel (i, j) has its centre at (i + 0.5, j + 0.5)).
 * For perspective the result is meaningful only for depth > 0. */
void cb__camera_project(const cb__frame *f, const double p[3], double *depth,
			double *sx, double *sy);

/* World point -> view coordinates (right, up, depth). */
void cb__camera_to_view(const cb__frame *f, const double p[3], double v[3]);

/* View coordinates (depth > 0 for perspective) -> pixel coordinates. */
void cb__camera_view_to_screen(const cb__frame *f, const double v[3],
			       double *sx, double *sy);

#endif
