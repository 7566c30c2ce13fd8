/*
 * param_kinds.c - one row of a parameter table at a time, by its kind:
 * the range text, the strict parsers, the check of a value set in code
 * and the canonical text (see "Render parameters" in docs/DESIGN.md).
 * The tables themselves, and whole cb_render_params, are params.c's.
 */
#include "cuboid.h"
#include "params_internal.h"

#include <assert.h>
#include <ctype.h>
#include <errno.h>
#include <math.h>
#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* Value text echoed in an error is cut to this many bytes, so that an
 * error reply cannot be inflated by the request. */
#define ECHO_MAX 40

const char *cb_param_kind_name(cb_param_kind k)
{
	static const char *const names[] = {
	    "number", "integer", "enum",   "flag", "list",
	    "tf",     "string",	 "preset", "box",  "planes"};
	return (unsigned)k < sizeof names / sizeof names[0] ? names[k] : "?";
}

/* The first (canonical) name of value v in values, or NULL. */
const char *cb__param_value_name(const cb_param_value *values, int v)
{
	for (const cb_param_value *e = values; e->name; e++)
		if (!e->alias && e->value == v)
			return e->name;
	return NULL;
}

/* The entry spelled s (an alias too), or NULL. */
const cb_param_value *cb__param_value_find(const cb_param_value *values,
					   const char *s)
{
	for (const cb_param_value *e = values; s && e->name; e++)
		if (strcmp(e->name, s) == 0)
			return e;
	return NULL;
}

/* ---- ranges ---------------------------------------------------------- */

/* Appends printf output to buf at *used, never past len (truncates). */
static void append(char *buf, size_t len, size_t *used, const char *fmt, ...)
    __attribute__((format(printf, 4, 5)));

static void append(char *buf, size_t len, size_t *used, const char *fmt, ...)
{
	if (*used >= len)
		return;
	va_list ap;
	va_start(ap, fmt);
	int n = vsnprintf(buf + *used, len - *used, fmt, ap);
	va_end(ap);
	if (n > 0)
		*used += (size_t)n < len - *used ? (size_t)n : len - *used - 1;
}

int cb_param_range(const cb_param *row, char *buf, size_t len)
{
	size_t used = 0;
	if (len)
		buf[0] = '\0';
	/* %.15g: the table's bounds as written (1000000, not 1e+06). */
	switch (row->kind) {
	case CB_PARAM_NUMBER:
	case CB_PARAM_INTEGER:
		if (row->flags & CB_PARAM_ZERO_OK)
			append(buf, len, &used, "0 or ");
		if (row->flags & CB_PARAM_MIN_OPEN)
			append(buf, len, &used, "(%.15g, %.15g]", row->min,
			       row->max);
		else
			append(buf, len, &used, "%.15g..%.15g", row->min,
			       row->max);
		break;
	case CB_PARAM_ENUM:
		for (const cb_param_value *e = row->values; e->name; e++)
			if (!e->alias)
				append(buf, len, &used, "%s%s",
				       e == row->values ? "" : ", ", e->name);
		break;
	case CB_PARAM_FLAG:
	case CB_PARAM_PRESET:
		append(buf, len, &used, "0 or 1");
		break;
	case CB_PARAM_LIST:
		append(buf, len, &used, "%s with sides %.15g..%.15g, or auto",
		       row->arg, row->min, row->max);
		break;
	case CB_PARAM_TF:
		append(buf, len, &used, "a preset (");
		for (int i = 0; i < cb_tf_preset_count(); i++)
			append(buf, len, &used, "%s%s", i ? ", " : "",
			       cb_tf_preset_name(i));
		append(buf, len, &used,
		       ") or V:R,G,B,A;... with V 0..255 "
		       "increasing, R,G,B,A 0..1");
		break;
	case CB_PARAM_STRING:
		append(buf, len, &used, "1..%.15g bytes", row->max);
		break;
	case CB_PARAM_BOX:
		append(buf, len, &used,
		       "%s, whole numbers with 0 <= lo < hi <= %.15g, or off",
		       row->arg, row->max);
		break;
	case CB_PARAM_PLANES:
		append(buf, len, &used,
		       "up to %d planes A,B,C,D joined by ';' (kept: A x + B y "
		       "+ C z + D >= 0), decimal numbers in -%.15g..%.15g, "
		       "(A, B, C) not 0; or off",
		       row->count, row->max, row->max);
		break;
	}
	return (int)used;
}

/* Whether x is allowed by row's number range. */
static int in_range(const cb_param *row, double x)
{
	if (x == 0 && (row->flags & CB_PARAM_ZERO_OK))
		return 1;
	if (row->flags & CB_PARAM_MIN_OPEN)
		return x > row->min && x <= row->max;
	return x >= row->min && x <= row->max;
}

/* CB_E_INVALID with "NAME: 'VALUE' <what> <row's range>". */
static int bad_value(cb_error *err, const cb_param *row, const char *name,
		     const char *value, const char *what)
{
	char range[400];
	cb_param_range(row, range, sizeof range);
	return cb_error_set(err, CB_E_INVALID, "%s: '%.*s' %s %s", name,
			    ECHO_MAX, value, what, range);
}

/* ---- parsing --------------------------------------------------------- */

/* 1 when v is a plain decimal number: [+-] digits [. digits] [e [+-]
 * digits], at least one digit before the exponent. strtod alone would
 * also take hex floats ("0x1p4" = 16), "infinity" and "nan(...)": a
 * client that sends those has a bug to hear about, not a frame. */
static int is_decimal(const char *v)
{
	const char *s = v;
	if (*s == '+' || *s == '-')
		s++;
	int digits = 0;
	while (isdigit((unsigned char)*s))
		s++, digits++;
	if (*s == '.') {
		s++;
		while (isdigit((unsigned char)*s))
			s++, digits++;
	}
	if (!digits)
		return 0;
	if (*s == 'e' || *s == 'E') {
		s++;
		if (*s == '+' || *s == '-')
			s++;
		if (!isdigit((unsigned char)*s))
			return 0;
		while (isdigit((unsigned char)*s))
			s++;
	}
	return *s == '\0';
}

/* A strict finite double (no overflow, no underflow to a denormal). */
static int parse_number(const cb_param *row, const char *name, const char *v,
			double *out, cb_error *err)
{
	if (!is_decimal(v))
		return bad_value(err, row, name, v,
				 "is not a decimal number in");
	errno = 0;
	char *end;
	double d = strtod(v, &end);
	if (*end != '\0' || errno == ERANGE || !isfinite(d))
		return bad_value(err, row, name, v, "is out of range");
	if (!in_range(row, d))
		return bad_value(err, row, name, v, "is out of range");
	*out = d == 0 ? 0.0 : d; /* -0 and 0 are one frame: one ETag */
	return CB_OK;
}

/* A whole decimal number: digits only ('-' first where min < 0), at most
 * 9 of them, so no int overflows. */
static int parse_whole(const char *v, int allow_minus, long *out)
{
	const char *s = v;
	int neg = allow_minus && *s == '-';
	s += neg;
	size_t n = strlen(s);
	if (n == 0 || n > 9)
		return -1;
	for (size_t i = 0; i < n; i++)
		if (!isdigit((unsigned char)s[i]))
			return -1;
	long x = strtol(s, NULL, 10);
	*out = neg ? -x : x;
	return 0;
}

static int parse_integer(const cb_param *row, const char *name, const char *v,
			 int *out, cb_error *err)
{
	long x;
	if (parse_whole(v, row->min < 0, &x) != 0)
		return bad_value(err, row, name, v,
				 strlen(v) > 9 ? "is out of range"
					       : "is not a whole number in");
	if (!in_range(row, (double)x))
		return bad_value(err, row, name, v, "is out of range");
	*out = (int)x;
	return CB_OK;
}

/* 0 or 1, or another spelling that the row lists (values, all aliases:
 * ortho's true and false), nothing else: a flag spelled "yes" is more
 * likely a mistake than a wish. row may be NULL (no other spellings). */
int cb__param_parse_flag(const cb_param *row, const char *name, const char *v,
			 int *out, cb_error *err)
{
	const cb_param_value *e =
	    row && row->values ? cb__param_value_find(row->values, v) : NULL;
	if (strcmp(v, "0") == 0 || strcmp(v, "1") == 0)
		*out = v[0] == '1';
	else if (e)
		*out = e->value;
	else
		return cb_error_set(err, CB_E_INVALID,
				    "%s: '%.*s' is not 0 or 1", name, ECHO_MAX,
				    v);
	return CB_OK;
}

/* count whole numbers (at most 9 digits each) in min..max joined by sep
 * and nothing else, into x; 0 on success, -1 otherwise. */
static int parse_ints(const char *v, int count, char sep, double min,
		      double max, int *x)
{
	const char *s = v;
	for (int a = 0; a < count; a++) {
		long n = 0;
		int digits = 0;
		while (isdigit((unsigned char)*s) && digits < 9) {
			n = n * 10 + (*s - '0');
			s++;
			digits++;
		}
		if (!digits || n < min || n > max ||
		    *s != (a + 1 < count ? sep : '\0'))
			return -1;
		x[a] = (int)n;
		s += a + 1 < count;
	}
	return 0;
}

/* count sides joined by 'x' (each in the row's range), or "auto" (all
 * 0). A partly zero list is refused: cb_render_params.cuboid is all 0
 * or a size. */
static int parse_list(const cb_param *row, const char *name, const char *v,
		      int *out, cb_error *err)
{
	int tmp[8];
	assert(row->count >= 1 && row->count <= 8);
	if (strcmp(v, "auto") == 0) {
		memset(out, 0, (size_t)row->count * sizeof *out);
		return CB_OK;
	}
	if (parse_ints(v, row->count, 'x', row->min, row->max, tmp) != 0)
		return bad_value(err, row, name, v, "is not");
	memcpy(out, tmp, (size_t)row->count * sizeof *out);
	return CB_OK;
}

/* count / 2 pairs lo,hi joined by ',' (whole numbers, 0 <= lo < hi <=
 * max), or "off" (all 0). */
static int parse_box(const cb_param *row, const char *name, const char *v,
		     int *out, cb_error *err)
{
	int tmp[8];
	assert(row->count >= 2 && row->count <= 8 && row->count % 2 == 0);
	if (strcmp(v, "off") == 0) {
		memset(out, 0, (size_t)row->count * sizeof *out);
		return CB_OK;
	}
	if (parse_ints(v, row->count, ',', 0, row->max, tmp) != 0)
		return bad_value(err, row, name, v, "is not");
	for (int a = 1; a < row->count; a += 2)
		if (tmp[a - 1] >= tmp[a])
			return bad_value(err, row, name, v,
					 "has a pair with lo >= hi: want");
	memcpy(out, tmp, (size_t)row->count * sizeof *out);
	return CB_OK;
}

/* Up to count planes of four decimal numbers (',' between numbers, ';'
 * between planes), or "off". */
static int parse_planes(const cb_param *row, const char *name, const char *v,
			cb_clip *out, cb_error *err)
{
	cb_clip c;
	memset(&c, 0, sizeof c);
	assert(row->count >= 1 && row->count <= CB_MAX_CLIP_PLANES);
	if (strcmp(v, "off") == 0) {
		*out = c;
		return CB_OK;
	}
	const char *s = v;
	for (;;) {
		if (c.count == row->count)
			return bad_value(err, row, name, v,
					 "has too many planes: want");
		double *q = c.plane[c.count];
		for (int k = 0; k < 4; k++) {
			const char sep = k < 3 ? ',' : ';';
			size_t n = strcspn(s, k < 3 ? "," : ";");
			char num[40];
			if (n == 0 || n >= sizeof num)
				return bad_value(err, row, name, v, "is not");
			memcpy(num, s, n);
			num[n] = '\0';
			char *end;
			errno = 0;
			const double d =
			    is_decimal(num) ? strtod(num, &end) : NAN;
			if (!isfinite(d) || errno == ERANGE ||
			    fabs(d) > row->max)
				return bad_value(err, row, name, v, "is not");
			q[k] = d == 0 ? 0.0 : d; /* -0 and 0: one frame */
			s += n;
			if (k < 3 && *s != sep)
				return bad_value(err, row, name, v, "is not");
			if (k < 3)
				s++;
		}
		if (q[0] == 0 && q[1] == 0 && q[2] == 0)
			return bad_value(err, row, name, v,
					 "has a plane without a normal: want");
		c.count++;
		if (*s == '\0')
			break;
		s++; /* ';' */
		if (*s == '\0')
			return bad_value(err, row, name, v, "is not");
	}
	*out = c;
	return CB_OK;
}

/* cb_param_parse with the name to put in messages (an alias's). */
int cb__param_parse_as(const cb_param *row, const char *name, void *base,
		       const char *v, cb_error *err)
{
	char *field = (char *)base + row->offset;
	if (!v)
		return cb_error_set(err, CB_E_INVALID, "%s: has no value",
				    name);
	switch (row->kind) {
	case CB_PARAM_NUMBER:
		return parse_number(row, name, v, (double *)(void *)field, err);
	case CB_PARAM_INTEGER:
		return parse_integer(row, name, v, (int *)(void *)field, err);
	case CB_PARAM_ENUM: {
		const cb_param_value *e = cb__param_value_find(row->values, v);
		if (!e)
			return bad_value(err, row, name, v, "is not one of");
		*(int *)(void *)field = e->value;
		return CB_OK;
	}
	case CB_PARAM_FLAG:
		return cb__param_parse_flag(row, name, v, (int *)(void *)field,
					    err);
	case CB_PARAM_LIST:
		return parse_list(row, name, v, (int *)(void *)field, err);
	case CB_PARAM_BOX:
		return parse_box(row, name, v, (int *)(void *)field, err);
	case CB_PARAM_PLANES:
		return parse_planes(row, name, v, (cb_clip *)(void *)field,
				    err);
	case CB_PARAM_STRING: {
		const size_t n = strlen(v);
		if (n == 0 || n > (size_t)row->max)
			return bad_value(err, row, name, v, "is not");
		memcpy(field, v, n + 1);
		return CB_OK;
	}
	case CB_PARAM_TF:
	case CB_PARAM_PRESET:
		break;
	}
	return cb_error_set(err, CB_E_INVALID,
			    "%s: a %s parameter is set by "
			    "cb_render_params_set",
			    name, cb_param_kind_name(row->kind));
}

int cb_param_parse(const cb_param *row, void *base, const char *value,
		   cb_error *err)
{
	return cb__param_parse_as(row, row->name, base, value, err);
}

/* ---- checking -------------------------------------------------------- */

/* Whether the field holds a value row allows (the parser's rule for a
 * value set in code); the value as text in val for the message. */
static int field_ok(const cb_param *row, const char *field, char *val,
		    size_t len)
{
	const int *ip = (const int *)(const void *)field;
	switch (row->kind) {
	case CB_PARAM_NUMBER: {
		const double x = *(const double *)(const void *)field;
		snprintf(val, len, "%.17g", x);
		return in_range(row, x); /* NaN: no */
	}
	case CB_PARAM_INTEGER:
		snprintf(val, len, "%d", *ip);
		return in_range(row, *ip);
	case CB_PARAM_ENUM:
		snprintf(val, len, "%d", *ip);
		return cb__param_value_name(row->values, *ip) != NULL;
	case CB_PARAM_FLAG:
		snprintf(val, len, "%d", *ip);
		return *ip == 0 || *ip == 1;
	case CB_PARAM_LIST: {
		const int *x = ip;
		int zeros = 0, bad = 0;
		size_t used = 0;
		for (int a = 0; a < row->count; a++) {
			zeros += x[a] == 0;
			bad +=
			    x[a] != 0 && (x[a] < row->min || x[a] > row->max);
			append(val, len, &used, "%s%d", a ? "x" : "", x[a]);
		}
		/* all 0 (auto) or a size: never partly zero */
		return !bad && (zeros == 0 || zeros == row->count);
	}
	case CB_PARAM_STRING: {
		const size_t n = strnlen(field, (size_t)row->max + 1);
		snprintf(val, len, "%zu bytes", n);
		return n >= 1 && n <= (size_t)row->max;
	}
	case CB_PARAM_BOX: {
		int zeros = 0, bad = 0;
		size_t used = 0;
		for (int a = 0; a < row->count; a++) {
			zeros += ip[a] == 0;
			bad += ip[a] < 0 || ip[a] > row->max ||
			       (a % 2 == 1 && ip[a - 1] >= ip[a]);
			append(val, len, &used, "%s%d", a ? "," : "", ip[a]);
		}
		return zeros == row->count || !bad; /* off, or a box */
	}
	case CB_PARAM_PLANES: {
		const cb_clip *c = (const cb_clip *)(const void *)field;
		snprintf(val, len, "%d planes", c->count);
		if (c->count < 0 || c->count > row->count)
			return 0;
		for (int k = 0; k < c->count; k++) {
			const double *q = c->plane[k];
			for (int i = 0; i < 4; i++)
				if (!(fabs(q[i]) <= row->max)) /* NaN too */
					return 0;
			if (q[0] == 0 && q[1] == 0 && q[2] == 0)
				return 0;
		}
		return 1;
	}
	case CB_PARAM_TF:
	case CB_PARAM_PRESET:
		break;
	}
	return 1;
}

int cb_param_check(const cb_param *row, const void *base, cb_error *err)
{
	const char *field = (const char *)base + row->offset;
	if (row->kind == CB_PARAM_TF) {
		const cb_tf *tf = *(const cb_tf *const *)(const void *)field;
		if (tf && (tf->count < 1 || tf->count > CB_TF_MAX_POINTS))
			return cb_error_set(err, CB_E_INVALID,
					    "%s: %d control points (1..%d "
					    "allowed)",
					    row->name, tf->count,
					    CB_TF_MAX_POINTS);
		return CB_OK;
	}
	char val[64];
	if (field_ok(row, field, val, sizeof val))
		return CB_OK;
	/* the range text only now: cb_render checks every frame */
	char range[400];
	cb_param_range(row, range, sizeof range);
	const char *what = "not";
	if (row->kind == CB_PARAM_NUMBER || row->kind == CB_PARAM_INTEGER)
		what = "out of range";
	else if (row->kind == CB_PARAM_ENUM)
		what = "not one of";
	return cb_error_set(err, CB_E_INVALID, "%s: %s is %s %s", row->name,
			    val, what, range);
}

/* ---- formatting ------------------------------------------------------ */

/* snprintf's length, or -1 when it did not fit. */
int cb__param_fitted(int n, size_t len)
{
	return n < 0 || (size_t)n >= len ? -1 : n;
}

/* count whole numbers joined by sep, or zero_word when all are 0. */
static int format_ints(const int *x, int count, char sep, const char *zero_word,
		       char *buf, size_t len)
{
	int zeros = 0;
	for (int a = 0; a < count; a++)
		zeros += x[a] == 0;
	if (zeros == count)
		return cb__param_fitted(snprintf(buf, len, "%s", zero_word),
					len);
	size_t used = 0;
	for (int a = 0; a < count; a++) {
		const int n = cb__param_fitted(
		    a ? snprintf(buf + used, len - used, "%c%d", sep, x[a])
		      : snprintf(buf + used, len - used, "%d", x[a]),
		    len - used);
		if (n < 0)
			return -1;
		used += (size_t)n;
	}
	return (int)used;
}

int cb_param_format(const cb_param *row, const void *base, char *buf,
		    size_t len)
{
	const char *field = (const char *)base + row->offset;
	switch (row->kind) {
	case CB_PARAM_NUMBER:
		/* %.17g round-trips a double exactly */
		return cb__param_fitted(
		    snprintf(buf, len, "%.17g",
			     *(const double *)(const void *)field),
		    len);
	case CB_PARAM_INTEGER:
	case CB_PARAM_FLAG:
		return cb__param_fitted(
		    snprintf(buf, len, "%d", *(const int *)(const void *)field),
		    len);
	case CB_PARAM_ENUM: {
		const int x = *(const int *)(const void *)field;
		const char *s = cb__param_value_name(row->values, x);
		return cb__param_fitted(s ? snprintf(buf, len, "%s", s)
					  : snprintf(buf, len, "%d", x),
					len);
	}
	case CB_PARAM_LIST:
		return format_ints((const int *)(const void *)field, row->count,
				   'x', "auto", buf, len);
	case CB_PARAM_BOX:
		return format_ints((const int *)(const void *)field, row->count,
				   ',', "off", buf, len);
	case CB_PARAM_PLANES: {
		const cb_clip *c = (const cb_clip *)(const void *)field;
		if (c->count == 0)
			return cb__param_fitted(snprintf(buf, len, "off"), len);
		size_t used = 0;
		for (int k = 0; k < c->count; k++)
			for (int i = 0; i < 4; i++) {
				/* %.17g round-trips a double exactly */
				const int n = cb__param_fitted(
				    snprintf(buf + used, len - used, "%s%.17g",
					     i ? "," : (k ? ";" : ""),
					     c->plane[k][i]),
				    len - used);
				if (n < 0)
					return -1;
				used += (size_t)n;
			}
		return (int)used;
	}
	case CB_PARAM_TF: {
		/* The points, not the name: "grey" and its spelled-out
		 * spec are the same frame. */
		const cb_tf *tf = *(const cb_tf *const *)(const void *)field;
		cb_tf grey;
		if (!tf) {
			if (cb_tf_parse("grey", &grey, NULL) != CB_OK)
				return -1;
			tf = &grey;
		}
		return cb_tf_format(tf, buf, len);
	}
	case CB_PARAM_STRING:
		return cb__param_fitted(snprintf(buf, len, "%s", field), len);
	case CB_PARAM_PRESET:
		return cb__param_fitted(snprintf(buf, len, "0"), len);
	}
	return -1;
}
