/* test_tf.c - transfer function presets, spec parsing, evaluation. */
#include <stdarg.h>
#include <stddef.h>
#include <setjmp.h>
#include <stdint.h>
#include <cmocka.h>

#include "cuboid.h"
#include "reference.h"

#include <math.h>
#include <stdio.h>
#include <string.h>

static void test_presets_parse(void **state)
{
	(void)state;
	int n = cb_tf_preset_count();
	assert_true(n >= 4);
	const char *want[] = {"grey", "ct-bone", "ct-soft", "mri"};
	for (size_t w = 0; w < sizeof want / sizeof want[0]; w++) {
		int found = 0;
		for (int i = 0; i < n; i++)
			found += strcmp(cb_tf_preset_name(i), want[w]) == 0;
		assert_int_equal(found, 1);
	}
	assert_null(cb_tf_preset_name(-1));
	assert_null(cb_tf_preset_name(n));

	for (int i = 0; i < n; i++) {
		cb_tf tf;
		cb_error err = {0};
		const char *name = cb_tf_preset_name(i);
		assert_non_null(name);
		assert_int_equal(cb_tf_parse(name, &tf, &err), 0);
		assert_string_equal(tf.name, name);
		assert_true(tf.count >= 2 && tf.count <= CB_TF_MAX_POINTS);
		/* Empty space stays empty: transparent at 0. */
		float rgba[4];
		cb_tf_eval(&tf, 0, rgba);
		assert_true(rgba[3] == 0.0f);
		for (int k = 1; k < tf.count; k++)
			assert_true(tf.points[k].value >
				    tf.points[k - 1].value);
		/* Presets differ from each other. */
		for (int j = 0; j < i; j++) {
			cb_tf other;
			assert_int_equal(
			    cb_tf_parse(cb_tf_preset_name(j), &other, NULL), 0);
			assert_false(other.count == tf.count &&
				     memcmp(other.points, tf.points,
					    sizeof(cb_tf_point) * tf.count) ==
					 0);
		}
	}
}

static void test_grey_exact(void **state)
{
	(void)state;
	cb_tf tf;
	assert_int_equal(cb_tf_parse("grey", &tf, NULL), 0);
	float rgba[4];
	/* Opacity 0 up to 40. */
	for (int v = 0; v <= 40; v++) {
		cb_tf_eval(&tf, (float)v, rgba);
		assert_true(rgba[3] == 0.0f);
	}
	cb_tf_eval(&tf, 255, rgba);
	assert_true(rgba[3] == 0.3f);
	assert_true(rgba[0] == 1.0f && rgba[1] == 1.0f && rgba[2] == 1.0f);
	/* Linear in between: half way from 40 to 255. */
	cb_tf_eval(&tf, 147.5f, rgba);
	assert_float_equal(rgba[3], 0.15f, 1e-6);
	/* Above 40 it is opaque at all. */
	cb_tf_eval(&tf, 41, rgba);
	assert_true(rgba[3] > 0.0f);
	/* Grey: r == g == b everywhere. */
	for (int v = 0; v <= 255; v++) {
		cb_tf_eval(&tf, (float)v, rgba);
		assert_true(rgba[0] == rgba[1] && rgba[1] == rgba[2]);
	}

	/* The documented spec gives the same points, bit for bit. */
	cb_tf spec;
	assert_int_equal(
	    cb_tf_parse("0:0,0,0,0;40:0.157,0.157,0.157,0;255:1,1,1,0.3", &spec,
			NULL),
	    0);
	assert_int_equal(spec.count, tf.count);
	assert_memory_equal(spec.points, tf.points,
			    sizeof(cb_tf_point) * tf.count);
	assert_string_equal(spec.name, "custom");
}

/* cb_tf_eval(v) against ref_tf_eval, which shares no code with it: float
 * interpolation differs from double by a few units in the last place of
 * values in 0..1. */
static void expect_like_reference(const cb_tf *tf, float v)
{
	float got[4];
	double want[4];
	cb_tf_eval(tf, v, got);
	ref_tf_eval(tf, v, want);
	for (int k = 0; k < 4; k++)
		if (fabs(got[k] - want[k]) > 1e-6)
			fail_msg("%s at %.9g: component %d is %.9g, the "
				 "reference %.9g",
				 tf->name, (double)v, k, (double)got[k],
				 want[k]);
}

static void test_eval(void **state)
{
	(void)state;
	cb_tf tf;
	cb_error err = {0};
	assert_int_equal(
	    cb_tf_parse("10:0,0.5,1,0; 20:1,0.5,0,1 ;30.5:0.25,0.25,0.25,0.5",
			&tf, &err),
	    0);
	assert_int_equal(tf.count, 3);
	assert_true(tf.points[2].value == 30.5f);
	float rgba[4];

	/* At the points: exactly their colours. */
	cb_tf_eval(&tf, 10, rgba);
	assert_true(rgba[0] == 0 && rgba[1] == 0.5f && rgba[2] == 1 &&
		    rgba[3] == 0);
	cb_tf_eval(&tf, 20, rgba);
	assert_true(rgba[0] == 1 && rgba[1] == 0.5f && rgba[2] == 0 &&
		    rgba[3] == 1);
	cb_tf_eval(&tf, 30.5f, rgba);
	assert_true(rgba[0] == 0.25f && rgba[3] == 0.5f);

	/* Between: linear. */
	cb_tf_eval(&tf, 15, rgba);
	assert_float_equal(rgba[0], 0.5, 1e-6);
	assert_float_equal(rgba[1], 0.5, 1e-6);
	assert_float_equal(rgba[2], 0.5, 1e-6);
	assert_float_equal(rgba[3], 0.5, 1e-6);
	cb_tf_eval(&tf, 12.5f, rgba);
	assert_float_equal(rgba[0], 0.25, 1e-6);
	assert_float_equal(rgba[2], 0.75, 1e-6);
	cb_tf_eval(&tf, 25.25f, rgba);
	assert_float_equal(rgba[0], 0.625, 1e-6);
	assert_float_equal(rgba[3], 0.75, 1e-6);

	/* Clamped to the end points. */
	const float below[] = {9.99f, 0, -5, -INFINITY, NAN};
	for (size_t i = 0; i < sizeof below / sizeof below[0]; i++) {
		cb_tf_eval(&tf, below[i], rgba);
		assert_true(rgba[0] == 0 && rgba[1] == 0.5f && rgba[2] == 1 &&
			    rgba[3] == 0);
	}
	const float above[] = {30.51f, 255, 1e9f, INFINITY};
	for (size_t i = 0; i < sizeof above / sizeof above[0]; i++) {
		cb_tf_eval(&tf, above[i], rgba);
		assert_true(rgba[0] == 0.25f && rgba[1] == 0.25f &&
			    rgba[2] == 0.25f && rgba[3] == 0.5f);
	}

	/* Everywhere else: the reference's evaluation in double from the
	 * points (tests/reference.c), to float rounding. */
	for (float v = 0; v < 40; v += 0.37f)
		expect_like_reference(&tf, v);

	/* One point: constant everywhere. */
	assert_int_equal(cb_tf_parse("100:0.1,0.2,0.3,0.4", &tf, &err), 0);
	assert_int_equal(tf.count, 1);
	for (float v = -10; v < 300; v += 50) {
		cb_tf_eval(&tf, v, rgba);
		assert_true(rgba[0] == 0.1f && rgba[3] == 0.4f);
	}
}

/* Every preset at every quarter value (the trilinear table's entries)
 * and at values between them, against the reference. */
static void test_eval_presets_like_reference(void **state)
{
	(void)state;
	for (int i = 0; i < cb_tf_preset_count(); i++) {
		cb_tf tf;
		cb_error err = {0};
		assert_int_equal(cb_tf_parse(cb_tf_preset_name(i), &tf, &err),
				 0);
		for (int q = -8; q <= 255 * 4 + 8; q++) {
			expect_like_reference(&tf, (float)q / 4.0f);
			expect_like_reference(&tf, (float)q / 4.0f + 0.1f);
		}
	}
}

static void test_eval_many_points(void **state)
{
	(void)state;
	/* CB_TF_MAX_POINTS points: the binary search finds every segment. */
	char spec[4096];
	size_t len = 0;
	for (int i = 0; i < CB_TF_MAX_POINTS; i++)
		len += (size_t)snprintf(spec + len, sizeof spec - len,
					"%s%d:%g,0,0,%g", i ? ";" : "", i * 4,
					(i % 2) ? 1.0 : 0.0, i / 100.0);
	cb_tf tf;
	cb_error err = {0};
	assert_int_equal(cb_tf_parse(spec, &tf, &err), 0);
	assert_int_equal(tf.count, CB_TF_MAX_POINTS);
	for (int i = 0; i + 1 < CB_TF_MAX_POINTS; i++) {
		float rgba[4];
		cb_tf_eval(&tf, (float)(i * 4 + 1), rgba);
		float want = (i % 2) ? 0.75f : 0.25f;
		assert_float_equal(rgba[0], want, 1e-6);
		cb_tf_eval(&tf, (float)(i * 4), rgba);
		assert_true(rgba[0] == ((i % 2) ? 1.0f : 0.0f));
	}

	/* One more point is too many. */
	snprintf(spec + len, sizeof spec - len, ";255:0,0,0,0");
	assert_int_equal(cb_tf_parse(spec, &tf, &err), CB_E_INVALID);
	assert_non_null(strstr(err.message, "more than"));
}

static void test_malformed(void **state)
{
	(void)state;
	/* spec, and a fragment the message must contain. */
	static const struct {
		const char *spec, *msg;
	} bad[] = {
	    {"", "empty"},
	    {"   ", "empty"},
	    {"nosuch", "unknown preset"},
	    {"Grey", "unknown preset"},
	    {"grey ", "unknown preset"},
	    {"0:0,0,0,0;30:0,0,0,0;20:1,1,1,1",
	     "point 3: value 20 not greater than previous 30"},
	    {"0:0,0,0,0;40:0,0,0,0;30:1,1,1,1",
	     "point 3: value 30 not greater than previous 40"},
	    {"40:0,0,0,0;40:1,1,1,1", "point 2: value 40 not greater"},
	    {"256:0,0,0,0", "value 256 not in 0..255"},
	    {"-1:0,0,0,0", "value -1 not in 0..255"},
	    {"0:1.5,0,0,0", "red 1.5 not in 0..1"},
	    {"0:0,-0.1,0,0", "green -0.1 not in 0..1"},
	    {"0:0,0,2,0", "blue 2 not in 0..1"},
	    {"0:0,0,0,1.0001", "alpha 1.0001 not in 0..1"},
	    {"0:0,0,0", "only 3 of 4"},
	    {"0:0,0,0;255:1,1,1,1", "point 1: only 3 of 4"},
	    {"0:0,0,0,0,0", "more than 4"},
	    {"0:0,0,0,0;", "trailing ';'"},
	    {"0:0,0,0,0;;255:1,1,1,1", "point 2: empty"},
	    {";0:0,0,0,0", "point 1: empty"},
	    {"0:0,0,0,0x", "expected ';' or end"},
	    {"0:0,0,0,0 junk", "expected ';' or end"},
	    {"0:0,0,0,0;255:1,1,1,1 ", NULL}, /* trailing blank: ok */
	    {"0", "expected ':'"},
	    {"0:", "expected a number for red"},
	    {"0;0,0,0,0", "expected ':'"},
	    {"0:0;0,0,0", "only 1 of 4"},
	    {"0:0,,0,0", "expected a number for green"},
	    {"0:nan,0,0,0", "expected a number for red"},
	    {"0:inf,0,0,0", "expected a number for red"},
	    {"0:0x1,0,0,0", "expected ','"},
	    {"0:1e-1,0,0,0", "expected ','"},
	    {"0:.,0,0,0", "expected a number for red"},
	    {"0:0..5,0,0,0", "expected ','"},
	    {"0:--1,0,0,0", "expected a number for red"},
	    {"0:0.0000000000000001,0,0,0", "more than 15 digits"},
	    {"0:0,0,0,0;255:1,1,1,1\x01", "byte 0x01"},
	    {":0,0,0,0", "expected a number for value"},
	    {"0:0,0,0,0:1", "expected ';' or end"},
	    {"1 2:0,0,0,0", "expected ':'"},
	};
	for (size_t i = 0; i < sizeof bad / sizeof bad[0]; i++) {
		cb_tf tf;
		memset(&tf, 0x5a, sizeof tf);
		cb_tf before = tf;
		cb_error err = {0};
		int rc = cb_tf_parse(bad[i].spec, &tf, &err);
		if (!bad[i].msg) {
			assert_int_equal(rc, 0);
			continue;
		}
		if (rc != CB_E_INVALID || !strstr(err.message, bad[i].msg) ||
		    strncmp(err.message, "tf: ", 4) != 0)
			fail_msg("spec '%s': rc %d, message '%s', want '%s'",
				 bad[i].spec, rc, err.message, bad[i].msg);
		assert_int_equal(err.code, CB_E_INVALID);
		/* A failed parse leaves the output alone. */
		assert_memory_equal(&tf, &before, sizeof tf);
	}

	/* NULL arguments; a NULL err is allowed. */
	cb_tf tf;
	assert_int_equal(cb_tf_parse(NULL, &tf, NULL), CB_E_INVALID);
	assert_int_equal(cb_tf_parse("grey", NULL, NULL), CB_E_INVALID);
	assert_int_equal(cb_tf_parse("0:2,0,0,0", &tf, NULL), CB_E_INVALID);
}

static void test_numbers(void **state)
{
	(void)state;
	cb_tf tf;
	cb_error err = {0};
	/* Accepted number forms, and where they land. */
	assert_int_equal(
	    cb_tf_parse("0:.5,1.,+0.25,-0;255.0:1,0001,0.99999999999999,1", &tf,
			&err),
	    0);
	assert_true(tf.points[0].r == 0.5f);
	assert_true(tf.points[0].g == 1.0f);
	assert_true(tf.points[0].b == 0.25f);
	assert_true(tf.points[0].a == 0.0f && !signbit(tf.points[0].a));
	assert_true(tf.points[1].value == 255.0f);
	assert_true(tf.points[1].g == 1.0f);
	assert_true(tf.points[1].b == 1.0f); /* rounds to the float 1 */
	/* Decimal conversion is correctly rounded: 0.1 is the float 0.1. */
	assert_int_equal(cb_tf_parse("0.1:0.1,0.2,0.3,0.7", &tf, &err), 0);
	assert_true(tf.points[0].value == 0.1f);
	assert_true(tf.points[0].r == 0.1f && tf.points[0].g == 0.2f &&
		    tf.points[0].b == 0.3f && tf.points[0].a == 0.7f);
	/* Values that differ in text but not as floats are not increasing. */
	assert_int_equal(cb_tf_parse("1:0,0,0,0;1.00000001:0,0,0,0", &tf, &err),
			 CB_E_INVALID);
	assert_non_null(strstr(err.message, "not greater"));
}

/* Window/level: the windowed TF at lo + v * width / 255 is the TF at v
 * (for every preset, v across 0..255), its end colours hold beyond the
 * window, and a window too narrow to keep two points apart merges them
 * (the later wins), so the values stay strictly increasing. */
static void test_window(void **state)
{
	(void)state;
	static const double wl[][2] = {{100, 51}, {127.5, 255}, {0, 400}};
	for (int i = 0; i < cb_tf_preset_count(); i++) {
		cb_tf tf, w;
		assert_int_equal(cb_tf_parse(cb_tf_preset_name(i), &tf, NULL),
				 CB_OK);
		for (int k = 0; k < 3; k++) {
			const double level = wl[k][0], width = wl[k][1];
			cb_tf_window(&tf, level, width, &w);
			assert_int_equal(w.count, tf.count);
			const double lo = level - width / 2;
			for (int v = 0; v <= 255; v++) {
				float a[4], b[4];
				cb_tf_eval(&tf, (float)v, a);
				cb_tf_eval(&w, (float)(lo + v * width / 255),
					   b);
				for (int c = 0; c < 4; c++)
					assert_true(fabsf(a[c] - b[c]) < 1e-4f);
			}
			float below[4], above[4], first[4], last[4];
			cb_tf_eval(&tf, 0, first);
			cb_tf_eval(&tf, 255, last);
			cb_tf_eval(&w, (float)(lo - 10), below);
			cb_tf_eval(&w, (float)(lo + width + 10), above);
			assert_memory_equal(below, first, sizeof first);
			assert_memory_equal(above, last, sizeof last);
		}
	}
	/* 0, 0.0001 and 255 in a window of 1: the first two land on one
	 * float; the later stays */
	cb_tf tf, w;
	assert_int_equal(
	    cb_tf_parse("0:1,0,0,0;0.0001:0,1,0,0.5;255:0,0,1,1", &tf, NULL),
	    CB_OK);
	cb_tf_window(&tf, 200, 1, &w);
	assert_int_equal(w.count, 2);
	assert_true(w.points[0].g == 1 && w.points[1].b == 1);
	assert_true(w.points[0].value < w.points[1].value);
}

int main(void)
{
	const struct CMUnitTest tests[] = {
	    cmocka_unit_test(test_presets_parse),
	    cmocka_unit_test(test_grey_exact),
	    cmocka_unit_test(test_eval),
	    cmocka_unit_test(test_eval_presets_like_reference),
	    cmocka_unit_test(test_eval_many_points),
	    cmocka_unit_test(test_malformed),
	    cmocka_unit_test(test_numbers),
	    cmocka_unit_test(test_window),
	};
	return cmocka_run_group_tests(tests, NULL, NULL);
}
