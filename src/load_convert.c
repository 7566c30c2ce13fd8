/*
 * load_convert.c - cb__load_source: the one pipeline every format goes
 * through (window, map to 8 bits, finish the volume). Below every loader,
 * above load_util.c.
 *
 * Window rules (the same for every format):
 *   - uint8 sources are copied as they are; their window is the physical
 *     value of 0..255 (0..255 unless a NIfTI file scales them).
 *   - other types map physical value v (stored * slope + inter) to
 *     round(clamp((v - lo) / (hi - lo), 0, 1) * 255).
 *   - lo..hi is the caller's window, or else the 0.5..99.5 percentile
 *     range of the finite samples: exact for 8- and 16-bit integers (one
 *     bin per value), to 1/65536 of the data range for the others (min/max
 *     pass, then a 65536-bin histogram; lo is the lower edge of its bin,
 *     hi the upper edge). If the percentiles coincide but the data does
 *     not (e.g. a mask that is 99.6% zero), the full min..max is used, so
 *     the rare values stay visible.
 *   - lo == hi (a constant volume) is a threshold: v > lo -> 255, else 0.
 *     No division by zero.
 *   - NaN maps to 0; +-inf clamp to 255 / 0 and are left out of the
 *     percentiles.
 */
#include "load_internal.h"
#include "slab.h"
#include "orient.h"

#include <assert.h>
#include <math.h>
#include <stdio.h>
#include <string.h>

/* Bins of the float histogram: the precision of a float window. */
#define FLOAT_BINS 65536

/* Maps physical value v through window lo..hi; see the rules above. */
static inline uint8_t map_value(double v, double lo, double hi)
{
	if (isnan(v))
		return 0;
	if (hi == lo)
		return v > lo ? 255 : 0;
	double t = (v - lo) / (hi - lo);
	if (!(t > 0))
		return 0;
	if (t >= 1)
		return 255;
	/* round(s), half away from zero, without a libm call: s - q is
	 * exact, whereas s + 0.5 can round up a value just below .5. */
	double s = t * 255.0;
	uint8_t q = (uint8_t)s;
	return (uint8_t)(q + (s - q >= 0.5));
}

/* 8- and 16-bit integers are windowed and mapped through one table entry
 * per stored value; the others go through doubles. */
static int is_table_type(cb__stype t)
{
	return t == CB__U8 || t == CB__I8 || t == CB__U16 || t == CB__I16;
}

/* Table size and the offset that makes a stored value a table index. */
static size_t table_size(cb__stype t)
{
	return cb__stype_size(t) == 1 ? 256 : 65536;
}

static long table_offset(cb__stype t)
{
	return t == CB__I8 ? 128 : t == CB__I16 ? 32768 : 0;
}

/* Converts n samples of type t to doubles. */
static void to_double(const void *p, cb__stype t, int n, double *d)
{
	switch (t) {
	case CB__U8:
		for (int i = 0; i < n; i++)
			d[i] = ((const uint8_t *)p)[i];
		break;
	case CB__I8:
		for (int i = 0; i < n; i++)
			d[i] = ((const int8_t *)p)[i];
		break;
	case CB__U16:
		for (int i = 0; i < n; i++)
			d[i] = ((const uint16_t *)p)[i];
		break;
	case CB__I16:
		for (int i = 0; i < n; i++)
			d[i] = ((const int16_t *)p)[i];
		break;
	case CB__F32:
		for (int i = 0; i < n; i++)
			d[i] = ((const float *)p)[i];
		break;
	case CB__I32:
		for (int i = 0; i < n; i++)
			d[i] = ((const int32_t *)p)[i];
		break;
	case CB__F64:
		for (int i = 0; i < n; i++)
			d[i] = ((const double *)p)[i];
		break;
	}
}

/* Adds row p of a table type to hist (indexed by value + offset). */
static void hist_row(const void *p, cb__stype t, int n, uint64_t *hist)
{
	switch (t) {
	case CB__U8:
		for (int i = 0; i < n; i++)
			hist[((const uint8_t *)p)[i]]++;
		break;
	case CB__I8:
		for (int i = 0; i < n; i++)
			hist[((const int8_t *)p)[i] + 128]++;
		break;
	case CB__U16:
		for (int i = 0; i < n; i++)
			hist[((const uint16_t *)p)[i]]++;
		break;
	case CB__I16:
		for (int i = 0; i < n; i++)
			hist[((const int16_t *)p)[i] + 32768]++;
		break;
	default:
		assert(0 && "not a table type");
	}
}

/* Maps row p of a table type through table into out. */
static void table_row(const void *p, cb__stype t, int n, const uint8_t *table,
		      uint8_t *out)
{
	switch (t) {
	case CB__U8:
		for (int i = 0; i < n; i++)
			out[i] = table[((const uint8_t *)p)[i]];
		break;
	case CB__I8:
		for (int i = 0; i < n; i++)
			out[i] = table[((const int8_t *)p)[i] + 128];
		break;
	case CB__U16:
		for (int i = 0; i < n; i++)
			out[i] = table[((const uint16_t *)p)[i]];
		break;
	case CB__I16:
		for (int i = 0; i < n; i++)
			out[i] = table[((const int16_t *)p)[i] + 32768];
		break;
	default:
		assert(0 && "not a table type");
	}
}

/* Ranks (0-based, in sorted order) of the 0.5 and 99.5 percentiles of n
 * samples: nearest rank, rounding outward so the window never shrinks
 * below what the percentile promises. */
static void percentile_ranks(uint64_t n, uint64_t *lo, uint64_t *hi)
{
	assert(n > 0);
	double last = (double)(n - 1);
	*lo = (uint64_t)floor(0.005 * last);
	*hi = (uint64_t)ceil(0.995 * last);
	if (*hi > n - 1)
		*hi = n - 1;
}

/* Bin holding the sample of rank r. */
static size_t hist_rank(const uint64_t *hist, size_t nbins, uint64_t r)
{
	uint64_t c = 0;
	for (size_t i = 0; i < nbins; i++) {
		c += hist[i];
		if (c > r)
			return i;
	}
	return nbins - 1;
}

/* Stored-value window lo..hi and range min..max; `found` is 0 when the
 * source has no finite sample at all. */
typedef struct stored_window {
	double lo, hi, min, max;
	int found;
} stored_window;

/* Percentile window of a table type: one exact pass. */
static int window_table(const cb__source *s, uint64_t *hist, stored_window *w,
			cb_error *err)
{
	size_t nbins = table_size(s->type);
	memset(hist, 0, nbins * sizeof *hist);
	for (int z = 0; z < s->dims[2]; z++)
		for (int y = 0; y < s->dims[1]; y++) {
			const void *p;
			int rc = s->row(s->ctx, y, z, &p, err);
			if (rc)
				return rc;
			hist_row(p, s->type, s->dims[0], hist);
		}
	uint64_t n =
	    (uint64_t)s->dims[0] * (uint64_t)s->dims[1] * (uint64_t)s->dims[2];
	uint64_t rlo, rhi;
	percentile_ranks(n, &rlo, &rhi);
	double off = (double)table_offset(s->type);
	w->lo = (double)hist_rank(hist, nbins, rlo) - off;
	w->hi = (double)hist_rank(hist, nbins, rhi) - off;
	w->min = (double)hist_rank(hist, nbins, 0) - off;
	w->max = (double)hist_rank(hist, nbins, n - 1) - off;
	w->found = 1;
	return CB_OK;
}

/* min + f * (max - min) without overflowing when max - min does not fit
 * a double; exact at f = 0 and f = 1. */
static double lerp(double min, double max, double f)
{
	return min * (1.0 - f) + max * f;
}

/* Percentile window of a float-like type: a min/max pass, then a pass
 * filling FLOAT_BINS bins over min..max. */
static int window_float(const cb__source *s, double *dbuf, uint64_t *hist,
			stored_window *w, cb_error *err)
{
	const int nx = s->dims[0];
	double mn = INFINITY, mx = -INFINITY;
	uint64_t n = 0;
	for (int z = 0; z < s->dims[2]; z++)
		for (int y = 0; y < s->dims[1]; y++) {
			const void *p;
			int rc = s->row(s->ctx, y, z, &p, err);
			if (rc)
				return rc;
			to_double(p, s->type, nx, dbuf);
			for (int i = 0; i < nx; i++) {
				double d = dbuf[i];
				if (!isfinite(d))
					continue;
				n++;
				mn = d < mn ? d : mn;
				mx = d > mx ? d : mx;
			}
		}
	w->found = n > 0;
	if (!w->found)
		return CB_OK;
	w->min = mn;
	w->max = mx;
	if (mn == mx) {
		w->lo = w->hi = mn;
		return CB_OK;
	}
	/* Halves keep (d - mn) / (mx - mn) finite for any finite data. */
	const double half_min = mn * 0.5, half_range = mx * 0.5 - mn * 0.5;
	memset(hist, 0, FLOAT_BINS * sizeof *hist);
	for (int z = 0; z < s->dims[2]; z++)
		for (int y = 0; y < s->dims[1]; y++) {
			const void *p;
			int rc = s->row(s->ctx, y, z, &p, err);
			if (rc)
				return rc;
			to_double(p, s->type, nx, dbuf);
			for (int i = 0; i < nx; i++) {
				double d = dbuf[i];
				if (!isfinite(d))
					continue;
				double f = (d * 0.5 - half_min) / half_range;
				size_t b = (size_t)(f * FLOAT_BINS);
				hist[b < FLOAT_BINS ? b : FLOAT_BINS - 1]++;
			}
		}
	uint64_t rlo, rhi;
	percentile_ranks(n, &rlo, &rhi);
	size_t blo = hist_rank(hist, FLOAT_BINS, rlo);
	size_t bhi = hist_rank(hist, FLOAT_BINS, rhi);
	w->lo = lerp(mn, mx, (double)blo / FLOAT_BINS);
	w->hi = lerp(mn, mx, (double)(bhi + 1) / FLOAT_BINS);
	return CB_OK;
}

/* Physical window lo..hi from stored-value percentiles: scaling is
 * monotonic, so a negative slope swaps the ends. */
static void physical_window(const cb__source *s, const stored_window *w,
			    double *lo, double *hi)
{
	if (!w->found) {
		*lo = *hi = 0;
		return;
	}
	double a = w->lo, b = w->hi;
	if (a == b && w->min < w->max) {
		a = w->min;
		b = w->max;
	}
	a = a * s->slope + s->inter;
	b = b * s->slope + s->inter;
	*lo = a < b ? a : b;
	*hi = a < b ? b : a;
}

/* Where the file's voxels go in storage: file voxel (x, y, z) at
 * v->origin + start + x step[0] + y step[1] + z step[2] (signed bytes);
 * identity: each file row is a storage row. Only the file voxels
 * lo[a] <= a < hi[a] on each file axis a go (are read at all): every
 * voxel of a whole volume; for a slab volume the file axis that storage
 * z comes from is limited to the slab's slices. That is a range of file
 * slices when it is file z (flipped or not), of file rows in each slice
 * when it is file y, and of the samples in every row when it is file x
 * (every row is then read and only those samples kept). */
typedef struct placement {
	int identity;
	ptrdiff_t start, step[3];
	int lo[3], hi[3];
} placement;

static placement place(const cb__orient *o, const cb_volume *v)
{
	placement pl = {.identity = cb__orient_is_identity(o)};
	const ptrdiff_t pitch[3] = {1, (ptrdiff_t)v->pitch_y,
				    (ptrdiff_t)v->pitch_z};
	for (int r = 0; r < 3; r++) {
		pl.step[o->perm[r]] = o->flip[r] ? -pitch[r] : pitch[r];
		if (o->flip[r])
			pl.start += (ptrdiff_t)(o->dims[r] - 1) * pitch[r];
		pl.lo[o->perm[r]] = 0;
		pl.hi[o->perm[r]] = o->dims[r];
	}
	/* the storage slices held, the border slices not counted (they
	 * are copies: cb_volume_finish) */
	const int nz = o->dims[2], a = o->perm[2];
	const int z_lo = v->slice_lo < 0 ? 0 : v->slice_lo;
	const int z_hi = v->slice_hi > nz ? nz : v->slice_hi;
	pl.lo[a] = o->flip[2] ? nz - z_hi : z_lo;
	pl.hi[a] = o->flip[2] ? nz - z_lo : z_hi;
	return pl;
}

/* The storage of file row (y, z): the row itself, or rowbuf, which
 * put_row then scatters. */
static uint8_t *row_out(const placement *pl, cb_volume *v, uint8_t *rowbuf,
			int y, int z)
{
	return pl->identity ? cb_volume_row(v, y, z) : rowbuf;
}

/* Scatters the samples lo[0] <= x < hi[0] of rowbuf, file row (y, z). */
static void put_row(const placement *pl, cb_volume *v, const uint8_t *rowbuf,
		    int y, int z)
{
	if (pl->identity)
		return;
	uint8_t *d = v->origin + pl->start + (ptrdiff_t)y * pl->step[1] +
		     (ptrdiff_t)z * pl->step[2];
	const ptrdiff_t dx = pl->step[0];
	for (int x = pl->lo[0]; x < pl->hi[0]; x++)
		d[(ptrdiff_t)x * dx] = rowbuf[x];
}

/* Buffers of one conversion, from the caller's allocator. */
typedef struct convert_buffers {
	uint64_t *hist;
	uint8_t *table;
	double *dbuf;
} convert_buffers;

static void buffers_free(const cb_allocator *a, convert_buffers *b)
{
	cb_free(a, b->hist);
	cb_free(a, b->table);
	cb_free(a, b->dbuf);
}

/* Converts src into v (created, not finished) through pl (rowbuf: nx
 * bytes unless pl is the identity); sets the window. */
static int convert(const cb__source *s, const cb_load_options *opt,
		   const placement *pl, uint8_t *rowbuf, cb_volume *v,
		   cb_error *err)
{
	const int nx = s->dims[0];
	const void *p;
	int rc;

	/* The file rows that hold the volume's slices (place; for a slab
	 * volume, the window above reads all of them), in file order. */
	const int y_lo = pl->lo[1], y_hi = pl->hi[1];
	const int z_lo = pl->lo[2], z_hi = pl->hi[2];
	if (s->type == CB__U8) {
		for (int z = z_lo; z < z_hi; z++)
			for (int y = y_lo; y < y_hi; y++) {
				if ((rc = s->row(s->ctx, y, z, &p, err)))
					return rc;
				memcpy(row_out(pl, v, rowbuf, y, z), p,
				       (size_t)nx);
				put_row(pl, v, rowbuf, y, z);
			}
		v->window_lo = 0 * s->slope + s->inter;
		v->window_hi = 255 * s->slope + s->inter;
		return CB_OK;
	}

	const cb_allocator *a = opt->alloc;
	const int table = is_table_type(s->type);
	const size_t nbins = table ? table_size(s->type) : FLOAT_BINS;
	convert_buffers b = {0};
	if (!opt->window_set) {
		b.hist = cb_alloc(a, nbins * sizeof *b.hist, 64);
		if (!b.hist)
			goto nomem;
	}
	if (table)
		b.table = cb_alloc(a, nbins, 64);
	else
		b.dbuf = cb_alloc(a, (size_t)nx * sizeof *b.dbuf, 64);
	if (!b.table && !b.dbuf)
		goto nomem;

	double lo = opt->window_lo, hi = opt->window_hi;
	if (!opt->window_set) {
		stored_window w = {0};
		rc = table ? window_table(s, b.hist, &w, err)
			   : window_float(s, b.dbuf, b.hist, &w, err);
		if (rc) {
			buffers_free(a, &b);
			return rc;
		}
		physical_window(s, &w, &lo, &hi);
	}

	if (table) {
		long off = table_offset(s->type);
		for (size_t i = 0; i < nbins; i++) {
			double stored = (double)((long)i - off);
			b.table[i] =
			    map_value(stored * s->slope + s->inter, lo, hi);
		}
	}
	for (int z = z_lo; z < z_hi; z++)
		for (int y = y_lo; y < y_hi; y++) {
			if ((rc = s->row(s->ctx, y, z, &p, err))) {
				buffers_free(a, &b);
				return rc;
			}
			uint8_t *out = row_out(pl, v, rowbuf, y, z);
			if (table) {
				table_row(p, s->type, nx, b.table, out);
			} else {
				to_double(p, s->type, nx, b.dbuf);
				for (int i = 0; i < nx; i++)
					out[i] = map_value(
					    b.dbuf[i] * s->slope + s->inter, lo,
					    hi);
			}
			put_row(pl, v, rowbuf, y, z);
		}
	buffers_free(a, &b);
	v->window_lo = lo;
	v->window_hi = hi;
	return CB_OK;

nomem:
	buffers_free(a, &b);
	return cb_error_set(err, CB_E_NOMEM,
			    "%s: out of memory for conversion buffers",
			    s->path);
}

/* The file's order as it is, unless its orientation says more. */
static int plan(const cb__source *src, cb__orient *o, cb_error *err)
{
	memset(o, 0, sizeof *o);
	for (int a = 0; a < 3; a++)
		o->perm[a] = a;
	memcpy(o->dims, src->dims, sizeof o->dims);
	memcpy(o->spacing, src->spacing, sizeof o->spacing);
	if (!src->orientation_from)
		return CB_OK;
	return cb__orient_plan(src->affine, src->dims, src->path,
			       strcmp(src->orientation_from, "space") == 0
				   ? "space directions"
			       : strcmp(src->orientation_from, "dicom") == 0
				   ? "Image Orientation/Position (Patient)"
				   : src->orientation_from,
			       o, err);
}

int cb__source_dims(const cb__source *src, int dims[3], cb_error *err)
{
	cb__orient o;
	int rc = plan(src, &o, err);
	if (!rc)
		memcpy(dims, o.dims, sizeof o.dims);
	return rc;
}

int cb__source_slab_rows(const cb__source *src, int slice_lo, int slice_hi,
			 int *z_lo, int *z_hi, cb_error *err)
{
	cb__orient o;
	int rc = plan(src, &o, err);
	if (rc)
		return rc;
	const int nz = o.dims[2];
	const int lo = slice_lo < 0 ? 0 : slice_lo;
	const int hi = slice_hi > nz ? nz : slice_hi;
	*z_lo = 0;
	*z_hi = src->dims[2];
	/* storage z from an in-plane file axis, or no slice: every slice */
	if (o.perm[2] != 2 || lo >= hi)
		return CB_OK;
	/* place(): the file slices that hold storage slices lo .. hi - 1 */
	*z_lo = o.flip[2] ? nz - hi : lo;
	*z_hi = o.flip[2] ? nz - lo : hi;
	return CB_OK;
}

int cb__source_window(const cb__source *s, const cb_allocator *a, double *lo,
		      double *hi, cb_error *err)
{
	const int table = is_table_type(s->type);
	const size_t nbins = table ? table_size(s->type) : FLOAT_BINS;
	uint64_t *hist = cb_alloc(a, nbins * sizeof *hist, 64);
	double *dbuf =
	    table ? NULL : cb_alloc(a, (size_t)s->dims[0] * sizeof *dbuf, 64);
	int rc = CB_OK;
	if (!hist || (!table && !dbuf)) {
		rc = cb_error_set(err, CB_E_NOMEM,
				  "%s: out of memory for the window histogram",
				  s->path);
	} else {
		stored_window w = {0};
		rc = table ? window_table(s, hist, &w, err)
			   : window_float(s, dbuf, hist, &w, err);
		if (!rc)
			physical_window(s, &w, lo, hi);
	}
	cb_free(a, hist);
	cb_free(a, dbuf);
	return rc;
}

int cb__load_source(const cb__source *src, const cb_load_options *opt,
		    cb_volume **out, cb_error *err)
{
	assert(src && opt && out && src->row);
	*out = NULL;
	if (opt->window_set &&
	    !(isfinite(opt->window_lo) && isfinite(opt->window_hi)))
		return cb_error_set(err, CB_E_INVALID,
				    "%s: window %g..%g is not finite",
				    src->path, opt->window_lo, opt->window_hi);
	/* The file's own window (DICOM) when the caller gives none. */
	cb_load_options with_window;
	if (!opt->window_set && src->window_set) {
		with_window = *opt;
		with_window.window_set = 1;
		with_window.window_lo = src->window_lo;
		with_window.window_hi = src->window_hi;
		opt = &with_window;
	}
	cb__orient o;
	int rc = plan(src, &o, err);
	if (rc)
		return rc;
	cb_volume *v;
	cb_error inner = {0};
	/* a slab read as one where rows can be asked for in any order
	 * (place picks the file rows that hold its slices, in any
	 * orientation); else whole (cb_volume_load cuts it) */
	const int slab = opt->slices_set && src->random_access;
	rc = cb__volume_create_slices(&v, o.dims, o.spacing, cb__max_bytes(opt),
				      opt->alloc, slab ? opt->slice_lo : -1,
				      slab ? opt->slice_hi : o.dims[2] + 1,
				      &inner);
	if (rc)
		return cb__error_wrap(err, src->path, &inner);
	const placement pl = place(&o, v);
	uint8_t *rowbuf = NULL;
	if (!pl.identity &&
	    !(rowbuf = cb_alloc(opt->alloc, (size_t)src->dims[0], 64)))
		rc = cb_error_set(err, CB_E_NOMEM,
				  "%s: out of memory for a row buffer",
				  src->path);
	if (!rc)
		rc = convert(src, opt, &pl, rowbuf, v, err);
	cb_free(opt->alloc, rowbuf);
	if (!rc && (rc = cb_volume_finish_on(v, opt->parallel, &inner)))
		cb__error_wrap(err, src->path, &inner);
	if (rc) {
		cb_volume_free(v);
		return rc;
	}
	if (src->orientation_from) {
		memcpy(v->affine, o.affine, sizeof v->affine);
		memcpy(v->axes, o.axes, sizeof v->axes);
		memcpy(v->file_axes, o.file_axes, sizeof v->file_axes);
		snprintf(v->orientation_from, sizeof v->orientation_from, "%s",
			 src->orientation_from);
	}
	snprintf(v->name, sizeof v->name, "%s", src->name);
	snprintf(v->source, sizeof v->source, "%s", src->path);
	v->source_type = cb__stype_public(src->type);
	*out = v;
	return CB_OK;
}
