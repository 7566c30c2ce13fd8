/*
 * fuzz_common.h - what the libFuzzer targets in tests/fuzz/ share: a private
 * scratch directory (on tmpfs when there is one), writing an input there
 * under a given name, a check macro that crashes loudly (so libFuzzer
 * records the input), and a small finished volume for render checks.
 *
 * Header-only (static functions): each target is one translation unit.
 */
#ifndef CUBOID_FUZZ_COMMON_H
#define CUBOID_FUZZ_COMMON_H

#include "cuboid.h"

#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <dirent.h>
#include <unistd.h>

/* The input being replayed, when a test (not libFuzzer) runs a harness:
 * failed checks name it. */
static const char *fz_input_name;

/* A violated property: print it and abort, which libFuzzer (and ASan)
 * turn into a crash report with the input saved. */
#define FZ_CHECK(cond, ...)                                                    \
	do {                                                                   \
		if (!(cond)) {                                                 \
			fprintf(                                               \
			    stderr,                                            \
			    "fuzz check failed at %s:%d%s%s: %s: ", __FILE__,  \
			    __LINE__, fz_input_name ? " on " : "",             \
			    fz_input_name ? fz_input_name : "", #cond);        \
			fprintf(stderr, __VA_ARGS__);                          \
			fputc('\n', stderr);                                   \
			abort();                                               \
		}                                                              \
	} while (0)

static char fz_dir_path[256];

static inline void fz_cleanup(void)
{
	if (!fz_dir_path[0])
		return;
	DIR *d = opendir(fz_dir_path);
	if (d) {
		struct dirent *e;
		char p[512];
		while ((e = readdir(d)))
			if (e->d_name[0] != '.' ||
			    (e->d_name[1] && e->d_name[1] != '.')) {
				snprintf(p, sizeof p, "%s/%s", fz_dir_path,
					 e->d_name);
				unlink(p);
			}
		closedir(d);
	}
	rmdir(fz_dir_path);
	fz_dir_path[0] = '\0';
}

/* The scratch directory: /dev/shm (tmpfs: no disk I/O per input) when it
 * is writable, else $TMPDIR or /tmp. Removed at exit. */
static inline const char *fz_dir(void)
{
	if (fz_dir_path[0])
		return fz_dir_path;
	const char *base = access("/dev/shm", W_OK) == 0 ? "/dev/shm" : NULL;
	if (!base)
		base = getenv("TMPDIR");
	if (!base || !*base)
		base = "/tmp";
	snprintf(fz_dir_path, sizeof fz_dir_path, "%s/cuboid-fuzz-XXXXXX",
		 base);
	if (!mkdtemp(fz_dir_path)) {
		perror("fuzz: mkdtemp");
		abort();
	}
	atexit(fz_cleanup);
	return fz_dir_path;
}

/* Writes n bytes to name in the scratch directory (replacing it); the
 * path goes to path. */
static inline void fz_write(const char *name, const void *data, size_t n,
			    char *path, size_t pathlen)
{
	snprintf(path, pathlen, "%s/%s", fz_dir(), name);
	FILE *f = fopen(path, "wb");
	if (!f || (n && fwrite(data, 1, n, f) != n) || fclose(f) != 0) {
		perror(path);
		abort();
	}
}

/* Removes name from the scratch directory, if it is there. */
static inline void fz_remove(const char *name)
{
	char path[512];
	snprintf(path, sizeof path, "%s/%s", fz_dir(), name);
	unlink(path);
}

/* A copy of data as a NUL-terminated string (an embedded NUL ends it, as
 * it would for any C caller). Free with free(). */
static inline char *fz_string(const uint8_t *data, size_t n)
{
	char *s = malloc(n + 1);
	if (!s)
		abort();
	memcpy(s, data, n);
	s[n] = '\0';
	return s;
}

/*
 * Renders vol at w x h with every algorithm and every sample loop the CPU
 * runs (scalar, AVX2, AVX-512) and checks the library's promise that all
 * of them give the same bytes. Returns the cb_render result of the first
 * (scalar pixel order) render.
 */
static inline int fz_render_all_equal(const cb_volume *vol, cb_render_params p,
				      int w, int h)
{
	const size_t bytes = (size_t)w * (size_t)h * 3;
	uint8_t *ref = malloc(bytes), *img = malloc(bytes);
	if (!ref || !img)
		abort();
	p.camera.width = w;
	p.camera.height = h;
	cb_error err = {0};
	p.algo = CB_ALGO_PIXEL;
	p.isa = CB_ISA_SCALAR;
	int rc = cb_render(vol, &p, NULL, ref, NULL, &err);
	if (rc == CB_OK) {
		static const struct {
			cb_algo algo;
			cb_isa isa;
		} runs[] = {{CB_ALGO_PIXEL, CB_ISA_AVX2},
			    {CB_ALGO_TILED, CB_ISA_AVX2},
			    {CB_ALGO_CUBOID, CB_ISA_AVX2},
			    {CB_ALGO_PIXEL, CB_ISA_AVX512},
			    {CB_ALGO_TILED, CB_ISA_AVX512},
			    {CB_ALGO_CUBOID, CB_ISA_AVX512},
			    {CB_ALGO_CUBOID, CB_ISA_SCALAR}};
		for (size_t i = 0; i < sizeof runs / sizeof runs[0]; i++) {
			if (!cb_isa_available(runs[i].isa))
				continue;
			p.algo = runs[i].algo;
			p.isa = runs[i].isa;
			/* skipping on and off alternately, whatever auto
			 * would decide for this volume and interpolation */
			p.skip = (int)(i & 1);
			cb_error e2 = {0};
			int rc2 = cb_render(vol, &p, NULL, img, NULL, &e2);
			FZ_CHECK(rc2 == CB_OK,
				 "%s %s fails (%d: %s) where "
				 "pixel order renders",
				 cb_algo_name(p.algo), cb_isa_name(p.isa), rc2,
				 e2.message);
			size_t diff = 0;
			while (diff < bytes && img[diff] == ref[diff])
				diff++;
			FZ_CHECK(diff == bytes,
				 "%s %s differs from scalar pixel order at "
				 "byte %zu (pixel %zu of %dx%d)",
				 cb_algo_name(p.algo), cb_isa_name(p.isa), diff,
				 diff / 3, w, h);
		}
	} else {
		FZ_CHECK(err.message[0] != '\0',
			 "render error %d without "
			 "a message",
			 rc);
	}
	free(ref);
	free(img);
	return rc;
}

#endif /* CUBOID_FUZZ_COMMON_H */
