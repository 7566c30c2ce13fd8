/*
 * slab_check.c - assert_same_slab (slab_check.h).
 */
#include <stdarg.h>
#include <stddef.h>
#include <setjmp.h>
#include <stdint.h>
#include <cmocka.h>

#include "slab_check.h"

#include <string.h>

void assert_same_slab(const cb_volume *v, const cb_volume *c, const char *what,
		      int lo, int hi)
{
	assert_int_equal(v->slab, c->slab);
	assert_int_equal(v->slice_lo, c->slice_lo);
	assert_int_equal(v->slice_hi, c->slice_hi);
	assert_memory_equal(v->dims, c->dims, sizeof v->dims);
	assert_true(v->window_lo == c->window_lo &&
		    v->window_hi == c->window_hi);
	assert_memory_equal(v->affine, c->affine, sizeof v->affine);
	assert_string_equal(v->axes, c->axes);
	const size_t row = (size_t)v->dims[0] + 2;
	for (int z = v->slice_lo; z < v->slice_hi; z++)
		for (int y = -1; y <= v->dims[1]; y++) {
			const uint8_t *a =
			    cb_volume_row((cb_volume *)v, y, z) - 1;
			const uint8_t *b =
			    cb_volume_row((cb_volume *)c, y, z) - 1;
			if (memcmp(a, b, row) != 0) {
				print_error("%s slab %d..%d: row y %d of "
					    "slice %d differs\n",
					    what, lo, hi, y, z);
				fail();
			}
		}
}
