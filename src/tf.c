/*
 * tf.c - transfer functions: presets, a strict spec parser, evaluation.
 *
 * Presets are stored as spec strings and go through the same parser as
 * user specs: one source of truth, so a preset and its spec text (which
 * the server can show) always give the same points, bit for bit.
 *
 * Numbers are parsed by hand rather than with strtod: strtod depends on
 * the locale (a server that called setlocale could read "0.5" as 0) and
 * accepts much that a spec must not ("inf", "nan", hex, exponents,
 * leading white space). A number is [-+]digits[.digits] with at most 15
 * digits, so the mantissa and the power of ten are both exact doubles
 * and one division rounds it correctly.
 */
#include "cuboid.h"

#include <assert.h>
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

typedef struct tf_preset {
	const char *name;
	const char *spec;
} tf_preset;

/* Every preset is fully transparent at low values so empty space (and
 * noise near 0) stays empty and empty-space skipping works. */
static const tf_preset presets[] = {
    /* The benchmarks' TF: a grey ramp (colour v/255), opacity 0 up to
     * 40, then linear to 0.3 at 255. */
    {"grey", "0:0,0,0,0;40:0.157,0.157,0.157,0;255:1,1,1,0.3"},
    /* CT, bone window: soft tissue faint and reddish, bone opaque
     * ivory. */
    {"ct-bone", "0:0,0,0,0;90:0.55,0.25,0.15,0;140:0.9,0.6,0.45,0.05;"
		"200:1,0.95,0.85,0.6;255:1,1,1,0.9"},
    /* CT, soft tissue: skin and muscle in flesh tones, low opacity so
     * inner structure shows through. */
    {"ct-soft", "0:0,0,0,0;30:0.5,0.2,0.15,0;70:0.8,0.4,0.3,0.08;"
		"120:0.95,0.75,0.6,0.15;180:1,0.95,0.9,0.3;255:1,1,1,0.4"},
    /* MRI: dark blue to warm white, transparent below the noise floor. */
    {"mri", "0:0,0,0,0;25:0.1,0.1,0.3,0;80:0.4,0.3,0.6,0.05;"
	    "150:0.85,0.6,0.5,0.2;255:1,0.95,0.8,0.5"},
    /* X-ray: a grey ramp at full opacity above the noise floor, for the
     * blend modes that show one value per ray (MIP of MRI or
     * angiography, average as a radiograph). */
    {"xray", "0:0,0,0,0;20:0,0,0,0;21:0.08,0.08,0.08,1;255:1,1,1,1"},
    /* Rainbow: blue to red, for seeing value bands in a phantom. */
    {"rainbow", "0:0,0,0,0;30:0,0,1,0;80:0,1,1,0.05;130:0,1,0,0.1;"
		"180:1,1,0,0.2;255:1,0,0,0.4"},
};

#define PRESET_COUNT ((int)(sizeof presets / sizeof presets[0]))

int cb_tf_preset_count(void)
{
	return PRESET_COUNT;
}

const char *cb_tf_preset_name(int index)
{
	if (index < 0 || index >= PRESET_COUNT)
		return NULL;
	return presets[index].name;
}

/* ---- parsing ----------------------------------------------------------- */

#define MAX_DIGITS 15

static const char *const component_names[5] = {"value", "red", "green", "blue",
					       "alpha"};

static int is_blank(char c)
{
	return c == ' ' || c == '\t';
}

static const char *skip_blanks(const char *p)
{
	while (is_blank(*p))
		p++;
	return p;
}

/* Describes the character at p for an error message. */
static void describe_char(const char *p, char *buf, size_t size)
{
	if (*p == '\0')
		snprintf(buf, size, "end of spec");
	else if ((unsigned char)*p >= 0x20 && (unsigned char)*p < 0x7f)
		snprintf(buf, size, "'%c'", *p);
	else
		snprintf(buf, size, "byte 0x%02x", (unsigned char)*p);
}

/* Parses [-+]digits[.digits] (at least one digit) at *pp into *out and
 * advances *pp; returns 0, or an error code after filling err. */
static int parse_number(const char **pp, const char *spec, int point, int comp,
			double *out, cb_error *err)
{
	const char *p = *pp;
	const char *start = p;
	int neg = 0;
	if (*p == '-' || *p == '+')
		neg = *p++ == '-';
	uint64_t mant = 0;
	int digits = 0, frac = 0, seen_dot = 0;
	for (;; p++) {
		if (*p >= '0' && *p <= '9') {
			if (++digits > MAX_DIGITS)
				return cb_error_set(
				    err, CB_E_INVALID,
				    "tf: point %d: %s has more than %d "
				    "digits at offset %d",
				    point, component_names[comp], MAX_DIGITS,
				    (int)(start - spec));
			mant = mant * 10 + (uint64_t)(*p - '0');
			frac += seen_dot;
		} else if (*p == '.' && !seen_dot) {
			seen_dot = 1;
		} else {
			break;
		}
	}
	if (digits == 0) {
		char what[24];
		describe_char(start, what, sizeof what);
		return cb_error_set(err, CB_E_INVALID,
				    "tf: point %d: expected a number for %s at "
				    "offset %d, found %s",
				    point, component_names[comp],
				    (int)(start - spec), what);
	}
	static const double pow10[MAX_DIGITS + 1] = {
	    1e0, 1e1, 1e2,  1e3,  1e4,	1e5,  1e6,  1e7,
	    1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15};
	assert(frac <= MAX_DIGITS);
	double v = (double)mant / pow10[frac];
	/* + 0.0 turns "-0" into +0, so no point stores a negative zero. */
	*out = (neg ? -v : v) + 0.0;
	*pp = p;
	return 0;
}

/* Expects the separator sep (after optional blanks) at *pp. */
static int expect_sep(const char **pp, const char *spec, int point, int comp,
		      char sep, cb_error *err)
{
	const char *p = skip_blanks(*pp);
	if (*p != sep) {
		char what[24];
		describe_char(p, what, sizeof what);
		if (sep == ',' && (*p == ';' || *p == '\0'))
			return cb_error_set(
			    err, CB_E_INVALID,
			    "tf: point %d: only %d of 4 colour components "
			    "(r,g,b,a) at offset %d",
			    point, comp, (int)(p - spec));
		return cb_error_set(err, CB_E_INVALID,
				    "tf: point %d: expected '%c' after %s at "
				    "offset %d, found %s",
				    point, sep, component_names[comp],
				    (int)(p - spec), what);
	}
	*pp = p + 1;
	return 0;
}

/* Parses a custom spec into out; out->name is left to the caller. */
static int parse_points(const char *spec, cb_tf *out, cb_error *err)
{
	const char *p = skip_blanks(spec);
	if (*p == '\0')
		return cb_error_set(err, CB_E_INVALID,
				    "tf: empty spec (want a preset name or "
				    "V:R,G,B,A;...)");
	int count = 0;
	for (;;) {
		int point = count + 1; /* 1-based in messages */
		if (count == CB_TF_MAX_POINTS)
			return cb_error_set(err, CB_E_INVALID,
					    "tf: more than %d points",
					    CB_TF_MAX_POINTS);
		double c[5];
		int rc;
		p = skip_blanks(p);
		if (*p == ';' || *p == '\0')
			return cb_error_set(err, CB_E_INVALID,
					    "tf: point %d: empty at offset %d",
					    point, (int)(p - spec));
		for (int i = 0; i < 5; i++) {
			if (i > 0 && (rc = expect_sep(&p, spec, point, i - 1,
						      i == 1 ? ':' : ',', err)))
				return rc;
			p = skip_blanks(p);
			if ((rc = parse_number(&p, spec, point, i, &c[i], err)))
				return rc;
		}
		/* The spec asks for ranges that also exclude inf and nan;
		 * the hand parser cannot produce them, isfinite documents
		 * the requirement. */
		if (!isfinite(c[0]) || c[0] < 0 || c[0] > 255)
			return cb_error_set(err, CB_E_INVALID,
					    "tf: point %d: value %g not in "
					    "0..255",
					    point, c[0]);
		for (int i = 1; i < 5; i++)
			if (!isfinite(c[i]) || c[i] < 0 || c[i] > 1)
				return cb_error_set(err, CB_E_INVALID,
						    "tf: point %d: %s %g not "
						    "in 0..1",
						    point, component_names[i],
						    c[i]);
		cb_tf_point *pt = &out->points[count];
		pt->value = (float)c[0];
		pt->r = (float)c[1];
		pt->g = (float)c[2];
		pt->b = (float)c[3];
		pt->a = (float)c[4];
		/* Compare the stored floats: two values that differ in the
		 * text can round to the same float. */
		if (count > 0 && !(pt->value > out->points[count - 1].value))
			return cb_error_set(
			    err, CB_E_INVALID,
			    "tf: point %d: value %g not greater than "
			    "previous %g",
			    point, pt->value, out->points[count - 1].value);
		count++;

		p = skip_blanks(p);
		if (*p == '\0')
			break;
		if (*p == ',') {
			return cb_error_set(err, CB_E_INVALID,
					    "tf: point %d: more than 4 colour "
					    "components at offset %d",
					    point, (int)(p - spec));
		}
		if (*p != ';') {
			char what[24];
			describe_char(p, what, sizeof what);
			return cb_error_set(err, CB_E_INVALID,
					    "tf: point %d: expected ';' or end "
					    "at offset %d, found %s",
					    point, (int)(p - spec), what);
		}
		p++;
		if (*skip_blanks(p) == '\0')
			return cb_error_set(err, CB_E_INVALID,
					    "tf: trailing ';' after point %d",
					    point);
	}
	out->count = count;
	return 0;
}

/* Writes v as the shortest [digits][.digits] that parse_number reads back
 * to the float v; returns the length, or -1 when none of at most
 * MAX_DIGITS digits does (or it does not fit). Fixed point, because the
 * spec grammar has no exponent. */
static int format_number(float v, char *buf, size_t len)
{
	for (int frac = 0; frac <= MAX_DIGITS; frac++) {
		char t[64];
		const int n = snprintf(t, sizeof t, "%.*f", frac, (double)v);
		if (n < 0 || (size_t)n >= sizeof t)
			return -1;
		int digits = 0;
		for (const char *c = t; *c; c++)
			digits += *c >= '0' && *c <= '9';
		if (digits > MAX_DIGITS)
			return -1;
		const char *p = t;
		double d;
		if (parse_number(&p, t, 0, 0, &d, NULL) == 0 && *p == '\0' &&
		    (float)d == v) {
			if ((size_t)n >= len)
				return -1;
			memcpy(buf, t, (size_t)n + 1);
			return n;
		}
	}
	return -1;
}

int cb_tf_format(const cb_tf *tf, char *buf, size_t len)
{
	size_t used = 0;
	if (len)
		buf[0] = '\0';
	for (int i = 0; i < tf->count; i++) {
		const cb_tf_point *pt = &tf->points[i];
		const float c[5] = {pt->value, pt->r, pt->g, pt->b, pt->a};
		for (int k = 0; k < 5; k++) {
			static const char sep[5] = {';', ':', ',', ',', ','};
			if (i > 0 || k > 0) {
				if (used + 1 >= len)
					return -1;
				buf[used++] = sep[k];
				buf[used] = '\0';
			}
			const int n =
			    format_number(c[k], buf + used, len - used);
			if (n < 0)
				return -1;
			used += (size_t)n;
		}
	}
	return (int)used;
}

static int is_letter(char c)
{
	return (c >= 'a' && c <= 'z') || (c >= 'A' && c <= 'Z');
}

int cb_tf_parse(const char *spec, cb_tf *out, cb_error *err)
{
	if (!out)
		return cb_error_set(err, CB_E_INVALID, "tf: NULL output");
	if (!spec)
		return cb_error_set(err, CB_E_INVALID, "tf: NULL spec");
	for (int i = 0; i < PRESET_COUNT; i++) {
		if (strcmp(spec, presets[i].name) == 0) {
			cb_tf tf;
			int rc = parse_points(presets[i].spec, &tf, err);
			assert(rc == 0); /* the tests parse every preset */
			if (rc)
				return rc;
			snprintf(tf.name, sizeof tf.name, "%s",
				 presets[i].name);
			*out = tf;
			return 0;
		}
	}
	/* A word is a preset name, never the start of a spec: say so
	 * rather than "expected a number". */
	if (is_letter(*spec)) {
		char known[256] = "";
		size_t len = 0;
		for (int i = 0; i < PRESET_COUNT && len < sizeof known; i++)
			len += (size_t)snprintf(known + len, sizeof known - len,
						"%s%s", i ? ", " : "",
						presets[i].name);
		return cb_error_set(err, CB_E_INVALID,
				    "tf: unknown preset '%.64s' (presets: %s)",
				    spec, known);
	}
	/* Parse into a temporary so *out is untouched on error. */
	cb_tf tf;
	int rc = parse_points(spec, &tf, err);
	if (rc)
		return rc;
	snprintf(tf.name, sizeof tf.name, "custom");
	*out = tf;
	return 0;
}

/* ---- evaluation -------------------------------------------------------- */

static void point_rgba(const cb_tf_point *p, float rgba[4])
{
	rgba[0] = p->r;
	rgba[1] = p->g;
	rgba[2] = p->b;
	rgba[3] = p->a;
}

void cb_tf_eval(const cb_tf *tf, float v, float rgba[4])
{
	assert(tf && tf->count >= 1 && tf->count <= CB_TF_MAX_POINTS);
	const cb_tf_point *pts = tf->points;
	int n = tf->count;
	if (n <= 0) {
		/* Not a parsed TF; without asserts, draw nothing. */
		rgba[0] = rgba[1] = rgba[2] = rgba[3] = 0;
		return;
	}
	/* !(v > first) also sends NaN to the first point. */
	if (!(v > pts[0].value)) {
		point_rgba(&pts[0], rgba);
		return;
	}
	if (v >= pts[n - 1].value) {
		point_rgba(&pts[n - 1], rgba);
		return;
	}
	/* Binary search for the segment lo..lo+1 with
	 * pts[lo].value <= v < pts[lo+1].value. */
	int lo = 0, hi = n - 1;
	while (hi - lo > 1) {
		int mid = lo + (hi - lo) / 2;
		if (pts[mid].value <= v)
			lo = mid;
		else
			hi = mid;
	}
	const cb_tf_point *a = &pts[lo], *b = &pts[lo + 1];
	assert(a->value <= v && v < b->value);
	/* Always the same float operations in the same order, so every
	 * caller (and every traversal of the renderer) gets identical
	 * bits for the same v. */
	float t = (v - a->value) / (b->value - a->value);
	rgba[0] = a->r + t * (b->r - a->r);
	rgba[1] = a->g + t * (b->g - a->g);
	rgba[2] = a->b + t * (b->b - a->b);
	rgba[3] = a->a + t * (b->a - a->a);
}

void cb_tf_window(const cb_tf *tf, double level, double width, cb_tf *out)
{
	assert(tf && out && width > 0);
	const double lo = level - width / 2, scale = width / 255.0;
	cb_tf w = *tf;
	int n = 0;
	for (int i = 0; i < tf->count; i++) {
		cb_tf_point pt = tf->points[i];
		pt.value = (float)(lo + scale * pt.value);
		/* strictly increasing, as cb_tf_eval's search needs */
		if (n > 0 && !(pt.value > w.points[n - 1].value))
			n--;
		w.points[n++] = pt;
	}
	w.count = n;
	*out = w;
}
