/* alloc.c - errors and the injectable allocator (the system one when none
 * is given; the tests' failing allocator is tests/failing_alloc.h). */
#include "cuboid.h"

#include <stdarg.h>
#include <stdio.h>
#include <stdlib.h>

int cb_error_set(cb_error *err, int code, const char *fmt, ...)
{
	if (err) {
		va_list ap;
		va_start(ap, fmt);
		vsnprintf(err->message, sizeof err->message, fmt, ap);
		va_end(ap);
		err->code = code;
	}
	return code;
}

static void *system_alloc(size_t size, size_t align)
{
	void *p = NULL;
	if (align < sizeof(void *))
		align = sizeof(void *);
	if (size == 0)
		size = 1;
	if (posix_memalign(&p, align, size) != 0)
		return NULL;
	return p;
}

void *cb_alloc(const cb_allocator *a, size_t size, size_t align)
{
	if (a && a->alloc)
		return a->alloc(a->ctx, size, align);
	return system_alloc(size, align);
}

void cb_free(const cb_allocator *a, void *ptr)
{
	if (!ptr)
		return;
	if (a && a->free)
		a->free(a->ctx, ptr);
	else
		free(ptr);
}
