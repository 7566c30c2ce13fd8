/*
 * reply.h - the JSON replies of cuboidd's routes: errors and documents.
 *
 * Below both of its users, handlers.c (the routes) and frames.c (the
 * render jobs), which would otherwise call each other; above http_util.c,
 * whose plain http_reply it fills. No I/O and no libmicrohttpd: only
 * http.c touches that (docs/DESIGN.md, "Layering").
 */
#ifndef CUBOIDD_REPLY_H
#define CUBOIDD_REPLY_H

#include "server/http.h"

#include <cjson/cJSON.h>

/* Fills rep with {"error": message} (printf-style), status and
 * Cache-Control: no-store. Out of memory, the body is a static
 * {"error": "out of memory"} with the same status. */
void server_reply_error(http_reply *rep, int status, const char *fmt, ...)
    __attribute__((format(printf, 3, 4)));

/* Sends doc (consumed, may be NULL) as an application/json reply with
 * status and Cache-Control: cache. A NULL doc, or no memory to print it,
 * gives a 500 error reply instead. Returns HTTP_REPLY_NOW. */
int server_reply_json(http_reply *rep, int status, cJSON *doc,
		      const char *cache);

#endif /* CUBOIDD_REPLY_H */
