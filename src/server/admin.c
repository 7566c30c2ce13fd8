/*
 * admin.c - the routes that change what cuboidd serves: POST /admin/reload
 * (rescan --volumes) and PUT /volumes/NAME (upload a volume file), both
 * behind the bearer token of --admin-token-file (docs/SERVER.md,
 * "Changing the volumes").
 *
 * An upload streams to a file in a fresh dot-directory of the volume
 * directory (mkdtemp, then O_EXCL: never a file someone else made, and a
 * dotfile is never scanned or served), on the polling thread that reads
 * the body. Once the body is complete the request is deferred and the
 * catalog's loader thread checks the file by loading it, renames it into
 * place and serves it (catalog_install); a file that does not load is
 * deleted and refused with the loader's message, and nothing else changes.
 */
#include "server/reply.h"
#include "server/server_internal.h"

#include <cjson/cJSON.h>

#include <errno.h>
#include <fcntl.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <strings.h>
#include <sys/stat.h>
#include <unistd.h>

int admin_token_equal(const char *given, size_t given_len, const char *token,
		      size_t token_len)
{
	/* The time depends on token_len only: every byte of the token is
	 * compared, whatever the given string's length or contents. */
	volatile unsigned char d = given_len != token_len;
	for (size_t i = 0; i < token_len; i++) {
		unsigned char g =
		    given_len ? (unsigned char)given[i % given_len] : 0;
		d |= (unsigned char)(g ^ (unsigned char)token[i]);
	}
	return d == 0;
}

int admin_token_load(const char *file, char *out, size_t cap, size_t *len,
		     char *err, size_t errlen)
{
	FILE *f = fopen(file, "r");
	if (!f) {
		snprintf(err, errlen, "--admin-token-file %s: cannot open: %s",
			 file, strerror(errno));
		return -1;
	}
	size_t n = fread(out, 1, cap - 1, f);
	int more = fgetc(f) != EOF;
	fclose(f);
	while (n && (out[n - 1] == '\n' || out[n - 1] == '\r' ||
		     out[n - 1] == ' ' || out[n - 1] == '\t'))
		n--;
	out[n] = '\0';
	int bad = more || n < 16;
	for (size_t i = 0; i < n && !bad; i++)
		bad = (unsigned char)out[i] <= 0x20 ||
		      (unsigned char)out[i] >= 0x7f;
	if (bad) {
		memset(out, 0, cap);
		snprintf(err, errlen,
			 "--admin-token-file %s: the token must be 16 to %zu "
			 "printable characters without spaces (one line)",
			 file, cap - 1);
		return -1;
	}
	*len = n;
	return 0;
}

/* 1 when req carries "Authorization: Bearer TOKEN" with s's token. */
static int authorized(const server *s, const http_request *req)
{
	const char *h = http_request_header(req, "Authorization");
	if (!h || strncasecmp(h, "Bearer ", 7) != 0)
		return 0;
	h += 7;
	while (*h == ' ')
		h++;
	size_t n = strlen(h);
	while (n && h[n - 1] == ' ')
		n--;
	return admin_token_equal(h, n, s->admin_token, s->admin_token_len);
}

/* ---- PUT /volumes/NAME ----------------------------------------------------
 */

typedef struct upload {
	server *s;
	int fd;
	char staged[600]; /* the dot-directory */
	char file[256];
	long long expected, written;
	int werr; /* errno of a failed write, 0 */
	http_pending *pending;
} upload;

static void upload_free(upload *u)
{
	if (u->fd >= 0)
		close(u->fd);
	if (u->staged[0]) {
		char path[900];
		snprintf(path, sizeof path, "%s/%s", u->staged, u->file);
		unlink(path);
		rmdir(u->staged);
	}
	free(u);
}

static int upload_chunk(void *cls, const char *data, size_t len)
{
	upload *u = cls;
	while (len) {
		ssize_t w = write(u->fd, data, len);
		if (w < 0 && errno == EINTR)
			continue;
		if (w <= 0) {
			u->werr = w < 0 ? errno : ENOSPC;
			return -1;
		}
		data += w;
		len -= (size_t)w;
		u->written += w;
	}
	return 0;
}

static void upload_abort(void *cls)
{
	upload_free(cls);
}

/* catalog_install's answer, on the loader thread: the deferred reply. */
static void upload_done(void *cls, int status, const char *message,
			const catalog_entry *e)
{
	upload *u = cls;
	http_reply rep;
	http_reply_init(&rep);
	if (e) {
		cJSON *o = cJSON_CreateObject();
		cJSON_AddStringToObject(o, "volume", e->name);
		cJSON_AddStringToObject(o, "file", e->file);
		cJSON_AddStringToObject(o, "status",
					status == 201 ? "added" : "replaced");
		cJSON_AddNumberToObject(o, "resident_bytes", (double)e->bytes);
		server_reply_json(&rep, status, o, "no-store");
	} else {
		server_reply_error(&rep, status, "%s", message);
		if (status == 503)
			http_reply_header(&rep, "Retry-After", "1");
	}
	http_finish(u->pending, &rep);
	/* the catalog removed the staged file and directory */
	u->staged[0] = '\0';
	upload_free(u);
}

static int upload_end(void *cls, const http_request *req, http_reply *rep)
{
	upload *u = cls;
	int fd = u->fd;
	u->fd = -1;
	if (u->werr || u->written != u->expected || close(fd) != 0) {
		int e = u->werr ? u->werr : EIO;
		server_reply_error(rep, e == ENOSPC ? 507 : 500,
				   "upload %s: cannot write the file: %s",
				   u->file, strerror(e));
		upload_free(u);
		return HTTP_REPLY_NOW;
	}
	u->pending = http_defer(req);
	catalog_install(u->s->cat, u->staged, u->file, upload_done, u);
	return HTTP_REPLY_LATER;
}

static int handle_upload(server *s, const char *tail, const http_request *req,
			 http_reply *rep)
{
	char file[256];
	if (http_unescape(tail, strlen(tail), 0, file, sizeof file) < 0 ||
	    !catalog_file_name_ok(file)) {
		server_reply_error(rep, 400,
				   "upload: the name in the path must be a "
				   "plain volume file name (no '/', not a "
				   "dotfile, .json, .md or .txt)");
		return HTTP_REPLY_NOW;
	}
	if (req->raw_query[0]) {
		server_reply_error(rep, 400, "%s takes no parameters",
				   req->raw_path);
		return HTTP_REPLY_NOW;
	}
	if (atomic_load(&s->draining)) {
		server_reply_error(rep, 503, "server is shutting down");
		http_reply_header(rep, "Retry-After", "1");
		return HTTP_REPLY_NOW;
	}
	if (req->content_length < 0) {
		server_reply_error(rep, 411,
				   "upload: a Content-Length is needed");
		return HTTP_REPLY_NOW;
	}
	if (req->content_length > s->opt.max_upload_bytes) {
		server_reply_error(rep, 413,
				   "upload: %lld bytes is more than the %lld "
				   "of --max-upload-bytes",
				   req->content_length,
				   s->opt.max_upload_bytes);
		return HTTP_REPLY_NOW;
	}
	upload *u = calloc(1, sizeof *u);
	if (!u) {
		server_reply_error(rep, 503, "out of memory");
		return HTTP_REPLY_NOW;
	}
	u->s = s;
	u->fd = -1;
	u->expected = req->content_length;
	snprintf(u->file, sizeof u->file, "%s", file);
	int n = snprintf(u->staged, sizeof u->staged, "%s/.upload-XXXXXX",
			 catalog_dir(s->cat));
	char path[900];
	if (n > 0 && (size_t)n < sizeof u->staged && mkdtemp(u->staged)) {
		snprintf(path, sizeof path, "%s/%s", u->staged, file);
		u->fd =
		    open(path, O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0644);
	} else {
		u->staged[0] = '\0';
	}
	if (u->fd < 0) {
		server_reply_error(rep, 500,
				   "upload: cannot create a file in the "
				   "volume directory: %s",
				   strerror(errno));
		upload_free(u);
		return HTTP_REPLY_NOW;
	}
	http_body b = {upload_chunk, upload_end, upload_abort, u};
	http_read_body(req, &b);
	/* u is the body reader's now: its end or abort frees it */
	// cppcheck-suppress memleak
	return HTTP_REPLY_BODY;
}

/* ---- the routes ---------------------------------------------------------- */

int admin_handle(server *s, const http_request *req, http_reply *rep)
{
	static const char vprefix[] = "/volumes/";
	const char *path = req->raw_path;
	int upload_route = strcmp(req->method, "PUT") == 0 &&
			   strncmp(path, vprefix, sizeof vprefix - 1) == 0;
	int admin_route =
	    strcmp(path, "/admin") == 0 || strncmp(path, "/admin/", 7) == 0;
	if (!upload_route && !admin_route)
		return -1;
	if (!s->admin_token_len) {
		/* no token, no such routes: they do not exist */
		server_reply_error(rep, 404, "not found");
		return HTTP_REPLY_NOW;
	}
	if (!authorized(s, req)) {
		server_reply_error(rep, 401,
				   "this route needs the admin token: "
				   "Authorization: Bearer TOKEN");
		http_reply_header(rep, "WWW-Authenticate",
				  "Bearer realm=\"cuboidd\"");
		return HTTP_REPLY_NOW;
	}
	const server_backend *be = s->opt.backend;
	if (be && be->fixed_volumes &&
	    (upload_route || strcmp(path, "/admin/reload") == 0)) {
		server_reply_error(rep, 409, "%s", be->fixed_volumes);
		return HTTP_REPLY_NOW;
	}
	if (upload_route)
		return handle_upload(s, path + sizeof vprefix - 1, req, rep);
	if (strcmp(path, "/admin/reload") != 0) {
		server_reply_error(rep, 404,
				   "not found: the admin route is "
				   "POST /admin/reload");
		return HTTP_REPLY_NOW;
	}
	if (strcmp(req->method, "POST") != 0) {
		server_reply_error(rep, 405, "method %.16s not allowed",
				   req->method);
		http_reply_header(rep, "Allow", "POST");
		return HTTP_REPLY_NOW;
	}
	long long n = catalog_rescan(s->cat);
	cJSON *o = cJSON_CreateObject();
	cJSON_AddNumberToObject(o, "scan", (double)n);
	cJSON_AddStringToObject(o, "status",
				"rescanning; /volumes shows each file's "
				"state and reload.done reaches scan when it "
				"is over");
	return server_reply_json(rep, 202, o, "no-store");
}
