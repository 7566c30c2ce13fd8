/*
 * render_pixel.c - pixel-order ray casting, the baseline and reference.
 *
 * Scanline order (the paper's Fig. 1): every ray walks the whole volume
 * from its far end to the eye before the next pixel starts. Tasks are
 * bands of 8 rows, so each row is still one scanline.
 *
 * Tiled order (the common practice of CPU renderers): the same rays, but
 * the screen is walked in small square tiles, rays of a tile one after
 * another; tasks are blocks of task_tile x task_tile pixels.
 */
#include "frame.h"
#include "kernel.h"
#include "parallel.h"

#include <string.h>

#define BAND_ROWS 8

typedef struct pixel_job {
	const cb__frame *f;
	uint8_t *rgb;
	int tile;      /* tiled: tile side; scanline: 0 */
	int task_tile; /* tiled: block side */
	int blocks_x;
	cb__task_stats *stats; /* one per task */
} pixel_job;

static inline __attribute__((always_inline)) void cast(const cb__frame *f,
						       cb_interp interp, int px,
						       int py, uint8_t *rgb,
						       cb__task_stats *st)
{
	cb__ray ray;
	cb__ray_setup(f, px, py, &ray);
	if (ray.n < ray.n_end) {
		st->rays++;
		st->samples += ray.n_end - ray.n;
		cb__march_to_end(f, interp, &ray, &st->skipped);
	}
	cb__put_ray(f, &ray, rgb, px, py);
}

/* The pixels of [x0, x1) x [y0, y1) in row-major order, 8 or 16 rays at a
 * time through the vector loop, each ray walked whole before its group
 * ends. A group may take the end of one row and the start of the next:
 * a tile row of 8 then fills the 16 lanes of the AVX-512 loop. */
static void cast_rect_vector(const cb__frame *f, int x0, int y0, int x1, int y1,
			     uint8_t *rgb, cb__task_stats *st, cb__rays *rs)
{
	const int lanes = cb__lanes(f);
	int gx[16], gy[16];
	int x = x0, y = y0;
	while (y < y1) {
		int k = 0;
		unsigned mask = 0;
		while (k < lanes && y < y1) {
			/* the rest of this row, up to the free lanes */
			const int seg = lanes - k < x1 - x ? lanes - k : x1 - x;
			cb__ray_setup_row_soa(f, x, y, seg, rs, k);
			for (int j = 0; j < seg; j++) {
				gx[k + j] = x + j;
				gy[k + j] = y;
			}
			k += seg;
			x += seg;
			if (x == x1) {
				x = x0;
				y++;
			}
		}
		for (int i = 0; i < k; i++) {
			if (rs->n[i] < rs->n_end[i]) {
				st->rays++;
				st->samples += rs->n_end[i] - rs->n[i];
				mask |= 1u << i;
			}
		}
		if (mask)
			cb__march_group(f, rs, 0, mask);
		if (f->isa == CB_ISA_AVX512 && !f->slab) {
			uint8_t bytes[3][16];
			cb__pixel_bytes16_avx512(f, rs, 0, bytes);
			for (int i = 0; i < k; i++) {
				uint8_t *px =
				    rgb +
				    ((size_t)gy[i] * f->width + gx[i]) * 3;
				for (int a = 0; a < 3; a++)
					px[a] = bytes[a][i];
			}
			continue;
		}
		for (int i = 0; i < k; i++) {
			cb__ray ray;
			cb__rays_get(rs, i, &ray);
			cb__put_ray(f, &ray, rgb, gx[i], gy[i]);
		}
	}
}

static inline __attribute__((always_inline)) void
rect(const cb__frame *f, cb_interp interp, int x0, int y0, int x1, int y1,
     uint8_t *rgb, cb__task_stats *st, cb__rays *rs)
{
	if (f->isa != CB_ISA_SCALAR) {
		cast_rect_vector(f, x0, y0, x1, y1, rgb, st, rs);
		return;
	}
	for (int y = y0; y < y1; y++)
		for (int x = x0; x < x1; x++)
			cast(f, interp, x, y, rgb, st);
}

static void scanline_task(void *ctx, int index)
{
	const pixel_job *job = ctx;
	const cb__frame *f = job->f;
	int y0 = index * BAND_ROWS;
	int y1 = y0 + BAND_ROWS < f->height ? y0 + BAND_ROWS : f->height;
	/* counted here, stored once: the tasks' slots share cache lines,
	 * and counting into them made the threads' caches fight per ray */
	cb__task_stats local, *st = &local;
	memset(&local, 0, sizeof local);
	_Alignas(64) float mem[12 * 32]; /* cb__rays_bytes(16) */
	cb__rays rs;
	cb__rays_init(&rs, mem, 16);
	if (f->interp == CB_INTERP_LINEAR)
		rect(f, CB_INTERP_LINEAR, 0, y0, f->width, y1, job->rgb, st,
		     &rs);
	else
		rect(f, CB_INTERP_NEAREST, 0, y0, f->width, y1, job->rgb, st,
		     &rs);
	st->skipped += rs.leapt;
	job->stats[index] = local;
}

static void tiled_task(void *ctx, int index)
{
	const pixel_job *job = ctx;
	const cb__frame *f = job->f;
	const int bx0 = (index % job->blocks_x) * job->task_tile;
	const int by0 = (index / job->blocks_x) * job->task_tile;
	const int bx1 =
	    bx0 + job->task_tile < f->width ? bx0 + job->task_tile : f->width;
	const int by1 =
	    by0 + job->task_tile < f->height ? by0 + job->task_tile : f->height;
	/* counted here, stored once: the tasks' slots share cache lines,
	 * and counting into them made the threads' caches fight per ray */
	cb__task_stats local, *st = &local;
	memset(&local, 0, sizeof local);
	_Alignas(64) float mem[12 * 32]; /* cb__rays_bytes(16) */
	cb__rays rs;
	cb__rays_init(&rs, mem, 16);
	for (int ty = by0; ty < by1; ty += job->tile)
		for (int tx = bx0; tx < bx1; tx += job->tile) {
			int x1 = tx + job->tile < bx1 ? tx + job->tile : bx1;
			int y1 = ty + job->tile < by1 ? ty + job->tile : by1;
			if (f->interp == CB_INTERP_LINEAR)
				rect(f, CB_INTERP_LINEAR, tx, ty, x1, y1,
				     job->rgb, st, &rs);
			else
				rect(f, CB_INTERP_NEAREST, tx, ty, x1, y1,
				     job->rgb, st, &rs);
		}
	st->skipped += rs.leapt;
	job->stats[index] = local;
}

int cb__render_pixel_order(const cb__frame *f, const cb_render_params *p,
			   const cb_parallel_for *pf, uint8_t *rgb,
			   cb__task_stats *total)
{
	pixel_job job = {.f = f, .rgb = rgb};
	int tasks;
	if (p->algo == CB_ALGO_TILED) {
		/* Blocks hold whole tiles, so the walk inside a block is the
		 * same whatever the block size. */
		int block = p->task_tile < p->tile
				? p->tile
				: p->task_tile / p->tile * p->tile;
		job.tile = p->tile;
		job.task_tile = block;
		job.blocks_x = (f->width + block - 1) / block;
		tasks = job.blocks_x * ((f->height + block - 1) / block);
	} else {
		tasks = (f->height + BAND_ROWS - 1) / BAND_ROWS;
	}
	job.stats = cb_alloc(p->alloc, (size_t)tasks * sizeof *job.stats, 64);
	if (!job.stats)
		return CB_E_NOMEM;
	memset(job.stats, 0, (size_t)tasks * sizeof *job.stats);
	cb__parallel_run(pf, tasks,
			 p->algo == CB_ALGO_TILED ? tiled_task : scanline_task,
			 &job);
	for (int i = 0; i < tasks; i++) {
		total->rays += job.stats[i].rays;
		total->samples += job.stats[i].samples;
		total->skipped += job.stats[i].skipped;
	}
	cb_free(p->alloc, job.stats);
	return CB_OK;
}
