/*
 * skip.c - empty-space skipping (see skip.h for why it is exact): the
 * per-frame brick pyramid, and the scalar jump that the vector loops'
 * leap16 (kernel_avx512.c) and leap8 (kernel_avx2.c) mirror lane by lane.
 */
#include "parallel.h"
#include "skip.h"

#include <assert.h>
#include <math.h>
#include <stdatomic.h>
#include <string.h>

/* Whether table entries lo..hi (inclusive) are all the identity. */
static int all_identity(const int32_t *opaque_before, int lo, int hi)
{
	return opaque_before[hi + 1] - opaque_before[lo] == 0;
}

/* Prefix counts of the frame's non-identity table entries (size + 1),
 * for O(1) range tests; returns whether sampling is trilinear. */
static int opaque_prefix(const cb__frame *f, int32_t *opaque_before)
{
	const int linear = f->interp == CB_INTERP_LINEAR;
	const int entries = linear ? CB__LINEAR_TABLE_SIZE : 256;
	opaque_before[0] = 0;
	for (int i = 0; i < entries; i++)
		opaque_before[i + 1] =
		    opaque_before[i] + (f->table[i].t != 1.0f);
	return linear;
}

/* Whether every sample a range can produce is the identity. */
static int range_empty(const int32_t *opaque_before, int linear,
		       const cb_range *r)
{
	return linear
		   ? all_identity(opaque_before, r->lo_halo * 4, r->hi_halo * 4)
		   : all_identity(opaque_before, r->lo, r->hi);
}

/* Coarser levels of the brick pyramid: cells per axis of level k. */
static int level_count(const int nbricks[3], int k, int count[3])
{
	int all_one = 1;
	for (int a = 0; a < 3; a++) {
		count[a] = (int)(((long long)nbricks[a] + (1ll << k) - 1) >> k);
		all_one &= count[a] == 1;
	}
	return all_one;
}

static size_t cells_of(const int count[3])
{
	return (size_t)count[0] * (size_t)count[1] * (size_t)count[2];
}

/*
 * A frame skips (CB_SKIP_AUTO) when at least this share of its bricks is
 * empty. Skipping paid on every volume measured with trilinear sampling.
 * With nearest sampling, whose samples cost about as little as the block
 * lookup, it cost a little on the small MRI while the loops looked up
 * every step, so auto used to leave small volumes alone; since the vector
 * loops leave out lookups in occupied space (CB__LEAP_IDLE) it costs
 * nothing there and pays on the phantoms, and the size rule is gone
 * (docs/BENCHMARKS.md, section 4, "Empty-space skipping", has the
 * measurements side by side). The scalar loop still looks up every step:
 * it is the reference, not the fast path.
 */
#define LEAP_MIN_EMPTY_SHARE 0.05

int cb__leap_pays(const cb_volume *vol, size_t empty_bricks)
{
	const double bricks =
	    (double)vol->nbricks[0] * vol->nbricks[1] * vol->nbricks[2];
	return (double)empty_bricks >= LEAP_MIN_EMPTY_SHARE * bricks;
}

enum { MAX_LEVELS = 16 };

/* One frame's pyramid build, in tasks over slabs of one z each. */
typedef struct leap_job {
	const cb_volume *vol;
	int32_t opaque_before[CB__LINEAR_TABLE_SIZE + 1];
	int linear;
	const uint8_t *level[MAX_LEVELS]; /* level[0]: the bricks' flags */
	uint8_t *out;			  /* the level being built */
	int count[MAX_LEVELS][3];	  /* cells per axis of each level */
	int levels, k;			  /* levels built; the one building */
	atomic_size_t empty;		  /* empty bricks */
} leap_job;

/* Bytes of the pyramid: the bricks' shifts (with the slack frame.h asks
 * for), then every coarser level. */
static size_t pyramid_bytes(const cb_volume *vol)
{
	int count[3];
	level_count(vol->nbricks, 0, count);
	size_t bytes = cells_of(count) + 4;
	for (int k = 1; !level_count(vol->nbricks, k - 1, count); k++) {
		level_count(vol->nbricks, k, count);
		bytes += cells_of(count);
	}
	return (bytes + 63) / 64 * 64;
}

size_t cb__leap_bytes(const cb_volume *vol)
{
	return pyramid_bytes(vol) + sizeof(leap_job); /* the build's state */
}

static size_t cell_index(const int count[3], int x, int y, int z)
{
	return ((size_t)z * (size_t)count[1] + (size_t)y) * (size_t)count[0] +
	       (size_t)x;
}

/* Level 0, slab z: 1 for an empty brick, else 0. */
static void flag_task(void *ctx, int z)
{
	leap_job *job = ctx;
	const int *nb = job->vol->nbricks;
	const size_t first = cell_index(nb, 0, 0, z);
	const size_t n = (size_t)nb[0] * (size_t)nb[1];
	uint8_t *flag = (uint8_t *)job->level[0];
	size_t empty = 0;
	for (size_t i = first; i < first + n; i++) {
		flag[i] = (uint8_t)range_empty(job->opaque_before, job->linear,
					       &job->vol->brick_ranges[i]);
		empty += flag[i];
	}
	atomic_fetch_add(&job->empty, empty);
}

/* Level k, slab z: a cell is empty iff its (up to) 8 children are. */
static void level_task(void *ctx, int z)
{
	leap_job *job = ctx;
	const int k = job->k;
	const int *c = job->count[k], *pc = job->count[k - 1];
	const uint8_t *prev = job->level[k - 1];
	uint8_t *out = job->out + cell_index(c, 0, 0, z);
	for (int y = 0; y < c[1]; y++)
		for (int x = 0; x < c[0]; x++) {
			int e = 1;
			for (int d = 0; d < 8 && e; d++) {
				const int cx = 2 * x + (d & 1),
					  cy = 2 * y + (d >> 1 & 1),
					  cz = 2 * z + (d >> 2);
				if (cx < pc[0] && cy < pc[1] && cz < pc[2])
					e = prev[cell_index(pc, cx, cy, cz)];
			}
			*out++ = (uint8_t)e;
		}
}

/* Slab z of bricks: the flag becomes the shift of the largest empty
 * level that holds the brick. */
static void shift_task(void *ctx, int z)
{
	leap_job *job = ctx;
	const int *nb = job->vol->nbricks;
	uint8_t *shift = (uint8_t *)job->level[0];
	for (int y = 0; y < nb[1]; y++)
		for (int x = 0; x < nb[0]; x++) {
			uint8_t *s = &shift[cell_index(nb, x, y, z)];
			if (!*s)
				continue;
			int k = 1;
			while (k < job->levels &&
			       job->level[k][cell_index(job->count[k], x >> k,
							y >> k, z >> k)])
				k++;
			*s = (uint8_t)(CB_BRICK_SHIFT + k - 1);
		}
}

size_t cb__leap_build(uint8_t *mem, const cb_volume *vol, cb__frame *f,
		      const cb_parallel_for *pf)
{
	/* Zeroed first: the parallel-for may skip tasks (a cancelled frame,
	 * whose image is thrown away), and then every byte must still be a
	 * valid shift, 0 (not empty) or at most CB_BRICK_SHIFT + MAX_LEVELS:
	 * a loop shifts by it. */
	memset(mem, 0, pyramid_bytes(vol));
	leap_job *job = (leap_job *)(void *)(mem + pyramid_bytes(vol));
	job->vol = vol;
	job->linear = opaque_prefix(f, job->opaque_before);
	atomic_init(&job->empty, 0);
	const int *nb = vol->nbricks;
	uint8_t *shift = mem;
	job->level[0] = shift;
	level_count(nb, 0, job->count[0]);
	cb__parallel_run(pf, nb[2], flag_task, job);
	memset(shift + cells_of(nb), 0, 4);

	uint8_t *next = shift + cells_of(nb) + 4;
	job->levels = 1;
	while (job->levels < MAX_LEVELS &&
	       !level_count(nb, job->levels - 1, job->count[job->levels - 1])) {
		job->k = job->levels;
		level_count(nb, job->k, job->count[job->k]);
		job->out = next;
		cb__parallel_run(pf, job->count[job->k][2], level_task, job);
		job->level[job->k] = next;
		next += cells_of(job->count[job->k]);
		job->levels++;
	}
	cb__parallel_run(pf, nb[2], shift_task, job);
	f->leap_shift = shift;
	f->brick_pitch_y = nb[0];
	f->brick_pitch_z = nb[0] * nb[1];
	return atomic_load(&job->empty);
}

int cb__leap_box_empty(const cb__frame *f, const int lo[3], const int hi[3])
{
	int b0[3], b1[3];
	for (int a = 0; a < 3; a++) {
		b0[a] = lo[a] >> CB_BRICK_SHIFT;
		b1[a] = (hi[a] - 1) >> CB_BRICK_SHIFT;
	}
	for (int z = b0[2]; z <= b1[2]; z++)
		for (int y = b0[1]; y <= b1[1]; y++)
			for (int x = b0[0]; x <= b1[0]; x++)
				if (!f->leap_shift[(size_t)z *
						       f->brick_pitch_z +
						   (size_t)y *
						       f->brick_pitch_y +
						   (size_t)x])
					return 0;
	return 1;
}

/*
 * If sample n lies in an empty block, the samples n..m that lie in it
 * are skipped: m is estimated from the distance to the block's faces and
 * taken only if pos(m), computed as every loop computes it, lies in the
 * block too. Each coordinate of pos is monotone in the sample index, so
 * then every sample n..m lies in the block (a box); otherwise only sample
 * n, whose block was looked up, is skipped.
 */
int32_t cb__leap(const cb__frame *f, const float p0[3], const float r[3],
		 int32_t n, int32_t n_end, float cur)
{
	int ix[3];
	float pos[3];
	for (int a = 0; a < 3; a++) {
		pos[a] = cb__pos(p0[a], r[a], n);
		ix[a] = (int)pos[a];
	}
	const size_t brick =
	    (size_t)(ix[2] >> CB_BRICK_SHIFT) * f->brick_pitch_z +
	    (size_t)(ix[1] >> CB_BRICK_SHIFT) * f->brick_pitch_y +
	    (size_t)(ix[0] >> CB_BRICK_SHIFT);
	int s = f->leap_shift[brick];
	/* a brick that cannot raise the ray's value: that brick alone */
	if (!s && f->brick_top && (float)f->brick_top[brick] <= cur)
		s = CB_BRICK_SHIFT;
	if (!s)
		return n;
	float k = 16777216.0f;
	for (int a = 0; a < 3; a++) {
		const int lo = ix[a] >> s << s;
		const float d = r[a] > 0.0f ? pos[a] - (float)lo
					    : (float)(lo + (1 << s)) - pos[a];
		const float steps = d / fabsf(r[a]);
		k = steps < k ? steps : k;
	}
	int32_t kk = (int32_t)k - 1;
	kk = kk > 0 ? kk : 0;
	kk = kk < n_end - n - 1 ? kk : n_end - n - 1;
	const int32_t m = n + kk;
	for (int a = 0; a < 3; a++)
		if ((int)cb__pos(p0[a], r[a], m) >> s != ix[a] >> s) {
			kk = 0;
			break;
		}
	assert(n + kk + 1 <= n_end);
	return n + kk + 1;
}
