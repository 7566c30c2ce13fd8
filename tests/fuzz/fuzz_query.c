/*
 * fuzz_query.c - the /render query of cuboidd (src/server/query.h):
 * query_split, render_query_parse, render_query_canonical, the library's
 * canonical form read back through cb_render_params_set, then the
 * library's own parameter check and, for a request the server would
 * render, a small frame of a fixed 9x7x5 anisotropic volume with every
 * algorithm (they must give the same bytes). The input is the raw query
 * string (the part after '?').
 *
 * The frame is rendered at most 16x16 (the requested aspect is kept
 * roughly): the camera maths and the sampling are what is fuzzed, not the
 * image size.
 */
#include "fuzz_common.h"

#include "server/query.h"

static cb_volume *g_vol;

int LLVMFuzzerInitialize(int *argc, char ***argv)
{
	(void)argc;
	(void)argv;
	const int dims[3] = {9, 7, 5};
	const double spacing[3] = {1.0, 1.5, 0.75};
	if (cb_volume_create(&g_vol, dims, spacing, 0, NULL, NULL))
		abort();
	for (int z = 0; z < dims[2]; z++)
		for (int y = 0; y < dims[1]; y++) {
			uint8_t *row = cb_volume_row(g_vol, y, z);
			for (int x = 0; x < dims[0]; x++)
				row[x] =
				    (uint8_t)((x * 37 + y * 91 + z * 53) % 256);
		}
	if (cb_volume_finish(g_vol, NULL))
		abort();
	return 0;
}

static int within(const query_list *q, const char *p)
{
	return p >= q->buf && p < q->buf + sizeof q->buf;
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
	char *raw = fz_string(data, size);
	static query_list q; /* 8 KiB: not on the fuzzer's stack */
	char err[256] = "";
	int rc = query_split(raw, &q, err, sizeof err);
	if (rc != 0) {
		FZ_CHECK(rc == 400 && err[0], "split: %d '%s'", rc, err);
		free(raw);
		return 0;
	}
	FZ_CHECK(q.n >= 0 && q.n <= QUERY_MAX_PARAMS, "n = %d", q.n);
	for (int i = 0; i < q.n; i++) {
		FZ_CHECK(within(&q, q.items[i].key) && q.items[i].key[0],
			 "key %d", i);
		FZ_CHECK(!q.items[i].value || within(&q, q.items[i].value),
			 "value %d", i);
	}

	static render_query rq, rq2;
	const long max_pixels = 16384L * 16384L;
	err[0] = '\0';
	rc = render_query_parse(&q, max_pixels, &rq, err, sizeof err);
	if (rc != 0) {
		FZ_CHECK((rc == 400 || rc == 413) && err[0], "parse: %d '%s'",
			 rc, err);
		free(raw);
		return 0;
	}
	static char canon[8192], canon2[8192];
	int n = render_query_canonical(&rq, canon, sizeof canon);
	FZ_CHECK(n > 0 && (size_t)n == strlen(canon), "canonical: %d", n);
	/* The same request parses to the same canonical form. */
	FZ_CHECK(render_query_parse(&q, max_pixels, &rq2, err, sizeof err) == 0,
		 "second parse fails");
	FZ_CHECK(render_query_canonical(&rq2, canon2, sizeof canon2) == n &&
		     memcmp(canon, canon2, (size_t)n) == 0,
		 "canonical form not deterministic");
	FZ_CHECK(memchr(rq.volume, '\0', sizeof rq.volume), "volume name");
	FZ_CHECK(rq.format == QUERY_PNG ? rq.quality == 0
					: rq.quality >= 1 && rq.quality <= 100,
		 "quality %d", rq.quality);

	cb_render_params p;
	render_query_params(&rq, &p);
	FZ_CHECK(p.tf == &rq.tf, "tf not bound");
	/* The library's canonical form reads back to itself: each pair set
	 * with cb_render_params_set on the defaults gives the same text. */
	static char lib[8192], lib2[8192];
	static cb_tf tf_back;
	n = cb_render_params_format(&p, lib, sizeof lib);
	FZ_CHECK(n > 0, "library canonical: %d", n);
	cb_render_params back;
	cb_render_params_default(&back);
	for (char *save = NULL, *pair = strtok_r(lib, "&", &save); pair;
	     pair = strtok_r(NULL, "&", &save)) {
		char *eq = strchr(pair, '=');
		FZ_CHECK(eq, "pair without '=': %s", pair);
		*eq = '\0';
		cb_error be = {0};
		FZ_CHECK(cb_render_params_set(&back, &tf_back, pair, eq + 1,
					      &be) == CB_OK,
			 "canonical %s=%s refused: %s", pair, eq + 1,
			 be.message);
	}
	cb_render_params_format(&p, lib, sizeof lib);
	FZ_CHECK(cb_render_params_format(&back, lib2, sizeof lib2) == n &&
		     strcmp(lib, lib2) == 0,
		 "canonical form does not read back: '%s' -> '%s'", lib, lib2);
	cb_error e = {0};
	rc = cb_render_params_check(g_vol, &p, &e);
	if (rc == CB_OK) {
		int w = p.camera.width, h = p.camera.height;
		while (w > 16 || h > 16) {
			w = w > 1 ? (w + 1) / 2 : 1;
			h = h > 1 ? (h + 1) / 2 : 1;
		}
		p.task_tile = 5;
		rc = fz_render_all_equal(g_vol, p, w, h);
		FZ_CHECK(rc == CB_OK, "checked parameters do not render: %d",
			 rc);
	} else {
		FZ_CHECK(e.message[0], "check error %d without message", rc);
	}
	free(raw);
	return 0;
}
