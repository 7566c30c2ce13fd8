/*
 * params_internal.h - what the library's own checks need of the parameter
 * table in params.c (internal): the name of the row that sets a field, so
 * that a message names a parameter without a second spelling of it.
 */
#ifndef CUBOID_PARAMS_INTERNAL_H
#define CUBOID_PARAMS_INTERNAL_H

#include "cuboid.h"

#include <stddef.h>

/* The name of the row whose field lies at offset in cb_render_params
 * ("?" if none does). */
const char *cb__param_name(size_t offset);

/* The row name of field F of cb_render_params. */
#define CB__PARAM_NAME(F) cb__param_name(offsetof(cb_render_params, F))

#endif
