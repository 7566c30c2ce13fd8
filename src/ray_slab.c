/*
 * ray_slab.c - a ray's part in one slab of z (cb_render_slab): its
 * samples there, the state it starts from and whether it carries samples
 * on (cb__slab_narrow), and the sweeps a frame's rays make
 * (cb__slab_directions). The contract is cuboid_slab.h's cb_slab.
 */
#include "frame.h"
#include "ray_line.h"

#include <stddef.h>

/*
 * A slab's samples of a ray (cb_slab): those whose z, pos_z(n) in float
 * as the kernels compute it, lies in [z0, z1). pos_z is monotone in n, so
 * they are one interval [a, b) of the ray's [n, n_end), found with the
 * same searches as the box's. Rays parallel to the planes (r_z == 0)
 * have all their samples in the slab that holds p0's z. The samples
 * [n, a) lie in the slabs the ray crossed before this one.
 */
void cb__slab_narrow(const cb__frame *f, int px, int py, cb__ray *ray)
{
	const cb_slab *s = f->slab;
	if (!s)
		return;
	const size_t i = (size_t)py * (size_t)f->width + (size_t)px;
	if (s->carried_out) /* until known to carry samples */
		s->carried_out[i] = 0;
	if (ray->n >= ray->n_end)
		return; /* a miss keeps the state its set-up gave it */
	const float *in = s->state_in ? s->state_in + i * 4 : NULL;
	const float p0 = ray->p0[2], rz = ray->r[2];
	/* pos_z = p0 - n rz: rz < 0 walks toward +z; rz == 0 goes with
	 * those (cb_slab_directions) */
	const int up = !(rz > 0.0f);
	if (up != (s->direction == CB_SLAB_UP)) {
		/* another sweep's ray: its state passes unchanged */
		if (in)
			for (int k = 0; k < 4; k++)
				ray->c[k] = in[k];
		ray->n = ray->n_end;
		return;
	}
	const int32_t lo = ray->n, hi = ray->n_end - 1;
	const float z0 = (float)s->z0, z1 = (float)s->z1;
	int32_t a, b;
	if (rz == 0.0f) {
		/* the slabs below p0's come first: not reached yet; those
		 * above it after: crossed */
		a = b = p0 < z0 ? hi + 1 : lo;
		if (p0 >= z0 && p0 < z1)
			b = hi + 1;
	} else {
		const double g0 = ((double)p0 - z0) / (double)rz;
		const double g1 = ((double)p0 - z1) / (double)rz;
		if (rz < 0.0f) { /* z grows with n: from z >= z0 to z >= z1 */
			a = first_where(p0, rz, POS_GE, z0, lo, hi, g0);
			b = first_where(p0, rz, POS_GE, z1, a, hi, g1);
		} else { /* z falls: from z < z1 to z < z0 */
			a = first_where(p0, rz, POS_LT, z1, lo, hi, g1);
			b = first_where(p0, rz, POS_LT, z0, a, hi, g0);
		}
	}
	if (s->carried_out && b > lo) /* samples here or before */
		s->carried_out[i] = 1;
	if (a > lo && in) {
		/* it has crossed earlier slabs: their state, and if its walk
		 * stopped there, nothing more to do */
		for (int k = 0; k < 4; k++)
			ray->c[k] = in[k];
		if (cb__ray_stopped(f, ray->c))
			b = a;
	}
	ray->n = a;
	ray->n_end = b;
}

int cb__slab_directions(const cb__frame *f)
{
	int dirs = 0;
	const int near_first = cb__near_first(f);
	for (int py = 0; py < f->height; py++)
		for (int px = 0; px < f->width; px++) {
			ray_line l;
			line_of(f, (double)px, (double)py, &l);
			const float rz =
			    near_first ? -(float)l.r[2] : (float)l.r[2];
			dirs |= rz > 0.0f ? CB_SLAB_DOWN : CB_SLAB_UP;
			if (f->ortho || dirs == (CB_SLAB_UP | CB_SLAB_DOWN))
				return dirs;
		}
	return dirs;
}
