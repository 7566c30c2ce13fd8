/*
 * webfiles.c - static files (see webfiles.h).
 */
#include "server/webfiles.h"

#include <errno.h>
#include <fcntl.h>
#include <limits.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <sys/stat.h>
#include <unistd.h>

int webfiles_map(const char *raw_path, char *rel, size_t relcap)
{
	if (raw_path[0] != '/')
		return 404;
	char dec[1024];
	long n = http_unescape(raw_path, strlen(raw_path), 0, dec, sizeof dec);
	if (n < 0)
		return 400;
	/* Reject, segment by segment, anything that is not a plain name:
	 * "..", ".hidden", "" (a doubled slash) in the middle. Checking the
	 * decoded form covers %2e%2e and %2f; the raw form has no other
	 * way to spell a dot or a slash. */
	if (strchr(dec, '\\'))
		return 404;
	const char *s = dec + 1;
	size_t o = 0;
	if (*s == '\0') {
		s = "index.html";
	}
	while (*s) {
		const char *slash = strchr(s, '/');
		size_t seg = slash ? (size_t)(slash - s) : strlen(s);
		if (seg == 0 || s[0] == '.')
			return 404;
		if (o + seg + 2 > relcap)
			return 404;
		if (o)
			rel[o++] = '/';
		memcpy(rel + o, s, seg);
		o += seg;
		if (!slash)
			break;
		s = slash + 1;
		if (*s == '\0')
			return 404; /* a trailing slash names a directory */
	}
	rel[o] = '\0';
	return 0;
}

const char *webfiles_content_type(const char *name)
{
	static const struct {
		const char *ext, *type;
	} types[] = {
	    {".html", "text/html; charset=utf-8"},
	    {".js", "text/javascript; charset=utf-8"},
	    {".mjs", "text/javascript; charset=utf-8"},
	    {".css", "text/css; charset=utf-8"},
	    {".json", "application/json"},
	    {".svg", "image/svg+xml"},
	    {".png", "image/png"},
	    {".jpg", "image/jpeg"},
	    {".ico", "image/x-icon"},
	    {".txt", "text/plain; charset=utf-8"},
	};
	const char *dot = strrchr(name, '.');
	if (dot)
		for (size_t i = 0; i < sizeof types / sizeof types[0]; i++)
			if (strcasecmp(dot, types[i].ext) == 0)
				return types[i].type;
	return "application/octet-stream";
}

static int not_found(http_reply *rep, int status)
{
	static const char nf[] = "{\"error\": \"not found\"}";
	static const char bad[] = "{\"error\": \"malformed path\"}";
	const char *msg = status == 400 ? bad : nf;
	http_reply_clear(rep);
	rep->status = status;
	snprintf(rep->content_type, sizeof rep->content_type,
		 "application/json");
	rep->body = (void *)msg;
	rep->body_len = strlen(msg);
	return status;
}

int webfiles_serve(const char *root_real, const char *raw_path,
		   const char *if_none_match, http_reply *rep)
{
	char rel[512];
	int rc = webfiles_map(raw_path, rel, sizeof rel);
	if (rc)
		return not_found(rep, rc);
	char joined[PATH_MAX], real[PATH_MAX];
	int n = snprintf(joined, sizeof joined, "%s/%s", root_real, rel);
	if (n < 0 || (size_t)n >= sizeof joined)
		return not_found(rep, 404);
	if (!realpath(joined, real))
		return not_found(rep, 404);
	size_t rl = strlen(root_real);
	if (strncmp(real, root_real, rl) != 0 || real[rl] != '/')
		return not_found(rep, 404); /* a symlink out of the root */
	/* O_NONBLOCK: opening a FIFO (or a device) planted under the root
	 * would otherwise block this polling thread until a writer comes;
	 * fstat below then refuses anything but a regular file. */
	int fd = open(real, O_RDONLY | O_CLOEXEC | O_NOFOLLOW | O_NONBLOCK);
	if (fd < 0)
		return not_found(rep, 404);
	struct stat st;
	if (fstat(fd, &st) != 0 || !S_ISREG(st.st_mode) ||
	    (size_t)st.st_size > WEBFILES_MAX_BYTES) {
		close(fd);
		return not_found(rep, 404);
	}
	/* Revalidate every time (no-cache) but let the browser skip the
	 * body when the file is unchanged. */
	char etag[64];
	snprintf(etag, sizeof etag, "\"w%llx-%llx%09ld\"",
		 (unsigned long long)st.st_size,
		 (unsigned long long)st.st_mtim.tv_sec, st.st_mtim.tv_nsec);
	http_reply_header(rep, "ETag", "%s", etag);
	http_reply_header(rep, "Cache-Control", "no-cache");
	http_reply_header(rep, "X-Content-Type-Options", "nosniff");
	if (http_etag_match(if_none_match, etag)) {
		close(fd);
		rep->status = 304;
		return 304;
	}
	size_t size = (size_t)st.st_size;
	char *buf = malloc(size ? size : 1);
	if (!buf) {
		close(fd);
		rep->status = 500;
		return 500;
	}
	size_t got = 0;
	while (got < size) {
		ssize_t r = read(fd, buf + got, size - got);
		if (r < 0 && errno == EINTR)
			continue;
		if (r <= 0)
			break;
		got += (size_t)r;
	}
	close(fd);
	if (got != size) {
		free(buf);
		rep->status = 500;
		return 500;
	}
	http_reply_take(rep, 200, webfiles_content_type(rel), buf, size);
	return 200;
}
