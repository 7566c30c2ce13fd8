/*
 * reference.h - an independent volume renderer for the tests, in double
 * precision, written from the definitions in docs/DESIGN.md (camera, ray
 * and sample positions, transfer function, opacity correction, sampling,
 * compositing, byte conversion) and sharing no code with libcuboid beyond
 * the volume itself (cb_volume_voxel) and the parsed transfer-function
 * points (cb_tf). The bit-exact sweeps compare traversals and loops with
 * one another, so a bug in code they share passes them all; this is what
 * catches it (docs/DESIGN.md, "The independent reference and its
 * tolerances").
 *
 * Slow on purpose: every sample is classified from the TF's points, with
 * no table, and every ray walks the whole box. Meant for small images.
 * Linked into every test binary through build/libcuboidtest.a; no cmocka
 * here, so any test (or tool) may call it.
 */
#ifndef CUBOID_TESTS_REFERENCE_H
#define CUBOID_TESTS_REFERENCE_H

#include "cuboid.h"

#include <stdint.h>

/* How far (in voxels) a sample's float position in the product may lie
 * from the exact one: p0 is rounded to float (|p| < 2^7 in the tests' volumes:
 * 2^-17 voxel), n * r adds rounding of r (2^-24 relative, times n) and of
 * the product and difference, about 1e-5 voxel in all for rays of a few
 * hundred samples. Ten times that: a sample nearer than this to a voxel
 * face or the box may legitimately fall on either side in float. */
#define REF_POS_EPS 1e-4
/* How far the product's float transmittance may be from the exact one
 * when deciding termination (T < 1 - termination): float products of a
 * few hundred factors, and for trilinear sampling the quarter-value
 * table, which moves each sample's opacity by up to an eighth of a value
 * of the TF's slope. */
#define REF_T_EPS 2e-3
/* How far shaded samples' colours (0..1) may move, weighted as they are
 * composited and summed along the ray, before its pixel is ambiguous,
 * when each moves by REF_POS_EPS (the product's float position) along
 * each axis: a short gradient, near a flat top or a saddle, turns far. */
#define REF_SHADE_EPS (1.0 / 255.0)

/* Tolerances of a comparison with the product (docs/DESIGN.md, "The
 * independent reference and its tolerances"). Largest |product -
 * reference| in levels on an unambiguous pixel: with nearest sampling
 * float against double moves a channel across a rounding boundary,
 * never further; trilinear sampling classifies at quarter values, which
 * moves each sample's value by up to 1/8, its opacity and colour by 1/8
 * of the TF's slope, and those errors add along a ray. */
#define REF_TOL_MAX_NEAREST 1
#define REF_TOL_MAX_LINEAR 2
/* |mean signed error| of each channel, in levels, over many lit channels
 * (tens of thousands): the errors above are unbiased, so the mean stays
 * near 0 (observed within 0.004), while a rounding dropped in the byte
 * conversion (-0.5 on average) or in the trilinear table index (every
 * value 1/8 low: -0.06 to -0.13 on test_reference's ramp) moves it past
 * these. */
#define REF_TOL_MEAN_NEAREST 0.02
#define REF_TOL_MEAN_LINEAR 0.03
/* Share of the rays the reference may call ambiguous (and leave out): a
 * bound, so that a wholesale change cannot hide behind ambiguity. */
#define REF_TOL_AMBIGUOUS_SHARE 0.10

/* A frame as the reference sees it: the camera in world units, from
 * scratch. */
typedef struct ref_frame {
	const cb_volume *vol;
	const cb_tf *tf;
	cb_interp interp;
	int front_to_back;
	cb_blend blend; /* composite, or the value of MIP, MinIP, average */
	double lo[3], hi[3];	/* the sampled box (voxels): the volume, or the
				   crop clamped to it */
	cb_clip clip;		/* and the kept sides of these planes */
	double t_min;		/* front to back: stop once T < t_min */
	double sample_distance; /* d of a' = 1 - (1 - a)^d */
	int width, height, ortho;
	double eye[3], fwd[3], right[3], up[3];
	double pixel_size; /* world units per pixel (per unit depth if
			      perspective) */
	double step;	   /* world units between samples */
	/* shading (composite frames with p->shading.on): the light and the
	 * half vector (unit, world), the coefficients */
	int shade;
	double iso, iso_rgb[3]; /* blend=iso: the value, the TF's colour */
	double light[3], half[3];
	double ambient, diffuse, specular;
	int shininess;
	/* gradient opacity (composite frames with grad_opacity_hi > 0):
	 * the ramp's ends */
	int grad_opacity;
	double grad_lo, grad_hi;
} ref_frame;

/* One ray's result. */
typedef struct ref_pixel {
	double rgb[3]; /* composited colour (not clamped) */
	int samples;   /* samples of the ray inside the box */
	/* Samples whose being inside the box or not is within float
	 * rounding (REF_POS_EPS of a face, or the eye's own sample of a
	 * perspective ray): the product may count them or not. */
	int samples_doubtful;
	/* The product may legitimately give a visibly different colour:
	 * a doubtful sample that is not transparent, a nearest sample
	 * within REF_POS_EPS of a voxel face whose neighbour classifies
	 * differently, or a termination decided within REF_T_EPS. */
	int ambiguous;
} ref_pixel;

/* Sets up f for p (camera, tf, interp, compositing, termination, sample
 * distance; the traversal, loop and skipping fields are ignored: they do
 * not change the image). p->tf must not be NULL. */
void ref_frame_init(ref_frame *f, const cb_volume *vol,
		    const cb_render_params *p);

/* The ray through the centre of pixel (px, py). */
void ref_trace(const ref_frame *f, int px, int py, ref_pixel *out);

/* Every pixel of the frame into out (width * height, rows top to bottom). */
void ref_render(const cb_volume *vol, const cb_render_params *p,
		ref_pixel *out);

/* The TF at value v in double from its points: below the first point its
 * colour, above the last the last's, linear between. */
void ref_tf_eval(const cb_tf *tf, double v, double rgba[4]);

/* A colour channel as a byte: clamped to 0..1, times 255, rounded half
 * up. */
uint8_t ref_byte(double c);

/* The product's image against the reference, channel by channel (bytes
 * against ref_byte of the reference). Ambiguous pixels are counted and
 * left out of everything else; "lit" channels are those where either
 * side's byte is not 0 (the mean over a black background would dilute a
 * bias to nothing). */
typedef struct ref_diff {
	long pixels, ambiguous, hits; /* hits: rays with samples */
	long channels;		      /* compared (lit, unambiguous) */
	long differ;		      /* of those, bytes not equal */
	int max_abs;		      /* largest |product - reference| */
	int worst_x, worst_y;	      /* where */
	double sum_signed[3];	      /* per channel R, G, B */
	long lit[3];
	long long samples, samples_doubtful;
} ref_diff;

/* Adds the comparison of rgb (width * height * 3) with ref to d (which
 * starts zeroed); several frames may be summed into one d. Only the
 * pixels (x, y) with x % stride == 0 and y % stride == 0 are compared
 * (ref holds those; the others are ignored). */
void ref_diff_add(ref_diff *d, const uint8_t *rgb, const ref_pixel *ref,
		  int width, int height, int stride);

/* The mean signed error of channel ch (product minus reference, in
 * levels) over its lit channels; 0 when none. */
double ref_diff_mean(const ref_diff *d, int ch);

/* Every stride-th pixel of every stride-th row into out (width * height,
 * the others left alone): a large frame checked at a fraction of the
 * cost. */
void ref_render_strided(const cb_volume *vol, const cb_render_params *p,
			int stride, ref_pixel *out);

#endif /* CUBOID_TESTS_REFERENCE_H */
