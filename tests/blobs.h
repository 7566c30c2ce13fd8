/* blobs.h - the test volume of tests/test_render.c and tests/test_slab.c
 * (blobs.c, in build/libcuboidtest.a). */
#ifndef CUBOID_TEST_BLOBS_H
#define CUBOID_TEST_BLOBS_H

#include "cuboid.h"

/* A finished nx x ny x nz volume (spacing NULL: 1, 1, 1) with structure
 * at several scales and transparent regions: blobs, a shell and
 * deterministic noise from seed (xorshift). NULL on failure. */
cb_volume *test_blobs_volume(int nx, int ny, int nz, const double *spacing,
			     unsigned seed);

#endif
