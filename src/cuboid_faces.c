/*
 * cuboid_faces.c - cuboid order's path for the scalar loop: the paper's
 * algorithm (Nukata et al., IPSJ 2003) as published. Each visit projects
 * the cuboid's faces that face the eye, scan converts them, and resumes
 * every ray found whose next sample lies in the cuboid, one at a time,
 * until its sample crosses the plane of the face it was found through
 * (one comparison, the paper's exit test). The set-up above it is
 * render_cuboid.c.
 */
#include "cuboid_frame.h"

/* x extent of the polygon within the band y in [yc - m, yc + m]. */
static int row_span(const double *xs, const double *ys, int n, double yc,
		    double m, double *xmin, double *xmax)
{
	const double lo = yc - m, hi = yc + m;
	double mn = INFINITY, mx = -INFINITY;
	for (int i = 0; i < n; i++) {
		int j = i + 1 == n ? 0 : i + 1;
		double x0 = xs[i], y0 = ys[i], x1 = xs[j], y1 = ys[j];
		if (y0 > y1) {
			double t = y0;
			y0 = y1;
			y1 = t;
			t = x0;
			x0 = x1;
			x1 = t;
		}
		if (y1 < lo || y0 > hi)
			continue;
		double xa = x0, xb = x1;
		if (y1 > y0) {
			double ta = (y0 < lo ? lo - y0 : 0.0) / (y1 - y0);
			double tb = ((y1 > hi ? hi : y1) - y0) / (y1 - y0);
			xa = x0 + ta * (x1 - x0);
			xb = x0 + tb * (x1 - x0);
		}
		mn = xa < mn ? xa : mn;
		mn = xb < mn ? xb : mn;
		mx = xa > mx ? xa : mx;
		mx = xb > mx ? xb : mx;
	}
	*xmin = mn;
	*xmax = mx;
	return mn <= mx;
}

/* Composites samples while they lie on this side of the face plane
 * (side 1: stop at pos >= plane; side 0: stop at pos < plane). */
static inline __attribute__((always_inline)) void
march_face(const cb__frame *f, cb_interp interp, cb__ray *ray, int axis,
	   int side, float plane, long long *leapt)
{
	float c[4] = {ray->c[0], ray->c[1], ray->c[2], ray->c[3]};
	const int32_t end = ray->n_end;
	int32_t n = ray->n;
	while (n < end) {
		float q = cb__pos(ray->p0[axis], ray->r[axis], n);
		if (side ? q >= plane : q < plane)
			break;
		if (f->leap_shift) { /* may leap past the plane */
			const int32_t m =
			    cb__leap(f, ray->p0, ray->r, n, end, c[0]);
			if (m != n) {
				*leapt += m - n;
				n = m;
				continue;
			}
		}
		if (cb__composite(f, interp, ray->p0, ray->r, n, c)) {
			n = end; /* terminated */
			break;
		}
		n++;
	}
	ray->n = n;
	for (int k = 0; k < 4; k++)
		ray->c[k] = c[k];
}

/* Composites samples while their cell lies in the box [lo, hi). */
static inline __attribute__((always_inline)) void
march_box(const cb__frame *f, cb_interp interp, cb__ray *ray, const int lo[3],
	  const int hi[3], long long *leapt)
{
	float c[4] = {ray->c[0], ray->c[1], ray->c[2], ray->c[3]};
	const int32_t end = ray->n_end;
	int32_t n = ray->n;
	while (n < end) {
		int in = 1;
		for (int a = 0; a < 3; a++) {
			int cell = (int)cb__pos(ray->p0[a], ray->r[a], n);
			in &= cell >= lo[a] && cell < hi[a];
		}
		if (!in)
			break;
		if (f->leap_shift) { /* may leap out of the box */
			const int32_t m =
			    cb__leap(f, ray->p0, ray->r, n, end, c[0]);
			if (m != n) {
				*leapt += m - n;
				n = m;
				continue;
			}
		}
		if (cb__composite(f, interp, ray->p0, ray->r, n, c)) {
			n = end; /* terminated */
			break;
		}
		n++;
	}
	ray->n = n;
	for (int k = 0; k < 4; k++)
		ray->c[k] = c[k];
}

/* Dispatches march_face to a loop specialised for its axis and side. */
static inline __attribute__((always_inline)) void
march_face_any(const cb__frame *f, cb_interp interp, cb__ray *ray, int axis,
	       int side, float plane, long long *leapt)
{
	switch (axis * 2 + side) {
	case 0:
		march_face(f, interp, ray, 0, 0, plane, leapt);
		break;
	case 1:
		march_face(f, interp, ray, 0, 1, plane, leapt);
		break;
	case 2:
		march_face(f, interp, ray, 1, 0, plane, leapt);
		break;
	case 3:
		march_face(f, interp, ray, 1, 1, plane, leapt);
		break;
	case 4:
		march_face(f, interp, ray, 2, 0, plane, leapt);
		break;
	default:
		march_face(f, interp, ray, 2, 1, plane, leapt);
		break;
	}
}

/* Whether ray i's next sample, n, is inside the box [lo, hi). */
static inline int soa_sample_in_box(const cb__rays *rs, int i, int32_t n,
				    const int lo[3], const int hi[3])
{
	for (int a = 0; a < 3; a++) {
		int cell = (int)cb__pos(rs->p0[a][i], rs->r[a][i], n);
		if (cell < lo[a] || cell >= hi[a])
			return 0;
	}
	return 1;
}

/* Whether ray i's sample n lies in a cuboid that is never visited. */
static inline int soa_sample_culled(const cuboid_frame *cf, const cb__rays *rs,
				    int i, int32_t n)
{
	int c[3];
	for (int a = 0; a < 3; a++)
		c[a] =
		    cf->col_of[a][(int)cb__pos(rs->p0[a][i], rs->r[a][i], n)];
	return cf->culled[((size_t)c[2] * (size_t)cf->count[1] + (size_t)c[1]) *
			      (size_t)cf->count[0] +
			  (size_t)c[0]];
}

/*
 * Whether a visit of the box [lo, hi) resumes ray i: its next sample lies
 * in the box, or in a cuboid that is never visited (all its bricks empty),
 * where it would otherwise wait. The loop jumps such a ray over the empty
 * space, several rays at a time, and stops it at the box's face as any
 * other. If the ray passes through the box, the empty cuboid lies before
 * the box along it (visits follow every ray's order) and the ray arrives
 * in the box; if it was only enumerated by the conservative scan, it may
 * composite samples beyond the box, still in order, which is exact (see
 * the top of this file) and only costs locality.
 */
static inline int soa_next_in_box(const cuboid_frame *cf, cb__rays *rs, int i,
				  const int lo[3], const int hi[3])
{
	const int32_t n = rs->n[i];
	if (n >= rs->n_end[i])
		return 0;
	return soa_sample_in_box(rs, i, n, lo, hi) ||
	       (cf->culled && soa_sample_culled(cf, rs, i, n));
}

/* Resumes the rays at tile indices i0..i1 (inclusive) through a face,
 * one at a time (the scalar path). */
static inline __attribute__((always_inline)) void
resume_span(const cuboid_frame *cf, cb_interp interp, cb__rays *rs, int i0,
	    int i1, const cuboid_faces *cb, int axis, int side, float plane,
	    cb__task_stats *st)
{
	const cb__frame *f = cf->f;
	for (int i = i0; i <= i1; i++) {
		if (!soa_next_in_box(cf, rs, i, cb->lo, cb->hi))
			continue;
		cb__ray ray;
		cb__rays_get(rs, i, &ray);
		march_face_any(f, interp, &ray, axis, side, plane,
			       &st->skipped);
		cb__rays_put(rs, i, &ray);
		st->resumes++;
	}
}

static inline __attribute__((always_inline)) void
visit_cuboid(const cuboid_frame *cf, cb_interp interp, int32_t index,
	     const tile_rect *t, cb__rays *rs, cb__task_stats *st)
{
	const cb__frame *f = cf->f;
	const int tw = t->x1 - t->x0;
	cuboid_faces cb;
	cuboid_faces_of(cf, index, &cb);
	st->cuboids++;
	if (cb.near) {
		/* Rare (next to the eye): the plain loop, whole tile. */
		const int count = tw * (t->y1 - t->y0);
		for (int i = 0; i < count; i++) {
			/* only rays inside: march_box stops at the box */
			if (rs->n[i] >= rs->n_end[i] ||
			    !soa_sample_in_box(rs, i, rs->n[i], cb.lo, cb.hi))
				continue;
			cb__ray ray;
			cb__rays_get(rs, i, &ray);
			march_box(f, interp, &ray, cb.lo, cb.hi, &st->skipped);
			cb__rays_put(rs, i, &ray);
			st->resumes++;
		}
		return;
	}
	for (int k = 0; k < cb.n; k++) {
		double xs[MAX_POLY], ys[MAX_POLY];
		int nv = face_polygon(cf, &cb, k, xs, ys);
		if (nv < 2)
			continue;
		double ymin = ys[0], ymax = ys[0];
		for (int i = 1; i < nv; i++) {
			ymin = ys[i] < ymin ? ys[i] : ymin;
			ymax = ys[i] > ymax ? ys[i] : ymax;
		}
		int r0, r1;
		pixel_range(ymin, ymax, cf->margin, f->height, &r0, &r1);
		r0 = r0 < t->y0 ? t->y0 : r0;
		r1 = r1 > t->y1 - 1 ? t->y1 - 1 : r1;
		const int axis = cb.axis[k], side = cb.side[k];
		const float plane = (float)(side ? cb.hi[axis] : cb.lo[axis]);
		for (int y = r0; y <= r1; y++) {
			double xmin, xmax;
			if (!row_span(xs, ys, nv, y + 0.5, cf->margin, &xmin,
				      &xmax))
				continue;
			int c0, c1;
			pixel_range(xmin, xmax, cf->margin, f->width, &c0, &c1);
			c0 = c0 < t->x0 ? t->x0 : c0;
			c1 = c1 > t->x1 - 1 ? t->x1 - 1 : c1;
			if (c0 > c1)
				continue;
			const int row = (y - t->y0) * tw - t->x0;
			resume_span(cf, interp, rs, row + c0, row + c1, &cb,
				    axis, side, plane, st);
		}
	}
}

/*
 * Prefetches the voxels of a cuboid (with its one-voxel border for
 * trilinear sampling). The visit order is known in advance, so the next
 * cuboid's lines stream in while this one is composited; without it each
 * line's first use is a demand miss that the short, irregular bursts of a
 * cuboid visit give the hardware prefetchers no chance to foresee.
 */
static void prefetch_cuboid(const cuboid_frame *cf, int32_t index)
{
	const cb__frame *f = cf->f;
	cuboid_faces cb;
	int c[3];
	cuboid_extent(cf, index, c, &cb);
	const int border = f->interp == CB_INTERP_LINEAR;
	const int x0 = cb.lo[0] - border, bytes = cb.hi[0] + border - x0;
	for (int z = cb.lo[2] - border; z < cb.hi[2] + border; z++)
		for (int y = cb.lo[1] - border; y < cb.hi[1] + border; y++) {
			const uint8_t *row = f->origin + x0 +
					     (ptrdiff_t)y * f->pitch_y +
					     (ptrdiff_t)z * f->pitch_z;
			for (int x = 0; x < bytes; x += 64)
				__builtin_prefetch(row + x, 0, 2);
			__builtin_prefetch(row + bytes - 1, 0, 2);
		}
}

/* The paper's path (scalar loop): rays in row-major order, each visit
 * enumerates the pixels of the cuboid's visible faces and marches each
 * ray found until it crosses the face's plane. */
static inline __attribute__((always_inline)) void
render_tile_faces(const cuboid_frame *cf, cb_interp interp, const tile_rect *t,
		  int tile_index, cb__rays *rs, cb__task_stats *st)
{
	const cb__frame *f = cf->f;
	const int tw = t->x1 - t->x0;
	const int count = tw * (t->y1 - t->y0);
	for (int y = t->y0; y < t->y1; y++) {
		const int row = (y - t->y0) * tw;
		cb__ray_setup_row_soa(f, t->x0, y, tw, rs, row);
		for (int i = row; i < row + tw; i++)
			count_ray(rs, i, st);
	}
	/* The bin is in back-to-front order; front to back walks it the
	 * other way. */
	const int32_t first = cf->bin_start[tile_index],
		      last = cf->bin_start[tile_index + 1];
	const int32_t visits = last - first;
	const int32_t *bin = cf->bin + first;
	const int rev = cb__near_first(f);
	if (visits > 0)
		prefetch_cuboid(cf, bin[rev ? visits - 1 : 0]);
	for (int32_t j = 0; j < visits; j++) {
		const int32_t i = rev ? visits - 1 - j : j;
		if (j + 1 < visits)
			prefetch_cuboid(cf, bin[rev ? i - 1 : i + 1]);
		visit_cuboid(cf, interp, bin[i], t, rs, st);
	}
	/* Safety sweep: complete any ray the cuboid pass left unfinished
	 * (after trailing empty space, which is no unfinished work). */
	for (int i = 0; i < count; i++) {
		const int col = i % tw;
		skip_empty(cf, rs, i);
		cb__ray ray;
		cb__rays_get(rs, i, &ray);
		if (ray.n < ray.n_end) {
			st->late_rays++;
			cb__march_to_end(f, interp, &ray, &st->skipped);
		}
		cb__put_ray(f, &ray, cf->rgb, t->x0 + col, t->y0 + i / tw);
	}
}

void cb__cuboid_tile_faces(const cuboid_frame *cf, const tile_rect *t,
			   int tile_index, cb__rays *rs, cb__task_stats *st)
{
	if (cf->f->interp == CB_INTERP_LINEAR)
		render_tile_faces(cf, CB_INTERP_LINEAR, t, tile_index, rs, st);
	else
		render_tile_faces(cf, CB_INTERP_NEAREST, t, tile_index, rs, st);
}
