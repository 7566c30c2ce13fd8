/*
 * params_internal.h - the parameter table's internals: the name of the
 * row that sets a field (params.c), so that a message names a parameter
 * without a second spelling of it, and what params.c uses of the one-row
 * parsers and formatters below it (param_kinds.c).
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

/* ---- param_kinds.c ---------------------------------------------------- */

/* The first (canonical) name of value v in values, or NULL. */
const char *cb__param_value_name(const cb_param_value *values, int v);

/* The entry spelled s (an alias too) in values, or NULL (s NULL too). */
const cb_param_value *cb__param_value_find(const cb_param_value *values,
					   const char *s);

/* 0 or 1, or another spelling row lists (row may be NULL: none), into
 * *out; name goes in the message. */
int cb__param_parse_flag(const cb_param *row, const char *name, const char *v,
			 int *out, cb_error *err);

/* cb_param_parse with the name to put in messages (an alias's). */
int cb__param_parse_as(const cb_param *row, const char *name, void *base,
		       const char *v, cb_error *err);

/* snprintf's result n for a buffer of len bytes, or -1 when it did not
 * fit. */
int cb__param_fitted(int n, size_t len);

#endif
