/*
 * test_params.c - the render parameter table (src/params.c) and what is
 * made from it: every row parses its default and its range ends and
 * refuses one past each end, garbage and unknown values with a message
 * naming it; the check agrees with the parser; the canonical form
 * round-trips and changes with every row; presets and aliases; then the
 * outside: cuboid-render's and cuboid-bench's --help and what they accept,
 * a real cuboidd's GET /params and /render, and the docs, all against the
 * same table walk.
 *
 * The binaries are $BUILD/..., else next to this test's directory (as
 * tests/test_server.c finds cuboidd).
 */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <cmocka.h>

#include "cuboid.h"
#include "server/query.h"

#include <cjson/cJSON.h>

#include <arpa/inet.h>
#include <fcntl.h>
#include <libgen.h>
#include <limits.h>
#include <math.h>
#include <netinet/in.h>
#include <poll.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/prctl.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/time.h>
#include <sys/wait.h>
#include <time.h>
#include <unistd.h>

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
	case CB_PARAM_BOX:
		snprintf(buf, len, "1,2,3,4,5,6");
		return;
	case CB_PARAM_PLANES:
		snprintf(buf, len, "1,0,0,-3.5");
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
		char v[128]; /* room for a list or box value and one more */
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
		case CB_PARAM_BOX: {
			expect_ok(row->name, "off");
			char ends[80] = "", over[80] = "", flat[80] = "",
			     few[80] = "";
			for (int a = 0; a < row->count; a++) {
				const char *c = a ? "," : "";
				/* 0,max pairs; one past max; lo == hi */
				snprintf(ends + strlen(ends), 16, "%s%d", c,
					 a % 2 ? (int)row->max : 0);
				snprintf(over + strlen(over), 16, "%s%d", c,
					 a == 1 ? (int)row->max + 1
						: (a % 2 ? 9 : 0));
				snprintf(flat + strlen(flat), 16, "%s%d", c,
					 a == 3 ? 2 : (a % 2 ? 9 : 2));
				if (a + 1 < row->count)
					snprintf(few + strlen(few), 16, "%s%d",
						 c, a % 2 ? 9 : 0);
			}
			expect_ok(row->name, ends);
			expect_refused(row->name, over);
			expect_refused(row->name, flat);
			expect_refused(row->name, few);
			snprintf(v, sizeof v, "%s,1", ends);
			expect_refused(row->name, v);
			expect_refused(row->name, "-1,2,0,1,0,1");
			expect_refused(row->name, "OFF");
			/* the field holds the numbers in order */
			cb_render_params p;
			cb_tf tf;
			cb_error err;
			assert_int_equal(
			    set1(&p, &tf, row->name, "1,2,30,40,500,600", &err),
			    CB_OK);
			const int *x = (const int *)(const void *)((char *)&p +
								   row->offset);
			assert_true(x[0] == 1 && x[1] == 2 && x[2] == 30 &&
				    x[3] == 40 && x[4] == 500 && x[5] == 600);
			break;
		}
		case CB_PARAM_PLANES: {
			expect_ok(row->name, "off");
			expect_ok(row->name, "1,0,0,-3.5");
			expect_ok(row->name, "0,0,-1,1e6;0.5,0.5,0,-2");
			/* as many planes as the row takes, and one more */
			char many[400] = "";
			for (int k = 0; k <= row->count; k++) {
				if (k == row->count)
					expect_ok(row->name, many);
				snprintf(many + strlen(many), 40, "%s1,%d,0,-1",
					 k ? ";" : "", k);
			}
			expect_refused(row->name, many);
			expect_refused(row->name, "0,0,0,1"); /* no normal */
			expect_refused(row->name, "1,0,0");
			expect_refused(row->name, "1,0,0,1,2");
			expect_refused(row->name, "1,0,0,1;");
			expect_refused(row->name, "1,0,0,1e7"); /* past max */
			expect_refused(row->name, "1,0,0,0x10");
			expect_refused(row->name, "1,0,0,nan");
			expect_refused(row->name, "1,,0,1");
			cb_render_params p;
			cb_tf tf;
			cb_error err;
			assert_int_equal(set1(&p, &tf, row->name,
					      "1,0,-0,-3.5;0,2,0,1", &err),
					 CB_OK);
			const cb_clip *c =
			    (const cb_clip *)(const void *)((char *)&p +
							    row->offset);
			assert_int_equal(c->count, 2);
			assert_true(c->plane[0][0] == 1 &&
				    c->plane[0][3] == -3.5 &&
				    c->plane[1][1] == 2 && c->plane[1][3] == 1);
			/* -0 is 0: one frame, one tag */
			assert_false(signbit(c->plane[0][2]));
			break;
		}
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
		case CB_PARAM_BOX:
			((int *)(void *)field)[0] = 5; /* lo > hi */
			((int *)(void *)field)[1] = 4;
			break;
		case CB_PARAM_PLANES:
			((cb_clip *)(void *)field)->count = 1; /* no normal */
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
	/* gradient opacity's ramp must rise; hi 0 turns it off */
	p = d;
	p.grad_opacity_lo = 20;
	p.grad_opacity_hi = 20;
	assert_int_equal(cb_render_params_check(vol, &p, &err), CB_E_INVALID);
	assert_non_null(strstr(err.message, "grad_opacity_hi: 20 must exceed"));
	p.grad_opacity_hi = 20.5;
	assert_int_equal(cb_render_params_check(vol, &p, &err), CB_OK);
	p.grad_opacity_hi = 0;
	assert_int_equal(cb_render_params_check(vol, &p, &err), CB_OK);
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
	const cb_param *blend = cb_param_find("blend");
	for (const cb_param_value *v = blend->values; v->name; v++)
		assert_string_equal(cb_blend_name((cb_blend)v->value), v->name);
	assert_string_equal(cb_blend_name((cb_blend)7), "?");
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

/* ---- the outside: tools, server, docs -------------------------------- */

static char g_build[900];

static void find_build(void)
{
	const char *env = getenv("BUILD");
	if (env) {
		snprintf(g_build, sizeof g_build, "%s", env);
		return;
	}
	char self[800];
	ssize_t n = readlink("/proc/self/exe", self, sizeof self - 1);
	assert_true(n > 0);
	self[n] = '\0';
	snprintf(g_build, sizeof g_build, "%s/..", dirname(self));
}

/* A list of names. */
typedef struct names {
	int n;
	char v[128][32];
} names;

static int has(const names *s, const char *name)
{
	for (int i = 0; i < s->n; i++)
		if (strcmp(s->v[i], name) == 0)
			return 1;
	return 0;
}

static void add(names *s, const char *name)
{
	assert_true(s->n < 128 && strlen(name) < sizeof s->v[0]);
	if (!has(s, name))
		snprintf(s->v[s->n++], sizeof s->v[0], "%s", name);
}

/* a and b hold the same names (what says which: the message). */
static void same_names(const names *a, const names *b, const char *what)
{
	for (int i = 0; i < a->n; i++)
		if (!has(b, a->v[i]))
			fail_msg("%s: %s only on the left", what, a->v[i]);
	for (int i = 0; i < b->n; i++)
		if (!has(a, b->v[i]))
			fail_msg("%s: %s only on the right", what, b->v[i]);
}

/* The options a tool's --help lists: each line "  --name ...". */
static void help_names(const char *tool, names *out)
{
	char cmd[1100];
	snprintf(cmd, sizeof cmd, "'%s/%s' --help", g_build, tool);
	FILE *f = popen(cmd, "r");
	assert_non_null(f);
	char line[512];
	out->n = 0;
	while (fgets(line, sizeof line, f)) {
		if (strncmp(line, "  --", 4) != 0)
			continue;
		char name[32];
		size_t k = 0;
		for (const char *c = line + 4;
		     k + 1 < sizeof name && *c && !strchr(" =[\n", *c); c++)
			name[k++] = *c;
		name[k] = '\0';
		add(out, name);
	}
	assert_int_equal(pclose(f), 0);
}

/* The table's walk: every row, and the aliases when asked. */
static void table_names(names *out, int aliases, const char *const *but)
{
	out->n = 0;
	for (int i = 0; i < cb_param_count(); i++) {
		int skip = 0;
		for (int k = 0; but && but[k]; k++)
			skip |= strcmp(but[k], cb_param_at(i)->name) == 0;
		if (!skip)
			add(out, cb_param_at(i)->name);
	}
	for (int i = 0; aliases && i < cb_param_alias_count(); i++)
		add(out, cb_param_alias_at(i)->name);
}

/* A value each name accepts: a row's default, an alias's from its
 * target's (1 for a flag alias). */
static void accepted_value(const char *name, char *buf, size_t len)
{
	const cb_param *row = cb_param_find(name);
	if (row) {
		snprintf(buf, len, "%s", row->def);
		return;
	}
	const cb_param_alias *a = cb_param_alias_find(name);
	assert_non_null(a);
	if (a->on)
		snprintf(buf, len, "1");
	else if (a->target2)
		snprintf(buf, len, "%sx%s", cb_param_find(a->target)->def,
			 cb_param_find(a->target2)->def);
	else
		snprintf(buf, len, "%s", cb_param_find(a->target)->def);
}

/* Runs argv (argv[0] a path), output discarded; its exit status. */
static int run(const char *const *argv)
{
	pid_t pid = fork();
	assert_true(pid >= 0);
	if (pid == 0) {
		int fd = open("/dev/null", O_WRONLY);
		if (fd >= 0) {
			dup2(fd, STDOUT_FILENO);
			dup2(fd, STDERR_FILENO);
		}
		execv(argv[0], (char *const *)argv);
		_exit(127);
	}
	int st;
	assert_int_equal(waitpid(pid, &st, 0), pid);
	return WIFEXITED(st) ? WEXITSTATUS(st) : 128;
}

static void test_cli_names(void **state)
{
	(void)state;
	find_build();
	names help, want;
	/* cuboid-render: every row and alias, and its own options */
	help_names("cuboid-render", &help);
	table_names(&want, 1, NULL);
	static const char *const render_own[] = {"volume", "threads", "window",
						 "repeat", "mpi"};
	for (size_t i = 0; i < 5; i++)
		add(&want, render_own[i]);
	same_names(&help, &want, "cuboid-render --help vs the table");
	/* cuboid-bench: the rows but those its sweep sets, the aliases,
	 * its own options (--isa among them, as a list) */
	static const char *const swept[] = {"az", "el", "algo", "isa", NULL};
	help_names("cuboid-bench", &help);
	table_names(&want, 1, swept);
	static const char *const bench_own[] = {
	    "volume", "frames", "threads",   "algos",
	    "views",  "isa",	"skip-list", "budget-list"};
	for (size_t i = 0; i < 8; i++)
		add(&want, bench_own[i]);
	same_names(&help, &want, "cuboid-bench --help vs the table");

	/* cuboid-render takes every name, as --name=V and --name V */
	char tool[1000], out[64];
	snprintf(tool, sizeof tool, "%s/cuboid-render", g_build);
	snprintf(out, sizeof out, "/tmp/cuboid-test-params-%d.png",
		 (int)getpid());
	table_names(&want, 1, NULL);
	for (int i = 0; i < want.n; i++) {
		char opt[64], val[64], eq[160];
		accepted_value(want.v[i], val, sizeof val);
		snprintf(opt, sizeof opt, "--%s", want.v[i]);
		snprintf(eq, sizeof eq, "--%s=%s", want.v[i], val);
		const char *a1[] = {
		    tool, "--volume", "phantom:shells:8", eq, "-o", out, NULL};
		if (run(a1) != 0)
			fail_msg("cuboid-render %s: refused", eq);
		const char *a2[] = {tool, "--volume", "phantom:shells:8",
				    opt,  val,	      "-o",
				    out,  NULL};
		if (run(a2) != 0)
			fail_msg("cuboid-render %s %s: refused", opt, val);
		/* one with a bare value also alone, even last */
		const cb_param *row = cb_param_find(want.v[i]);
		const cb_param_alias *al = cb_param_alias_find(want.v[i]);
		if ((row && row->bare) || (al && al->on)) {
			const char *a3[] = {
			    tool, "--volume", "phantom:shells:8", "-o", out,
			    opt,  NULL};
			if (run(a3) != 0)
				fail_msg("cuboid-render %s alone: refused",
					 opt);
		}
	}
	/* and refuses what the table refuses, with status 2 */
	const char *bad1[] = {tool,	    "--volume", "phantom:shells:8",
			      "--nosuch=1", "-o",	out,
			      NULL};
	assert_int_equal(run(bad1), 2);
	const char *bad2[] = {tool,    "--volume", "phantom:shells:8",
			      "--fov", "200",	   "-o",
			      out,     NULL};
	assert_int_equal(run(bad2), 2);
	const char *bad3[] = {tool,  "--volume", "phantom:shells:8",
			      "--w", "64",	 "--size",
			      "8x8", "-o",	 out,
			      NULL};
	assert_int_equal(run(bad3), 2);
	unlink(out);
}

/* ---- a real cuboidd -------------------------------------------------- */

typedef struct srv {
	pid_t pid;
	int port;
} srv;

static char g_tmp[64];

static void srv_start(srv *s)
{
	snprintf(g_tmp, sizeof g_tmp, "/tmp/cuboid-test-params.XXXXXX");
	assert_non_null(mkdtemp(g_tmp));
	/* one small volume: a bright 8^3 cube in a 16^3 box */
	char path[PATH_MAX];
	snprintf(path, sizeof path, "%s/box_16x16x16_uint8.raw", g_tmp);
	FILE *f = fopen(path, "wb");
	assert_non_null(f);
	for (int z = 0; z < 16; z++)
		for (int y = 0; y < 16; y++)
			for (int x = 0; x < 16; x++)
				fputc(x > 3 && x < 12 && y > 3 && y < 12 &&
					      z > 3 && z < 12
					  ? 200
					  : 0,
				      f);
	fclose(f);
	char bin[1000];
	snprintf(bin, sizeof bin, "%s/cuboidd", g_build);
	int out[2];
	assert_int_equal(pipe(out), 0);
	pid_t pid = fork();
	assert_true(pid >= 0);
	if (pid == 0) {
		prctl(PR_SET_PDEATHSIG, SIGKILL);
		dup2(out[1], STDOUT_FILENO);
		int null = open("/dev/null", O_WRONLY);
		if (null >= 0)
			dup2(null, STDERR_FILENO);
		close(out[0]);
		close(out[1]);
		execl(bin, bin, "--port", "0", "--volumes", g_tmp, "--web",
		      "/nonexistent", "--quiet", "--threads", "1",
		      (char *)NULL);
		_exit(127);
	}
	close(out[1]);
	char line[256];
	size_t n = 0;
	struct pollfd pfd = {.fd = out[0], .events = POLLIN};
	while (n < sizeof line - 1 && poll(&pfd, 1, 10000) > 0 &&
	       read(out[0], line + n, 1) == 1 && line[n] != '\n')
		n++;
	line[n] = '\0';
	close(out[0]);
	s->pid = pid;
	const char *colon = strrchr(line, ':');
	s->port = strstr(line, "listening on") && colon ? atoi(colon + 1) : 0;
	if (s->port <= 0) {
		kill(pid, SIGKILL);
		waitpid(pid, NULL, 0);
		fail_msg("cuboidd did not start: '%s'", line);
	}
}

static void srv_stop(srv *s)
{
	kill(s->pid, SIGTERM);
	int st = 0;
	for (int i = 0; i < 1000; i++) {
		if (waitpid(s->pid, &st, WNOHANG) == s->pid)
			break;
		struct timespec ts = {0, 10000000};
		nanosleep(&ts, NULL);
		if (i == 999) {
			kill(s->pid, SIGKILL);
			waitpid(s->pid, &st, 0);
		}
	}
	char cmd[128];
	snprintf(cmd, sizeof cmd, "rm -rf '%s'", g_tmp);
	assert_int_equal(system(cmd), 0);
	assert_true(WIFEXITED(st) && WEXITSTATUS(st) == 0);
}

/* GET target on a new connection (Connection: close); the status, and
 * the body (malloc'd, NUL-terminated) in *body. */
static int get(int port, const char *target, char **body)
{
	int fd = socket(AF_INET, SOCK_STREAM, 0);
	assert_true(fd >= 0);
	struct timeval tv = {30, 0};
	setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof tv);
	struct sockaddr_in a = {.sin_family = AF_INET,
				.sin_port = htons((uint16_t)port)};
	inet_pton(AF_INET, "127.0.0.1", &a.sin_addr);
	assert_int_equal(connect(fd, (struct sockaddr *)&a, sizeof a), 0);
	char req[2048];
	int n = snprintf(req, sizeof req,
			 "GET %s HTTP/1.1\r\nHost: 127.0.0.1\r\nConnection: "
			 "close\r\n\r\n",
			 target);
	assert_true(n > 0 && (size_t)n < sizeof req);
	assert_int_equal(send(fd, req, (size_t)n, MSG_NOSIGNAL), n);
	size_t cap = 1 << 16, len = 0;
	char *buf = malloc(cap);
	assert_non_null(buf);
	for (;;) {
		if (len + 1 == cap) {
			char *nb = realloc(buf, cap *= 2);
			assert_non_null(nb);
			buf = nb;
		}
		ssize_t got = recv(fd, buf + len, cap - len - 1, 0);
		if (got <= 0)
			break;
		len += (size_t)got;
	}
	close(fd);
	buf[len] = '\0';
	int status = len > 12 ? atoi(buf + 9) : 0;
	char *sep = strstr(buf, "\r\n\r\n");
	*body = strdup(sep ? sep + 4 : "");
	assert_non_null(*body);
	free(buf);
	return status;
}

static void test_http_params(void **state)
{
	(void)state;
	find_build();
	srv s;
	srv_start(&s);
	char *body;
	assert_int_equal(get(s.port, "/params", &body), 200);
	cJSON *j = cJSON_Parse(body);
	free(body);
	assert_non_null(j);
	/* GET /params is the table: every row with its kind, default,
	 * range and help, then the request's own rows, then the aliases */
	names got, want;
	got.n = 0;
	cJSON *params = cJSON_GetObjectItem(j, "params"), *o;
	assert_true(cJSON_IsArray(params));
	int request_rows = 0;
	for (o = params->child; o; o = o->next) {
		const char *name =
		    cJSON_GetStringValue(cJSON_GetObjectItem(o, "name"));
		const char *scope =
		    cJSON_GetStringValue(cJSON_GetObjectItem(o, "scope"));
		assert_non_null(name);
		assert_non_null(scope);
		assert_non_null(
		    cJSON_GetStringValue(cJSON_GetObjectItem(o, "help")));
		const char *def =
		    cJSON_GetStringValue(cJSON_GetObjectItem(o, "default"));
		const char *kind =
		    cJSON_GetStringValue(cJSON_GetObjectItem(o, "kind"));
		assert_non_null(def);
		assert_non_null(kind);
		if (strcmp(scope, "request") == 0) {
			request_rows++;
			continue;
		}
		assert_string_equal(scope, "render");
		add(&got, name);
		const cb_param *row = cb_param_find(name);
		assert_non_null(row);
		assert_string_equal(def, row->def);
		assert_string_equal(kind, cb_param_kind_name(row->kind));
		if (row->kind == CB_PARAM_NUMBER ||
		    row->kind == CB_PARAM_INTEGER) {
			assert_true(cJSON_GetNumberValue(cJSON_GetObjectItem(
					o, "min")) == row->min);
			assert_true(cJSON_GetNumberValue(cJSON_GetObjectItem(
					o, "max")) == row->max);
		}
		if (row->kind == CB_PARAM_ENUM) {
			cJSON *vals = cJSON_GetObjectItem(o, "values"), *v;
			int k = 0;
			for (v = vals ? vals->child : NULL; v; v = v->next) {
				while (row->values[k].alias)
					k++;
				assert_string_equal(cJSON_GetStringValue(v),
						    row->values[k++].name);
			}
		}
	}
	assert_int_equal(request_rows, render_query_param_count());
	table_names(&want, 0, NULL);
	same_names(&got, &want, "GET /params vs the table");
	got.n = 0;
	/* (plain loops: cppcheck cannot see cJSON_ArrayForEach) */
	cJSON *aliases = cJSON_GetObjectItem(j, "aliases");
	assert_true(cJSON_IsArray(aliases));
	for (o = aliases->child; o; o = o->next)
		add(&got, cJSON_GetStringValue(cJSON_GetObjectItem(o, "name")));
	want.n = 0;
	for (int i = 0; i < cb_param_alias_count(); i++)
		add(&want, cb_param_alias_at(i)->name);
	same_names(&got, &want, "GET /params aliases vs the table");
	cJSON_Delete(j);

	/* /render takes every name the CLI takes (the same walk) */
	table_names(&want, 1, NULL);
	for (int i = 0; i < want.n; i++) {
		char val[64], target[256];
		accepted_value(want.v[i], val, sizeof val);
		snprintf(target, sizeof target, "/render?%s=%s", want.v[i],
			 val);
		int st = get(s.port, target, &body);
		if (st != 200)
			fail_msg("%s: %d %s", target, st, body);
		free(body);
	}
	/* and refuses the same way, naming the parameter */
	assert_int_equal(get(s.port, "/render?nosuch=1", &body), 400);
	assert_non_null(strstr(body, "nosuch"));
	free(body);
	assert_int_equal(get(s.port, "/render?fov=200", &body), 400);
	assert_non_null(strstr(body, "fov:"));
	assert_non_null(strstr(body, "1..160"));
	free(body);
	assert_int_equal(get(s.port, "/params?x=1", &body), 400);
	free(body);
	srv_stop(&s);
}

/* The docs list every parameter: README.md each row as --name, and
 * docs/SERVER.md each row, alias and request parameter in its /render
 * table ("| `name` |"). */
static void test_docs(void **state)
{
	(void)state;
	find_build();
	const char *docs[] = {"README.md", "docs/SERVER.md"};
	for (int d = 0; d < 2; d++) {
		char path[1100];
		snprintf(path, sizeof path, "%s/../%s", g_build, docs[d]);
		FILE *f = fopen(path, "r");
		if (!f) {
			print_message("[  SKIPPED ] %s not found\n", path);
			continue;
		}
		static char text[1 << 18];
		size_t n = fread(text, 1, sizeof text - 1, f);
		text[n] = '\0';
		fclose(f);
		names all;
		table_names(&all, 1, NULL);
		for (int i = 0; d == 1 && i < render_query_param_count(); i++)
			add(&all, render_query_param_at(i)->name);
		for (int i = 0; i < all.n; i++) {
			char want[64];
			if (d == 0)
				snprintf(want, sizeof want, "`--%s", all.v[i]);
			else
				snprintf(want, sizeof want, "| `%s` |",
					 all.v[i]);
			if (!strstr(text, want))
				fail_msg("%s does not list %s", docs[d], want);
		}
	}
}

int main(void)
{
	/* a server or tool that dies must not kill the test with SIGPIPE */
	signal(SIGPIPE, SIG_IGN);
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
	    cmocka_unit_test(test_cli_names),
	    cmocka_unit_test(test_http_params),
	    cmocka_unit_test(test_docs),
	};
	return cmocka_run_group_tests(tests, NULL, NULL);
}
