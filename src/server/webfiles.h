/*
 * webfiles.h - static files of the viewer, served from one directory.
 *
 * Safety rules: only regular files below the root; the decoded path may
 * not contain "..", a segment starting with '.', a backslash or a NUL,
 * and the resolved real path must still be below the root's real path,
 * so a symlink cannot lead out. Directories are never listed.
 */
#ifndef CUBOIDD_WEBFILES_H
#define CUBOIDD_WEBFILES_H

#include "server/http.h"

#include <stddef.h>

/* Largest file served (the viewer's files are a few KiB). */
#define WEBFILES_MAX_BYTES (8u << 20)

/*
 * Checks raw_path (percent-encoded, as sent) and maps it to a path
 * relative to the root: "/" -> "index.html". Returns 0 with rel set, or
 * 400 (malformed escape) or 404 (anything unsafe or hidden).
 */
int webfiles_map(const char *raw_path, char *rel, size_t relcap);

/*
 * Serves raw_path from root_real (a real path without trailing '/'):
 * fills rep with the file (200), 304 when if_none_match matches its
 * entity tag, or a JSON error (400/404). Returns rep->status.
 */
int webfiles_serve(const char *root_real, const char *raw_path,
		   const char *if_none_match, http_reply *rep);

/* Content type for a file name by extension. */
const char *webfiles_content_type(const char *name);

#endif /* CUBOIDD_WEBFILES_H */
