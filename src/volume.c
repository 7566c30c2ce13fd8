/*
 * volume.c - volume storage: aligned, padded, bordered, with per-brick
 * value ranges (the metadata empty-space skipping and a frame's cuboid
 * culling read, whatever shape the frame gives its cuboids).
 *
 * Layout. Rows of x are contiguous; every row and slice starts on a 64-byte
 * line. Around the data lies a one-voxel border replicating the edge voxels
 * (clamp-to-edge), so trilinear sampling reads (x-1..x+1) without tests.
 * The x border of row (y, z) lives in the padding of the rows beside it:
 * voxel (-1, y, z) is the byte before the row, voxel (nx, y, z) the byte
 * after it, so the row itself stays line-aligned.
 *
 * Pitches. With a power-of-two size such as 512^3, consecutive rows and
 * slices are multiples of 4 KiB apart and every row of a cuboid maps to the
 * same few L1 sets: the cuboid evicts itself. pick_pitches() pads the row
 * pitch to an odd number of lines and searches the slice pitch (within 64
 * extra lines) for the one that spreads the lines of the paper's cuboid most
 * evenly over the 64 sets of a 32 KiB, 8-way L1.
 */
#include "cuboid.h"
#include "slab.h"

#include <assert.h>
#include <emmintrin.h>
#include <math.h>
#include <stdio.h>
#include <string.h>
#include <sys/mman.h>

#define LINE 64
#define L1_SETS 64
#define HUGE_PAGE (2u << 20)
/* Volumes at least this large get 2 MiB alignment and MADV_HUGEPAGE. */
#define HUGE_THRESHOLD (32u << 20)

/* Largest number of lines of the default cuboid that share one L1 set when
 * rows are py lines apart and slices pz lines apart. */
static int max_set_load(size_t py, size_t pz, int cx, int cy, int cz)
{
	int load[L1_SETS] = {0};
	int worst = 0;
	int lines_per_row = (cx + LINE - 1) / LINE;
	for (int z = 0; z < cz; z++)
		for (int y = 0; y < cy; y++)
			for (int l = 0; l < lines_per_row; l++) {
				size_t line =
				    (size_t)z * pz + (size_t)y * py + (size_t)l;
				int s = (int)(line % L1_SETS);
				if (++load[s] > worst)
					worst = load[s];
			}
	return worst;
}

static void pick_pitches(const int dims[3], size_t *pitch_y, size_t *pitch_z)
{
	/* Room for the row and its two border bytes. */
	size_t py = ((size_t)dims[0] + 2 + LINE - 1) / LINE;
	if (py > 1 && py % 2 == 0)
		py++; /* odd: consecutive rows walk through every set */
	size_t base = py * ((size_t)dims[1] + 2);
	int cx = dims[0] < CB_DEFAULT_CUBOID_X ? dims[0] : CB_DEFAULT_CUBOID_X;
	int cy = dims[1] < CB_DEFAULT_CUBOID_Y ? dims[1] : CB_DEFAULT_CUBOID_Y;
	int cz = dims[2] < CB_DEFAULT_CUBOID_Z ? dims[2] : CB_DEFAULT_CUBOID_Z;
	size_t best = base;
	int best_load = max_set_load(py, base, cx, cy, cz);
	for (size_t extra = 1; extra < L1_SETS && best_load > 1; extra++) {
		int load = max_set_load(py, base + extra, cx, cy, cz);
		if (load < best_load) {
			best_load = load;
			best = base + extra;
		}
	}
	*pitch_y = py * LINE;
	*pitch_z = best * LINE;
}

static int checked_mul(size_t a, size_t b, size_t *out)
{
	if (a != 0 && b > SIZE_MAX / a)
		return -1;
	*out = a * b;
	return 0;
}

int cb_volume_create(cb_volume **out, const int dims[3],
		     const double spacing[3], size_t max_bytes,
		     const cb_allocator *alloc, cb_error *err)
{
	return cb__volume_create_slices(out, dims, spacing, max_bytes, alloc,
					-1, dims[2] + 1, err);
}

/*
 * A slab volume's storage: the whole volume's layout in address space
 * (reserved, not committed: MAP_NORESERVE), of which only the slices
 * held are ever written, so only they take memory. The vector loops
 * read voxel 0 for their idle lanes and the kernels' offsets count from
 * the origin, which thus stay where they are for a whole volume; those
 * reads of slices not held find zero pages.
 */
static void *map_slab(size_t bytes)
{
	void *p = mmap(NULL, bytes, PROT_READ | PROT_WRITE,
		       MAP_PRIVATE | MAP_ANONYMOUS | MAP_NORESERVE, -1, 0);
	return p == MAP_FAILED ? NULL : p;
}

static void free_storage(const cb_volume *v, const cb_allocator *va)
{
	if (v->storage_map_bytes_)
		munmap(v->storage_, v->storage_map_bytes_);
	else
		cb_free(va, v->storage_);
}

/* Slices [lo, hi) clamped to the stored range of a dims[2]-slice volume,
 * its two border slices included; 0 if none is left. */
static int clamp_slices(int nz, int *lo, int *hi)
{
	*lo = *lo < -1 ? -1 : *lo;
	*hi = *hi > nz + 1 ? nz + 1 : *hi;
	return *lo < *hi;
}

int cb__volume_create_slices(cb_volume **out, const int dims[3],
			     const double spacing[3], size_t max_bytes,
			     const cb_allocator *alloc, int slice_lo,
			     int slice_hi, cb_error *err)
{
	*out = NULL;
	for (int a = 0; a < 3; a++) {
		if (dims[a] < 1 || dims[a] > CB_MAX_DIM)
			return cb_error_set(
			    err, CB_E_TOO_LARGE,
			    "volume dimension %c = %d outside 1..%d", "xyz"[a],
			    dims[a], CB_MAX_DIM);
		if (spacing && !(spacing[a] > 0 && spacing[a] < 1e30))
			return cb_error_set(err, CB_E_INVALID,
					    "volume spacing %c = %g is not a "
					    "positive finite number",
					    "xyz"[a], spacing[a]);
	}
	if (spacing) {
		double lo = fmin(spacing[0], fmin(spacing[1], spacing[2]));
		double hi = fmax(spacing[0], fmax(spacing[1], spacing[2]));
		if (hi / lo > CB_MAX_SPACING_RATIO)
			return cb_error_set(
			    err, CB_E_INVALID,
			    "volume spacing %g x %g x %g: the largest is %.4g "
			    "times the smallest, more than the %g allowed "
			    "(every ray would take that many samples per "
			    "voxel)",
			    spacing[0], spacing[1], spacing[2], hi / lo,
			    CB_MAX_SPACING_RATIO);
	}
	if (!clamp_slices(dims[2], &slice_lo, &slice_hi))
		return cb_error_set(err, CB_E_INVALID,
				    "volume slices %d..%d: none of %d..%d",
				    slice_lo, slice_hi, -1, dims[2] + 1);
	const int slab = slice_lo > -1 || slice_hi < dims[2] + 1;
	size_t pitch_y, pitch_z, bytes, whole;
	pick_pitches(dims, &pitch_y, &pitch_z);
	if (checked_mul(pitch_z, (size_t)dims[2] + 2, &whole) ||
	    whole > SIZE_MAX - 2 * LINE ||
	    checked_mul(pitch_z, (size_t)(slice_hi - slice_lo), &bytes) ||
	    bytes > SIZE_MAX - 2 * LINE)
		return cb_error_set(err, CB_E_TOO_LARGE,
				    "volume %dx%dx%d overflows memory sizes",
				    dims[0], dims[1], dims[2]);
	bytes += 2 * LINE; /* the x border before the first and after the
			      last row */
	if (max_bytes && bytes > max_bytes)
		return cb_error_set(
		    err, CB_E_TOO_LARGE,
		    "volume %dx%dx%d needs %zu bytes, more than "
		    "the %zu allowed",
		    dims[0], dims[1], dims[2], bytes, max_bytes);

	cb_volume *v = cb_alloc(alloc, sizeof *v, 64);
	if (!v)
		return cb_error_set(err, CB_E_NOMEM,
				    "out of memory for a volume header");
	memset(v, 0, sizeof *v);
	if (alloc) {
		v->alloc_ = *alloc;
		v->has_alloc_ = 1;
	}
	const cb_allocator *va = v->has_alloc_ ? &v->alloc_ : NULL;
	int huge = bytes >= HUGE_THRESHOLD;
	if (slab) {
		v->storage_ = map_slab(whole + 2 * LINE);
		v->storage_map_bytes_ = v->storage_ ? whole + 2 * LINE : 0;
	} else {
		v->storage_ = cb_alloc(va, bytes, huge ? HUGE_PAGE : LINE);
	}
	if (!v->storage_) {
		cb_free(va, v);
		return cb_error_set(err, CB_E_NOMEM,
				    "out of memory for %zu bytes of voxels",
				    bytes);
	}
#ifdef MADV_HUGEPAGE
	if (!slab && huge && madvise(v->storage_, bytes, MADV_HUGEPAGE) == 0)
		v->storage_hugepage_ = 1;
#endif
	if (!slab) /* a new mapping is zero */
		memset(v->storage_, 0, bytes);
	v->storage_bytes_ = bytes;
	v->pitch_y = pitch_y;
	v->pitch_z = pitch_z;
	v->origin = (uint8_t *)v->storage_ + LINE + pitch_z + pitch_y;
	v->slab = slab;
	v->slice_lo = slice_lo;
	v->slice_hi = slice_hi;
	for (int a = 0; a < 3; a++) {
		v->dims[a] = dims[a];
		v->spacing[a] = spacing ? spacing[a] : 1.0;
	}
	size_t nbrick = 1;
	for (int a = 0; a < 3; a++) {
		v->nbricks[a] = (dims[a] + CB_BRICK - 1) / CB_BRICK;
		nbrick *= (size_t)v->nbricks[a];
	}
	v->brick_ranges = cb_alloc(va, nbrick * sizeof *v->brick_ranges, 64);
	if (!v->brick_ranges) {
		cb_volume_free(v);
		return cb_error_set(err, CB_E_NOMEM,
				    "out of memory for brick metadata");
	}
	memset(v->brick_ranges, 0, nbrick * sizeof *v->brick_ranges);
	/* No orientation: LPS as stored (cuboid.h, cb_volume.affine);
	 * loaders of oriented files replace it. */
	v->affine[0][0] = -v->spacing[0];
	v->affine[1][1] = -v->spacing[1];
	v->affine[2][2] = v->spacing[2];
	v->affine[3][3] = 1.0;
	snprintf(v->axes, sizeof v->axes, "LPS");
	snprintf(v->file_axes, sizeof v->file_axes, "LPS");
	snprintf(v->orientation_from, sizeof v->orientation_from, "none");
	snprintf(v->name, sizeof v->name, "volume");
	v->source_type = CB_TYPE_UINT8;
	v->window_lo = 0;
	v->window_hi = 255;
	*out = v;
	return CB_OK;
}

/* Replicates the edge voxels into the one-voxel border, in the slices
 * held. */
static void fill_border(cb_volume *v)
{
	const int nx = v->dims[0], ny = v->dims[1], nz = v->dims[2];
	const int z_lo = v->slice_lo < 0 ? 0 : v->slice_lo;
	const int z_hi = v->slice_hi > nz ? nz : v->slice_hi;
	for (int z = z_lo; z < z_hi; z++)
		for (int y = 0; y < ny; y++) {
			uint8_t *row = cb_volume_row(v, y, z);
			row[-1] = row[0];
			row[nx] = row[nx - 1];
		}
	/* y borders (whole rows including their x border bytes). */
	for (int z = z_lo; z < z_hi; z++) {
		uint8_t *first = cb_volume_row(v, 0, z) - 1;
		uint8_t *last = cb_volume_row(v, ny - 1, z) - 1;
		memcpy(first - v->pitch_y, first, (size_t)nx + 2);
		memcpy(last + v->pitch_y, last, (size_t)nx + 2);
	}
	/* z borders (whole slices including their y border rows). */
	for (int y = -1; y <= ny; y++) {
		uint8_t *first = cb_volume_row(v, y, 0) - 1;
		uint8_t *last = cb_volume_row(v, y, nz - 1) - 1;
		if (v->slice_lo == -1)
			memcpy(first - v->pitch_z, first, (size_t)nx + 2);
		if (v->slice_hi == nz + 1)
			memcpy(last + v->pitch_z, last, (size_t)nx + 2);
	}
}

/* A slab volume's value range and histogram: of the slices it holds (the
 * border not counted); no brick ranges (cb_render_slab does not skip). */
static void histogram_slices(const cb_volume *v, int z0, int z1,
			     uint64_t out[256]);

static void slab_values(cb_volume *v)
{
	const int z_lo = v->slice_lo < 0 ? 0 : v->slice_lo;
	const int z_hi = v->slice_hi > v->dims[2] ? v->dims[2] : v->slice_hi;
	histogram_slices(v, z_lo, z_hi, v->histogram);
	v->value_lo = 255;
	v->value_hi = 0;
	for (int k = 0; k < 256; k++)
		if (v->histogram[k]) {
			v->value_lo =
			    k < v->value_lo ? (uint8_t)k : v->value_lo;
			v->value_hi = (uint8_t)k;
		}
}

/* Bytes i < len of a 16-byte mask set, the others clear. */
static __m128i first_bytes(int len)
{
	const __m128i index =
	    _mm_setr_epi8(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15);
	return _mm_cmplt_epi8(index, _mm_set1_epi8((char)len));
}

static uint8_t min_byte(__m128i v)
{
	_Alignas(16) uint8_t b[16];
	_mm_store_si128((__m128i *)b, v);
	uint8_t m = b[0];
	for (int i = 1; i < 16; i++)
		m = b[i] < m ? b[i] : m;
	return m;
}

static uint8_t max_byte(__m128i v)
{
	_Alignas(16) uint8_t b[16];
	_mm_store_si128((__m128i *)b, v);
	uint8_t m = b[0];
	for (int i = 1; i < 16; i++)
		m = b[i] > m ? b[i] : m;
	return m;
}

/*
 * Range of one brick: its own voxels, and with the one-voxel halo that
 * trilinear samples inside it read (voxels lo-1 .. hi+1, the border
 * included). One 16-byte load per row covers the brick's 8 + 2 bytes; it
 * never leaves the storage (rows are padded, and the storage has a line
 * of slack after its last row).
 */
static void brick_range(const cb_volume *v, int bx, int by, int bz,
			cb_range *out)
{
	int lo[3], hi[3];
	const int b[3] = {bx, by, bz};
	for (int a = 0; a < 3; a++) {
		lo[a] = b[a] * CB_BRICK;
		hi[a] = lo[a] + CB_BRICK - 1;
		hi[a] = hi[a] < v->dims[a] - 1 ? hi[a] : v->dims[a] - 1;
	}
	/* byte 0 of a load is voxel lo[0] - 1 */
	const __m128i halo = first_bytes(hi[0] - lo[0] + 3);
	const __m128i own =
	    _mm_andnot_si128(first_bytes(1), first_bytes(hi[0] - lo[0] + 2));
	/* outside bytes become 255 for the minimum, 0 for the maximum */
	const __m128i ones = _mm_set1_epi8((char)0xff);
	const __m128i not_halo = _mm_andnot_si128(halo, ones),
		      not_own = _mm_andnot_si128(own, ones);
	__m128i hmin = ones, hmax = _mm_setzero_si128();
	__m128i omin = hmin, omax = hmax;
	for (int z = lo[2] - 1; z <= hi[2] + 1; z++)
		for (int y = lo[1] - 1; y <= hi[1] + 1; y++) {
			const uint8_t *row =
			    v->origin + lo[0] - 1 +
			    (ptrdiff_t)y * (ptrdiff_t)v->pitch_y +
			    (ptrdiff_t)z * (ptrdiff_t)v->pitch_z;
			const __m128i w = _mm_loadu_si128((const __m128i *)row);
			hmin = _mm_min_epu8(hmin, _mm_or_si128(w, not_halo));
			hmax = _mm_max_epu8(hmax, _mm_and_si128(w, halo));
			if (z < lo[2] || z > hi[2] || y < lo[1] || y > hi[1])
				continue;
			omin = _mm_min_epu8(omin, _mm_or_si128(w, not_own));
			omax = _mm_max_epu8(omax, _mm_and_si128(w, own));
		}
	out->lo = min_byte(omin);
	out->hi = max_byte(omax);
	out->lo_halo = min_byte(hmin);
	out->hi_halo = max_byte(hmax);
	assert(out->lo_halo <= out->lo && out->hi <= out->hi_halo);
}

/*
 * Counts the voxels of each value into v->histogram. Four partial tables,
 * one per byte of a group of four: runs of one value (empty space is
 * most of many volumes) would otherwise make every increment wait for
 * the one before it on the same counter.
 */
/* Adds the counts of voxel slices z0..z1-1 to out. */
static void histogram_slices(const cb_volume *v, int z0, int z1,
			     uint64_t out[256])
{
	uint32_t part[4][256];
	memset(out, 0, 256 * sizeof *out);
	const int nx = v->dims[0];
	for (int z = z0; z < z1; z++) {
		/* per slice: CB_MAX_DIM^2 voxels fit a 32-bit count */
		memset(part, 0, sizeof part);
		for (int y = 0; y < v->dims[1]; y++) {
			const uint8_t *row =
			    v->origin + (ptrdiff_t)y * (ptrdiff_t)v->pitch_y +
			    (ptrdiff_t)z * (ptrdiff_t)v->pitch_z;
			int x = 0;
			for (; x + 4 <= nx; x += 4) {
				part[0][row[x]]++;
				part[1][row[x + 1]]++;
				part[2][row[x + 2]]++;
				part[3][row[x + 3]]++;
			}
			for (; x < nx; x++)
				part[0][row[x]]++;
		}
		for (int k = 0; k < 256; k++)
			out[k] += (uint64_t)part[0][k] + part[1][k] +
				  part[2][k] + part[3][k];
	}
}

int cb_volume_histogram_slices(const cb_volume *vol, int z0, int z1,
			       uint64_t out[256], cb_error *err)
{
	if (!vol || !vol->storage_ || z0 < 0 || z1 > vol->dims[2] || z0 > z1 ||
	    z0 < vol->slice_lo || z1 > vol->slice_hi)
		return cb_error_set(err, CB_E_INVALID,
				    "histogram of slices [%d, %d): not held",
				    z0, z1);
	histogram_slices(vol, z0, z1, out);
	return CB_OK;
}

/* One layer of bricks (bz) and the histogram of its voxel slices: a
 * task of cb_volume_finish_on, writing only its own bricks and its own
 * row of counts. */
typedef struct finish_ctx {
	cb_volume *v;
	uint64_t (*counts)[256]; /* per layer */
} finish_ctx;

static void finish_layer(void *arg, int bz)
{
	finish_ctx *c = arg;
	cb_volume *v = c->v;
	const int *nb = v->nbricks;
	cb_range *br = v->brick_ranges + (size_t)bz * nb[1] * nb[0];
	for (int by = 0; by < nb[1]; by++)
		for (int bx = 0; bx < nb[0]; bx++, br++)
			brick_range(v, bx, by, bz, br);
	int z1 = (bz + 1) * CB_BRICK;
	histogram_slices(v, bz * CB_BRICK, z1 < v->dims[2] ? z1 : v->dims[2],
			 c->counts[bz]);
}

int cb_volume_finish_on(cb_volume *v, const cb_parallel_for *pf, cb_error *err)
{
	if (!v || !v->storage_)
		return cb_error_set(err, CB_E_INVALID, "no volume to finish");
	fill_border(v);
	if (v->slab) {
		slab_values(v);
		return CB_OK;
	}
	const int *nb = v->nbricks;
	const cb_allocator *va = v->has_alloc_ ? &v->alloc_ : NULL;
	finish_ctx c = {v, cb_alloc(va, (size_t)nb[2] * sizeof *c.counts, 64)};
	if (!c.counts)
		return cb_error_set(err, CB_E_NOMEM,
				    "out of memory for the histogram of %d "
				    "layers",
				    nb[2]);
	if (pf && pf->run)
		pf->run(pf->self, nb[2], finish_layer, &c);
	else
		for (int bz = 0; bz < nb[2]; bz++)
			finish_layer(&c, bz);
	memset(v->histogram, 0, sizeof v->histogram);
	for (int bz = 0; bz < nb[2]; bz++)
		for (int k = 0; k < 256; k++)
			v->histogram[k] += c.counts[bz][k];
	cb_free(va, c.counts);
	v->value_lo = 255;
	v->value_hi = 0;
	const cb_range *br = v->brick_ranges;
	for (size_t i = 0; i < (size_t)nb[0] * nb[1] * nb[2]; i++, br++) {
		v->value_lo = br->lo < v->value_lo ? br->lo : v->value_lo;
		v->value_hi = br->hi > v->value_hi ? br->hi : v->value_hi;
	}
	return CB_OK;
}

int cb_volume_finish(cb_volume *v, cb_error *err)
{
	return cb_volume_finish_on(v, NULL, err);
}

int cb_volume_keep_slices(cb_volume *v, int slice_lo, int slice_hi,
			  cb_error *err)
{
	if (!v || !v->storage_)
		return cb_error_set(err, CB_E_INVALID, "no volume to cut");
	if (!clamp_slices(v->dims[2], &slice_lo, &slice_hi) ||
	    slice_lo < v->slice_lo || slice_hi > v->slice_hi)
		return cb_error_set(err, CB_E_INVALID,
				    "volume slices %d..%d: not within the "
				    "%d..%d held",
				    slice_lo, slice_hi, v->slice_lo,
				    v->slice_hi);
	const cb_allocator *va = v->has_alloc_ ? &v->alloc_ : NULL;
	const size_t bytes =
	    (size_t)(slice_hi - slice_lo) * v->pitch_z + 2 * LINE;
	const size_t whole = v->pitch_z * ((size_t)v->dims[2] + 2) + 2 * LINE;
	uint8_t *mem = map_slab(whole);
	if (!mem)
		return cb_error_set(err, CB_E_NOMEM,
				    "out of memory for %zu bytes of voxels",
				    bytes);
	/* slice slice_lo and the line before it, at the offset they have */
	const size_t at = (size_t)(slice_lo + 1) * v->pitch_z;
	memcpy(mem + at, (const uint8_t *)v->storage_ + at, bytes);
	free_storage(v, va);
	v->storage_ = mem;
	v->storage_map_bytes_ = whole;
	v->storage_bytes_ = bytes;
	v->storage_hugepage_ = 0;
	v->origin = mem + LINE + v->pitch_z + v->pitch_y;
	v->slab = slice_lo > -1 || slice_hi < v->dims[2] + 1;
	v->slice_lo = slice_lo;
	v->slice_hi = slice_hi;
	return CB_OK;
}

size_t cb_volume_resident_bytes(const cb_volume *v)
{
	if (!v)
		return 0;
	return v->storage_bytes_ + sizeof *v +
	       (size_t)v->nbricks[0] * (size_t)v->nbricks[1] *
		   (size_t)v->nbricks[2] * sizeof *v->brick_ranges;
}

void cb_volume_free(cb_volume *v)
{
	if (!v)
		return;
	cb_allocator a = v->alloc_;
	const cb_allocator *va = v->has_alloc_ ? &a : NULL;
	cb_free(va, v->brick_ranges);
	free_storage(v, va);
	cb_free(va, v);
}
