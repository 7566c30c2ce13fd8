/*
 * cuboid_frame.h - what cuboid order's frame set-up (render_cuboid.c)
 * hands its two visit paths below it: the paper's scalar path
 * (cuboid_faces.c) and the vector loops' packets (cuboid_packets.c). The
 * frame's cuboid grid, visit bins and screen boxes, and the geometry both
 * the set-up and the paper's path use (internal).
 */
#ifndef CUBOID_CUBOID_FRAME_H
#define CUBOID_CUBOID_FRAME_H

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

typedef struct tile_rect {
	int x0, y0, x1, y1; /* [x0, x1) x [y0, y1) */
} tile_rect;

static inline void cuboid_extent(const cuboid_frame *cf, int32_t index,
				 int c[3], cuboid_faces *out)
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

static inline void cuboid_faces_of(const cuboid_frame *cf, int32_t index,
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

static inline void to_view(const cuboid_frame *cf, const double q[3],
			   double v[3])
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
static inline int face_polygon(const cuboid_frame *cf, const cuboid_faces *cb,
			       int k, double *xs, double *ys)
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

static inline double clampd(double v, double lo, double hi)
{
	return v < lo ? lo : (v > hi ? hi : v);
}

/* Pixel index range [*i0, *i1] whose centres lie in [lo - m, hi + m],
 * clamped to 0..size-1 (empty if *i0 > *i1). */
static inline void pixel_range(double lo, double hi, double m, int size,
			       int *i0, int *i1)
{
	lo = clampd(lo - m - 0.5, -2.0, size + 1.0);
	hi = clampd(hi + m - 0.5, -2.0, size + 1.0);
	int a = (int)ceil(lo), b = (int)floor(hi);
	*i0 = a < 0 ? 0 : a;
	*i1 = b > size - 1 ? size - 1 : b;
}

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

/* Counts ray i and its samples if it meets the volume. */
static inline void count_ray(const cb__rays *rs, int i, cb__task_stats *st)
{
	if (rs->n[i] < rs->n_end[i]) {
		st->rays++;
		st->samples += rs->n_end[i] - rs->n[i];
	}
}

/* The paper's path (the scalar loop) over one task tile: rays in
 * row-major order in rs (tw * th of them), each visit enumerating the
 * pixels of its cuboid's visible faces. cuboid_faces.c. */
void cb__cuboid_tile_faces(const cuboid_frame *cf, const tile_rect *t,
			   int tile_index, cb__rays *rs, cb__task_stats *st);

/* The vector path's packets: CB__PACKET_W x CB__PACKET_H neighbouring
 * pixels, one vector of 16 rays. */
#define CB__PACKET_W 4
#define CB__PACKET_H 4

/* Ray slots the vector path needs for a tile of tw x th pixels (whole
 * packets). */
static inline int cb__cuboid_packet_slots(int tw, int th)
{
	return (tw + CB__PACKET_W - 1) / CB__PACKET_W *
	       ((th + CB__PACKET_H - 1) / CB__PACKET_H) * 16;
}

/* The vector loops' path over one task tile: rays in packets of 4 x 4
 * pixels in rs (cb__cuboid_packet_slots of them), row a scratch cb__rays
 * of the tile's width for set-up, alive one byte per packet.
 * cuboid_packets.c. */
void cb__cuboid_tile_packets(const cuboid_frame *cf, const tile_rect *t,
			     int tile_index, cb__rays *rs, cb__rays *row,
			     uint8_t *alive, cb__task_stats *st);

#endif
