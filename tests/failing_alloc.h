/*
 * failing_alloc.h - a test allocator that fails on purpose: allocation
 * number fail_at (0-based) and every later one fail while fail_at >= 0,
 * and it counts every allocation and every one not yet freed.
 *
 * A test tool, so not part of libcuboid or include/cuboid.h: the library
 * only knows cb_allocator. Header-only (static inline), so the cmocka
 * tests and the fuzz targets (one translation unit each, built by
 * mk/check.mk without the test objects) all get it by including this.
 * Not thread-safe: count and live are plain longs.
 */
#ifndef CUBOID_TESTS_FAILING_ALLOC_H
#define CUBOID_TESTS_FAILING_ALLOC_H

#include "cuboid.h"

#include <stdlib.h>

typedef struct failing_allocator {
	cb_allocator base; /* pass &f.base */
	long count;	   /* allocations attempted so far */
	long fail_at;	   /* -1: never fail */
	long live;	   /* allocations not yet freed */
} failing_allocator;

/* cb_allocator.alloc: fails from allocation fail_at on, else aligned
 * memory from the system, as cb_alloc(NULL, ...) gives (posix_memalign,
 * alignment at least that of a pointer, size 0 as 1). */
static inline void *failing_allocator_alloc(void *ctx, size_t size,
					    size_t align)
{
	failing_allocator *f = ctx;
	long n = f->count++;
	if (f->fail_at >= 0 && n >= f->fail_at)
		return NULL;
	void *p = NULL;
	if (align < sizeof(void *))
		align = sizeof(void *);
	if (posix_memalign(&p, align, size ? size : 1) != 0)
		return NULL;
	f->live++;
	return p;
}

/* cb_allocator.free: ptr is not NULL (cb_free filters that out). */
static inline void failing_allocator_free(void *ctx, void *ptr)
{
	failing_allocator *f = ctx;
	f->live--;
	free(ptr);
}

/* Initialises f so that allocation number fail_at fails (-1: none). */
static inline void failing_allocator_init(failing_allocator *f, long fail_at)
{
	f->base.alloc = failing_allocator_alloc;
	f->base.free = failing_allocator_free;
	f->base.ctx = f;
	f->count = 0;
	f->fail_at = fail_at;
	f->live = 0;
}

#endif /* CUBOID_TESTS_FAILING_ALLOC_H */
