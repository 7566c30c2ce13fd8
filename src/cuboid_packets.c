/*
 * cuboid_packets.c - cuboid order's path for the vector loops: packets of
 * 4 x 4 neighbouring rays marched in step through each cuboid (the design
 * and why are in docs/DESIGN.md, Traversals, item 5). The set-up above it
 * is render_cuboid.c.
 */
#include "cuboid_frame.h"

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

/*
 * The vector path keeps a tile's rays in packets of CB__PACKET_W x
 * CB__PACKET_H neighbouring pixels, 16 consecutive entries of the ray arrays
 * (lane (ly % 4) * 4 + lx % 4 of packet (ly / 4) * packets_x + lx / 4). A visit
 * marches the packets that its cuboid's screen box touches, all 16 rays
 * of a packet at once while their samples are inside the cuboid: the
 * rays' state loads and stores as whole vectors, and the lanes of a
 * packet are neighbours, whose samples share the cuboid's cache lines.
 * With one cuboid for the whole volume this is tiled order.
 */

static inline int packet_slot(int packets_x, int lx, int ly)
{
	return (((ly / CB__PACKET_H) * packets_x + lx / CB__PACKET_W) << 4) +
	       (ly % CB__PACKET_H) * CB__PACKET_W + lx % CB__PACKET_W;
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
	for (int lx = 0; lx < tw; lx += CB__PACKET_W) {
		const int i = packet_slot(packets_x, lx, y - t->y0);
		const int k = tw - lx < CB__PACKET_W ? tw - lx : CB__PACKET_W;
		if (k == CB__PACKET_W) /* whole runs: fixed-size copies */
			copy_rays(rs, i, row, lx, CB__PACKET_W);
		else
			copy_rays(rs, i, row, lx, k);
		for (int j = 0; j < k; j++)
			count_ray(rs, i + j, st);
	}
}

void cb__cuboid_tile_packets(const cuboid_frame *cf, const tile_rect *t,
			     int tile_index, cb__rays *rs, cb__rays *row,
			     uint8_t *alive, cb__task_stats *st)
{
	const cb__frame *f = cf->f;
	const int tw = t->x1 - t->x0, th = t->y1 - t->y0;
	const int packets_x = (tw + CB__PACKET_W - 1) / CB__PACKET_W;
	const int packets_y = (th + CB__PACKET_H - 1) / CB__PACKET_H;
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
		const int qx0 =
		    (b[0] > t->x0 ? b[0] - t->x0 : 0) / CB__PACKET_W;
		const int qy0 =
		    (b[1] > t->y0 ? b[1] - t->y0 : 0) / CB__PACKET_H;
		const int qx1 =
		    (b[2] < t->x1 - 1 ? b[2] - t->x0 : tw - 1) / CB__PACKET_W;
		const int qy1 =
		    (b[3] < t->y1 - 1 ? b[3] - t->y0 : th - 1) / CB__PACKET_H;
		/* one pass over the footprint: the box is made at the first
		 * packet with rays left; none left, the cuboid is idle */
		float box[6];
		int visited = 0;
		for (int qy = qy0; qy <= qy1; qy++)
			for (int qx = qx0; qx <= qx1; qx++) {
				const int p = qy * packets_x + qx;
				if (!alive[p])
					continue;
				if (!visited) {
					cuboid_faces cb;
					int c[3];
					cuboid_extent(cf, index, c, &cb);
					for (int a = 0; a < 3; a++) {
						box[a] = (float)cb.lo[a];
						box[3 + a] = (float)cb.hi[a];
					}
					st->cuboids++;
					visited = 1;
				}
				st->packet_visits++;
				if (!cb__march_box16(f, rs, p * 16, box, &bs)) {
					alive[p] = 0;
					live--;
				}
			}
		st->cuboids_idle += !visited; /* no ray left to march in
						 its footprint */
	}
	st->cuboids_idle += visits - j;
	st->resumes += bs.entered;
	st->lane_steps += bs.steps * cb__lanes(f);
	st->lane_samples += bs.samples;
	/* Rays that wait at the edge of a cuboid that is never visited (all
	 * its bricks empty, at the end of their path) leap over the empty
	 * space here, several at a time. */
	if (cf->culled && !f->rel_window) /* (its group loop counts offsets
					     from the origin; else the sweep
					     below leaps them, one by one) */
		finish_empty(f, rs, packets * 16, st);
	/* Store the pixels; safety sweep: complete any ray the cuboid pass
	 * left unfinished (after trailing empty space, which is no
	 * unfinished work). */
	for (int p = 0; p < packets; p++) {
		const int lx0 = (p % packets_x) * CB__PACKET_W;
		const int ly0 = (p / packets_x) * CB__PACKET_H;
		uint8_t bytes[3][16];
		const int done = f->isa == CB_ISA_AVX512 && !f->slab &&
				 cb__rays_done16(rs, p * 16);
		if (done) /* the common case */
			cb__pixel_bytes16_avx512(f, rs, p * 16, bytes);
		for (int k = 0; k < 16; k++) {
			const int lx = lx0 + k % CB__PACKET_W,
				  ly = ly0 + k / CB__PACKET_W;
			if (lx >= tw || ly >= th)
				continue;
			if (done) {
				uint8_t *px =
				    cf->rgb + ((size_t)(t->y0 + ly) * f->width +
					       t->x0 + lx) *
						  3;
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
			cb__put_ray(f, &ray, cf->rgb, t->x0 + lx, t->y0 + ly);
		}
	}
}
