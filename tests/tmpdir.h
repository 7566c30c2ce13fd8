/* tmpdir.h - a fresh temporary directory per test group (tmpdir.c, in
 * build/libcuboidtest.a): the files a test writes, removed after. */
#ifndef CUBOID_TEST_TMPDIR_H
#define CUBOID_TEST_TMPDIR_H

#include <stddef.h>

/* Makes $TMPDIR (or /tmp)/cuboid-test-TAG-XXXXXX into buf; 0 or -1. */
int test_tmpdir_make(char *buf, size_t size, const char *tag);

/* Removes dir and everything under it; 0 or -1. */
int test_tmpdir_remove(const char *dir);

#endif
