/*
 * render_cuboid.c - cuboid-order ray casting (Nukata et al., IPSJ 2003).
 *
 * The volume is split into cuboids: by default of a shape chosen per
 * frame, long along the rays (cb__cuboid_shape(); docs/BENCHMARKS.md,
 * section 8, on its size), or the paper's 128 x 8 x 8, long along the
 * contiguous x axis. Cuboids are visited in an order in which
 * every ray meets its cuboids back to front: per axis, the columns below
 * the eye's column ascending, those above it descending, the eye's own
 * last; the axes nested with the largest component of the view vector
 * innermost. That order is a table built once per frame (visit_order()).
 *
 * Two paths visit a cuboid. The paper's (the scalar loop, --paper):
 * the faces that face the eye are projected and scan converted; each
 * pixel so found resumes its ray from its saved state (the ray's next
 * sample index; the position is p0 - n r, see frame.h), composites the
 * samples inside the cuboid, stopping with one comparison when the sample
 * crosses the plane of the face it was found through, and saves it. The
 * vector loops' (the default): a tile's rays live in packets of 4 x 4
 * neighbouring pixels, and a visit marches every packet that the
 * cuboid's screen box touches, all 16 rays at once, while any of them is
 * inside the cuboid (render_tile_packets()). Either way every cache line
 * fetched for a cuboid is used by all the rays that need it before the
 * visits move on.
 *
 * Parallelism and state locality: the screen is cut into task tiles (64 x
 * 64 by default); each task renders its tile in cuboid order, with the
 * ray state of its own pixels only (48 bytes a pixel, 192 KiB a tile: it
 * stays in L2; one array per field, so a packet's 16 rays load as one
 * vector). The cuboids are binned to tiles once per frame by their
 * projected bounding boxes.
 *
 * Exactness does not depend on the scan conversion. Each visit resumes a
 * ray at its next sample and composites consecutive samples in order, so
 * the result equals pixel order provided every sample is eventually
 * composited; which visit composites a sample only decides locality, so
 * the rays of a packet that march along with those inside the cuboid stay
 * exact. Enumeration is conservative (a margin of a few pixels that
 * covers float error; cuboids next to the eye are enumerated over the whole
 * tile), a visit resumes only rays (or packets) whose next sample lies in
 * the cuboid, and a final sweep completes any ray left unfinished (counted in
 * late_rays, which the tests require to be 0: the sweep is a safety net, not a
 * path).
 */
#include "camera.h"
#include "frame.h"
#include "kernel.h"
#include "skip.h"

#include <math.h>
#include <stdatomic.h>
#include <string.h>

#define MAX_POLY 8

typedef struct cuboid_frame {
	const cb__frame *f;
	const cb_render_params *p;
	int size[3];	/* cuboid size in voxels */
	int count[3];	/* cuboids per axis */
	int eye_col[3]; /* eye's cuboid column per axis, -1..count */
	/* view coordinates (right, up, depth) = view0 + sum q_a * axis_view[a]
	 * for voxel coordinates q */
	double view0[3];
	double axis_view[3][3];
	double margin;	  /* pixels added around every projected face */
	double near_eps;  /* perspective: faces are clipped at this depth */
	double near_dist; /* perspective: cuboids closer to the eye than this
			     are enumerated over the whole tile */
	int32_t *visit;	  /* cuboid indices in visit order */
	int32_t *bbox;	  /* per cuboid x0, y0, x1, y1 (inclusive pixels) */
	int32_t ncub;	  /* cuboids */
	int bbox_chunks;  /* tasks that compute bbox */
	int task_tile, tiles_x, tiles_y;
	int32_t *bin_start; /* tiles + 1 offsets into bin */
	int32_t *bin;	    /* cuboid indices per tile, in visit order */
	uint8_t *rgb;
	cb__task_stats *stats;
	/* skipping: per cuboid, 1 if all its bricks are empty (it is never
	 * visited); per axis, the cuboid column of each voxel coordinate */
	uint8_t *culled;
	int32_t *col_of[3];
	atomic_int failed;
} cuboid_frame;

/* The faces of one cuboid that face the eye. */
typedef struct cuboid_faces {
	int lo[3], hi[3]; /* voxel extent [lo, hi) */
	int n;		  /* visible faces */
	int axis[6];
	int side[6]; /* 1: the face at hi (ray moves +axis), 0: at lo */
	int near;    /* enumerate over the whole tile */
} cuboid_faces;

static void cuboid_extent(const cuboid_frame *cf, int32_t index, int c[3],
			  cuboid_faces *out)
{
	c[0] = index % cf->count[0];
	c[1] = (index / cf->count[0]) % cf->count[1];
	c[2] = index / cf->count[0] / cf->count[1];
	for (int a = 0; a < 3; a++) {
		out->lo[a] = c[a] * cf->size[a];
		int hi = out->lo[a] + cf->size[a];
		out->hi[a] = hi < cf->f->dims[a] ? hi : cf->f->dims[a];
	}
}

static void cuboid_faces_of(const cuboid_frame *cf, int32_t index,
			    cuboid_faces *out)
{
	int c[3];
	cuboid_extent(cf, index, c, out);
	out->n = 0;
	/* The faces rays leave through. Back to front, rays move toward the
	 * eye: the face facing it, none in the eye's column. Front to back,
	 * they move away: the face turned from it, and in the eye's column
	 * either face, depending on the ray. */
	for (int a = 0; a < 3; a++) {
		const int e = cf->eye_col[a];
		if (!cb__near_first(cf->f)) {
			if (c[a] == e)
				continue;
			out->axis[out->n] = a;
			out->side[out->n++] = c[a] < e;
			continue;
		}
		if (c[a] <= e) {
			out->axis[out->n] = a;
			out->side[out->n++] = 0;
		}
		if (c[a] >= e) {
			out->axis[out->n] = a;
			out->side[out->n++] = 1;
		}
	}
	out->near = out->n == 0;
	if (!out->near && !cf->f->ortho) {
		/* Distance from the eye to the cuboid box, in world units. */
		double d2 = 0.0;
		for (int a = 0; a < 3; a++) {
			double e = cf->f->eye[a];
			double lo = out->lo[a] * cf->f->spacing[a];
			double hi = out->hi[a] * cf->f->spacing[a];
			double d = e < lo ? lo - e : (e > hi ? e - hi : 0.0);
			d2 += d * d;
		}
		out->near = d2 < cf->near_dist * cf->near_dist;
	}
}

static void to_view(const cuboid_frame *cf, const double q[3], double v[3])
{
	for (int k = 0; k < 3; k++)
		v[k] = cf->view0[k] + q[0] * cf->axis_view[0][k] +
		       q[1] * cf->axis_view[1][k] + q[2] * cf->axis_view[2][k];
}

/*
 * Projects visible face k of a cuboid to pixel space. Perspective faces
 * are clipped at depth near_eps first (the part closer to the eye plane
 * lies outside the view, see near_dist). Returns the vertex count (0 if
 * nothing of the face is in front).
 */
static int face_polygon(const cuboid_frame *cf, const cuboid_faces *cb, int k,
			double *xs, double *ys)
{
	const int a = cb->axis[k], b = (a + 1) % 3, c = (a + 2) % 3;
	double v[4][3];
	static const int corner[4][2] = {{0, 0}, {1, 0}, {1, 1}, {0, 1}};
	for (int i = 0; i < 4; i++) {
		double q[3];
		q[a] = cb->side[k] ? cb->hi[a] : cb->lo[a];
		q[b] = corner[i][0] ? cb->hi[b] : cb->lo[b];
		q[c] = corner[i][1] ? cb->hi[c] : cb->lo[c];
		to_view(cf, q, v[i]);
	}
	if (cf->f->ortho) {
		for (int i = 0; i < 4; i++)
			cb__camera_view_to_screen(cf->f, v[i], &xs[i], &ys[i]);
		return 4;
	}
	/* Sutherland-Hodgman against depth >= near_eps. */
	double out[MAX_POLY][3];
	int n = 0;
	const double eps = cf->near_eps;
	for (int i = 0; i < 4; i++) {
		const double *p = v[i], *q = v[(i + 1) % 4];
		int pin = p[2] >= eps, qin = q[2] >= eps;
		if (pin)
			memcpy(out[n++], p, sizeof out[0]);
		if (pin != qin) {
			double t = (eps - p[2]) / (q[2] - p[2]);
			for (int j = 0; j < 3; j++)
				out[n][j] = p[j] + t * (q[j] - p[j]);
			out[n][2] = eps;
			n++;
		}
	}
	for (int i = 0; i < n; i++)
		cb__camera_view_to_screen(cf->f, out[i], &xs[i], &ys[i]);
	return n;
}

static double clampd(double v, double lo, double hi)
{
	return v < lo ? lo : (v > hi ? hi : v);
}

/* Pixel index range [*i0, *i1] whose centres lie in [lo - m, hi + m],
 * clamped to 0..size-1 (empty if *i0 > *i1). */
static void pixel_range(double lo, double hi, double m, int size, int *i0,
			int *i1)
{
	lo = clampd(lo - m - 0.5, -2.0, size + 1.0);
	hi = clampd(hi + m - 0.5, -2.0, size + 1.0);
	int a = (int)ceil(lo), b = (int)floor(hi);
	*i0 = a < 0 ? 0 : a;
	*i1 = b > size - 1 ? size - 1 : b;
}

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
			const int32_t m = cb__leap(f, ray->p0, ray->r, n, end);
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
			const int32_t m = cb__leap(f, ray->p0, ray->r, n, end);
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

typedef struct tile_rect {
	int x0, y0, x1, y1; /* [x0, x1) x [y0, y1) */
} tile_rect;

/* Moves ray i past the samples in empty blocks (exact, skip.h). Returns
 * its next sample. Empty cuboids are never visited, so a ray that reaches
 * one would otherwise wait at its edge. */
static inline int32_t skip_empty(const cuboid_frame *cf, cb__rays *rs, int i)
{
	int32_t n = rs->n[i];
	if (!cf->f->leap_shift || n >= rs->n_end[i])
		return n;
	const float p0[3] = {rs->p0[0][i], rs->p0[1][i], rs->p0[2][i]};
	const float r[3] = {rs->r[0][i], rs->r[1][i], rs->r[2][i]};
	n = cb__leap_through(cf->f, p0, r, n, rs->n_end[i], &rs->leapt);
	rs->n[i] = n;
	return n;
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

/* The vector loop over the rays of a tile that are not done: with
 * skipping, the cuboid pass leaves rays whose remaining samples lie in
 * never-visited empty cuboids, and they leap to their ends here. One whose
 * colour or transmittance changes had samples left to composite and counts
 * as late (the tests require none). A left-over sample that changes
 * neither (opaque black over black, back to front) goes uncounted: it
 * changes no pixel either. */
static void finish_empty(const cb__frame *f, cb__rays *rs, int count,
			 cb__task_stats *st)
{
	const int lanes = cb__lanes(f);
	for (int i0 = 0; i0 < count; i0 += lanes) {
		unsigned mask = 0;
		float before[16][4];
		for (int k = 0; k < lanes && i0 + k < count; k++) {
			const int i = i0 + k;
			if (rs->n[i] >= rs->n_end[i])
				continue;
			mask |= 1u << k;
			for (int a = 0; a < 4; a++)
				before[k][a] = rs->c[a][i];
		}
		if (!mask)
			continue;
		cb__march_group(f, rs, i0, mask);
		for (unsigned m = mask; m; m &= m - 1) {
			const int k = __builtin_ctz(m);
			int changed = 0;
			for (int a = 0; a < 4; a++)
				changed |= before[k][a] != rs->c[a][i0 + k];
			st->late_rays += changed;
		}
	}
}

/* Counts ray i and its samples if it meets the volume. */
static inline void count_ray(const cb__rays *rs, int i, cb__task_stats *st)
{
	if (rs->n[i] < rs->n_end[i]) {
		st->rays++;
		st->samples += rs->n_end[i] - rs->n[i];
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
		uint8_t *px =
		    cf->rgb +
		    ((size_t)(t->y0 + i / tw) * f->width + t->x0 + col) * 3;
		skip_empty(cf, rs, i);
		cb__ray ray;
		cb__rays_get(rs, i, &ray);
		if (ray.n < ray.n_end) {
			st->late_rays++;
			cb__march_to_end(f, interp, &ray, &st->skipped);
		}
		cb__store_pixel(&ray, px);
	}
}

/*
 * The vector path keeps a tile's rays in packets of PACKET_W x PACKET_H
 * neighbouring pixels, 16 consecutive entries of the ray arrays (lane
 * (ly % 4) * 4 + lx % 4 of packet (ly / 4) * packets_x + lx / 4). A visit
 * marches the packets that its cuboid's screen box touches, all 16 rays
 * of a packet at once while their samples are inside the cuboid: the
 * rays' state loads and stores as whole vectors, and the lanes of a
 * packet are neighbours, whose samples share the cuboid's cache lines.
 * With one cuboid for the whole volume this is tiled order.
 */
#ifndef PACKET_W
#define PACKET_W 4
#endif
#define PACKET_H (16 / PACKET_W)

static inline int packet_slot(int packets_x, int lx, int ly)
{
	return (((ly / PACKET_H) * packets_x + lx / PACKET_W) << 4) +
	       (ly % PACKET_H) * PACKET_W + lx % PACKET_W;
}

/* Copies rays src_i .. src_i + k - 1 of src to dst_i .. of dst. */
static inline __attribute__((always_inline)) void
copy_rays(cb__rays *dst, int dst_i, const cb__rays *src, int src_i, int k)
{
	const size_t bytes = (size_t)k * sizeof(float);
	for (int a = 0; a < 3; a++) {
		memcpy(dst->p0[a] + dst_i, src->p0[a] + src_i, bytes);
		memcpy(dst->r[a] + dst_i, src->r[a] + src_i, bytes);
	}
	for (int a = 0; a < 4; a++)
		memcpy(dst->c[a] + dst_i, src->c[a] + src_i, bytes);
	memcpy(dst->n + dst_i, src->n + src_i, bytes);
	memcpy(dst->n_end + dst_i, src->n_end + src_i, bytes);
}

/* The rays of a tile's row in packet order (four pixels a run), from
 * set-up into row (a scratch cb__rays of the tile's width). */
static void packets_setup_row(const cb__frame *f, const tile_rect *t, int y,
			      int packets_x, cb__rays *row, cb__rays *rs,
			      cb__task_stats *st)
{
	const int tw = t->x1 - t->x0;
	cb__ray_setup_row_soa(f, t->x0, y, tw, row, 0);
	for (int lx = 0; lx < tw; lx += PACKET_W) {
		const int i = packet_slot(packets_x, lx, y - t->y0);
		const int k = tw - lx < PACKET_W ? tw - lx : PACKET_W;
		if (k == PACKET_W) /* whole runs: fixed-size copies */
			copy_rays(rs, i, row, lx, PACKET_W);
		else
			copy_rays(rs, i, row, lx, k);
		for (int j = 0; j < k; j++)
			count_ray(rs, i + j, st);
	}
}

static inline __attribute__((always_inline)) void
render_tile_packets(const cuboid_frame *cf, const tile_rect *t, int tile_index,
		    cb__rays *rs, cb__rays *row, uint8_t *alive,
		    cb__task_stats *st)
{
	const cb__frame *f = cf->f;
	const int tw = t->x1 - t->x0, th = t->y1 - t->y0;
	const int packets_x = (tw + PACKET_W - 1) / PACKET_W;
	const int packets_y = (th + PACKET_H - 1) / PACKET_H;
	const int packets = packets_x * packets_y;
	for (int y = t->y0; y < t->y1; y++)
		packets_setup_row(f, t, y, packets_x, row, rs, st);
	int live = 0;
	for (int p = 0; p < packets; p++) {
		alive[p] = !cb__rays_done16(rs, p * 16);
		live += alive[p];
	}
	/* The bin is in back-to-front order; front to back walks it the
	 * other way. */
	const int32_t first = cf->bin_start[tile_index],
		      last = cf->bin_start[tile_index + 1];
	const int32_t visits = last - first;
	const int32_t *bin = cf->bin + first;
	const int rev = cb__near_first(f);
	cb__box_stats bs = {0, 0, 0};
	int32_t j = 0;
	for (; j < visits && live > 0; j++) {
		const int32_t index = bin[rev ? visits - 1 - j : j];
		/* The packets the cuboid's screen box touches in this tile. */
		const int32_t *b = &cf->bbox[4 * (size_t)index];
		const int qx0 = (b[0] > t->x0 ? b[0] - t->x0 : 0) / PACKET_W;
		const int qy0 = (b[1] > t->y0 ? b[1] - t->y0 : 0) / PACKET_H;
		const int qx1 =
		    (b[2] < t->x1 - 1 ? b[2] - t->x0 : tw - 1) / PACKET_W;
		const int qy1 =
		    (b[3] < t->y1 - 1 ? b[3] - t->y0 : th - 1) / PACKET_H;
		int any = 0;
		for (int qy = qy0; qy <= qy1 && !any; qy++)
			for (int qx = qx0; qx <= qx1; qx++)
				any |= alive[qy * packets_x + qx];
		if (!any) { /* no ray left to march in its footprint */
			st->cuboids_idle++;
			continue;
		}
		cuboid_faces cb;
		int c[3];
		cuboid_extent(cf, index, c, &cb);
		const float box[6] = {(float)cb.lo[0], (float)cb.lo[1],
				      (float)cb.lo[2], (float)cb.hi[0],
				      (float)cb.hi[1], (float)cb.hi[2]};
		st->cuboids++;
		for (int qy = qy0; qy <= qy1; qy++)
			for (int qx = qx0; qx <= qx1; qx++) {
				const int p = qy * packets_x + qx;
				if (!alive[p])
					continue;
				st->packet_visits++;
				if (!cb__march_box16(f, rs, p * 16, box, &bs)) {
					alive[p] = 0;
					live--;
				}
			}
	}
	st->cuboids_idle += visits - j;
	st->resumes += bs.entered;
	st->lane_steps += bs.steps * cb__lanes(f);
	st->lane_samples += bs.samples;
	/* Rays that wait at the edge of a cuboid that is never visited (all
	 * its bricks empty, at the end of their path) leap over the empty
	 * space here, several at a time. */
	if (cf->culled)
		finish_empty(f, rs, packets * 16, st);
	/* Store the pixels; safety sweep: complete any ray the cuboid pass
	 * left unfinished (after trailing empty space, which is no
	 * unfinished work). */
	for (int p = 0; p < packets; p++) {
		const int lx0 = (p % packets_x) * PACKET_W;
		const int ly0 = (p / packets_x) * PACKET_H;
		uint8_t bytes[3][16];
		const int done =
		    f->isa == CB_ISA_AVX512 && cb__rays_done16(rs, p * 16);
		if (done) /* the common case */
			cb__pixel_bytes16_avx512(rs, p * 16, bytes);
		for (int k = 0; k < 16; k++) {
			const int lx = lx0 + k % PACKET_W,
				  ly = ly0 + k / PACKET_W;
			if (lx >= tw || ly >= th)
				continue;
			uint8_t *px =
			    cf->rgb +
			    ((size_t)(t->y0 + ly) * f->width + t->x0 + lx) * 3;
			if (done) {
				for (int a = 0; a < 3; a++)
					px[a] = bytes[a][k];
				continue;
			}
			const int i = p * 16 + k;
			skip_empty(cf, rs, i);
			cb__ray ray;
			cb__rays_get(rs, i, &ray);
			if (ray.n < ray.n_end) {
				st->late_rays++;
				cb__march_to_end(f, f->interp, &ray,
						 &st->skipped);
			}
			cb__store_pixel(&ray, px);
		}
	}
}

static void tile_task(void *ctx, int index)
{
	cuboid_frame *cf = ctx;
	const cb__frame *f = cf->f;
	tile_rect t;
	t.x0 = (index % cf->tiles_x) * cf->task_tile;
	t.y0 = (index / cf->tiles_x) * cf->task_tile;
	t.x1 =
	    t.x0 + cf->task_tile < f->width ? t.x0 + cf->task_tile : f->width;
	t.y1 =
	    t.y0 + cf->task_tile < f->height ? t.y0 + cf->task_tile : f->height;
	const int tw = t.x1 - t.x0, th = t.y1 - t.y0;
	const int scalar = f->isa == CB_ISA_SCALAR;
	/* vector: whole packets, one row of set-up, a flag per packet */
	const int packets =
	    ((tw + PACKET_W - 1) / PACKET_W) * ((th + PACKET_H - 1) / PACKET_H);
	const int n = scalar ? tw * th : packets * 16;
	const size_t ray_bytes = cb__rays_bytes(n);
	const size_t row_bytes = scalar ? 0 : cb__rays_bytes(tw);
	const size_t alive_bytes = scalar ? 0 : (size_t)packets;
	uint8_t *mem =
	    cb_alloc(cf->p->alloc, ray_bytes + row_bytes + alive_bytes, 64);
	if (!mem) {
		atomic_store(&cf->failed, 1);
		return;
	}
	cb__rays rs;
	cb__rays_init(&rs, mem, n);
	/* counted here, stored once: the tasks' slots share cache lines,
	 * and counting into them made the threads' caches fight per ray */
	cb__task_stats st;
	memset(&st, 0, sizeof st);
	if (!scalar) {
		cb__rays row;
		cb__rays_init(&row, mem + ray_bytes, tw);
		render_tile_packets(cf, &t, index, &rs, &row,
				    mem + ray_bytes + row_bytes, &st);
	} else if (f->interp == CB_INTERP_LINEAR) {
		render_tile_faces(cf, CB_INTERP_LINEAR, &t, index, &rs, &st);
	} else {
		render_tile_faces(cf, CB_INTERP_NEAREST, &t, index, &rs, &st);
	}
	st.skipped += rs.leapt;
	cf->stats[index] = st;
	cb_free(cf->p->alloc, mem);
}

/* Column order along one axis: below the eye ascending, above it
 * descending, the eye's own column last. Returns the count written. */
static int axis_order(int count, int eye_col, int *out)
{
	int n = 0;
	for (int c = 0; c < count && c < eye_col; c++)
		out[n++] = c;
	for (int c = count - 1; c >= 0 && c > eye_col; c--)
		out[n++] = c;
	if (eye_col >= 0 && eye_col < count)
		out[n++] = eye_col;
	return n;
}

static int visit_order(cuboid_frame *cf, const cb_render_params *p)
{
	const cb__frame *f = cf->f;
	/* Nesting: the axis along which the view vector is longest goes
	 * innermost, so consecutive cuboids follow the rays. */
	double view[3];
	for (int a = 0; a < 3; a++) {
		double centre = 0.5 * f->dims[a] * f->spacing[a];
		view[a] = f->ortho ? f->fwd[a] : centre - f->eye[a];
		view[a] = fabs(view[a]);
	}
	int nest[3] = {0, 1, 2}; /* outer .. inner */
	for (int i = 0; i < 3; i++)
		for (int j = i + 1; j < 3; j++)
			if (view[nest[j]] < view[nest[i]]) {
				int t = nest[i];
				nest[i] = nest[j];
				nest[j] = t;
			}
	int *order[3];
	int total = cf->count[0] + cf->count[1] + cf->count[2];
	int *buf = cb_alloc(p->alloc, (size_t)total * sizeof *buf, 64);
	if (!buf)
		return CB_E_NOMEM;
	order[0] = buf;
	order[1] = buf + cf->count[0];
	order[2] = order[1] + cf->count[1];
	for (int a = 0; a < 3; a++)
		axis_order(cf->count[a], cf->eye_col[a], order[a]);
	const int o = nest[0], m = nest[1], in = nest[2];
	int32_t k = 0;
	for (int i = 0; i < cf->count[o]; i++)
		for (int j = 0; j < cf->count[m]; j++)
			for (int l = 0; l < cf->count[in]; l++) {
				int c[3];
				c[o] = order[o][i];
				c[m] = order[m][j];
				c[in] = order[in][l];
				cf->visit[k++] = (c[2] * cf->count[1] + c[1]) *
						     cf->count[0] +
						 c[0];
			}
	cb_free(p->alloc, buf);
	return CB_OK;
}

/* Screen bounding box (inclusive pixels, margin included) of a cuboid. */
static void cuboid_bbox(const cuboid_frame *cf, int32_t index, int32_t *box)
{
	const cb__frame *f = cf->f;
	cuboid_faces cb;
	cuboid_faces_of(cf, index, &cb);
	box[0] = box[1] = 1;
	box[2] = box[3] = 0; /* empty */
	if (cf->culled && cb__leap_box_empty(f, cb.lo, cb.hi)) {
		cf->culled[index] = 1;
		return; /* never visited: rays jump over it */
	}
	if (cb.near) {
		box[0] = box[1] = 0;
		box[2] = f->width - 1;
		box[3] = f->height - 1;
		return;
	}
	double xmin = INFINITY, xmax = -INFINITY, ymin = INFINITY,
	       ymax = -INFINITY;
	for (int k = 0; k < cb.n; k++) {
		double xs[MAX_POLY], ys[MAX_POLY];
		int nv = face_polygon(cf, &cb, k, xs, ys);
		for (int i = 0; i < nv; i++) {
			xmin = xs[i] < xmin ? xs[i] : xmin;
			xmax = xs[i] > xmax ? xs[i] : xmax;
			ymin = ys[i] < ymin ? ys[i] : ymin;
			ymax = ys[i] > ymax ? ys[i] : ymax;
		}
	}
	if (!(xmin <= xmax))
		return;
	int x0, x1, y0, y1;
	pixel_range(xmin, xmax, cf->margin, f->width, &x0, &x1);
	pixel_range(ymin, ymax, cf->margin, f->height, &y0, &y1);
	if (x0 > x1 || y0 > y1)
		return;
	box[0] = x0;
	box[1] = y0;
	box[2] = x1;
	box[3] = y1;
}

static void bbox_task(void *ctx, int index)
{
	cuboid_frame *cf = ctx;
	const int32_t per = (cf->ncub + cf->bbox_chunks - 1) / cf->bbox_chunks;
	const int32_t first = index * per;
	const int32_t last = first + per < cf->ncub ? first + per : cf->ncub;
	for (int32_t i = first; i < last; i++)
		cuboid_bbox(cf, i, &cf->bbox[4 * (size_t)i]);
}

/* Bins cuboids (in visit order) to the task tiles their boxes touch. */
static int bin_cuboids(cuboid_frame *cf, int32_t ncub)
{
	const int ntiles = cf->tiles_x * cf->tiles_y;
	const int T = cf->task_tile;
	cf->bin_start = cb_alloc(
	    cf->p->alloc, ((size_t)ntiles + 1) * sizeof *cf->bin_start, 64);
	if (!cf->bin_start)
		return CB_E_NOMEM;
	memset(cf->bin_start, 0, ((size_t)ntiles + 1) * sizeof *cf->bin_start);
	long long entries = 0;
	for (int32_t i = 0; i < ncub; i++) {
		const int32_t *b = &cf->bbox[4 * (size_t)cf->visit[i]];
		if (b[0] > b[2])
			continue;
		for (int ty = b[1] / T; ty <= b[3] / T; ty++)
			for (int tx = b[0] / T; tx <= b[2] / T; tx++) {
				cf->bin_start[ty * cf->tiles_x + tx + 1]++;
				entries++;
			}
	}
	if (entries > INT32_MAX)
		return CB_E_NOMEM;
	for (int t = 0; t < ntiles; t++)
		cf->bin_start[t + 1] += cf->bin_start[t];
	cf->bin =
	    cb_alloc(cf->p->alloc,
		     (size_t)(entries ? entries : 1) * sizeof *cf->bin, 64);
	if (!cf->bin)
		return CB_E_NOMEM;
	int32_t *fill =
	    cb_alloc(cf->p->alloc, (size_t)ntiles * sizeof *fill, 64);
	if (!fill)
		return CB_E_NOMEM;
	memcpy(fill, cf->bin_start, (size_t)ntiles * sizeof *fill);
	for (int32_t i = 0; i < ncub; i++) {
		const int32_t *b = &cf->bbox[4 * (size_t)cf->visit[i]];
		if (b[0] > b[2])
			continue;
		for (int ty = b[1] / T; ty <= b[3] / T; ty++)
			for (int tx = b[0] / T; tx <= b[2] / T; tx++)
				cf->bin[fill[ty * cf->tiles_x + tx]++] =
				    cf->visit[i];
	}
	cb_free(cf->p->alloc, fill);
	return CB_OK;
}

/* Float error bounds and the margins that cover them (see the top). */
static void error_margins(cuboid_frame *cf)
{
	const cb__frame *f = cf->f;
	double diag2 = 0.0, max_spacing = 0.0;
	for (int a = 0; a < 3; a++) {
		diag2 += (double)f->dims[a] * f->dims[a];
		max_spacing =
		    f->spacing[a] > max_spacing ? f->spacing[a] : max_spacing;
	}
	/* A float sample lies within this (world) distance of the exact ray
	 * through its pixel centre: p0 and n*r are at most a diagonal long
	 * and each of the few float roundings errs by 2^-24 relative; the
	 * factor 8 is a safety margin. */
	const double pos_err = 8.0 * sqrt(diag2) * max_spacing * 0x1p-24;
	/* Margin in pixels around every projected face: small, since every
	 * pixel it adds costs a resume attempt, but well above the float error
	 * of the projection (about 1e-4 pixel at ordinary distances). Rays it
	 * still misses would be completed by the safety sweep; the tests
	 * require that none are. */
	const double margin = 0.125;
	if (f->ortho) {
		cf->margin = margin + pos_err / f->pixel_size;
		cf->near_eps = 0.0;
		cf->near_dist = 0.0;
		return;
	}
	cf->margin = margin;
	/* tan of the widest ray angle, margin included. */
	const double half_diag = 0.5 * sqrt((double)f->width * f->width +
					    (double)f->height * f->height) +
				 cf->margin + 1.0;
	const double tan_max = half_diag * f->pixel_size;
	const double cos_max = 1.0 / sqrt(1.0 + tan_max * tan_max);
	/* A sample at distance >= near_dist from the eye projects within
	 * pos_err / (depth * pixel_size) <= margin / 2 of its pixel centre. */
	cf->near_dist = 2.0 * pos_err / (cf->margin * cos_max * f->pixel_size);
	/* In-view points of a face at least near_dist away have depth >=
	 * near_dist * cos_max; clip well below that. */
	cf->near_eps = 0.5 * cf->near_dist * cos_max;
}

void cb__cuboid_shape(const cb__frame *f, const cb_render_params *p,
		      int size[3])
{
	static const int paper[3] = {CB_DEFAULT_CUBOID_X, CB_DEFAULT_CUBOID_Y,
				     CB_DEFAULT_CUBOID_Z};
	int fixed = p->cuboid[0] || p->cuboid[1] || p->cuboid[2];
	if (fixed || p->cuboid_budget == 0) {
		for (int a = 0; a < 3; a++) {
			int s = p->cuboid[a] ? p->cuboid[a] : paper[a];
			size[a] = s < f->dims[a] ? s : f->dims[a];
		}
		return;
	}
	/* Long along the rays, small in projection (the paper's advice for a
	 * view-dependent shape): per axis, how far a ray moves along it per
	 * unit along the dominant axis, widened by the spread of the rays
	 * across the image; sides in that proportion, volume = the budget, and
	 * at least one cache line along x. */
	double d[3], spread = 0.0;
	for (int a = 0; a < 3; a++) {
		double centre = 0.5 * f->dims[a] * f->spacing[a];
		d[a] = fabs(f->ortho ? f->fwd[a] : centre - f->eye[a]) /
		       f->spacing[a];
	}
	if (!f->ortho)
		spread = 0.5 *
			 sqrt((double)f->width * f->width +
			      (double)f->height * f->height) *
			 f->pixel_size;
	int dom = 0;
	for (int a = 1; a < 3; a++)
		if (d[a] > d[dom])
			dom = a;
	double e[3], prod = 1.0;
	for (int a = 0; a < 3; a++) {
		e[a] = a == dom ? 1.0 : fmin(1.0, d[a] / d[dom] + spread);
		e[a] = fmax(e[a], 1e-3);
		prod *= e[a];
	}
	const double budget = (double)p->cuboid_budget;
	double k = cbrt(budget / prod), side[3];
	for (int a = 0; a < 3; a++)
		side[a] = k * e[a];
	if (side[0] < 64.0) {
		side[0] = 64.0;
		k = sqrt(budget / 64.0 / (e[1] * e[2]));
		side[1] = k * e[1];
		side[2] = k * e[2];
	}
	for (int a = 0; a < 3; a++) {
		int s = a == 0 ? (int)(side[0] / 64.0 + 0.5) * 64
			       : (int)(side[a] + 0.5);
		s = s < 2 ? 2 : s;
		size[a] = s < f->dims[a] ? s : f->dims[a];
	}
}

int cb__render_cuboid_order(const cb__frame *f, const cb_render_params *p,
			    const cb_parallel_for *pf, uint8_t *rgb,
			    cb__task_stats *total)
{
	cuboid_frame cf;
	memset(&cf, 0, sizeof cf);
	cf.f = f;
	cf.p = p;
	cf.rgb = rgb;
	atomic_init(&cf.failed, 0);
	int shape[3];
	cb__cuboid_shape(f, p, shape);
	for (int a = 0; a < 3; a++) {
		cf.size[a] = shape[a];
		cf.count[a] = (f->dims[a] + cf.size[a] - 1) / cf.size[a];
		/* The eye's column; orthographic eyes sit at infinity on the
		 * side the rays come from. */
		if (f->ortho) {
			float r = (float)f->fwd[a];
			cf.eye_col[a] = r > 0 ? -1 : (r < 0 ? cf.count[a] : -1);
		} else {
			float e = f->eye_voxel[a];
			cf.eye_col[a] = e < 0.0f ? -1
					: e >= (float)f->dims[a]
					    ? cf.count[a]
					    : (int)e / cf.size[a];
		}
		for (int k = 0; k < 3; k++)
			cf.axis_view[a][k] = 0.0;
	}
	/* view coordinates of voxel coordinate q: basis . (q * spacing - eye)
	 */
	const double *basis[3] = {f->right, f->up, f->fwd};
	for (int k = 0; k < 3; k++) {
		cf.view0[k] =
		    -(f->eye[0] * basis[k][0] + f->eye[1] * basis[k][1] +
		      f->eye[2] * basis[k][2]);
		for (int a = 0; a < 3; a++)
			cf.axis_view[a][k] = f->spacing[a] * basis[k][a];
	}
	error_margins(&cf);

	const int32_t ncub = cf.count[0] * cf.count[1] * cf.count[2];
	cf.task_tile = p->task_tile;
	cf.tiles_x = (f->width + cf.task_tile - 1) / cf.task_tile;
	cf.tiles_y = (f->height + cf.task_tile - 1) / cf.task_tile;
	const int ntiles = cf.tiles_x * cf.tiles_y;
	int rc = CB_E_NOMEM;
	cf.visit = cb_alloc(p->alloc, (size_t)ncub * sizeof *cf.visit, 64);
	cf.bbox = cb_alloc(p->alloc, (size_t)ncub * 4 * sizeof *cf.bbox, 64);
	cf.stats = cb_alloc(p->alloc, (size_t)ntiles * sizeof *cf.stats, 64);
	if (!cf.visit || !cf.bbox || !cf.stats)
		goto out;
	if (f->leap_shift) {
		const size_t cols = (size_t)f->dims[0] + (size_t)f->dims[1] +
				    (size_t)f->dims[2];
		cf.culled = cb_alloc(p->alloc, (size_t)ncub, 64);
		cf.col_of[0] =
		    cb_alloc(p->alloc, cols * sizeof *cf.col_of[0], 64);
		if (!cf.culled || !cf.col_of[0])
			goto out;
		memset(cf.culled, 0, (size_t)ncub);
		cf.col_of[1] = cf.col_of[0] + f->dims[0];
		cf.col_of[2] = cf.col_of[1] + f->dims[1];
		for (int a = 0; a < 3; a++)
			for (int v = 0; v < f->dims[a]; v++)
				cf.col_of[a][v] = v / cf.size[a];
	}
	memset(cf.stats, 0, (size_t)ntiles * sizeof *cf.stats);
	/* Every box starts empty: the parallel-for may skip tasks (a cancelled
	 * frame, see cb_parallel_for), and binning must then see no cuboid,
	 * not what the allocation held (finding F11: out-of-bounds bins). */
	for (int32_t i = 0; i < ncub; i++) {
		int32_t *b = cf.bbox + 4 * (size_t)i;
		b[0] = b[1] = 1;
		b[2] = b[3] = 0;
	}
	rc = visit_order(&cf, p);
	if (rc)
		goto out;
	/* Projection of every cuboid, in chunks over the pool: at 1024^3 it is
	 * tens of thousands of cuboids, too many for one thread per frame. */
	cf.bbox_chunks = ncub / 1024 + 1 < 64 ? ncub / 1024 + 1 : 64;
	cf.ncub = ncub;
	cb__parallel_run(pf, cf.bbox_chunks, bbox_task, &cf);
	rc = bin_cuboids(&cf, ncub);
	if (rc)
		goto out;
	cb__parallel_run(pf, ntiles, tile_task, &cf);
	if (atomic_load(&cf.failed)) {
		rc = CB_E_NOMEM;
		goto out;
	}
	for (int t = 0; t < ntiles; t++) {
		total->rays += cf.stats[t].rays;
		total->samples += cf.stats[t].samples;
		total->skipped += cf.stats[t].skipped;
		total->cuboids += cf.stats[t].cuboids;
		total->resumes += cf.stats[t].resumes;
		total->late_rays += cf.stats[t].late_rays;
		total->packet_visits += cf.stats[t].packet_visits;
		total->cuboids_idle += cf.stats[t].cuboids_idle;
		total->lane_steps += cf.stats[t].lane_steps;
		total->lane_samples += cf.stats[t].lane_samples;
	}
	rc = CB_OK;
out:
	cb_free(p->alloc, cf.col_of[0]);
	cb_free(p->alloc, cf.culled);
	cb_free(p->alloc, cf.bin);
	cb_free(p->alloc, cf.bin_start);
	cb_free(p->alloc, cf.stats);
	cb_free(p->alloc, cf.bbox);
	cb_free(p->alloc, cf.visit);
	return rc;
}
