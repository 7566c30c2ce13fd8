/*
 * fuzz_rawname.c - the name parsers: cb_raw_name_parse (the Open SciVis
 * name_XxYxZ_type.raw convention), cb_volume_display_name at several
 * output sizes, and for inputs starting "phantom:" the phantom spec of
 * cb_volume_load (with a 1 MiB budget). The input is the path.
 */
#include "../failing_alloc.h"
#include "fuzz_common.h"

static void check_display(const char *path, const cb_raw_name *rn, int ok)
{
	static const size_t sizes[] = {0, 1, 2, 5, 16, 127, 128, 300};
	for (size_t i = 0; i < sizeof sizes / sizeof sizes[0]; i++) {
		const size_t n = sizes[i];
		char out[320];
		memset(out, 0x5a, sizeof out);
		cb_volume_display_name(path, out, n);
		for (size_t k = n; k < sizeof out; k++)
			FZ_CHECK(out[k] == 0x5a,
				 "display name wrote byte %zu of %zu", k, n);
		if (n == 0)
			continue;
		FZ_CHECK(memchr(out, '\0', n) != NULL,
			 "display name not terminated within %zu bytes", n);
		/* A raw name displays as its name part (phantom specs have
		 * their own rule). */
		if (ok && n == 300 && strlen(rn->name) < sizeof rn->name - 1 &&
		    strncmp(path, "phantom:", 8) != 0)
			FZ_CHECK(strcmp(out, rn->name) == 0,
				 "display name '%s', raw name '%s'", out,
				 rn->name);
	}
	cb_volume_display_name(path, NULL, 16);
}

int LLVMFuzzerTestOneInput(const uint8_t *data, size_t size)
{
	char *path = fz_string(data, size);
	cb_raw_name rn;
	cb_error err = {0};
	int rc = cb_raw_name_parse(path, &rn, &err);
	if (rc == CB_OK) {
		for (int a = 0; a < 3; a++)
			FZ_CHECK(rn.dims[a] >= 1 && rn.dims[a] <= CB_MAX_DIM,
				 "dims[%d] = %d", a, rn.dims[a]);
		FZ_CHECK((unsigned)rn.type <= CB_TYPE_FLOAT32, "type %d",
			 (int)rn.type);
		FZ_CHECK(memchr(rn.name, '\0', sizeof rn.name) != NULL,
			 "name not terminated");
		FZ_CHECK(rn.name[0] != '\0', "empty name");
	} else {
		FZ_CHECK(rc == CB_E_INVALID || rc == CB_E_TOO_LARGE, "code %d",
			 rc);
		FZ_CHECK(err.message[0] != '\0', "no message");
	}
	check_display(path, &rn, rc == CB_OK);

	if (strncmp(path, "phantom:", 8) == 0) {
		failing_allocator fa;
		failing_allocator_init(&fa, -1);
		cb_load_options o;
		cb_load_options_default(&o);
		o.max_bytes = 1 << 20;
		o.alloc = &fa.base;
		cb_volume *v = (cb_volume *)&o;
		cb_error e = {0};
		rc = cb_volume_load(path, &o, &v, &e);
		if (rc == CB_OK) {
			FZ_CHECK(v && v->dims[0] == v->dims[1] &&
				     v->dims[1] == v->dims[2],
				 "phantom not cubic");
			cb_volume_free(v);
		} else {
			FZ_CHECK(v == NULL && e.message[0], "error %d", rc);
		}
		FZ_CHECK(fa.live == 0, "%ld allocations left", fa.live);
	}
	free(path);
	return 0;
}
