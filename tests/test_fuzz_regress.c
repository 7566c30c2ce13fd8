/*
 * test_fuzz_regress.c - every input the fuzzers (tests/fuzz/) ever failed
 * on, replayed through the same harness, plus the committed seed corpora
 * as a smoke test of the harnesses themselves.
 *
 * The harness of each target is compiled in here (its entry point renamed),
 * so a replay checks exactly what the fuzzer checked: no crash, no
 * sanitizer report (under `make test-asan`), every property of the target
 * (errors named and leak-free, loaded volumes sane and rendering the same
 * bytes with every algorithm, parsers' outputs within their grammar).
 * A failed property aborts, which cmocka reports as a failed test.
 *
 * Inputs: tests/fuzz/regress/<target>/<finding>-<what> (one file each;
 * docs/RELIABILITY.md lists the findings) and tests/fuzz/corpus/<target>/.
 * $CUBOID_FUZZ_DIR overrides the tests/fuzz location.
 *
 * The known-finding filters of the harnesses are off here
 * (CUBOID_FUZZ_ALL=1): a regression input must run even while its bug is
 * open. An open finding therefore shows wherever it is observable: F3 (a
 * leak inside teem) fails this test under LeakSanitizer and valgrind only.
 */
#include <setjmp.h>
#include <stdarg.h>
#include <stddef.h>
#include <stdint.h>

#include <cmocka.h>

#include <dirent.h>
#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/stat.h>

/* Each harness, its libFuzzer entry points renamed. */
#define LLVMFuzzerTestOneInput fz_one_tf
#include "fuzz/fuzz_tf.c"
#undef LLVMFuzzerTestOneInput
#define LLVMFuzzerTestOneInput fz_one_rawname
#include "fuzz/fuzz_rawname.c"
#undef LLVMFuzzerTestOneInput
#define LLVMFuzzerTestOneInput fz_one_query
#define LLVMFuzzerInitialize fz_init_query
#include "fuzz/fuzz_query.c"
#undef LLVMFuzzerTestOneInput
#undef LLVMFuzzerInitialize
#define LLVMFuzzerTestOneInput fz_one_load_raw
#include "fuzz/fuzz_load_raw.c"
#undef LLVMFuzzerTestOneInput
#define LLVMFuzzerTestOneInput fz_one_load_nii
#include "fuzz/fuzz_load_nii.c"
#undef LLVMFuzzerTestOneInput
#define LLVMFuzzerTestOneInput fz_one_load_niigz
#include "fuzz/fuzz_load_niigz.c"
#undef LLVMFuzzerTestOneInput
#define LLVMFuzzerTestOneInput fz_one_load_nrrd
#include "fuzz/fuzz_load_nrrd.c"
#undef LLVMFuzzerTestOneInput
#define LLVMFuzzerTestOneInput fz_one_load_nhdr
#include "fuzz/fuzz_load_nhdr.c"
#undef LLVMFuzzerTestOneInput

typedef int (*fz_fn)(const uint8_t *data, size_t size);

static const struct {
	const char *name;
	fz_fn fn;
} targets[] = {
    {"fuzz_tf", fz_one_tf},
    {"fuzz_rawname", fz_one_rawname},
    {"fuzz_query", fz_one_query},
    {"fuzz_load_raw", fz_one_load_raw},
    {"fuzz_load_nii", fz_one_load_nii},
    {"fuzz_load_niigz", fz_one_load_niigz},
    {"fuzz_load_nrrd", fz_one_load_nrrd},
    {"fuzz_load_nhdr", fz_one_load_nhdr},
};
#define NTARGETS (sizeof targets / sizeof targets[0])

static const char *fuzz_dir(void)
{
	static char dir[1024];
	const char *env = getenv("CUBOID_FUZZ_DIR");
	if (env && *env)
		return env;
	/* Next to this source file: __FILE__ is relative to the directory
	 * make ran in (the repository root), or absolute. */
	const char *file = __FILE__;
	const char *slash = strrchr(file, '/');
	snprintf(dir, sizeof dir, "%.*s/fuzz", slash ? (int)(slash - file) : 1,
		 slash ? file : ".");
	return dir;
}

static uint8_t *read_all(const char *path, size_t *size)
{
	FILE *f = fopen(path, "rb");
	*size = 0;
	if (!f) {
		fail_msg("cannot open %s: %s", path, strerror(errno));
		return NULL;
	}
	size_t cap = 4096, n = 0;
	uint8_t *buf = malloc(cap);
	assert_non_null(buf);
	size_t got;
	while ((got = fread(buf + n, 1, cap - n, f)) > 0) {
		n += got;
		if (n == cap) {
			cap *= 2;
			uint8_t *bigger = realloc(buf, cap);
			if (!bigger)
				free(buf);
			assert_non_null(bigger);
			buf = bigger;
		}
	}
	fclose(f);
	*size = n;
	return buf;
}

static int by_name(const struct dirent **a, const struct dirent **b)
{
	return strcmp((*a)->d_name, (*b)->d_name);
}

/* Runs every file of <fuzz dir>/<sub>/<target>/ through its harness;
 * returns the number of inputs run. */
static int replay(const char *sub, int must_exist)
{
	const char *v = getenv("CUBOID_FUZZ_VERBOSE");
	const int verbose = v && *v == '1';
	int total = 0;
	for (size_t t = 0; t < NTARGETS; t++) {
		char dir[1200];
		snprintf(dir, sizeof dir, "%s/%s/%s", fuzz_dir(), sub,
			 targets[t].name);
		struct dirent **ents;
		int n = scandir(dir, &ents, NULL, by_name);
		if (n < 0) {
			if (must_exist)
				fail_msg("cannot read %s: %s", dir,
					 strerror(errno));
			continue;
		}
		for (int i = 0; i < n; i++) {
			char path[1500];
			snprintf(path, sizeof path, "%s/%s", dir,
				 ents[i]->d_name);
			struct stat st;
			if (ents[i]->d_name[0] != '.' && stat(path, &st) == 0 &&
			    S_ISREG(st.st_mode)) {
				size_t size;
				uint8_t *data = read_all(path, &size);
				/* A failed check prints this name; with
				 * CUBOID_FUZZ_VERBOSE=1 every input is
				 * named first (for sanitizer reports). */
				fz_input_name = path;
				if (verbose)
					fprintf(stderr, "replay %s\n", path);
				targets[t].fn(data, size);
				fz_input_name = NULL;
				free(data);
				total++;
			}
			free(ents[i]);
		}
		free(ents);
	}
	return total;
}

/* The seeds: each harness runs, and accepts its own seeds. */
static void test_corpus_replay(void **state)
{
	(void)state;
	int n = replay("corpus", 1);
	print_message("%d seed inputs replayed\n", n);
	assert_true(n >= (int)NTARGETS);
}

/* Every input a fuzzer failed on. */
static void test_regress_replay(void **state)
{
	(void)state;
	int n = replay("regress", 0);
	print_message("%d regression inputs replayed\n", n);
}

static int setup(void **state)
{
	(void)state;
	setenv("CUBOID_FUZZ_ALL", "1", 1);
	return fz_init_query(NULL, NULL);
}

int main(void)
{
	const struct CMUnitTest tests[] = {
	    cmocka_unit_test(test_corpus_replay),
	    cmocka_unit_test(test_regress_replay),
	};
	return cmocka_run_group_tests(tests, setup, NULL);
}
