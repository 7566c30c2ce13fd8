/*
 * test_server_corpora.c - cuboidd against the bad-input corpora: a volume
 * directory of every malformed file in tests/bad/volumes (each listed as
 * failed, by name, the good ones served) and every malformed request in
 * tests/bad/requests/requests.txt (each answered as listed, the server
 * healthy throughout and exiting cleanly).
 */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <cmocka.h>

#include "server_harness.h"

#include <arpa/inet.h>
#include <ctype.h>
#include <dirent.h>
#include <fcntl.h>
#include <limits.h>
#include <signal.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <netinet/in.h>
#include <sys/prctl.h>
#include <sys/socket.h>
#include <sys/stat.h>
#include <sys/time.h>
#include <sys/wait.h>
#include <unistd.h>

/* ---- helpers ------------------------------------------------------------- */

/* The repository root, for the corpora under tests/bad: $CUBOID_ROOT,
 * else the working directory (make test runs from the root), else two
 * levels above this binary's directory (BUILD/tests/). */
static void repo_path(const char *rel, char *out, size_t cap)
{
	const char *root = getenv("CUBOID_ROOT");
	if (root) {
		snprintf(out, cap, "%s/%s", root, rel);
		return;
	}
	snprintf(out, cap, "%s", rel);
	if (access(out, R_OK) == 0)
		return;
	char dir[900];
	self_dir(dir, sizeof dir);
	snprintf(out, cap, "%s/../../%s", dir, rel);
}

/* Copies file src to directory dir. */
static void copy_file(const char *src, const char *dir, const char *name)
{
	FILE *f = fopen(src, "rb");
	assert_non_null(f);
	unsigned char buf[1 << 16];
	char path[PATH_MAX];
	snprintf(path, sizeof path, "%s/%s", dir, name);
	FILE *o = fopen(path, "wb");
	assert_non_null(o);
	size_t n;
	while ((n = fread(buf, 1, sizeof buf, f)) > 0)
		assert_int_equal(fwrite(buf, 1, n, o), n);
	fclose(f);
	fclose(o);
}

/* ---- the malformed volume corpus ----------------------------------------- */

static void test_bad_volume_directory(void **state)
{
	(void)state;
	char dir[300], bad[PATH_MAX];
	snprintf(dir, sizeof dir, "%s/badvols", g_tmp);
	assert_int_equal(mkdir(dir, 0755), 0);
	repo_path("tests/bad/volumes", bad, sizeof bad);
	DIR *d = opendir(bad);
	if (!d)
		fail_msg("%s: cannot open the malformed volume corpus", bad);
	/* The files the server must try and report: all but the notes
	 * (.md, .txt), the JSON sidecars and the data file of a detached
	 * NRRD header (the rules of docs/SERVER.md, "Volumes"). */
	static char want[128][256];
	int copied = 0, nwant = 0;
	struct dirent *de;
	while ((de = readdir(d)) != NULL) {
		const char *nm = de->d_name;
		if (nm[0] == '.')
			continue;
		char src[PATH_MAX + 300];
		snprintf(src, sizeof src, "%s/%s", bad, nm);
		copy_file(src, dir, nm);
		copied++;
		size_t len = strlen(nm);
		int skip = len > 5 && (strcmp(nm + len - 5, ".json") == 0);
		skip |= len > 3 && strcmp(nm + len - 3, ".md") == 0;
		skip |= len > 4 && strcmp(nm + len - 4, ".txt") == 0;
		if (len > 4 && strcmp(nm + len - 4, ".raw") == 0) {
			char hdr[PATH_MAX + 300];
			snprintf(hdr, sizeof hdr, "%s/%.*s.nhdr", bad,
				 (int)(len - 4), nm);
			skip |= access(hdr, F_OK) == 0;
		}
		if (!skip && nwant < 128 && len < sizeof want[0])
			memcpy(want[nwant++], nm, len + 1);
	}
	closedir(d);
	assert_true(copied >= 20);
	assert_true(nwant >= 20);
	/* Two good volumes among them, and a header that claims 4 TB: it
	 * must be refused before anything is allocated, not end in the
	 * OOM killer. */
	make_ball_in(dir, "good");
	unsigned char small[16 * 16 * 16];
	memset(small, 200, sizeof small);
	write_file(dir, "zgood_16x16x16_uint8.raw", small, sizeof small);
	static const char huge[] = "NRRD0004\ntype: uint8\ndimension: 3\n"
				   "sizes: 16000 16000 16000\nencoding: raw\n"
				   "\n";
	write_file(dir, "huge.nrrd", huge, sizeof huge - 1);

	srv s = {0};
	/* Entries that are no volume: said in the log, not skipped in
	 * silence, and a control byte in a name never reaches it raw. */
	char odd[400];
	snprintf(odd, sizeof odd, "%s/fifo_16x16x16_uint8.raw", dir);
	assert_int_equal(mkfifo(odd, 0644), 0);
	write_file(dir, "ctl\x1b[31m_16x16x16_uint8.raw", small, sizeof small);
	const char *extra[] = {"--quiet", NULL};
	srv_start_in(&s, dir, extra);
	{
		FILE *lf = fopen(s.log, "r");
		assert_non_null(lf);
		static char text[1 << 16];
		size_t tl = fread(text, 1, sizeof text - 1, lf);
		text[tl] = '\0';
		fclose(lf);
		assert_non_null(strstr(text, "'fifo' skipped: not a regular "
					     "file or directory"));
		assert_non_null(
		    strstr(text, "'ctl_[31m' skipped: control characters"));
		assert_null(strchr(text, '\x1b'));
	}
	resp r;
	get(s.port, "/volumes", &r);
	assert_int_equal(r.status, 200);
	cJSON *vols = json_body(&r);
	resp_free(&r);
	int loaded = 0, failed = 0;
	const cJSON *v;
	cJSON_ArrayForEach(v, cJSON_GetObjectItem(vols, "volumes"))
	{
		const char *st = cJSON_GetObjectItem(v, "status")->valuestring;
		if (strcmp(st, "loaded") == 0) {
			loaded++;
			continue;
		}
		failed++;
		const cJSON *e = cJSON_GetObjectItem(v, "error");
		assert_true(cJSON_IsString(e) && strlen(e->valuestring) > 0);
	}
	assert_int_equal(loaded, 2);
	/* Every bad file is listed by its file name, failed, with an error
	 * that names it; and nothing else failed. */
	assert_int_equal(failed, nwant + 1);
	for (int i = 0; i < nwant; i++) {
		const cJSON *e = NULL, *it;
		cJSON_ArrayForEach(it, cJSON_GetObjectItem(vols, "volumes"))
		{
			const cJSON *fl = cJSON_GetObjectItem(it, "file");
			if (cJSON_IsString(fl) &&
			    strcmp(fl->valuestring, want[i]) == 0)
				e = it;
		}
		if (!e)
			fail_msg("/volumes does not list %s", want[i]);
		const char *st = cJSON_GetObjectItem(e, "status")->valuestring;
		const cJSON *msg = cJSON_GetObjectItem(e, "error");
		if (strcmp(st, "failed") != 0 || !cJSON_IsString(msg) ||
		    !strstr(msg->valuestring, want[i]))
			fail_msg("%s: status %s, error %s", want[i], st,
				 cJSON_IsString(msg) ? msg->valuestring : "-");
	}
	const cJSON *h = find_volume(vols, "huge");
	assert_non_null(h);
	assert_string_equal(cJSON_GetObjectItem(h, "status")->valuestring,
			    "failed");
	assert_non_null(
	    strstr(cJSON_GetObjectItem(h, "error")->valuestring, "allowed"));
	/* /readyz: ready (it serves what it has), and says what failed. */
	get(s.port, "/readyz", &r);
	assert_int_equal(r.status, 200);
	cJSON *rz = json_body(&r);
	resp_free(&r);
	assert_int_equal((int)json_num(rz, "volumes_loaded"), 2);
	assert_int_equal((int)json_num(rz, "volumes_failed"), failed);
	assert_int_equal(cJSON_GetArraySize(cJSON_GetObjectItem(rz, "failed")),
			 failed);
	for (int i = 0; i < nwant; i++) {
		int seen = 0;
		const cJSON *it;
		cJSON_ArrayForEach(it, cJSON_GetObjectItem(rz, "failed"))
		{
			const cJSON *fl = cJSON_GetObjectItem(it, "file");
			seen += cJSON_IsString(fl) &&
				strcmp(fl->valuestring, want[i]) == 0;
		}
		if (seen != 1)
			fail_msg("/readyz lists %s %d times", want[i], seen);
	}
	cJSON_Delete(rz);
	cJSON_Delete(vols);
	print_message("      %d bad files (%d of the corpus, huge.nrrd) listed "
		      "failed; %d good served\n",
		      failed, nwant, loaded);
	unsigned char *px;
	get(s.port, "/render?volume=good&w=48&h=48", &r);
	assert_int_equal(r.status, 200);
	int w, hh;
	px = png_decode(&r, &w, &hh);
	free(px);
	resp_free(&r);
	get(s.port, "/render?volume=zgood&w=48&h=48&algo=pixel", &r);
	assert_int_equal(r.status, 200);
	resp_free(&r);
	get(s.port, "/render?volume=huge", &r);
	assert_int_equal(r.status, 404);
	resp_free(&r);
	get(s.port, "/render?volume=truncated", &r);
	assert_int_equal(r.status, 404);
	resp_free(&r);
	srv_stop(&s);
}

/* ---- the malformed request corpus ---------------------------------------- */

/* Expands the corpus escapes of src into out (see
 * tests/bad/requests/README.md): \xHH, \r, \n, \t, \s (space), \\, \|
 * and {N*text} (text N times). Returns the length, or -1 when malformed
 * or out of room. */
static long corpus_unescape(const char *src, char *out, size_t cap)
{
	size_t o = 0;
	for (const char *s = src; *s;) {
		if (*s == '{') {
			char *end;
			long n = strtol(s + 1, &end, 10);
			const char *close = strchr(s, '}');
			if (*end != '*' || !close || n < 1)
				return -1;
			size_t tl = (size_t)(close - end - 1);
			char text[256];
			if (tl >= sizeof text)
				return -1;
			memcpy(text, end + 1, tl);
			text[tl] = '\0';
			char exp[512];
			long el = corpus_unescape(text, exp, sizeof exp);
			if (el < 0)
				return -1;
			for (long i = 0; i < n; i++) {
				if (o + (size_t)el >= cap)
					return -1;
				memcpy(out + o, exp, (size_t)el);
				o += (size_t)el;
			}
			s = close + 1;
			continue;
		}
		char c = *s++;
		if (c == '\\') {
			char e = *s++;
			if (e == 'x' && isxdigit((unsigned char)s[0]) &&
			    isxdigit((unsigned char)s[1])) {
				char hex[3] = {s[0], s[1], 0};
				c = (char)strtol(hex, NULL, 16);
				s += 2;
			} else if (e == 'r')
				c = '\r';
			else if (e == 'n')
				c = '\n';
			else if (e == 't')
				c = '\t';
			else if (e == 's')
				c = ' ';
			else if (e == '\\' || e == '|' || e == '{')
				c = e;
			else
				return -1;
		}
		if (o + 1 >= cap)
			return -1;
		out[o++] = c;
	}
	out[o] = '\0';
	return (long)o;
}

/* 1 when status is one of the '|'-separated numbers of want. */
static int status_in(int status, const char *want)
{
	for (const char *p = want; *p;) {
		if (atoi(p) == status)
			return 1;
		p = strchr(p, '|');
		if (!p)
			break;
		p++;
	}
	return 0;
}

/* The server still serves, and both good volumes are still listed. */
static void corpus_health(int port, int line)
{
	resp r;
	get(port, "/render?w=32&h=24&az=5", &r);
	if (r.status != 200)
		fail_msg("after line %d: /render %d", line, r.status);
	int w, h;
	unsigned char *px = png_decode(&r, &w, &h);
	free(px);
	assert_int_equal(w, 32);
	resp_free(&r);
	get(port, "/volumes", &r);
	assert_int_equal(r.status, 200);
	cJSON *j = json_body(&r);
	resp_free(&r);
	const char *names[] = {"ball", "cube"};
	for (int i = 0; i < 2; i++) {
		const cJSON *v = find_volume(j, names[i]);
		if (!v || strcmp(cJSON_GetObjectItem(v, "status")->valuestring,
				 "loaded") != 0)
			fail_msg("after line %d: volume %s not loaded", line,
				 names[i]);
	}
	cJSON_Delete(j);
}

/* One case of the request corpus: the bytes to send and the answer
 * expected. The buffers are static (one case at a time). */
typedef struct corpus_case {
	int lineno;
	const char *want;   /* STATUS field: "404" or "404|400" */
	const char *method; /* or "RAW" */
	const char *target; /* as written in the file, for messages */
	const char *req;    /* the request bytes */
	size_t len;
} corpus_case;

/* Reads the next case of f (path for messages) into c: 1, or 0 at the
 * end. A malformed line fails the test. */
static int corpus_next(FILE *f, const char *path, int *lineno, corpus_case *c)
{
	static char line[140000], req[140000], target[130000], hdrs[130000];
	while (fgets(line, sizeof line, f)) {
		++*lineno;
		line[strcspn(line, "\n")] = '\0';
		if (!line[0] || line[0] == '#')
			continue;
		/* STATUS | METHOD | TARGET [| HEADER]... */
		char *fields[16];
		int nf = 0;
		char *p = line;
		while (nf < 16) {
			fields[nf++] = p;
			char *sep = strstr(p, " | ");
			if (!sep)
				break;
			*sep = '\0';
			p = sep + 3;
		}
		if (nf < 3)
			fail_msg("%s:%d: want STATUS | METHOD | TARGET", path,
				 *lineno);
		if (corpus_unescape(fields[2], target, sizeof target) < 0)
			fail_msg("%s:%d: bad escape in the target", path,
				 *lineno);
		hdrs[0] = '\0';
		size_t hl = 0;
		for (int i = 3; i < nf; i++) {
			long n = corpus_unescape(fields[i], hdrs + hl,
						 sizeof hdrs - hl - 2);
			if (n < 0)
				fail_msg("%s:%d: bad escape in a header", path,
					 *lineno);
			hl += (size_t)n;
			/* A field that spells its own line ends (many
			 * headers in one) gets none added. */
			if (hl < 2 || strcmp(hdrs + hl - 2, "\r\n") != 0) {
				memcpy(hdrs + hl, "\r\n", 3);
				hl += 2;
			}
		}
		int n;
		if (strcmp(fields[1], "RAW") == 0)
			n = snprintf(req, sizeof req, "%s", target);
		else
			n = snprintf(req, sizeof req,
				     "%s %s HTTP/1.1\r\nHost: 127.0.0.1\r\n"
				     "Connection: close\r\n%s\r\n",
				     fields[1], target, hdrs);
		assert_true(n > 0 && (size_t)n < sizeof req);
		*c = (corpus_case){*lineno,   fields[0], fields[1],
				   fields[2], req,	 (size_t)n};
		return 1;
	}
	return 0;
}

/* Sends c on a fresh connection to port and reads the answer into r. */
static void corpus_send(int port, const corpus_case *c, resp *r)
{
	int fd = connect_to(port);
	assert_true(fd >= 0);
	struct timeval tv = {5, 0};
	setsockopt(fd, SOL_SOCKET, SO_RCVTIMEO, &tv, sizeof tv);
	send_all(fd, c->req, c->len);
	read_resp(fd, r, strcmp(c->method, "HEAD") == 0);
	close(fd);
}

/* The corpus's volume directory under g_tmp/name: ball (64^3), cube
 * (16^3) and broken (fails to load). */
static void corpus_volumes(const char *name, char *dir, size_t cap)
{
	snprintf(dir, cap, "%s/%s", g_tmp, name);
	assert_int_equal(mkdir(dir, 0755), 0);
	make_ball_in(dir, "ball");
	unsigned char cube[16 * 16 * 16];
	memset(cube, 180, sizeof cube);
	write_file(dir, "cube_16x16x16_uint8.raw", cube, sizeof cube);
	write_file(dir, "broken_16x16x16_uint8.raw", "short", 5);
}

static void test_bad_request_corpus(void **state)
{
	(void)state;
	char path[PATH_MAX];
	repo_path("tests/bad/requests/requests.txt", path, sizeof path);
	FILE *f = fopen(path, "r");
	if (!f)
		fail_msg("%s: cannot open the bad request corpus", path);
	char dir[300];
	corpus_volumes("corpusvols", dir, sizeof dir);
	srv s = {0};
	const char *extra[] = {"--quiet", NULL};
	srv_start_in(&s, dir, extra);

	int lineno = 0, cases = 0, failures = 0;
	corpus_case c;
	while (corpus_next(f, path, &lineno, &c)) {
		resp r;
		corpus_send(s.port, &c, &r);
		cases++;
		if (!status_in(r.status, c.want)) {
			failures++;
			print_error("%s:%d: %s %.60s: status %d, want %s: "
				    "%.120s\n",
				    path, lineno, c.method, c.target, r.status,
				    c.want, r.body ? (char *)r.body : "");
		}
		if (r.body && strstr((char *)r.body, SECRET))
			fail_msg("%s:%d: served the secret", path, lineno);
		resp_free(&r);
		if (cases % 10 == 0)
			corpus_health(s.port, lineno);
	}
	fclose(f);
	corpus_health(s.port, lineno);
	print_message("      %d malformed requests, %d answered wrong\n", cases,
		      failures);
	assert_true(cases >= 50);
	assert_int_equal(failures, 0);
	/* Every one of them counted as an error response, none crashed
	 * anything: the process exits cleanly. */
	srv_stop(&s);
}

/* ---- the same corpus through HAProxy ------------------------------------- */

/* A free loopback port (bound, then released: a race with other
 * programs is possible but harmless here; the start would fail). */
static int free_port(void)
{
	int fd = socket(AF_INET, SOCK_STREAM, 0);
	assert_true(fd >= 0);
	struct sockaddr_in a = {.sin_family = AF_INET};
	a.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
	assert_int_equal(bind(fd, (struct sockaddr *)&a, sizeof a), 0);
	socklen_t n = sizeof a;
	assert_int_equal(getsockname(fd, (struct sockaddr *)&a, &n), 0);
	close(fd);
	return ntohs(a.sin_port);
}

/* Appends to out (cap) the text of tmpl with every "@KEY@" of keys[i]
 * replaced by vals[i]. */
static void fill_template(const char *tmpl, const char *const *keys,
			  const char *const *vals, int n, char *out, size_t cap)
{
	size_t o = 0;
	for (const char *p = tmpl; *p;) {
		int hit = -1;
		for (int i = 0; i < n && hit < 0; i++)
			if (strncmp(p, keys[i], strlen(keys[i])) == 0)
				hit = i;
		const char *add = hit >= 0 ? vals[hit] : p;
		size_t len = hit >= 0 ? strlen(vals[hit]) : 1;
		assert_true(o + len < cap);
		memcpy(out + o, add, len);
		o += len;
		p += hit >= 0 ? strlen(keys[hit]) : 1;
	}
	out[o] = '\0';
}

/* 1 when r is an answer HAProxy made itself (its error pages), not one
 * it passed on from cuboidd (whose errors are JSON or libmicrohttpd's
 * "<html><head>" pages). */
static int made_by_haproxy(const resp *r)
{
	return r->body &&
	       strncmp((const char *)r->body, "<html><body><h1>", 16) == 0;
}

static void test_proxy_differential(void **state)
{
	(void)state;
	if (system("command -v haproxy >/dev/null 2>&1") != 0) {
		print_message("      haproxy not installed: skipped "
			      "(scripts/deps.sh installs it)\n");
		skip();
	}
	char tpath[PATH_MAX], path[PATH_MAX];
	repo_path("deploy/haproxy.cfg", tpath, sizeof tpath);
	repo_path("tests/bad/requests/requests.txt", path, sizeof path);
	FILE *t = fopen(tpath, "r");
	if (!t)
		fail_msg("%s: cannot open the HAProxy template", tpath);
	static char tmpl[65536], cfg[70000];
	size_t tn = fread(tmpl, 1, sizeof tmpl - 1, t);
	tmpl[tn] = '\0';
	fclose(t);

	char dir[300];
	corpus_volumes("proxyvols", dir, sizeof dir);
	srv s = {0};
	const char *extra[] = {"--quiet", NULL};
	srv_start_in(&s, dir, extra);
	int pport = free_port();
	char bind[64], servers[96], stats[300], cfgpath[300];
	snprintf(bind, sizeof bind, "127.0.0.1:%d", pport);
	snprintf(servers, sizeof servers, "\tserver r1 127.0.0.1:%d", s.port);
	snprintf(stats, sizeof stats, "%s/haproxy.sock", g_tmp);
	const char *keys[] = {"@BIND@", "@TLS_BIND@", "@SERVERS@", "@STATS@"};
	const char *vals[] = {bind, "", servers, stats};
	fill_template(tmpl, keys, vals, 4, cfg, sizeof cfg);
	snprintf(cfgpath, sizeof cfgpath, "%s/haproxy.cfg", g_tmp);
	write_file(g_tmp, "haproxy.cfg", cfg, strlen(cfg));
	pid_t hp = fork();
	assert_true(hp >= 0);
	if (hp == 0) {
		prctl(PR_SET_PDEATHSIG, SIGKILL);
		int null = open("/dev/null", O_WRONLY);
		dup2(null, 1);
		dup2(null, 2);
		execlp("haproxy", "haproxy", "-db", "-f", cfgpath,
		       (char *)NULL);
		_exit(127);
	}
	/* ready once its health check has seen the replica up */
	int up = 0;
	for (int i = 0; i < 200 && !up; i++) {
		resp r;
		int fd = connect_to(pport);
		if (fd >= 0) {
			close(fd);
			get(pport, "/readyz", &r);
			up = r.status == 200;
			resp_free(&r);
		}
		if (!up)
			sleep_ms(50);
	}
	if (!up) {
		kill(hp, SIGKILL);
		waitpid(hp, NULL, 0);
		fail_msg("HAProxy on port %d never forwarded /readyz", pport);
	}

	FILE *f = fopen(path, "r");
	assert_non_null(f);
	/* Consistent: the same answer; or HAProxy refused the request itself
	 * (its own error page) or waited for a body that never came (no
	 * answer), so cuboidd never saw it; or HAProxy rewrote a request
	 * cuboidd refuses for its framing or version (400, 505) into one
	 * cuboidd serves: HAProxy parses every request into its own form and
	 * sends HTTP/1.1 with one Content-Length, so what it forwards is
	 * well framed. Anything else (another error, a frame where cuboidd
	 * gave none, an answer cut short) is a difference. */
	int lineno = 0, cases = 0, same = 0, stricter = 0, normalised = 0,
	    differ = 0;
	corpus_case c;
	while (corpus_next(f, path, &lineno, &c)) {
		resp d, p;
		corpus_send(s.port, &c, &d);
		corpus_send(pport, &c, &p);
		cases++;
		if (p.status == d.status) {
			same++;
		} else if ((made_by_haproxy(&p) && p.status >= 400 &&
			    p.status < 500) ||
			   (p.status == 0 && !p.len)) {
			stricter++;
		} else if ((d.status == 400 || d.status == 505) &&
			   p.status >= 200 && p.status < 300 &&
			   !p.closed_early) {
			normalised++;
			print_message("      line %d: %s %.50s: cuboidd %d, "
				      "rewritten by HAProxy and served %d\n",
				      lineno, c.method, c.target, d.status,
				      p.status);
		} else {
			differ++;
			print_error("%s:%d: %s %.60s: direct %d, through "
				    "HAProxy %d: %.100s\n",
				    path, lineno, c.method, c.target, d.status,
				    p.status, p.body ? (char *)p.body : "");
		}
		resp_free(&d);
		resp_free(&p);
	}
	fclose(f);
	kill(hp, SIGTERM);
	waitpid(hp, NULL, 0);
	print_message("      %d hostile requests: %d answered the same direct "
		      "and through HAProxy, %d refused or held by HAProxy "
		      "first, %d rewritten by it into good requests, %d "
		      "differently\n",
		      cases, same, stricter, normalised, differ);
	assert_true(cases >= 50);
	assert_int_equal(differ, 0);
	srv_stop(&s);
}

int main(void)
{
	const struct CMUnitTest corpora[] = {
	    cmocka_unit_test(test_bad_volume_directory),
	    cmocka_unit_test(test_bad_request_corpus),
	    cmocka_unit_test(test_proxy_differential),
	};
	signal(SIGPIPE, SIG_IGN);
	int fails = cmocka_run_group_tests_name("server corpora", corpora,
						setup_files, teardown_files);
	return fails ? 1 : 0;
}
