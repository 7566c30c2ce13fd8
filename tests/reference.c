/*
 * reference.c - the tests' independent renderer (reference.h). Every
 * formula is the definition in docs/DESIGN.md and include/cuboid.h,
 * written out again in double precision without looking for speed:
 *
 *   camera   z up; out = (cos el sin az, -cos el cos az, sin el) from the
 *            box centre to the eye; eye = centre + dist * radius * out,
 *            dist = 1 / sin(fov / 2) radii when 0 (the bounding sphere
 *            fills the shorter side); fwd = -out, right = (cos az, sin az,
 *            0), up = right x fwd; the fov spans the shorter side
 *            (perspective: 2 tan(fov / 2) / short per pixel at unit
 *            depth; orthographic: the sphere's diameter / short at the fit
 *            distance, scaled by dist / fit).
 *   rays     through pixel centres (px + 0.5, py + 0.5); perspective from
 *            the eye, orthographic from the image plane through the eye
 *            along fwd; samples at k * step, k = 0, 1, ..., step = sample
 *            distance * the smallest spacing, those inside the box
 *            [0, dims) in voxel coordinates (world / spacing).
 *   sampling nearest: the voxel containing the point; trilinear: between
 *            voxel centres (voxel i at i + 0.5), edge voxels replicated.
 *   TF       piecewise linear between the points, end points' colours
 *            beyond them; opacity a clamped to 0..1 and corrected for the
 *            sample distance d: a' = 1 - (1 - a)^d; the sample's colour
 *            is a' * rgb and its transparency 1 - a'.
 *   compose  back to front: c = c (1 - a') + a' rgb from the far end;
 *            front to back: c += T a' rgb, T *= 1 - a' from the eye,
 *            stopping after the first sample that leaves T < 1 -
 *            termination.
 *   shading  (composite, shade=1) the gradient of voxel i per axis is
 *            V(i + 1) - V(i - 1), V the volume with its edge voxels
 *            extended; a sample's is its voxel's (nearest) or the
 *            trilinear blend of its corners' (linear), divided by the
 *            spacing per axis: n its direction. Light l: from the
 *            camera, cos el (cos az view + sin az right) + sin el up,
 *            view = -fwd; h = (l + view) / |l + view|. A sample of
 *            colour a' rgb becomes a' rgb (ka + kd |n.l|) + ks |n.h|^s
 *            a' (a zero gradient: a' rgb ka).
 *   gradient opacity  (composite, grad_opacity_hi > 0) before shading,
 *            a sample keeps the fraction clamp((|g| / 2 - lo) / (hi -
 *            lo), 0, 1) of its opacity a' and colour a' rgb, g the
 *            shading's gradient in world units.
 *   iso      the first sample (from the eye) whose value v >= iso; the
 *            surface is at the exact crossing on the line between it and
 *            the sample before, q = p' + (iso - v') / (v - v') (p - p')
 *            (at the sample itself if it is the ray's first), coloured
 *            by the TF's colour at iso, opaque, and lit as above with
 *            the gradient at q; no crossing: black.
 *   bytes    clamp to 0..1, round(255 c) half up.
 */
#include "reference.h"

#include <math.h>
#include <stdlib.h>
#include <string.h>

static const double REF_PI = 3.14159265358979323846;

void ref_tf_eval(const cb_tf *tf, double v, double rgba[4])
{
	const cb_tf_point *p = tf->points;
	const int n = tf->count;
	const cb_tf_point *a = &p[0], *b = &p[0];
	double t = 0.0;
	if (v >= p[n - 1].value) {
		a = b = &p[n - 1];
	} else if (v > p[0].value) {
		/* a linear scan: the reference need not be fast */
		int i = 0;
		while (!(v < p[i + 1].value))
			i++;
		a = &p[i];
		b = &p[i + 1];
		t = (v - a->value) / ((double)b->value - a->value);
	}
	const double ca[4] = {a->r, a->g, a->b, a->a};
	const double cb[4] = {b->r, b->g, b->b, b->a};
	for (int k = 0; k < 4; k++)
		rgba[k] = ca[k] + t * (cb[k] - ca[k]);
}

uint8_t ref_byte(double c)
{
	c = c < 0.0 ? 0.0 : (c > 1.0 ? 1.0 : c);
	return (uint8_t)floor(c * 255.0 + 0.5);
}

void ref_frame_init(ref_frame *f, const cb_volume *vol,
		    const cb_render_params *p)
{
	memset(f, 0, sizeof *f);
	const cb_camera *c = &p->camera;
	const double deg = REF_PI / 180.0;
	f->vol = vol;
	f->tf = p->tf;
	f->interp = p->interp;
	f->front_to_back = p->compositing == CB_FRONT_TO_BACK;
	f->blend = p->blend;
	const int *crop = p->crop;
	const int cropped =
	    crop[0] || crop[1] || crop[2] || crop[3] || crop[4] || crop[5];
	for (int a = 0; a < 3; a++) {
		const double d = vol->dims[a];
		f->lo[a] = cropped ? fmin(crop[2 * a], d) : 0.0;
		f->hi[a] = cropped ? fmin(crop[2 * a + 1], d) : d;
	}
	f->clip = p->clip;
	f->t_min = f->front_to_back && f->blend == CB_BLEND_COMPOSITE
		       ? 1.0 - p->termination
		       : 0.0;
	f->sample_distance = p->sample_distance;
	f->width = c->width;
	f->height = c->height;
	f->ortho = c->orthographic != 0;

	double centre[3], diag2 = 0.0, min_spacing = vol->spacing[0];
	for (int a = 0; a < 3; a++) {
		const double extent = vol->dims[a] * vol->spacing[a];
		centre[a] = extent / 2.0;
		diag2 += extent * extent;
		if (vol->spacing[a] < min_spacing)
			min_spacing = vol->spacing[a];
	}
	const double radius = sqrt(diag2) / 2.0;
	const double half_fov = c->fov_deg * deg / 2.0;
	const double fit = 1.0 / sin(half_fov);
	const double dist = c->distance == 0.0 ? fit : c->distance;
	const double az = c->azimuth_deg * deg, el = c->elevation_deg * deg;
	const double out[3] = {cos(el) * sin(az), -cos(el) * cos(az), sin(el)};
	for (int a = 0; a < 3; a++) {
		f->eye[a] = centre[a] + dist * radius * out[a];
		f->fwd[a] = -out[a];
	}
	f->right[0] = cos(az);
	f->right[1] = sin(az);
	f->right[2] = 0.0;
	f->up[0] = f->right[1] * f->fwd[2] - f->right[2] * f->fwd[1];
	f->up[1] = f->right[2] * f->fwd[0] - f->right[0] * f->fwd[2];
	f->up[2] = f->right[0] * f->fwd[1] - f->right[1] * f->fwd[0];
	const int short_side = c->width < c->height ? c->width : c->height;
	f->pixel_size = f->ortho ? 2.0 * radius * (dist / fit) / short_side
				 : 2.0 * tan(half_fov) / short_side;
	f->step = p->sample_distance * min_spacing;

	f->shade = p->shading.on && p->blend == CB_BLEND_COMPOSITE;
	f->iso = p->iso;
	if (p->blend == CB_BLEND_ISO) {
		double rgba[4];
		ref_tf_eval(p->tf, p->iso, rgba);
		for (int k = 0; k < 3; k++)
			f->iso_rgb[k] = fmin(1.0, fmax(0.0, rgba[k]));
	}
	const double laz = p->shading.light_az * deg;
	const double lel = p->shading.light_el * deg;
	double hn = 0.0;
	for (int a = 0; a < 3; a++) {
		f->light[a] = cos(lel) * cos(laz) * -f->fwd[a] +
			      cos(lel) * sin(laz) * f->right[a] +
			      sin(lel) * f->up[a];
		f->half[a] = f->light[a] - f->fwd[a];
		hn += f->half[a] * f->half[a];
	}
	for (int a = 0; a < 3; a++)
		f->half[a] = hn > 1e-18 ? f->half[a] / sqrt(hn) : f->light[a];
	f->ambient = p->shading.ambient;
	f->diffuse = p->shading.diffuse;
	f->specular = p->shading.specular;
	f->shininess = p->shading.shininess;
	f->grad_opacity =
	    p->grad_opacity_hi > 0.0 && p->blend == CB_BLEND_COMPOSITE;
	f->grad_lo = p->grad_opacity_lo;
	f->grad_hi = p->grad_opacity_hi;
}

static int clampi(int i, int n)
{
	return i < 0 ? 0 : (i >= n ? n - 1 : i);
}

static double voxel(const cb_volume *v, int x, int y, int z)
{
	return cb_volume_voxel(v, clampi(x, v->dims[0]), clampi(y, v->dims[1]),
			       clampi(z, v->dims[2]));
}

/* The value a sample at voxel coordinates q sees. */
static double sample_value(const ref_frame *f, const double q[3])
{
	const cb_volume *v = f->vol;
	if (f->interp == CB_INTERP_NEAREST)
		return voxel(v, (int)floor(q[0]), (int)floor(q[1]),
			     (int)floor(q[2]));
	int i0[3];
	double w[3];
	for (int a = 0; a < 3; a++) {
		const double u = q[a] - 0.5;
		i0[a] = (int)floor(u);
		w[a] = u - i0[a];
	}
	double sum = 0.0;
	for (int corner = 0; corner < 8; corner++) {
		double weight = 1.0;
		int i[3];
		for (int a = 0; a < 3; a++) {
			const int o = corner >> a & 1;
			i[a] = i0[a] + o;
			weight *= o ? w[a] : 1.0 - w[a];
		}
		sum += weight * voxel(v, i[0], i[1], i[2]);
	}
	return sum;
}

/* The gradient of voxel i (any integers: the edge voxels extend). */
static void voxel_gradient(const cb_volume *v, const int i[3], double g[3])
{
	g[0] = voxel(v, i[0] + 1, i[1], i[2]) - voxel(v, i[0] - 1, i[1], i[2]);
	g[1] = voxel(v, i[0], i[1] + 1, i[2]) - voxel(v, i[0], i[1] - 1, i[2]);
	g[2] = voxel(v, i[0], i[1], i[2] + 1) - voxel(v, i[0], i[1], i[2] - 1);
}

/* The gradient a sample at q sees, in world units. */
static void sample_gradient(const ref_frame *f, const double q[3], double g[3])
{
	const cb_volume *v = f->vol;
	if (f->interp == CB_INTERP_NEAREST) {
		const int i[3] = {(int)floor(q[0]), (int)floor(q[1]),
				  (int)floor(q[2])};
		voxel_gradient(v, i, g);
	} else {
		int i0[3];
		double w[3];
		for (int a = 0; a < 3; a++) {
			const double u = q[a] - 0.5;
			i0[a] = (int)floor(u);
			w[a] = u - i0[a];
		}
		g[0] = g[1] = g[2] = 0.0;
		for (int corner = 0; corner < 8; corner++) {
			double weight = 1.0;
			int i[3];
			for (int a = 0; a < 3; a++) {
				const int o = corner >> a & 1;
				i[a] = i0[a] + o;
				weight *= o ? w[a] : 1.0 - w[a];
			}
			double gc[3];
			voxel_gradient(v, i, gc);
			for (int a = 0; a < 3; a++)
				g[a] += weight * gc[a];
		}
	}
	for (int a = 0; a < 3; a++)
		g[a] /= v->spacing[a];
}

/* Sample s (premultiplied colour, transparency) lit with world gradient
 * g. */
static void shade_sample(const ref_frame *f, const double g[3], double s[4])
{
	const double len = sqrt(g[0] * g[0] + g[1] * g[1] + g[2] * g[2]);
	double k = f->ambient, spec = 0.0;
	if (len > 0.0) {
		const double nl = fabs(g[0] * f->light[0] + g[1] * f->light[1] +
				       g[2] * f->light[2]) /
				  len;
		const double nh = fabs(g[0] * f->half[0] + g[1] * f->half[1] +
				       g[2] * f->half[2]) /
				  len;
		k += f->diffuse * nl;
		spec = f->specular * pow(nh, f->shininess) * (1.0 - s[3]);
	}
	for (int ch = 0; ch < 3; ch++)
		s[ch] = s[ch] * k + spec;
}

/* What world gradient g does to sample s: gradient opacity, then
 * shading, as the frame asks. */
static void lit_sample(const ref_frame *f, const double g[3], double s[4])
{
	if (f->grad_opacity) {
		const double len =
		    sqrt(g[0] * g[0] + g[1] * g[1] + g[2] * g[2]);
		const double q =
		    fmin(1.0, fmax(0.0, (0.5 * len - f->grad_lo) /
					    (f->grad_hi - f->grad_lo)));
		for (int ch = 0; ch < 3; ch++)
			s[ch] *= q;
		s[3] = 1.0 - (1.0 - s[3]) * q;
	}
	if (f->shade)
		shade_sample(f, g, s);
}

/* Sample s at q lit (lit_sample); returns how far (0..1, the largest
 * channel, opacity included) it moves when q moves by REF_POS_EPS along
 * each axis in turn (the product's float position is that near; a short
 * gradient, near a flat top or a saddle, turns far), summed over the
 * axes. */
static double lit_at(const ref_frame *f, const double q[3], double s[4])
{
	const double base[4] = {s[0], s[1], s[2], s[3]};
	double g[3];
	sample_gradient(f, q, g);
	lit_sample(f, g, s);
	double doubt = 0.0;
	for (int a = 0; f->interp == CB_INTERP_LINEAR && a < 3; a++) {
		double worst = 0.0;
		for (int side = -1; side <= 1; side += 2) {
			double p[3] = {q[0], q[1], q[2]}, t[4];
			p[a] += side * REF_POS_EPS;
			memcpy(t, base, sizeof t);
			sample_gradient(f, p, g);
			lit_sample(f, g, t);
			for (int ch = 0; ch < 4; ch++)
				worst = fmax(worst, fabs(t[ch] - s[ch]));
		}
		doubt += worst;
	}
	return doubt;
}

/* Premultiplied colour and transparency of value v. */
static void classify(const ref_frame *f, double v, double s[4])
{
	double rgba[4];
	ref_tf_eval(f->tf, v, rgba);
	double a = rgba[3] < 0.0 ? 0.0 : (rgba[3] > 1.0 ? 1.0 : rgba[3]);
	a = 1.0 - pow(1.0 - a, f->sample_distance);
	for (int k = 0; k < 3; k++)
		s[k] = a * rgba[k];
	s[3] = 1.0 - a;
}

static int same_class(const double s[4], const double t[4])
{
	for (int k = 0; k < 4; k++)
		if (fabs(s[k] - t[k]) > 1e-12)
			return 0;
	return 1;
}

/* Nearest sampling: whether a voxel face within REF_POS_EPS of q has a
 * neighbour that classifies differently (float may pick either); the
 * values such neighbours have widen [*lo, *hi] (a blend mode's doubt). */
static int nearest_doubt(const ref_frame *f, const double q[3],
			 const double s[4], double *lo, double *hi)
{
	int doubt = 0;
	const int *dims = f->vol->dims;
	int i[3];
	for (int a = 0; a < 3; a++)
		i[a] = (int)floor(q[a]);
	for (int a = 0; a < 3; a++) {
		const double fr = q[a] - i[a];
		for (int side = -1; side <= 1; side += 2) {
			if (side < 0 ? fr >= REF_POS_EPS
				     : fr <= 1.0 - REF_POS_EPS)
				continue;
			int j[3] = {i[0], i[1], i[2]};
			j[a] += side;
			if (j[a] < 0 || j[a] >= dims[a])
				continue; /* the box's face: sample_doubt */
			const double u =
			    cb_volume_voxel(f->vol, j[0], j[1], j[2]);
			double t[4];
			classify(f, u, t);
			if ((f->shade || f->grad_opacity) && t[3] != 1.0) {
				double g[3];
				voxel_gradient(f->vol, j, g);
				for (int b = 0; b < 3; b++)
					g[b] /= f->vol->spacing[b];
				lit_sample(f, g, t);
			}
			if (!same_class(s, t)) {
				doubt = 1;
				*lo = fmin(*lo, u);
				*hi = fmax(*hi, u);
			}
		}
	}
	return doubt;
}

/* Premultiplied colour of value v at full opacity (a blend mode's). */
static void blend_colour(const ref_frame *f, double v, double rgb[3])
{
	double rgba[4];
	ref_tf_eval(f->tf, v, rgba);
	const double a = rgba[3] < 0.0 ? 0.0 : (rgba[3] > 1.0 ? 1.0 : rgba[3]);
	for (int k = 0; k < 3; k++)
		rgb[k] = a * rgba[k];
}

static int same_colour(const ref_frame *f, double u, double v)
{
	double a[3], b[3];
	blend_colour(f, u, a);
	blend_colour(f, v, b);
	for (int k = 0; k < 3; k++)
		if (fabs(a[k] - b[k]) > 0.25 / 255.0)
			return 0;
	return 1;
}

/* Whether float rounding decides if voxel point q is a sample: within
 * REF_POS_EPS of a face of the box (and within the box so widened), or,
 * for perspective rays, of the eye on an axis the ray moves along (the
 * product keeps only samples on the far side of the eye, decided in
 * float: the eye's own sample, k = 0, is always in doubt). */
static int sample_doubt(const ref_frame *f, const double q[3],
			const double eye_q[3], const double dir[3])
{
	int near_face = 0;
	for (int a = 0; a < 3; a++) {
		if (q[a] < f->lo[a] - REF_POS_EPS ||
		    q[a] >= f->hi[a] + REF_POS_EPS)
			return 0;
		near_face |= q[a] < f->lo[a] + REF_POS_EPS ||
			     q[a] >= f->hi[a] - REF_POS_EPS;
	}
	/* a clip plane: the product decides on its own line in double */
	for (int p = 0; p < f->clip.count; p++) {
		const double *c = f->clip.plane[p];
		const double s = c[0] * q[0] + c[1] * q[1] + c[2] * q[2] + c[3];
		const double norm =
		    sqrt(c[0] * c[0] + c[1] * c[1] + c[2] * c[2]);
		if (s < -REF_POS_EPS * norm)
			return 0;
		near_face |= s < REF_POS_EPS * norm;
	}
	if (near_face)
		return 1;
	if (!f->ortho)
		for (int a = 0; a < 3; a++)
			if (dir[a] != 0.0 &&
			    fabs(q[a] - eye_q[a]) < REF_POS_EPS)
				return 1;
	return 0;
}

static int inside(const ref_frame *f, const double q[3])
{
	for (int a = 0; a < 3; a++)
		if (!(q[a] >= f->lo[a] && q[a] < f->hi[a]))
			return 0;
	for (int p = 0; p < f->clip.count; p++) {
		const double *c = f->clip.plane[p];
		if (!(c[0] * q[0] + c[1] * q[1] + c[2] * q[2] + c[3] >= 0.0))
			return 0;
	}
	return 1;
}

/* Sample k of the ray (o, dir) in voxel coordinates (q), whether it is
 * inside the sampled region, and whether float may decide otherwise;
 * returns whether either holds (the sample matters). */
static int sample_at(const ref_frame *f, const double o[3], const double dir[3],
		     long k, const double eye_q[3], double q[3], int *in,
		     int *doubt)
{
	for (int a = 0; a < 3; a++)
		q[a] =
		    (o[a] + (double)k * f->step * dir[a]) / f->vol->spacing[a];
	*in = inside(f, q);
	*doubt = sample_doubt(f, q, eye_q, dir);
	return *in || *doubt;
}

/* Whether q lies within REF_POS_EPS of a voxel face (nearest sampling
 * may then read either voxel). */
static int near_voxel_face(const double q[3])
{
	for (int a = 0; a < 3; a++) {
		const double fr = q[a] - floor(q[a]);
		if (fr < REF_POS_EPS || fr > 1.0 - REF_POS_EPS)
			return 1;
	}
	return 0;
}

/* The lit colour of the iso surface at q (rgb), and how far it moves when
 * q moves by eps along each axis in turn, summed over the axes. */
static double iso_colour(const ref_frame *f, const double q[3], double eps,
			 double rgb[3])
{
	double s[4] = {f->iso_rgb[0], f->iso_rgb[1], f->iso_rgb[2], 0.0}, g[3];
	sample_gradient(f, q, g);
	shade_sample(f, g, s);
	double doubt = 0.0;
	for (int a = 0; a < 3; a++) {
		double worst = 0.0;
		for (int side = -1; side <= 1; side += 2) {
			double p[3] = {q[0], q[1], q[2]};
			double t[4] = {f->iso_rgb[0], f->iso_rgb[1],
				       f->iso_rgb[2], 0.0};
			p[a] += side * eps;
			sample_gradient(f, p, g);
			shade_sample(f, g, t);
			for (int ch = 0; ch < 3; ch++)
				worst = fmax(worst, fabs(t[ch] - s[ch]));
		}
		doubt += worst;
	}
	for (int ch = 0; ch < 3; ch++)
		rgb[ch] = s[ch];
	return doubt;
}

/* The iso ray of origin o, direction dir, samples k_lo..k_hi (iso's
 * definition above). Ambiguous where float may take another sample for
 * the crossing: a doubtful sample up to it (at the box's faces), a value
 * within 0.01 of iso there (float's values differ from the exact ones by
 * about 1e-3 at most), a nearest sample within REF_POS_EPS of a voxel
 * face, or a lit colour that moves by more than REF_SHADE_EPS when the
 * crossing moves by its float error. */
static void iso_trace(const ref_frame *f, const double o[3],
		      const double dir[3], long k_lo, long k_hi,
		      const double eye_q[3], ref_pixel *out)
{
	const cb_volume *v = f->vol;
	double prev_q[3] = {0, 0, 0}, prev_v = 0.0;
	int have_prev = 0, done = 0;
	double step_vox = 0.0; /* the step's length in voxels */
	for (int a = 0; a < 3; a++)
		step_vox =
		    fmax(step_vox, fabs(f->step * dir[a] / v->spacing[a]));
	for (long k = k_lo; k <= k_hi; k++) {
		double q[3];
		int in, doubt;
		if (!sample_at(f, o, dir, k, eye_q, q, &in, &doubt))
			continue;
		const double value = sample_value(f, q);
		if (doubt) {
			/* float may take it or not, which may move the
			 * crossing or its refinement */
			out->samples_doubtful++;
			if (!done)
				out->ambiguous = 1;
		}
		if (!in)
			continue;
		out->samples++;
		if (done)
			continue;
		const int near =
		    f->interp == CB_INTERP_NEAREST && near_voxel_face(q);
		if (fabs(value - f->iso) < 0.01 || (near && value < f->iso))
			out->ambiguous = 1;
		if (value < f->iso) {
			memcpy(prev_q, q, sizeof q);
			prev_v = value;
			have_prev = 1;
			continue;
		}
		done = 1;
		if (near)
			out->ambiguous = 1;
		double at[3] = {q[0], q[1], q[2]}, eps = REF_POS_EPS;
		if (have_prev) {
			const double t = (f->iso - prev_v) / (value - prev_v);
			for (int a = 0; a < 3; a++)
				at[a] = prev_q[a] + t * (q[a] - prev_q[a]);
			/* float's values move t by about 2e-3 / (v - v') */
			eps += fmin(1.0, 2e-3 / (value - prev_v)) * step_vox;
		}
		if (iso_colour(f, at, eps, out->rgb) > REF_SHADE_EPS)
			out->ambiguous = 1;
	}
}

void ref_trace(const ref_frame *f, int px, int py, ref_pixel *out)
{
	memset(out, 0, sizeof *out);
	const cb_volume *v = f->vol;
	const double sx = (px + 0.5 - f->width / 2.0) * f->pixel_size;
	const double sy = (f->height / 2.0 - (py + 0.5)) * f->pixel_size;
	double o[3], dir[3], len = 0.0;
	for (int a = 0; a < 3; a++) {
		if (f->ortho) {
			o[a] = f->eye[a] + sx * f->right[a] + sy * f->up[a];
			dir[a] = f->fwd[a];
		} else {
			o[a] = f->eye[a];
			dir[a] = f->fwd[a] + sx * f->right[a] + sy * f->up[a];
		}
		len += dir[a] * dir[a];
	}
	len = sqrt(len);
	for (int a = 0; a < 3; a++)
		dir[a] /= len;

	/* The k whose points may be in the box (widened by a sample each
	 * way; every candidate is then tested on its own). */
	double kmin = 0.0, kmax = INFINITY;
	for (int a = 0; a < 3; a++) {
		const double extent = v->dims[a] * v->spacing[a];
		if (fabs(dir[a]) < 1e-300) {
			if (o[a] < -1.0 || o[a] > extent + 1.0)
				return;
			continue;
		}
		double k1 = (0.0 - o[a]) / (dir[a] * f->step);
		double k2 = (extent - o[a]) / (dir[a] * f->step);
		if (k1 > k2) {
			const double t = k1;
			k1 = k2;
			k2 = t;
		}
		kmin = fmax(kmin, k1);
		kmax = fmin(kmax, k2);
	}
	if (!(kmax >= kmin - 2.0))
		return;
	const long k_lo = (long)fmax(0.0, floor(kmin) - 1.0);
	const long k_hi = (long)ceil(kmax) + 1;
	double eye_q[3];
	for (int a = 0; a < 3; a++)
		eye_q[a] = f->eye[a] / v->spacing[a];

	if (f->blend == CB_BLEND_ISO) {
		iso_trace(f, o, dir, k_lo, k_hi, eye_q, out);
		return;
	}
	/* Back to front from the far end, front to back from the eye. */
	const int ftb = f->front_to_back;
	double c[3] = {0.0, 0.0, 0.0}, T = 1.0;
	int stopped = 0;
	/* A blend mode's values: the largest, smallest and sum of the
	 * samples', and the range and count of those float may add, drop
	 * or swap for a neighbour's (doubtful samples, nearest doubts). */
	const int blend = f->blend != CB_BLEND_COMPOSITE;
	double vmax = -INFINITY, vmin = INFINITY, vsum = 0.0;
	/* dlo, dhi: every value float may add (a doubtful sample's, a
	 * neighbour's); ds*: the doubtful samples' count and values;
	 * swing: how far nearest doubts may move the sum */
	double dlo = INFINITY, dhi = -INFINITY, swing = 0.0;
	double dslo = INFINITY, dshi = -INFINITY;
	int ds = 0;
	double shade_doubts = 0.0;
	for (long i = 0; i <= k_hi - k_lo; i++) {
		const long k = ftb ? k_lo + i : k_hi - i;
		double q[3];
		int in, doubt;
		if (!sample_at(f, o, dir, k, eye_q, q, &in, &doubt))
			continue;
		double s[4];
		const double value = sample_value(f, q);
		classify(f, value, s);
		double shade_doubt = 0.0;
		if ((f->shade || f->grad_opacity) && s[3] != 1.0)
			shade_doubt = lit_at(f, q, s);
		if (doubt) {
			out->samples_doubtful++;
			if (blend) {
				dlo = fmin(dlo, value);
				dhi = fmax(dhi, value);
				dslo = fmin(dslo, value);
				dshi = fmax(dshi, value);
				ds++;
			} else if (s[3] != 1.0 && !stopped) {
				out->ambiguous = 1;
			}
		}
		if (!in)
			continue;
		out->samples++;
		if (blend) {
			vmax = fmax(vmax, value);
			vmin = fmin(vmin, value);
			vsum += value;
			double lo = INFINITY, hi = -INFINITY;
			if (f->interp == CB_INTERP_NEAREST &&
			    nearest_doubt(f, q, s, &lo, &hi)) {
				dlo = fmin(dlo, lo);
				dhi = fmax(dhi, hi);
				swing += fmax(hi - value, value - lo);
			}
			continue;
		}
		if (stopped)
			continue; /* counted, as the product counts them */
		double lo = INFINITY, hi = -INFINITY;
		if (f->interp == CB_INTERP_NEAREST &&
		    nearest_doubt(f, q, s, &lo, &hi))
			out->ambiguous = 1;
		/* a shaded sample's doubt, weighted as its colour is */
		shade_doubts = ftb ? shade_doubts + T * shade_doubt
				   : shade_doubts * s[3] + shade_doubt;
		if (ftb) {
			for (int ch = 0; ch < 3; ch++)
				c[ch] += T * s[ch];
			T *= s[3];
			if (f->t_min > 0.0) {
				if (fabs(T - f->t_min) < REF_T_EPS * f->t_min)
					out->ambiguous = 1;
				stopped = T < f->t_min;
			}
		} else {
			for (int ch = 0; ch < 3; ch++)
				c[ch] = c[ch] * s[3] + s[ch];
		}
	}
	if (blend && out->samples == 0 && ds) {
		/* float may find the samples the exact line does not */
		double rgb[3];
		blend_colour(f, dshi, rgb);
		blend_colour(f, dslo, c);
		if (rgb[0] + rgb[1] + rgb[2] + c[0] + c[1] + c[2] > 0.0)
			out->ambiguous = 1;
		c[0] = c[1] = c[2] = 0.0;
	}
	if (blend && out->samples > 0) {
		/* The ray's value, and whether the doubtful values could
		 * change its colour: MIP's and MinIP's by being beyond it,
		 * average's by moving the mean. */
		const double n = (double)out->samples;
		double val = vsum / n;
		if (f->blend == CB_BLEND_MIP) {
			val = vmax;
			if (dhi > vmax && !same_colour(f, dhi, vmax))
				out->ambiguous = 1;
		} else if (f->blend == CB_BLEND_MINIP) {
			val = vmin;
			if (dlo < vmin && !same_colour(f, dlo, vmin))
				out->ambiguous = 1;
		} else {
			/* a doubtful sample in or out moves the mean by up
			 * to its distance from it over the count, a nearest
			 * doubt by its swing over the count */
			double shift = swing / n;
			if (ds)
				shift +=
				    ds *
				    fmax(fabs(dshi - val), fabs(dslo - val)) /
				    fmax(n - ds, 1.0);
			if (shift > 0.0 &&
			    !same_colour(f, val - shift, val + shift))
				out->ambiguous = 1;
		}
		blend_colour(f, val, c);
	}
	if (shade_doubts > REF_SHADE_EPS)
		out->ambiguous = 1;
	for (int ch = 0; ch < 3; ch++)
		out->rgb[ch] = c[ch];
}

void ref_render_strided(const cb_volume *vol, const cb_render_params *p,
			int stride, ref_pixel *out)
{
	ref_frame f;
	ref_frame_init(&f, vol, p);
	for (int y = 0; y < f.height; y += stride)
		for (int x = 0; x < f.width; x += stride)
			ref_trace(&f, x, y, &out[(size_t)y * f.width + x]);
}

void ref_render(const cb_volume *vol, const cb_render_params *p, ref_pixel *out)
{
	ref_render_strided(vol, p, 1, out);
}

void ref_diff_add(ref_diff *d, const uint8_t *rgb, const ref_pixel *ref,
		  int width, int height, int stride)
{
	for (int y = 0; y < height; y += stride)
		for (int x = 0; x < width; x += stride) {
			const size_t i = (size_t)y * width + x;
			const ref_pixel *r = &ref[i];
			d->pixels++;
			d->hits += r->samples > 0;
			d->samples += r->samples;
			d->samples_doubtful += r->samples_doubtful;
			if (r->ambiguous) {
				d->ambiguous++;
				continue;
			}
			for (int ch = 0; ch < 3; ch++) {
				const int want = ref_byte(r->rgb[ch]);
				const int got = rgb[3 * i + ch];
				if (!want && !got)
					continue;
				const int e = got - want;
				d->channels++;
				d->differ += e != 0;
				d->lit[ch]++;
				d->sum_signed[ch] += e;
				if (abs(e) > d->max_abs) {
					d->max_abs = abs(e);
					d->worst_x = x;
					d->worst_y = y;
				}
			}
		}
}

double ref_diff_mean(const ref_diff *d, int ch)
{
	return d->lit[ch] ? d->sum_signed[ch] / (double)d->lit[ch] : 0.0;
}
