/*
 * test_params.c - the render parameter table (src/params.c) and what is
 * made from it: every row parses its default and its range ends and
 * refuses one past each end, garbage and unknown values with a message
 * naming it; the check agrees with the parser; the canonical form
 * round-trips and changes with every row; presets and aliases.
 */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <cmocka.h>

#include "cuboid.h"

#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

/* ---- helpers --------------------------------------------------------- */

/* Parses value into a default parameter set; the status, err filled. */
static int set1(cb_render_params *p, cb_tf *tf, const char *name,
		const char *value, cb_error *err)
{
	cb_render_params_default(p);
	memset(err, 0, sizeof *err);
	return cb_render_params_set(p, tf, name, value, err);
}

static void expect_ok(const char *name, const char *value)
{
	cb_render_params p;
	cb_tf tf;
	cb_error err;
	if (set1(&p, &tf, name, value, &err) != CB_OK)
		fail_msg("%s=%s refused: %s", name, value, err.message);
}

/* name=value is refused, with a message that starts with "name:". */
static void expect_refused(const char *name, const char *value)
{
	cb_render_params p, before;
	cb_tf tf;
	cb_error err;
	cb_render_params_default(&before);
	int rc = set1(&p, &tf, name, value, &err);
	char want[64];
	snprintf(want, sizeof want, "%s:", name);
	if (rc != CB_E_INVALID || strncmp(err.message, want, strlen(want)))
		fail_msg("%s=%s: got %d '%s', want CB_E_INVALID naming it",
			 name, value, rc, err.message);
	/* refused: nothing changed */
	if (memcmp(&p, &before, sizeof p) != 0)
		fail_msg("%s=%s: refused but changed the parameters", name,
			 value);
}

static void fmt_double(char *buf, size_t len, double x)
{
	snprintf(buf, len, "%.17g", x);
}

/* Whether a and b set the same picture and traversal: every field, the
 * TF by its points. */
static int same_params(const cb_render_params *a, const cb_render_params *b)
{
	cb_render_params x = *a, y = *b;
	const cb_tf *ta = x.tf, *tb = y.tf;
	x.tf = y.tf = NULL;
	if (memcmp(&x, &y, sizeof x) != 0)
		return 0;
	cb_tf grey;
	assert_int_equal(cb_tf_parse("grey", &grey, NULL), CB_OK);
	ta = ta ? ta : &grey;
	tb = tb ? tb : &grey;
	return ta->count == tb->count &&
	       memcmp(ta->points, tb->points,
		      (size_t)ta->count * sizeof ta->points[0]) == 0;
}

/* The canonical text of p (fails the test when it does not fit). */
static void canon(const cb_render_params *p, char *buf, size_t len)
{
	int n = cb_render_params_format(p, buf, len);
	assert_true(n > 0 && (size_t)n == strlen(buf));
}

/* Sets every name=value pair of text (canonical form) on a fresh default
 * set with cb_render_params_set, one at a time. */
static void parse_back(const char *text, cb_render_params *p, cb_tf *tf)
{
	cb_render_params_default(p);
	char *copy = strdup(text);
	assert_non_null(copy);
	for (char *save = NULL, *pair = strtok_r(copy, "&", &save); pair;
	     pair = strtok_r(NULL, "&", &save)) {
		char *eq = strchr(pair, '=');
		assert_non_null(eq);
		*eq = '\0';
		cb_error err = {0};
		if (cb_render_params_set(p, tf, pair, eq + 1, &err))
			fail_msg("canonical pair %s=%s refused: %s", pair,
				 eq + 1, err.message);
	}
	free(copy);
}

/* A valid value of row other than its default (for "changes the
 * canonical form"). */
static void other_value(const cb_param *row, char *buf, size_t len)
{
	switch (row->kind) {
	case CB_PARAM_NUMBER:
	case CB_PARAM_INTEGER:
		if (row->kind == CB_PARAM_NUMBER)
			fmt_double(buf, len, row->max);
		else
			snprintf(buf, len, "%d", (int)row->max);
		if (strcmp(buf, row->def) == 0)
			snprintf(buf, len, "%d", (int)row->min + 1);
		return;
	case CB_PARAM_ENUM:
		for (const cb_param_value *v = row->values; v->name; v++)
			if (!v->alias && strcmp(v->name, row->def) != 0) {
				snprintf(buf, len, "%s", v->name);
				return;
			}
		fail_msg("%s: one value only", row->name);
		return;
	case CB_PARAM_FLAG:
	case CB_PARAM_PRESET:
		snprintf(buf, len, "%s", strcmp(row->def, "0") ? "0" : "1");
		return;
	case CB_PARAM_LIST:
		snprintf(buf, len, "2x3x4");
		return;
	case CB_PARAM_TF:
		snprintf(buf, len, "ct-bone");
		return;
	case CB_PARAM_STRING:
		snprintf(buf, len, "x");
		return;
	}
}

/* ---- the table itself ------------------------------------------------ */

static void test_rows_well_formed(void **state)
{
	(void)state;
	assert_true(cb_param_count() >= 20);
	assert_null(cb_param_at(-1));
	assert_null(cb_param_at(cb_param_count()));
	for (int i = 0; i < cb_param_count(); i++) {
		const cb_param *row = cb_param_at(i);
		assert_non_null(row->name);
		assert_non_null(row->def);
		assert_non_null(row->arg);
		assert_non_null(row->help);
		assert_true(row->name[0] && row->help[0]);
		assert_ptr_equal(cb_param_find(row->name), row);
		assert_string_not_equal(cb_param_kind_name(row->kind), "?");
		for (int j = 0; j < i; j++)
			assert_string_not_equal(row->name,
						cb_param_at(j)->name);
		/* a name must read the same in a URL and on a command
		 * line: no characters either would need quoted */
		for (const char *c = row->name; *c; c++)
			assert_true((*c >= 'a' && *c <= 'z') || *c == '_' ||
				    (*c >= '0' && *c <= '9'));
		assert_null(cb_param_alias_find(row->name));
		if (row->kind == CB_PARAM_ENUM) {
			assert_non_null(row->values);
			assert_false(row->values[0].alias);
			/* every alias spells a value named before it */
			for (const cb_param_value *v = row->values; v->name;
			     v++) {
				int found = !v->alias;
				for (const cb_param_value *c = row->values;
				     c < v && !found; c++)
					found =
					    !c->alias && c->value == v->value;
				assert_true(found);
			}
		}
		if (row->kind == CB_PARAM_PRESET)
			assert_non_null(row->preset);
		/* a bare value is a value */
		if (row->bare)
			expect_ok(row->name, row->bare);
	}
	assert_null(cb_param_find("nosuch"));
	assert_null(cb_param_find(NULL));
	for (int i = 0; i < cb_param_alias_count(); i++) {
		const cb_param_alias *a = cb_param_alias_at(i);
		assert_ptr_equal(cb_param_alias_find(a->name), a);
		assert_non_null(cb_param_find(a->target));
		if (a->target2)
			assert_non_null(cb_param_find(a->target2));
		if (a->on)
			expect_ok(a->target, a->on);
		char text[200];
		assert_true(cb_param_alias_describe(a, text, sizeof text) > 0);
		assert_non_null(strstr(text, a->target));
	}
	assert_null(cb_param_alias_at(cb_param_alias_count()));
}

/* The parameters a /render request or a tool took before the table, by
 * their old spellings: every one is still understood. */
static void test_every_old_name_known(void **state)
{
	(void)state;
	static const char *const names[] = {"az",
					    "el",
					    "dist",
					    "fov",
					    "ortho",
					    "w",
					    "h",
					    "tf",
					    "algo",
					    "interp",
					    "step",
					    "compositing",
					    "termination",
					    "skip",
					    "scalar",
					    "paper",
					    "cuboid",
					    "cuboid_budget",
					    "isa",
					    "size",
					    "tile",
					    "task-tile",
					    "cuboid-budget",
					    "no-skip"};
	for (size_t i = 0; i < sizeof names / sizeof names[0]; i++)
		if (!cb_param_find(names[i]) && !cb_param_alias_find(names[i]))
			fail_msg("%s: neither a row nor an alias", names[i]);
}

static void test_defaults(void **state)
{
	(void)state;
	cb_render_params d, p;
	cb_render_params_default(&d);
	assert_null(d.tf);
	assert_null(d.alloc);
	/* every row's default parses, and is what the default set holds */
	for (int i = 0; i < cb_param_count(); i++) {
		const cb_param *row = cb_param_at(i);
		cb_tf tf;
		cb_error err = {0};
		p = d;
		if (cb_render_params_set(&p, &tf, row->name, row->def, &err))
			fail_msg("%s: default '%s' refused: %s", row->name,
				 row->def, err.message);
		assert_true(same_params(&p, &d));
		assert_int_equal(cb_param_check(row, &d, &err), CB_OK);
	}
	/* the library's documented defaults */
	assert_true(d.camera.fov_deg == 30 && d.camera.distance == 0);
	assert_int_equal(d.camera.width, 512);
	assert_int_equal(d.camera.height, 512);
	assert_int_equal(d.algo, CB_ALGO_CUBOID);
	assert_int_equal(d.compositing, CB_FRONT_TO_BACK);
	assert_true(d.termination == 0.99 && d.sample_distance == 1);
	assert_int_equal(d.cuboid_budget, CB_DEFAULT_CUBOID_BUDGET);
	assert_int_equal(d.skip, CB_SKIP_AUTO);
	assert_int_equal(d.isa, CB_ISA_AUTO);
	assert_int_equal(d.tile, 8);
	assert_int_equal(d.task_tile, 64);
}

/* One past the end x of a number row, outward (dir -1 below, +1 above):
 * the next double, which the parser must refuse. */
static double past(double x, int dir)
{
	return nextafter(x, dir < 0 ? -INFINITY : INFINITY);
}

/* x as row's kind writes it: an integer, or a double exactly. */
static void fmt_value(const cb_param *row, char *buf, size_t len, double x)
{
	if (row->kind == CB_PARAM_INTEGER)
		snprintf(buf, len, "%d", (int)x);
	else
		fmt_double(buf, len, x);
}

static void check_number_row(const cb_param *row)
{
	char v[64];
	const int integer = row->kind == CB_PARAM_INTEGER;
	/* the ends */
	if (!(row->flags & CB_PARAM_MIN_OPEN)) {
		fmt_value(row, v, sizeof v, row->min);
		expect_ok(row->name, v);
	} else {
		/* (min, max]: min itself is out, just above it in */
		fmt_double(v, sizeof v, row->min);
		expect_refused(row->name, v);
		fmt_double(v, sizeof v,
			   row->min + (row->max - row->min) * 1e-9);
		expect_ok(row->name, v);
	}
	fmt_value(row, v, sizeof v, row->max);
	expect_ok(row->name, v);
	/* one past each end: the next integer, or the next double */
	fmt_value(row, v, sizeof v, integer ? row->max + 1 : past(row->max, 1));
	expect_refused(row->name, v);
	const double below = integer ? row->min - 1 : past(row->min, -1);
	fmt_value(row, v, sizeof v, below);
	if (!((row->flags & CB_PARAM_ZERO_OK) && below == 0))
		expect_refused(row->name, v);
	/* zero: allowed exactly when the row says so or the range has it */
	const int zero_in =
	    row->min <= 0 && 0 <= row->max &&
	    !((row->flags & CB_PARAM_MIN_OPEN) && row->min == 0);
	if ((row->flags & CB_PARAM_ZERO_OK) || zero_in) {
		expect_ok(row->name, "0");
	} else {
		expect_refused(row->name, "0");
	}
	if ((row->flags & CB_PARAM_ZERO_OK) && (!integer || row->min >= 2)) {
		/* between 0 and min: out */
		fmt_value(row, v, sizeof v, row->min / 2);
		expect_refused(row->name, v);
	}
	/* syntax */
	expect_refused(row->name, "1x");
	expect_refused(row->name, "0x10");
	expect_refused(row->name, " 1");
	expect_refused(row->name, "nan");
	expect_refused(row->name, "inf");
	expect_refused(row->name, "99999999999999999999");
	if (integer) {
		expect_refused(row->name, "1.5");
		expect_refused(row->name, "+1");
	}
}

static void test_every_row_range(void **state)
{
	(void)state;
	for (int i = 0; i < cb_param_count(); i++) {
		const cb_param *row = cb_param_at(i);
		/* garbage and nothing, in every row */
		expect_refused(row->name, "#garbage!");
		expect_refused(row->name, "");
		char v[64];
		switch (row->kind) {
		case CB_PARAM_NUMBER:
		case CB_PARAM_INTEGER:
			check_number_row(row);
			break;
		case CB_PARAM_ENUM: {
			for (const cb_param_value *e = row->values; e->name;
			     e++) {
				cb_render_params p;
				cb_tf tf;
				cb_error err;
				assert_int_equal(
				    set1(&p, &tf, row->name, e->name, &err),
				    CB_OK);
				assert_int_equal(
				    *(int *)(void *)((char *)&p + row->offset),
				    e->value);
			}
			expect_refused(row->name, "nosuchvalue");
			/* names are exact: no case folding */
			snprintf(v, sizeof v, "%s", row->values[0].name);
			for (char *c = v; *c; c++)
				*c = (char)(*c >= 'a' && *c <= 'z' ? *c - 32
								   : *c);
			expect_refused(row->name, v);
			/* the message lists the values */
			cb_render_params p;
			cb_tf tf;
			cb_error err;
			set1(&p, &tf, row->name, "nosuchvalue", &err);
			for (const cb_param_value *e = row->values; e->name;
			     e++)
				if (!e->alias)
					assert_non_null(
					    strstr(err.message, e->name));
			break;
		}
		case CB_PARAM_FLAG:
		case CB_PARAM_PRESET:
			expect_ok(row->name, "0");
			expect_ok(row->name, "1");
			expect_refused(row->name, "2");
			expect_refused(row->name, "yes");
			expect_refused(row->name, "-1");
			break;
		case CB_PARAM_LIST: {
			expect_ok(row->name, "auto");
			char lo[64] = "", hi[64] = "", over[64] = "",
			     zero[64] = "", few[64] = "";
			for (int a = 0; a < row->count; a++) {
				const char *x = a ? "x" : "";
				snprintf(lo + strlen(lo), 16, "%s%d", x,
					 (int)row->min);
				snprintf(hi + strlen(hi), 16, "%s%d", x,
					 (int)row->max);
				snprintf(over + strlen(over), 16, "%s%d", x,
					 a ? (int)row->min : (int)row->max + 1);
				snprintf(zero + strlen(zero), 16, "%s%d", x,
					 a ? (int)row->min : 0);
				if (a + 1 < row->count)
					snprintf(few + strlen(few), 16, "%s%d",
						 x, (int)row->min);
			}
			expect_ok(row->name, lo);
			expect_ok(row->name, hi);
			expect_refused(row->name, over);
			expect_refused(row->name, zero);
			expect_refused(row->name, few);
			snprintf(v, sizeof v, "%sx1", lo);
			expect_refused(row->name, v);
			expect_refused(row->name, "AUTO");
			break;
		}
		case CB_PARAM_TF:
			for (int k = 0; k < cb_tf_preset_count(); k++)
				expect_ok(row->name, cb_tf_preset_name(k));
			expect_ok(row->name, "0:0,0,0,0;255:1,1,1,1");
			expect_refused(row->name, "nosuchpreset");
			expect_refused(row->name, "0:2,0,0,1");
			break;
		case CB_PARAM_STRING:
			fail_msg("%s: the render table has no strings",
				 row->name);
			break;
		}
	}
	/* An unknown name and a missing value. */
	cb_render_params p;
	cb_error err;
	cb_render_params_default(&p);
	assert_int_equal(cb_render_params_set(&p, NULL, "azz", "1", &err),
			 CB_E_INVALID);
	assert_non_null(strstr(err.message, "'azz'"));
	assert_int_equal(cb_render_params_set(&p, NULL, "az", NULL, &err),
			 CB_E_INVALID);
	assert_non_null(strstr(err.message, "az"));
	/* a TF needs storage */
	assert_int_equal(cb_render_params_set(&p, NULL, "tf", "grey", &err),
			 CB_E_INVALID);
	assert_non_null(strstr(err.message, "tf"));
}

/* The library's check (values set in code) refuses what the parser
 * refuses, naming the row: one rule for both. */
static void test_check_agrees(void **state)
{
	(void)state;
	const int dims[3] = {8, 8, 8};
	cb_volume *vol;
	assert_int_equal(cb_volume_create(&vol, dims, NULL, 0, NULL, NULL),
			 CB_OK);
	assert_int_equal(cb_volume_finish(vol, NULL), CB_OK);
	cb_render_params d;
	cb_render_params_default(&d);
	cb_error err;
	assert_int_equal(cb_render_params_check(vol, &d, &err), CB_OK);
	for (int i = 0; i < cb_param_count(); i++) {
		const cb_param *row = cb_param_at(i);
		cb_render_params p = d;
		char *field = (char *)&p + row->offset;
		switch (row->kind) {
		case CB_PARAM_NUMBER:
			*(double *)(void *)field = past(row->max, 1);
			break;
		case CB_PARAM_INTEGER:
			*(int *)(void *)field = (int)row->max + 1;
			break;
		case CB_PARAM_ENUM:
		case CB_PARAM_FLAG:
			*(int *)(void *)field = 77;
			break;
		case CB_PARAM_LIST:
			((int *)(void *)field)[0] = 0; /* partly zero */
			((int *)(void *)field)[1] = 8;
			break;
		default:
			continue;
		}
		memset(&err, 0, sizeof err);
		assert_int_not_equal(cb_param_check(row, &p, &err), CB_OK);
		char want[64];
		snprintf(want, sizeof want, "%s:", row->name);
		if (strncmp(err.message, want, strlen(want)))
			fail_msg("%s: check says '%s'", row->name, err.message);
		memset(&err, 0, sizeof err);
		assert_int_not_equal(cb_render_params_check(vol, &p, &err),
				     CB_OK);
		if (strncmp(err.message, want, strlen(want)))
			fail_msg("%s: cb_render_params_check says '%s'",
				 row->name, err.message);
		/* NaN, for numbers */
		if (row->kind == CB_PARAM_NUMBER) {
			*(double *)(void *)field = NAN;
			assert_int_not_equal(cb_param_check(row, &p, NULL),
					     CB_OK);
		}
	}
	/* a TF with no points */
	cb_tf empty = {.count = 0};
	cb_render_params p = d;
	p.tf = &empty;
	assert_int_equal(cb_render_params_check(vol, &p, &err), CB_E_INVALID);
	assert_non_null(strstr(err.message, "tf"));
	cb_volume_free(vol);
}

/* The enum name functions are the table's lists. */
static void test_enum_names(void **state)
{
	(void)state;
	const cb_param *algo = cb_param_find("algo");
	for (const cb_param_value *v = algo->values; v->name; v++) {
		cb_algo a;
		assert_int_equal(cb_algo_parse(v->name, &a), CB_OK);
		assert_int_equal(a, v->value);
		assert_string_equal(cb_algo_name(a), v->name);
	}
	const cb_param *isa = cb_param_find("isa");
	for (const cb_param_value *v = isa->values; v->name; v++) {
		cb_isa a;
		assert_int_equal(cb_isa_parse(v->name, &a), CB_OK);
		assert_string_equal(cb_isa_name(a), v->name);
	}
	const cb_param *interp = cb_param_find("interp");
	for (const cb_param_value *v = interp->values; v->name; v++) {
		cb_interp a;
		assert_int_equal(cb_interp_parse(v->name, &a), CB_OK);
		assert_string_equal(cb_interp_name(a), v->name);
	}
	const cb_param *comp = cb_param_find("compositing");
	for (const cb_param_value *v = comp->values; v->name; v++) {
		cb_compositing a;
		assert_int_equal(cb_compositing_parse(v->name, &a), CB_OK);
		assert_string_equal(cb_compositing_name(a), v->name);
	}
	cb_algo a;
	assert_int_equal(cb_algo_parse("fast", &a), CB_E_INVALID);
	assert_int_equal(cb_algo_parse(NULL, &a), CB_E_INVALID);
	assert_string_equal(cb_algo_name((cb_algo)9), "?");
	assert_string_equal(cb_isa_name((cb_isa)-1), "?");
}

/* ---- the canonical form ---------------------------------------------- */

static void test_canonical_roundtrip(void **state)
{
	(void)state;
	static char a[8192], b[8192];
	cb_render_params p, q;
	cb_tf tf, tf2;
	/* the defaults, then every row at another value, then all of them
	 * at once */
	cb_render_params_default(&p);
	canon(&p, a, sizeof a);
	parse_back(a, &q, &tf2);
	assert_true(same_params(&p, &q));
	cb_render_params all;
	cb_render_params_default(&all);
	cb_tf all_tf;
	for (int i = 0; i < cb_param_count(); i++) {
		const cb_param *row = cb_param_at(i);
		char v[64];
		other_value(row, v, sizeof v);
		cb_error err;
		assert_int_equal(set1(&p, &tf, row->name, v, &err), CB_OK);
		canon(&p, a, sizeof a);
		parse_back(a, &q, &tf2);
		if (!same_params(&p, &q))
			fail_msg("%s=%s: '%s' parses back to other params",
				 row->name, v, a);
		canon(&q, b, sizeof b);
		assert_string_equal(a, b);
		if (row->kind != CB_PARAM_PRESET)
			assert_int_equal(cb_render_params_set(
					     &all, &all_tf, row->name, v, &err),
					 CB_OK);
	}
	canon(&all, a, sizeof a);
	parse_back(a, &q, &tf2);
	assert_true(same_params(&all, &q));
	/* a custom TF with awkward numbers */
	cb_render_params_default(&p);
	cb_error err;
	assert_int_equal(
	    cb_render_params_set(&p, &tf, "tf",
				 "0:0,0,0,0;0.1:0.33333333333333,0.1,0.2,"
				 "0.00000000000001;17.25:1,0.5,0.05,0.3;"
				 "254.999999999999:0.7,0.8,0.9,1",
				 &err),
	    CB_OK);
	canon(&p, a, sizeof a);
	parse_back(a, &q, &tf2);
	assert_true(same_params(&p, &q));
	/* -0 is 0 */
	set1(&p, &tf, "az", "-0", &err);
	cb_render_params_default(&q);
	assert_true(same_params(&p, &q));
	/* too small a buffer */
	assert_int_equal(cb_render_params_format(&q, a, 8), -1);
}

/* Changing any one row changes the text, and no two rows' changes give
 * the same text: two different pictures cannot share a tag. */
static void test_canonical_changes(void **state)
{
	(void)state;
	enum { MAXROWS = 64 };
	static char texts[MAXROWS][8192];
	char def[8192];
	cb_render_params p;
	cb_tf tf;
	cb_render_params_default(&p);
	canon(&p, def, sizeof def);
	assert_true(cb_param_count() <= MAXROWS);
	for (int i = 0; i < cb_param_count(); i++) {
		const cb_param *row = cb_param_at(i);
		char v[64];
		other_value(row, v, sizeof v);
		cb_error err;
		assert_int_equal(set1(&p, &tf, row->name, v, &err), CB_OK);
		canon(&p, texts[i], sizeof texts[i]);
		if (strcmp(texts[i], def) == 0)
			fail_msg("%s=%s: the same canonical form as the "
				 "defaults",
				 row->name, v);
		for (int j = 0; j < i; j++)
			if (strcmp(texts[i], texts[j]) == 0)
				fail_msg("%s and %s: the same canonical form",
					 row->name, cb_param_at(j)->name);
		/* every row but the presets (which only set other rows)
		 * has its own pair */
		char pair[64];
		snprintf(pair, sizeof pair, "%s=", row->name);
		if (row->kind != CB_PARAM_PRESET)
			assert_non_null(strstr(def, pair));
	}
	/* spelled differently, the same: an alias, a value alias, 30.0 */
	char a[8192], b[8192];
	cb_error err;
	set1(&p, &tf, "az", "30.0", &err);
	canon(&p, a, sizeof a);
	set1(&p, &tf, "az", "3e1", &err);
	canon(&p, b, sizeof b);
	assert_string_equal(a, b);
	set1(&p, &tf, "skip", "1", &err);
	canon(&p, a, sizeof a);
	set1(&p, &tf, "skip", "on", &err);
	canon(&p, b, sizeof b);
	assert_string_equal(a, b);
	set1(&p, &tf, "size", "320x200", &err);
	canon(&p, a, sizeof a);
	const char *const n2[] = {"w", "h"}, *const v2[] = {"320", "200"};
	cb_render_params_default(&p);
	assert_int_equal(cb_render_params_set_list(&p, &tf, 2, n2, v2, &err),
			 CB_OK);
	canon(&p, b, sizeof b);
	assert_string_equal(a, b);
}

/* ---- presets, aliases, lists ------------------------------------------ */

static void test_presets_and_aliases(void **state)
{
	(void)state;
	cb_render_params p, q;
	cb_tf tf;
	cb_error err;
	/* paper: what the row says it sets, and nothing else */
	cb_render_params_default(&p);
	cb_render_params_paper(&p);
	assert_int_equal(p.compositing, CB_BACK_TO_FRONT);
	assert_true(p.termination == 1.0);
	assert_int_equal(p.cuboid_budget, 0);
	assert_int_equal(p.skip, 0);
	assert_int_equal(p.isa, CB_ISA_SCALAR);
	assert_int_equal(p.camera.width, 512);
	parse_back(cb_param_find("paper")->preset, &q, &tf);
	assert_true(same_params(&p, &q));
	/* first, whatever its position: explicit parameters win */
	const char *const n[] = {"compositing", "paper", "w"};
	const char *const v[] = {"front-to-back", "1", "64"};
	cb_render_params_default(&p);
	assert_int_equal(cb_render_params_set_list(&p, &tf, 3, n, v, &err),
			 CB_OK);
	assert_int_equal(p.compositing, CB_FRONT_TO_BACK);
	assert_int_equal(p.isa, CB_ISA_SCALAR);
	assert_int_equal(p.camera.width, 64);
	/* flag aliases: 1 sets the target, 0 its default */
	set1(&p, &tf, "scalar", "1", &err);
	assert_int_equal(p.isa, CB_ISA_SCALAR);
	set1(&p, &tf, "scalar", "0", &err);
	assert_int_equal(p.isa, CB_ISA_AUTO);
	set1(&p, &tf, "no-skip", "1", &err);
	assert_int_equal(p.skip, 0);
	expect_refused("scalar", "yes");
	expect_refused("scalar", "");
	/* two-row alias, all or nothing */
	assert_int_equal(set1(&p, &tf, "size", "320x200", &err), CB_OK);
	assert_int_equal(p.camera.width, 320);
	assert_int_equal(p.camera.height, 200);
	expect_refused("size", "320");
	expect_refused("size", "320x0");
	expect_refused("size", "0x200");
	expect_refused("size", "x");
	assert_int_equal(set1(&p, &tf, "cuboid-budget", "4096", &err), CB_OK);
	assert_int_equal(p.cuboid_budget, 4096);
	expect_refused("cuboid-budget", "100");
	/* ortho's old spellings */
	assert_int_equal(set1(&p, &tf, "ortho", "true", &err), CB_OK);
	assert_int_equal(p.camera.orthographic, 1);
	assert_int_equal(set1(&p, &tf, "ortho", "false", &err), CB_OK);
	assert_int_equal(p.camera.orthographic, 0);
}

static void expect_list_refused(int n, const char *const *names,
				const char *const *values, const char *needle)
{
	cb_render_params p;
	cb_tf tf;
	cb_error err = {0};
	cb_render_params_default(&p);
	int rc = cb_render_params_set_list(&p, &tf, n, names, values, &err);
	if (rc != CB_E_INVALID || strncmp(err.message, needle, strlen(needle)))
		fail_msg("got %d '%s', want CB_E_INVALID starting '%s'", rc,
			 err.message, needle);
}

static void test_set_list_repeats(void **state)
{
	(void)state;
	const char *const az2[] = {"az", "az"}, *const v2[] = {"1", "2"};
	expect_list_refused(2, az2, v2, "az: given more than once");
	const char *const wsize[] = {"w", "size"}, *const vws[] = {"5", "5x5"};
	expect_list_refused(2, wsize, vws, "size: sets w");
	const char *const isa2[] = {"isa", "scalar"}, *const vis[] = {"avx2",
								      "1"};
	expect_list_refused(2, isa2, vis, "scalar: sets isa");
	const char *const pp[] = {"paper", "paper"}, *const vpp[] = {"1", "1"};
	expect_list_refused(2, pp, vpp, "paper: given more than once");
	const char *const unk[] = {"az", "foo"}, *const vunk[] = {"1", "1"};
	expect_list_refused(2, unk, vunk, "unknown parameter 'foo'");
	const char *const nov[] = {"el"}, *const vnov[] = {NULL};
	expect_list_refused(1, nov, vnov, "el: has no value");
	const char *const badp[] = {"az", "paper"}, *const vbadp[] = {"1",
								      "true"};
	expect_list_refused(2, badp, vbadp, "paper:");
}

static void test_tf_format(void **state)
{
	(void)state;
	char text[8192];
	for (int k = 0; k < cb_tf_preset_count(); k++) {
		cb_tf a, b;
		assert_int_equal(cb_tf_parse(cb_tf_preset_name(k), &a, NULL),
				 CB_OK);
		int n = cb_tf_format(&a, text, sizeof text);
		assert_true(n > 0 && (size_t)n == strlen(text));
		assert_int_equal(cb_tf_parse(text, &b, NULL), CB_OK);
		assert_int_equal(a.count, b.count);
		assert_memory_equal(a.points, b.points,
				    (size_t)a.count * sizeof a.points[0]);
		assert_int_equal(cb_tf_format(&a, text, 4), -1);
	}
	/* the shortest spelling */
	cb_tf t;
	assert_int_equal(cb_tf_parse("0.5:0.1,1,0,0.25", &t, NULL), CB_OK);
	assert_int_equal(cb_tf_format(&t, text, sizeof text), 16);
	assert_string_equal(text, "0.5:0.1,1,0,0.25");
	/* a float no spec can give */
	t.points[0].a = 1e-20f;
	assert_int_equal(cb_tf_format(&t, text, sizeof text), -1);
}

int main(void)
{
	const struct CMUnitTest tests[] = {
	    cmocka_unit_test(test_rows_well_formed),
	    cmocka_unit_test(test_every_old_name_known),
	    cmocka_unit_test(test_defaults),
	    cmocka_unit_test(test_every_row_range),
	    cmocka_unit_test(test_check_agrees),
	    cmocka_unit_test(test_enum_names),
	    cmocka_unit_test(test_canonical_roundtrip),
	    cmocka_unit_test(test_canonical_changes),
	    cmocka_unit_test(test_presets_and_aliases),
	    cmocka_unit_test(test_set_list_repeats),
	    cmocka_unit_test(test_tf_format),
	};
	return cmocka_run_group_tests(tests, NULL, NULL);
}
