/*
 * phantom.c - synthetic test volumes of any size n^3.
 *
 * "shells": a solid core and concentric spherical shells of different
 * values (250, 200, 150, 100, 50 from the inside out) with empty gaps
 * between them and empty corners, so transfer functions can pick shells
 * apart and empty-space skipping has whole empty cuboids to skip.
 * Radii are fractions of n/2. The test is done in doubled integer
 * coordinates (2x - (n-1)), so the squared radius is exact and the phantom
 * is exactly symmetric under all 48 symmetries of the cube.
 *
 * "ml": the Marschner-Lobb signal (Marschner & Lobb 1994, fM = 6,
 * alpha = 0.25) sampled on [-1,1]^3 with the first and last voxels on the
 * faces, mapped from 0..1 to 0..255:
 *   rho(x,y,z) = (1 - sin(pi z / 2) + alpha (1 + rho_r(sqrt(x^2+y^2))))
 *                / (2 (1 + alpha)),   rho_r(r) = cos(2 pi fM cos(pi r / 2))
 * It separates into a z term and an (x, y) term, so both are tabulated
 * once and each voxel costs one add rather than a square root, a sine
 * and two cosines.
 */
#include "load_internal.h"

#include <assert.h>
#include <math.h>
#include <stdio.h>
#include <string.h>

#define ML_FM 6.0
#define ML_ALPHA 0.25

/* Shell boundaries as fractions of n/2, and the value inside each band:
 * band k is r < edge[k] (and r >= edge[k-1]). */
static const double shell_edge[] = {0.12, 0.25, 0.32, 0.45, 0.52,
				    0.65, 0.72, 0.85, 0.92};
static const uint8_t shell_value[] = {250, 0, 200, 0, 150, 0, 100, 0, 50};
#define SHELL_BANDS (sizeof shell_edge / sizeof shell_edge[0])

static int gen_shells(cb_volume *v, int n, const cb_allocator *a, cb_error *err)
{
	/* Squared doubled coordinate of each index, and the band edges in
	 * the same units: r / (n/2) < e  <=>  (2r)^2 < (e n)^2. */
	int64_t *sq = cb_alloc(a, (size_t)n * sizeof *sq, 64);
	if (!sq)
		return cb_error_set(err, CB_E_NOMEM,
				    "out of memory for the shells phantom");
	for (int i = 0; i < n; i++) {
		int64_t d = 2 * (int64_t)i - (n - 1);
		sq[i] = d * d;
	}
	double edge2[SHELL_BANDS];
	for (size_t k = 0; k < SHELL_BANDS; k++)
		edge2[k] = (shell_edge[k] * n) * (shell_edge[k] * n);
	const double outer = edge2[SHELL_BANDS - 1];

	for (int z = 0; z < n; z++)
		for (int y = 0; y < n; y++) {
			int64_t yz = sq[y] + sq[z];
			if ((double)yz >= outer)
				continue; /* the row misses every shell */
			uint8_t *row = cb_volume_row(v, y, z);
			/* From the middle outward the radius only grows, so
			 * the band index only advances; the left half is the
			 * mirror image (sq is symmetric). */
			size_t k = 0;
			for (int x = n / 2; x < n; x++) {
				double r2 = (double)(sq[x] + yz);
				while (k < SHELL_BANDS && r2 >= edge2[k])
					k++;
				if (k == SHELL_BANDS)
					break; /* outside: already zero */
				row[x] = row[n - 1 - x] = shell_value[k];
			}
		}
	cb_free(a, sq);
	return CB_OK;
}

static int gen_ml(cb_volume *v, int n, const cb_allocator *a, cb_error *err)
{
	/* Terms pre-scaled to 0..255 and the rounding 0.5 folded into the z
	 * term: value = (int)(zt[z] + rt[y][x]). */
	const double scale = 255.0 / (2.0 * (1.0 + ML_ALPHA));
	const double den = n > 1 ? (double)(n - 1) : 1.0;
	double *zt = cb_alloc(a, (size_t)n * sizeof *zt, 64);
	float *rt = cb_alloc(a, (size_t)n * (size_t)n * sizeof *rt, 64);
	if (!zt || !rt) {
		cb_free(a, zt);
		cb_free(a, rt);
		return cb_error_set(err, CB_E_NOMEM,
				    "out of memory for the ml phantom (%dx%d "
				    "table)",
				    n, n);
	}
	for (int i = 0; i < n; i++) {
		double c = (2.0 * i - (n - 1)) / den;
		zt[i] = (1.0 - sin(M_PI * c / 2.0)) * scale + 0.5;
	}
	for (int y = 0; y < n; y++)
		for (int x = 0; x < n; x++) {
			/* Integer squared radius: exact, symmetric in x, y. */
			int64_t dx = 2 * (int64_t)x - (n - 1);
			int64_t dy = 2 * (int64_t)y - (n - 1);
			double r = sqrt((double)(dx * dx + dy * dy)) / den;
			double rho_r =
			    cos(2.0 * M_PI * ML_FM * cos(M_PI * r / 2.0));
			rt[(size_t)y * n + x] =
			    (float)(ML_ALPHA * (1.0 + rho_r) * scale);
		}
	for (int z = 0; z < n; z++) {
		const float zs = (float)zt[z];
		for (int y = 0; y < n; y++) {
			uint8_t *row = cb_volume_row(v, y, z);
			const float *r = rt + (size_t)y * n;
			for (int x = 0; x < n; x++) {
				float s = zs + r[x];
				row[x] = s <= 0	    ? 0
					 : s >= 255 ? 255
						    : (uint8_t)s;
			}
		}
	}
	cb_free(a, zt);
	cb_free(a, rt);
	return CB_OK;
}

int cb_phantom_create(const char *kind, int n, const cb_load_options *opt,
		      cb_volume **out, cb_error *err)
{
	if (!out)
		return cb_error_set(err, CB_E_INVALID, "no output volume");
	*out = NULL;
	int shells = kind && strcmp(kind, "shells") == 0;
	int ml = kind && strcmp(kind, "ml") == 0;
	if (!shells && !ml)
		return cb_error_set(err, CB_E_INVALID,
				    "unknown phantom kind '%s' (want shells or "
				    "ml)",
				    kind ? kind : "(null)");
	if (n < 1)
		return cb_error_set(err, CB_E_INVALID,
				    "phantom %s: size %d is not positive", kind,
				    n);
	if (n > CB_MAX_DIM)
		return cb_error_set(err, CB_E_TOO_LARGE,
				    "phantom %s: size %d exceeds %d", kind, n,
				    CB_MAX_DIM);
	cb_load_options defaults;
	if (!opt) {
		cb_load_options_default(&defaults);
		opt = &defaults;
	}
	char spec[64];
	snprintf(spec, sizeof spec, "phantom:%s:%d", kind, n);
	const int dims[3] = {n, n, n};
	cb_volume *v;
	cb_error inner = {0};
	int rc = cb_volume_create(&v, dims, NULL, cb__max_bytes(opt),
				  opt->alloc, &inner);
	if (rc)
		return cb__error_wrap(err, spec, &inner);
	rc = shells ? gen_shells(v, n, opt->alloc, &inner)
		    : gen_ml(v, n, opt->alloc, &inner);
	if (!rc)
		rc = cb_volume_finish_on(v, opt->parallel, &inner);
	if (rc) {
		cb_volume_free(v);
		return cb__error_wrap(err, spec, &inner);
	}
	snprintf(v->name, sizeof v->name, "%s", kind);
	snprintf(v->source, sizeof v->source, "%s", spec);
	v->source_type = CB_TYPE_UINT8;
	v->window_lo = 0;
	v->window_hi = 255;
	*out = v;
	return CB_OK;
}
