/*
 * fuzz_tf.c - the transfer-function spec parser (cb_tf_parse) and
 * evaluation. The input is the spec. On success the points must be what
 * the spec grammar promises (1..64 points, values strictly increasing in
 * 0..255, colours in 0..1, a terminated name), evaluation must stay in
 * 0..1 for any value (NaN and infinities included) and reproduce every
 * control point exactly; on error the output is untouched and the message
 * starts with "tf:".
 */
#include "fuzz_common.h"

#include <math.h>

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
	char *spec = fz_string(data, size);
	cb_tf tf;
	memset(&tf, 0xa5, sizeof tf);
	cb_tf before = tf;
	cb_error err = {0};
	int rc = cb_tf_parse(spec, &tf, &err);
	if (rc != CB_OK) {
		FZ_CHECK(rc == CB_E_INVALID, "code %d", rc);
		FZ_CHECK(strncmp(err.message, "tf:", 3) == 0, "message '%s'",
			 err.message);
		FZ_CHECK(memcmp(&tf, &before, sizeof tf) == 0,
			 "output changed on error");
		free(spec);
		return 0;
	}
	FZ_CHECK(tf.count >= 1 && tf.count <= CB_TF_MAX_POINTS, "count %d",
		 tf.count);
	FZ_CHECK(memchr(tf.name, '\0', sizeof tf.name) != NULL,
		 "name not terminated");
	for (int i = 0; i < tf.count; i++) {
		const cb_tf_point *p = &tf.points[i];
		FZ_CHECK(p->value >= 0 && p->value <= 255, "point %d value %g",
			 i, (double)p->value);
		FZ_CHECK(i == 0 || p->value > tf.points[i - 1].value,
			 "point %d not increasing", i);
		const float c[4] = {p->r, p->g, p->b, p->a};
		for (int k = 0; k < 4; k++)
			FZ_CHECK(c[k] >= 0 && c[k] <= 1 && !signbit(c[k]),
				 "point %d component %d = %g", i, k,
				 (double)c[k]);
		float rgba[4];
		cb_tf_eval(&tf, p->value, rgba);
		FZ_CHECK(memcmp(rgba, c, sizeof rgba) == 0,
			 "eval at point %d does not give the point", i);
	}
	const float probes[] = {NAN,	 -INFINITY, INFINITY, -1.0f,
				0.0f,	 0.5f,	    17.25f,   127.5f,
				254.99f, 255.0f,    256.0f,   1e30f};
	for (size_t i = 0; i < sizeof probes / sizeof probes[0]; i++) {
		float rgba[4];
		cb_tf_eval(&tf, probes[i], rgba);
		for (int k = 0; k < 4; k++)
			FZ_CHECK(rgba[k] >= 0 && rgba[k] <= 1,
				 "eval(%g)[%d] = %g", (double)probes[i], k,
				 (double)rgba[k]);
	}
	/* Parsing is deterministic. */
	cb_tf again;
	FZ_CHECK(cb_tf_parse(spec, &again, NULL) == CB_OK &&
		     again.count == tf.count &&
		     memcmp(again.points, tf.points,
			    sizeof tf.points[0] * (size_t)tf.count) == 0,
		 "second parse differs");
	free(spec);
	return 0;
}
