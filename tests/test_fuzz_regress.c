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
 * $CUBOID_FUZZ_DIR overrides the tests/fuzz location. Both must be there:
 * a replay of nothing is a failure, not a pass.
 *
 * tests/fuzz/regress/EXPECTED says, for every regression input, what its
 * finding's fix promises beyond the harness's properties: "refused CODE
 * fragment" (the loader refuses it with CB_E_CODE and a message holding
 * fragment) or "loads" (the loader accepts it), checked by loading the
 * file the harness just wrote; or "checked" (the harness's properties
 * are the whole promise). An input without a line, or a line without an
 * input, fails the test.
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

/* Each target, and for loader targets the file in fz_dir() that its
 * harness writes and loads (NULL: none of a fixed name). */
static const struct {
	const char *name;
	fz_fn fn;
	const char *loads;
} targets[] = {
    {"fuzz_tf", fz_one_tf, NULL},
    {"fuzz_rawname", fz_one_rawname, NULL},
    {"fuzz_query", fz_one_query, NULL},
    {"fuzz_load_raw", fz_one_load_raw, NULL},
    {"fuzz_load_nii", fz_one_load_nii, "v.nii"},
    {"fuzz_load_niigz", fz_one_load_niigz, "v.nii.gz"},
    {"fuzz_load_nrrd", fz_one_load_nrrd, "v.nrrd"},
    {"fuzz_load_nhdr", fz_one_load_nhdr, "v.nhdr"},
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

/* What tests/fuzz/regress/EXPECTED promises for one input. */
typedef struct expectation {
	char input[160]; /* target/file */
	char outcome[16];
	int code;
	char fragment[200];
	int seen;
} expectation;

typedef struct expectations {
	expectation e[64];
	int n;
} expectations;

static int code_of(const char *name)
{
	static const struct {
		const char *name;
		int code;
	} codes[] = {{"INVALID", CB_E_INVALID},
		     {"NOMEM", CB_E_NOMEM},
		     {"IO", CB_E_IO},
		     {"FORMAT", CB_E_FORMAT},
		     {"TOO_LARGE", CB_E_TOO_LARGE}};
	for (size_t i = 0; i < sizeof codes / sizeof codes[0]; i++)
		if (strcmp(name, codes[i].name) == 0)
			return codes[i].code;
	fail_msg("EXPECTED: unknown error code %s", name);
	return 0;
}

static void read_expectations(expectations *ex)
{
	char path[1200];
	snprintf(path, sizeof path, "%s/regress/EXPECTED", fuzz_dir());
	FILE *f = fopen(path, "r");
	if (!f) {
		fail_msg("cannot open %s: %s", path, strerror(errno));
		return;
	}
	char line[512];
	ex->n = 0;
	while (fgets(line, sizeof line, f)) {
		line[strcspn(line, "\n")] = '\0';
		if (line[0] == '#' || line[0] == '\0')
			continue;
		assert_true(ex->n < (int)(sizeof ex->e / sizeof ex->e[0]));
		expectation *e = &ex->e[ex->n++];
		memset(e, 0, sizeof *e);
		char code[32] = "";
		int used = 0;
		if (sscanf(line, "%159s %15s%n", e->input, e->outcome, &used) <
		    2)
			fail_msg("%s: not \"target/input outcome ...\": %s",
				 path, line);
		if (strcmp(e->outcome, "refused") == 0) {
			int more = 0;
			if (sscanf(line + used, " %31s %n", code, &more) < 1)
				fail_msg("%s: refused without a code: %s", path,
					 line);
			e->code = code_of(code);
			snprintf(e->fragment, sizeof e->fragment, "%s",
				 line + used + more);
			if (!e->fragment[0])
				fail_msg("%s: refused without a message "
					 "fragment: %s",
					 path, line);
		} else if (strcmp(e->outcome, "loads") != 0 &&
			   strcmp(e->outcome, "checked") != 0) {
			fail_msg("%s: outcome '%s' is not refused, loads or "
				 "checked",
				 path, e->outcome);
		}
	}
	fclose(f);
}

static expectation *find_expectation(expectations *ex, const char *target,
				     const char *file)
{
	char key[400];
	snprintf(key, sizeof key, "%s/%s", target, file);
	for (int i = 0; i < ex->n; i++)
		if (strcmp(ex->e[i].input, key) == 0)
			return &ex->e[i];
	fail_msg("tests/fuzz/regress/EXPECTED has no line for %s: say what "
		 "its finding's fix promises",
		 key);
	return NULL;
}

/* The input the harness of target t just ran: what EXPECTED says. */
static void check_expectation(size_t t, expectation *e)
{
	e->seen++;
	if (strcmp(e->outcome, "checked") == 0)
		return;
	if (!targets[t].loads)
		fail_msg("%s: %s needs a loader target with a fixed file name",
			 e->input, e->outcome);
	char path[600];
	snprintf(path, sizeof path, "%s/%s", fz_dir(), targets[t].loads);
	cb_volume *v = NULL;
	cb_error err = {0};
	const int rc = cb_volume_load(path, NULL, &v, &err);
	cb_volume_free(v);
	if (strcmp(e->outcome, "loads") == 0) {
		if (rc != CB_OK)
			fail_msg("%s: refused (%d: %s), should load", e->input,
				 rc, err.message);
		return;
	}
	if (rc != e->code || !strstr(err.message, e->fragment) ||
	    !strstr(err.message, targets[t].loads))
		fail_msg("%s: got %d '%s', want %d with '%s' naming the file",
			 e->input, rc, err.message, e->code, e->fragment);
}

/* Runs every file of <fuzz dir>/<sub>/<target>/ through its harness, and
 * through its expectation in ex when ex is not NULL; returns the number
 * of inputs run. must_exist: every target has a directory. */
static int replay(const char *sub, int must_exist, expectations *ex)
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
				if (ex)
					check_expectation(
					    t, find_expectation(
						   ex, targets[t].name,
						   ents[i]->d_name));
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
	int n = replay("corpus", 1, NULL);
	print_message("%d seed inputs replayed\n", n);
	assert_true(n >= (int)NTARGETS);
}

/* Every input a fuzzer failed on, and what its fix promises. Targets
 * without findings have no directory; the regress directory itself and
 * EXPECTED must be there, and every line of it must have been replayed. */
static void test_regress_replay(void **state)
{
	(void)state;
	char dir[1200];
	snprintf(dir, sizeof dir, "%s/regress", fuzz_dir());
	struct stat st;
	if (stat(dir, &st) != 0 || !S_ISDIR(st.st_mode))
		fail_msg("no regression corpus at %s", dir);
	expectations *ex = calloc(1, sizeof *ex);
	assert_non_null(ex);
	read_expectations(ex);
	int n = replay("regress", 0, ex);
	print_message("%d regression inputs replayed, %d expectations\n", n,
		      ex->n);
	for (int i = 0; i < ex->n; i++)
		if (ex->e[i].seen != 1)
			fail_msg("EXPECTED names %s, which was replayed %d "
				 "times (a missing or moved input?)",
				 ex->e[i].input, ex->e[i].seen);
	assert_int_equal(n, ex->n);
	assert_true(n > 0);
	free(ex);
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
