/* slab_check.h - what test_load and test_dicom assert of a slab load
 * (slab_check.c, in build/libcuboidtest.a). */
#ifndef CUBOID_TEST_SLAB_CHECK_H
#define CUBOID_TEST_SLAB_CHECK_H

#include "cuboid.h"

/* Slab volume v (a slab load of [lo, hi)) against c, the whole volume
 * cut by cb_volume_keep_slices: the same slices held, dims, window,
 * affine, axes and bytes in every row held, borders included (what
 * names the load in a failure). */
void assert_same_slab(const cb_volume *v, const cb_volume *c, const char *what,
		      int lo, int hi);

#endif
