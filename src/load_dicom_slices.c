/*
 * load_dicom_slices.c - what the DICOM loader's header values and slices
 * mean, in plain C below load_dicom.cpp (which reads them with GDCM):
 * the numbers of header text, every slice's header judged against the
 * first (step 3), the directions of Image Orientation (Patient) and the
 * gaps of the sorted stack (step 4), and the stored bits and values of
 * a decoded slice (step 5). No I/O and no GDCM: arithmetic on what was read.
 *
 * World: DICOM's patient frame is LPS; the affine is RAS+, so its x and y
 * rows are negated (as for an NRRD in left-posterior-superior space).
 * Voxel (i, j, k) lies at IPP_k + i dc r + j dr c, r and c the row and
 * column directions of IOP, dc and dr the column and row spacings of
 * Pixel Spacing (row spacing first), and IPP_k = IPP_0 + k s n.
 */
#include "load_dicom.h"

#include <errno.h>
#include <limits.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

/* Slice gaps may differ from their mean by this fraction of it. */
static const double GAP_TOL = 0.01;

/* Direction cosines of two slices count as the same within this. */
static const double IOP_TOL = 1e-4;

int cb__dicom_decimals(const char *v, double *d, int n)
{
	const char *p = v;
	int k = 0;
	while (k < n && *p) {
		char *end;
		errno = 0;
		double x = strtod(p, &end);
		if (end == p || errno || !isfinite(x))
			break;
		d[k++] = x;
		while (*end == ' ')
			end++;
		if (*end != '\\')
			break;
		p = end + 1;
	}
	return k;
}

long cb__dicom_integer(const char *v, long def)
{
	double d;
	if (cb__dicom_decimals(v, &d, 1) != 1 || d != floor(d) ||
	    d < LONG_MIN || d > LONG_MAX)
		return def;
	return (long)d;
}

const char *cb__dicom_base(const char *path)
{
	const char *s = strrchr(path, '/');
	return s ? s + 1 : path;
}

int cb__dicom_slice_check(const cb__dicom_header *hd, int first,
			  cb__dicom_geometry *g, const char *dir, const char *b,
			  const char *file0, cb_error *err)
{
	const cb__dicom_geometry *h = &hd->g;
	if (hd->spp != 1)
		return cb_error_set(
		    err, CB_E_INVALID,
		    "%s: %s has %ld samples per pixel (colour); "
		    "only greyscale volumes are supported",
		    dir, b, hd->spp);
	if (hd->frames != 1)
		return cb_error_set(err, CB_E_INVALID,
				    "%s: %s has %ld frames; multi-frame DICOM "
				    "is not supported (one slice per file)",
				    dir, b, hd->frames);
	if (h->rows < 1 || h->cols < 1)
		return cb_error_set(err, CB_E_FORMAT,
				    "%s: %s has no valid Rows/Columns", dir, b);
	if (h->rows > CB_MAX_DIM || h->cols > CB_MAX_DIM)
		return cb_error_set(err, CB_E_TOO_LARGE,
				    "%s: %s claims %ld x %ld pixels, over the "
				    "limit %d per axis",
				    dir, b, h->cols, h->rows, CB_MAX_DIM);
	if (!(h->bits == 8 || h->bits == 16 || (h->bits == 32 && h->pixrep)) ||
	    h->stored < 1 || h->stored > h->bits || h->pixrep < 0 ||
	    h->pixrep > 1)
		return cb_error_set(err, CB_E_INVALID,
				    "%s: %s: unsupported pixel format (Bits "
				    "Allocated %ld, Bits Stored %ld, Pixel "
				    "Representation %ld)",
				    dir, b, h->bits, h->stored, h->pixrep);
	if (hd->iop_read != 6)
		return cb_error_set(
		    err, CB_E_FORMAT,
		    "%s: %s has no Image Orientation (Patient): "
		    "no way to stack the slices",
		    dir, b);
	if (hd->ipp_read != 3)
		return cb_error_set(err, CB_E_FORMAT,
				    "%s: %s has no Image Position (Patient): "
				    "no way to stack the slices",
				    dir, b);
	if (first) {
		*g = *h;
		return CB_OK;
	}
	if (h->rows != g->rows || h->cols != g->cols)
		return cb_error_set(err, CB_E_FORMAT,
				    "%s: mixed sizes: %s is %ld x %ld pixels, "
				    "%s %ld x %ld",
				    dir, b, h->cols, h->rows, file0, g->cols,
				    g->rows);
	if (h->bits != g->bits || h->stored != g->stored ||
	    h->pixrep != g->pixrep)
		return cb_error_set(err, CB_E_FORMAT,
				    "%s: mixed pixel formats: %s has %ld/%ld "
				    "bits (%s), %s %ld/%ld (%s)",
				    dir, b, h->stored, h->bits,
				    h->pixrep ? "signed" : "unsigned", file0,
				    g->stored, g->bits,
				    g->pixrep ? "signed" : "unsigned");
	for (int i = 0; i < 6; i++)
		if (fabs(h->iop[i] - g->iop[i]) > IOP_TOL)
			return cb_error_set(
			    err, CB_E_FORMAT,
			    "%s: mixed orientations: the Image Orientation "
			    "(Patient) of %s differs from that of %s",
			    dir, b, file0);
	if (fabs(h->pix[0] - g->pix[0]) > 1e-4 * g->pix[0] ||
	    fabs(h->pix[1] - g->pix[1]) > 1e-4 * g->pix[1])
		return cb_error_set(err, CB_E_FORMAT,
				    "%s: mixed pixel spacings: %s has %g x %g "
				    "mm, %s %g x %g",
				    dir, b, h->pix[1], h->pix[0], file0,
				    g->pix[1], g->pix[0]);
	return CB_OK;
}

int cb__dicom_directions(const cb__dicom_geometry *g, double r[3], double c[3],
			 double n[3], const char *dir, const char *file0,
			 cb_error *err)
{
	double lr = 0, lc = 0;
	for (int i = 0; i < 3; i++) {
		lr += g->iop[i] * g->iop[i];
		lc += g->iop[3 + i] * g->iop[3 + i];
	}
	lr = sqrt(lr);
	lc = sqrt(lc);
	if (!(lr > 0.5 && lc > 0.5))
		return cb_error_set(err, CB_E_FORMAT,
				    "%s: the Image Orientation (Patient) of %s "
				    "is not two directions",
				    dir, file0);
	for (int i = 0; i < 3; i++) {
		r[i] = g->iop[i] / lr;
		c[i] = g->iop[3 + i] / lc;
	}
	n[0] = r[1] * c[2] - r[2] * c[1];
	n[1] = r[2] * c[0] - r[0] * c[2];
	n[2] = r[0] * c[1] - r[1] * c[0];
	double ln = sqrt(n[0] * n[0] + n[1] * n[1] + n[2] * n[2]);
	if (!(ln > 0.99))
		return cb_error_set(err, CB_E_FORMAT,
				    "%s: the Image Orientation (Patient) of %s "
				    "has row and column directions that are "
				    "not perpendicular",
				    dir, file0);
	for (int i = 0; i < 3; i++)
		n[i] /= ln;
	return CB_OK;
}

int cb__dicom_gaps(const cb__dicom_slice *sl, size_t k, const double n[3],
		   double thick, double *step, const char *dir, cb_error *err)
{
	if (k == 1) {
		*step = thick > 0 && isfinite(thick) ? thick : 1.0;
		return CB_OK;
	}
	const double mean = (sl[k - 1].pos - sl[0].pos) / (double)(k - 1);
	for (size_t i = 1; i < k; i++) {
		const double gap = sl[i].pos - sl[i - 1].pos;
		if (!(gap > 1e-6 * (fabs(mean) + 1)))
			return cb_error_set(
			    err, CB_E_FORMAT,
			    "%s: %s and %s lie at the same position (%g mm "
			    "along the slice normal): a duplicate slice, or "
			    "two series with one UID",
			    dir, cb__dicom_base(sl[i - 1].file),
			    cb__dicom_base(sl[i].file), sl[i].pos);
	}
	for (size_t i = 1; i < k; i++) {
		const double gap = sl[i].pos - sl[i - 1].pos;
		if (fabs(gap - mean) > GAP_TOL * mean)
			return cb_error_set(
			    err, CB_E_FORMAT,
			    "%s: uneven slice gaps: %g mm between %s and %s, "
			    "%g mm on average (a missing slice?); refused "
			    "rather than drawn stretched",
			    dir, gap, cb__dicom_base(sl[i - 1].file),
			    cb__dicom_base(sl[i].file), mean);
		/* The in-plane offset from the first slice: 0 unless the
		 * stack is tilted (a CT gantry tilt, a shear). */
		double off2 = 0;
		for (int a = 0; a < 3; a++) {
			double d = sl[i].ipp[a] - sl[0].ipp[a] -
				   (sl[i].pos - sl[0].pos) * n[a];
			off2 += d * d;
		}
		if (sqrt(off2) > GAP_TOL * mean * (double)i + 1e-3)
			return cb_error_set(
			    err, CB_E_FORMAT,
			    "%s: %s lies %g mm off the slice normal through "
			    "%s: a tilted (sheared) stack, e.g. a gantry "
			    "tilt, is not supported",
			    dir, cb__dicom_base(sl[i].file), sqrt(off2),
			    cb__dicom_base(sl[0].file));
	}
	*step = mean;
	return CB_OK;
}

void cb__dicom_frame(cb__dicom_shared *sh, const cb__dicom_geometry *g,
		     const double r[3], const double c[3], const double n[3],
		     double step, const double ipp0[3], size_t k)
{
	/* LPS -> RAS: x and y negated. */
	const double sign[3] = {-1, -1, 1};
	for (int w = 0; w < 3; w++) {
		sh->affine[w][0] = sign[w] * r[w] * g->pix[1];
		sh->affine[w][1] = sign[w] * c[w] * g->pix[0];
		sh->affine[w][2] = sign[w] * n[w] * step;
		sh->affine[w][3] = sign[w] * ipp0[w];
	}
	sh->affine[3][3] = 1;
	sh->dims[0] = (int)g->cols;
	sh->dims[1] = (int)g->rows;
	sh->dims[2] = (int)k;
	sh->spacing[0] = g->pix[1];
	sh->spacing[1] = g->pix[0];
	sh->spacing[2] = step;
}

void cb__dicom_fix_bits(void *p, size_t n, long bits, long stored, int sign)
{
	if (stored >= bits)
		return;
	const unsigned sh = (unsigned)(bits - stored);
	if (bits == 8) {
		uint8_t *u = (uint8_t *)p;
		for (size_t i = 0; i < n; i++)
			u[i] =
			    sign
				? (uint8_t)((int8_t)(uint8_t)(u[i] << sh) >> sh)
				: (uint8_t)((uint8_t)(u[i] << sh) >> sh);
	} else if (bits == 16) {
		uint16_t *u = (uint16_t *)p;
		for (size_t i = 0; i < n; i++)
			u[i] =
			    sign ? (uint16_t)((int16_t)(uint16_t)(u[i] << sh) >>
					      sh)
				 : (uint16_t)((uint16_t)(u[i] << sh) >> sh);
	} else {
		uint32_t *u = (uint32_t *)p;
		for (size_t i = 0; i < n; i++)
			u[i] = sign ? (uint32_t)((int32_t)(u[i] << sh) >> sh)
				    : (u[i] << sh) >> sh;
	}
}

cb__stype cb__dicom_stype(const cb__dicom_geometry *g)
{
	if (g->bits == 8)
		return g->pixrep ? CB__I8 : CB__U8;
	if (g->bits == 16)
		return g->pixrep ? CB__I16 : CB__U16;
	return CB__I32;
}

/* Stored sample i of a slice as a double. */
static double sample(const void *p, cb__stype t, size_t i)
{
	switch (t) {
	case CB__U8:
		return ((const uint8_t *)p)[i];
	case CB__I8:
		return ((const int8_t *)p)[i];
	case CB__U16:
		return ((const uint16_t *)p)[i];
	case CB__I16:
		return ((const int16_t *)p)[i];
	default:
		return ((const int32_t *)p)[i];
	}
}

void cb__dicom_rescale(const void *p, cb__stype t, size_t n, double slope,
		       double inter, float *out)
{
	for (size_t i = 0; i < n; i++)
		out[i] = (float)(sample(p, t, i) * slope + inter);
}
