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
 * inside the cuboid (cuboid_packets.c; the paper's path is cuboid_faces.c).
 * Either way every cache line fetched for a cuboid is used by all the rays that
 * need it before the visits move on.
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
#include "cuboid_frame.h"

#include <math.h>
#include <stdatomic.h>
#include <string.h>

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
	const int slots = cb__cuboid_packet_slots(tw, th);
	const int n = scalar ? tw * th : slots;
	const size_t ray_bytes = cb__rays_bytes(n);
	const size_t row_bytes = scalar ? 0 : cb__rays_bytes(tw);
	const size_t alive_bytes = scalar ? 0 : (size_t)slots / 16;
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
		cb__cuboid_tile_packets(cf, &t, index, &rs, &row,
					mem + ray_bytes + row_bytes, &st);
	} else {
		cb__cuboid_tile_faces(cf, &t, index, &rs, &st);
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
	/* outside the crop: no ray has a sample in it */
	for (int a = 0; a < 3; a++)
		if ((float)cb.hi[a] <= f->box_lo[a] ||
		    (float)cb.lo[a] >= f->box_hi[a])
			return;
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
	if (f->rel_window) { /* the offset window must hold a cuboid */
		const int tallest = 2 * f->rel_window - 2;
		shape[2] = shape[2] < tallest ? shape[2] : tallest;
		shape[2] = shape[2] > 1 ? shape[2] : 1;
	}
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

	/* counted in 64 bits: cb_render_params_check bounds it, but only
	 * about for a per-frame shape (a wrapped count once sized the visit
	 * table at a byte: issue 16) */
	const long long cuboids =
	    (long long)cf.count[0] * cf.count[1] * cf.count[2];
	if (cuboids > 4 * CB_MAX_CUBOIDS)
		return CB_E_TOO_LARGE;
	const int32_t ncub = (int32_t)cuboids;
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
