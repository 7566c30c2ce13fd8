/*
 * rawname.c - what a volume's file name says: the Open SciVis raw naming
 * convention, name_XxYxZ_type.raw (x fastest, little-endian; the name
 * itself may contain underscores: the dimensions and the type are the last
 * two '_' fields), and the display name of any volume path. Below the
 * loaders that use it (load_raw.c, load_nifti.c, load_nrrd.c); it calls
 * none of them.
 */
#include "load_internal.h"

#include <stdio.h>
#include <string.h>
#include <strings.h>

static const char *const type_names[] = {
    [CB_TYPE_UINT8] = "uint8",	   [CB_TYPE_INT8] = "int8",
    [CB_TYPE_UINT16] = "uint16",   [CB_TYPE_INT16] = "int16",
    [CB_TYPE_FLOAT32] = "float32",
};

const char *cb_type_name(cb_type t)
{
	if ((unsigned)t < sizeof type_names / sizeof type_names[0])
		return type_names[t];
	return "unknown";
}

/* Outcome of parsing the XxYxZ field. */
enum dims_result { DIMS_OK, DIMS_SYNTAX, DIMS_ZERO, DIMS_BIG };

/* Parses "XxYxZ" (exactly len bytes at s) into dims; *axis is the first
 * axis that is zero or over CB_MAX_DIM. Syntax is checked in full first,
 * so a malformed name is never reported as merely "too large". */
static enum dims_result parse_dims(const char *s, size_t len, int dims[3],
				   int *axis)
{
	size_t i = 0;
	int big = -1, zero = -1;
	for (int a = 0; a < 3; a++) {
		if (a > 0) {
			if (i >= len || (s[i] != 'x' && s[i] != 'X'))
				return DIMS_SYNTAX;
			i++;
		}
		long v = 0;
		size_t start = i;
		for (; i < len && s[i] >= '0' && s[i] <= '9'; i++) {
			v = v * 10 + (s[i] - '0');
			if (v > CB_MAX_DIM)
				v = CB_MAX_DIM + 1; /* saturate: no overflow */
		}
		if (i == start)
			return DIMS_SYNTAX;
		if (v > CB_MAX_DIM && big < 0)
			big = a;
		if (v == 0 && zero < 0)
			zero = a;
		dims[a] = (int)v;
	}
	if (i != len)
		return DIMS_SYNTAX;
	*axis = zero >= 0 ? zero : big;
	return zero >= 0 ? DIMS_ZERO : big >= 0 ? DIMS_BIG : DIMS_OK;
}

int cb__raw_name_split(const char *path, cb_raw_name *out, size_t *name_len,
		       cb_error *err)
{
	*name_len = 0;
	memset(out, 0, sizeof *out);
	const char *slash = strrchr(path, '/');
	const char *base = slash ? slash + 1 : path;
	size_t n = strlen(base);
	if (n < 4 || strcasecmp(base + n - 4, ".raw") != 0)
		return cb_error_set(err, CB_E_INVALID,
				    "%s: not a raw file name (want "
				    "name_XxYxZ_type.raw)",
				    path);
	size_t stem = n - 4;
	/* The last '_' precedes the type, the one before it the dims. */
	const char *type_us = NULL, *dims_us = NULL;
	for (size_t i = stem; i > 0; i--)
		if (base[i - 1] == '_') {
			if (!type_us) {
				type_us = base + i - 1;
			} else {
				dims_us = base + i - 1;
				break;
			}
		}
	if (!dims_us || dims_us == base)
		return cb_error_set(err, CB_E_INVALID,
				    "%s: raw file name must be "
				    "name_XxYxZ_type.raw",
				    path);
	const char *dims_s = dims_us + 1, *type_s = type_us + 1;
	size_t dims_len = (size_t)(type_us - dims_s);
	size_t type_len = (size_t)(base + stem - type_s);
	int axis = 0;
	enum dims_result dr = parse_dims(dims_s, dims_len, out->dims, &axis);
	if (dr == DIMS_SYNTAX)
		return cb_error_set(err, CB_E_INVALID,
				    "%s: raw file name must be "
				    "name_XxYxZ_type.raw ('%.*s' is not XxYxZ)",
				    path, (int)dims_len, dims_s);
	/* From here on the name is known, even if the rest is bad. */
	*name_len = (size_t)(dims_us - base);
	snprintf(out->name, sizeof out->name, "%.*s", (int)*name_len, base);
	if (dr == DIMS_ZERO)
		return cb_error_set(err, CB_E_INVALID, "%s: dimension %c is 0",
				    path, "xyz"[axis]);
	int found = 0;
	for (size_t t = 0; t < sizeof type_names / sizeof type_names[0]; t++)
		if (strlen(type_names[t]) == type_len &&
		    strncasecmp(type_s, type_names[t], type_len) == 0) {
			out->type = (cb_type)t;
			found = 1;
		}
	if (!found)
		return cb_error_set(
		    err, CB_E_INVALID,
		    "%s: unknown voxel type '%.*s' (want uint8, "
		    "int8, uint16, int16 or float32)",
		    path, (int)type_len, type_s);
	if (dr == DIMS_BIG)
		return cb_error_set(err, CB_E_TOO_LARGE,
				    "%s: dimension %c exceeds the limit %d",
				    path, "xyz"[axis], CB_MAX_DIM);
	return CB_OK;
}

int cb_raw_name_parse(const char *path, cb_raw_name *out, cb_error *err)
{
	if (!path || !out)
		return cb_error_set(err, CB_E_INVALID, "no raw file name");
	size_t name_len;
	return cb__raw_name_split(path, out, &name_len, err);
}

/* Length of the UTF-8 sequence at s (1-4) when it is well formed and
 * not a control character (C0, DEL, C1), else 0. Overlong forms,
 * surrogates and code points past U+10FFFF are not well formed. */
static int printable_utf8(const unsigned char *s)
{
	if (s[0] >= 0x20 && s[0] < 0x7f)
		return 1;
	int n = s[0] >= 0xc2 && s[0] <= 0xdf   ? 2
		: s[0] >= 0xe0 && s[0] <= 0xef ? 3
		: s[0] >= 0xf0 && s[0] <= 0xf4 ? 4
					       : 0;
	for (int i = 1; i < n; i++)
		if ((s[i] & 0xc0) != 0x80)
			return 0;
	if (n == 2 && s[0] == 0xc2 && s[1] < 0xa0)
		return 0; /* C1 controls, U+0080..U+009F */
	if (n == 3 &&
	    ((s[0] == 0xe0 && s[1] < 0xa0) || (s[0] == 0xed && s[1] >= 0xa0)))
		return 0; /* overlong, or a surrogate */
	if (n == 4 &&
	    ((s[0] == 0xf0 && s[1] < 0x90) || (s[0] == 0xf4 && s[1] >= 0x90)))
		return 0; /* overlong, or past U+10FFFF */
	return n;
}

/* Replaces, in place, every byte of s that is not part of printable
 * UTF-8 with '_': a name goes into JSON, log lines, HTTP headers and
 * URLs, where a control byte or broken UTF-8 would corrupt the line or
 * the document. */
static void clean_name(char *s)
{
	unsigned char *p = (unsigned char *)s;
	while (*p) {
		int n = printable_utf8(p);
		if (n == 0) {
			*p++ = '_';
			continue;
		}
		p += n;
	}
}

static void display_name(const char *path, char *out, size_t size);

void cb_volume_display_name(const char *path, char *out, size_t size)
{
	display_name(path, out, size);
	if (out && size > 0)
		clean_name(out);
}

static void display_name(const char *path, char *out, size_t size)
{
	if (!out || size == 0)
		return;
	out[0] = '\0';
	if (!path)
		return;
	if (strncmp(path, "phantom:", 8) == 0) {
		const char *kind = path + 8;
		size_t n = strcspn(kind, ":");
		snprintf(out, size, "%.*s", (int)n, kind);
		return;
	}
	const char *slash = strrchr(path, '/');
	const char *base = slash ? slash + 1 : path;
	cb_raw_name rn;
	size_t name_len;
	/* A raw name shows its name part even when its type is unknown. */
	cb__raw_name_split(base, &rn, &name_len, NULL);
	if (name_len > 0) {
		snprintf(out, size, "%.*s", (int)name_len, base);
		return;
	}
	size_t n = strlen(base);
	/* A compression suffix, then one format extension. */
	if (n > 3 && strcasecmp(base + n - 3, ".gz") == 0)
		n -= 3;
	for (size_t i = n; i > 0; i--)
		if (base[i - 1] == '.') {
			if (i - 1 > 0)
				n = i - 1;
			break;
		}
	snprintf(out, size, "%.*s", (int)n, base);
}
