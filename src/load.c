/*
 * load.c - cb_volume_load, the dispatcher: it resolves the options and
 * picks the loader by spec ("phantom:KIND:N"), extension, or a directory
 * (DICOM). The loaders
 * (load_raw.c, load_nifti.c, load_nrrd.c, load_dicom.cpp, phantom.c) sit
 * below it, and below them what they share: load_convert.c (window, 8-bit
 * mapping) and load_util.c (types, file and gzip reading, errors). None of them
 * calls back up into this file (docs/DESIGN.md, "Layering").
 */
#include "load_internal.h"

#include <stdio.h>
#include <string.h>
#include <strings.h>
#include <sys/stat.h>

static int ends_with_ci(const char *s, const char *suffix)
{
	size_t n = strlen(s), m = strlen(suffix);
	return n >= m && strcasecmp(s + n - m, suffix) == 0;
}

/* "phantom:KIND:N" -> cb_phantom_create, with v->source = spec. */
static int load_phantom(const char *spec, const cb_load_options *opt,
			cb_volume **out, cb_error *err)
{
	const char *kind = spec + strlen("phantom:");
	const char *colon = strchr(kind, ':');
	char kbuf[32];
	if (!colon || (size_t)(colon - kind) >= sizeof kbuf)
		return cb_error_set(err, CB_E_INVALID,
				    "%s: phantom spec must be phantom:KIND:N "
				    "(KIND shells or ml)",
				    spec);
	memcpy(kbuf, kind, (size_t)(colon - kind));
	kbuf[colon - kind] = '\0';
	const char *num = colon + 1;
	long n = 0;
	int digits = 0, big = 0;
	for (; *num >= '0' && *num <= '9'; num++, digits++) {
		n = n * 10 + (*num - '0');
		if (n > CB_MAX_DIM) {
			big = 1;
			n = CB_MAX_DIM + 1; /* saturate, keep scanning */
		}
	}
	if (!digits || *num != '\0')
		return cb_error_set(err, CB_E_INVALID,
				    "%s: phantom size must be a number 1..%d",
				    spec, CB_MAX_DIM);
	if (big)
		return cb_error_set(err, CB_E_TOO_LARGE,
				    "%s: phantom size exceeds %d", spec,
				    CB_MAX_DIM);
	cb_error inner = {0};
	int rc = cb_phantom_create(kbuf, (int)n, opt, out, &inner);
	if (rc)
		return cb__error_wrap(err, spec, &inner);
	snprintf((*out)->source, sizeof(*out)->source, "%s", spec);
	return CB_OK;
}

static int load_any(const char *spec, const cb_load_options *opt, int *probe,
		    cb_volume **out, cb_error *err);

int cb_volume_probe(const char *spec, const cb_load_options *opt, int dims[3],
		    cb_error *err)
{
	cb_volume *v = NULL;
	if (!dims)
		return cb_error_set(err, CB_E_INVALID, "no dims to fill");
	return load_any(spec, opt, dims, &v, err);
}

int cb_volume_load(const char *spec, const cb_load_options *opt,
		   cb_volume **out, cb_error *err)
{
	int rc = load_any(spec, opt, NULL, out, err);
	/* a slab the loader did not read as one: cut from the whole */
	if (rc || !opt || !opt->slices_set || (*out)->slab)
		return rc;
	cb_error inner = {0};
	if ((rc = cb_volume_keep_slices(*out, opt->slice_lo, opt->slice_hi,
					&inner))) {
		cb_volume_free(*out);
		*out = NULL;
		return cb__error_wrap(err, spec, &inner);
	}
	return CB_OK;
}

static int load_any(const char *spec, const cb_load_options *opt, int *probe,
		    cb_volume **out, cb_error *err)
{
	if (!out)
		return cb_error_set(err, CB_E_INVALID, "no output volume");
	*out = NULL;
	if (!spec || !*spec)
		return cb_error_set(err, CB_E_INVALID, "no volume given");
	cb_load_options o;
	if (opt)
		o = *opt;
	else
		cb_load_options_default(&o);

	struct stat st;
	const int dir = stat(spec, &st) == 0 && S_ISDIR(st.st_mode);
	if (probe && strncmp(spec, "phantom:", 8) == 0)
		return cb_error_set(err, CB_E_INVALID,
				    "%s: no header to probe (a phantom is "
				    "known by making it)",
				    spec);
	if (probe && dir)
		return cb__dicom_probe(spec, &o, probe, err);
	if (strncmp(spec, "phantom:", 8) == 0)
		return load_phantom(spec, &o, out, err);
	if (dir)
		return cb_dicom_load(spec, NULL, NULL, &o, out, err);
	if (ends_with_ci(spec, ".raw"))
		return cb__load_raw(spec, &o, probe, out, err);
	if (ends_with_ci(spec, ".nii") || ends_with_ci(spec, ".nii.gz"))
		return cb__load_nifti(spec, &o, probe, out, err);
	if (ends_with_ci(spec, ".nrrd") || ends_with_ci(spec, ".nhdr"))
		return cb__load_nrrd(spec, &o, probe, out, err);
	return cb_error_set(
	    err, CB_E_INVALID,
	    "%s: unknown volume format (want name_XxYxZ_type.raw, "
	    ".nii, .nii.gz, .nrrd, .nhdr, a DICOM directory or "
	    "phantom:KIND:N)",
	    spec);
}
