# mk/check.mk - sanitizer, valgrind and fuzzing targets (docs/RELIABILITY.md).
#
#   make test-asan   the whole suite (cmocka + tests/e2e) built with ASan and
#                    UBSan into build-asan/, leak checking on
#   make test-tsan   the whole suite built with TSan into build-tsan/
#   make valgrind    every cmocka test binary of $(BUILD) under memcheck, then
#                    tests/e2e/server-valgrind.sh (a request mix against
#                    cuboidd under memcheck)
#   make fuzz        libFuzzer targets (clang) in build-fuzz/, each run for
#                    FUZZ_SECONDS (60) from tests/fuzz/corpus/<target>/
#   make check-all   test + test-asan + test-tsan + valgrind + mutate-fast
#                    (mk/mutate.mk; not fuzz, not the full mutate)
#
# Each sanitizer build is a separate build directory, made by re-running this
# Makefile with BUILD, OPT and SAN set (SAN goes to compile and link), so the
# rules are the ones `make` uses; nothing here changes the default build.

ASAN_BUILD ?= build-asan
TSAN_BUILD ?= build-tsan
FUZZ_BUILD ?= build-fuzz
FUZZ_CC ?= clang
FUZZ_SECONDS ?= 60
# Empty: every tests/fuzz/fuzz_*.c. Or a list of names: FUZZ_TARGETS="fuzz_tf".
FUZZ_TARGETS ?=

# UBSan: -fsanitize=undefined, plus float-cast-overflow (GCC leaves it out of
# "undefined"; a NaN or huge double converted to int is UB the camera and
# ray code could hit). Nothing recovers: the first report fails the test.
ASAN_SAN = -fsanitize=address,undefined,float-cast-overflow \
	-fno-omit-frame-pointer -fno-sanitize-recover=all
TSAN_SAN = -fsanitize=thread
FUZZ_SAN = -fsanitize=fuzzer-no-link,address,undefined \
	-fno-omit-frame-pointer -fno-sanitize-recover=all

# halt_on_error: the first report ends the process with a failure, so a test
# cannot pass over it. detect_leaks: LeakSanitizer at every exit (also of the
# cuboidd processes the tests start: a leak fails their clean-exit checks).
# CUBOID_SANITIZER tells the tests which runtime they are under, so that a
# test can skip what cannot work there (valgrind on a sanitized binary) or
# allow for the slowdown (TSan renders ~30x slower): see docs/RELIABILITY.md.
ASAN_ENV = CUBOID_SANITIZER=address ASAN_OPTIONS=detect_leaks=1:halt_on_error=1:abort_on_error=0:detect_stack_use_after_return=1:strict_string_checks=1:check_initialization_order=1:strict_init_order=1$${ASAN_OPTIONS:+:$$ASAN_OPTIONS} \
	UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1$${UBSAN_OPTIONS:+:$$UBSAN_OPTIONS}
TSAN_ENV = CUBOID_SANITIZER=thread TSAN_OPTIONS=halt_on_error=1:second_deadlock_stack=1$${TSAN_OPTIONS:+:$$TSAN_OPTIONS}

VALGRIND_FLAGS ?= --leak-check=full --error-exitcode=1 --errors-for-leak-kinds=definite,indirect,possible --num-callers=30

.PHONY: test-asan test-tsan valgrind valgrind-unit valgrind-server fuzz \
	fuzz-build check-all _fuzz-bins

# The browser test (tests/e2e/browser.sh) installs playwright-core into
# $BUILD/e2e with npm ci; a sanitizer build copies it from build/e2e when that
# has it for the same package-lock.json (browser.sh skips npm ci then).
define seed_e2e
	@if [ -d build/e2e/node_modules ] && [ ! -d $(1)/e2e/node_modules ]; then \
		mkdir -p $(1)/e2e && cp -a build/e2e/node_modules $(1)/e2e/; fi
endef

test-asan: deps
	@$(MAKE) --no-print-directory BUILD=$(ASAN_BUILD) OPT=-O1 SAN="$(ASAN_SAN)" all
	$(call seed_e2e,$(ASAN_BUILD))
	@$(ASAN_ENV) scripts/run-tests.sh $(ASAN_BUILD)

test-tsan: deps
	@$(MAKE) --no-print-directory BUILD=$(TSAN_BUILD) OPT=-O1 SAN="$(TSAN_SAN)" all
	$(call seed_e2e,$(TSAN_BUILD))
	@$(TSAN_ENV) scripts/run-tests.sh $(TSAN_BUILD)

# Memcheck on the default build (-O2 -g): what runs in production.
valgrind: valgrind-unit valgrind-server

valgrind-unit: deps
	@$(MAKE) --no-print-directory all
	@VALGRIND_FLAGS="$(VALGRIND_FLAGS)" scripts/check-valgrind.sh $(BUILD)

# The request mix against cuboidd is tests/e2e/server-valgrind.sh (its own
# memcheck flags); it also runs in `make test`.
valgrind-server: deps
	@$(MAKE) --no-print-directory all
	@BUILD=$(BUILD) tests/e2e/server-valgrind.sh

# Every part runs even when an earlier one fails; the failed ones are named
# at the end and make the target fail.
check-all: test
	@failed=""; for t in test-asan test-tsan valgrind mutate-fast; do \
		$(MAKE) --no-print-directory $$t || failed="$$failed $$t"; \
	done; \
	if [ -n "$$failed" ]; then echo "check-all: failed:$$failed"; exit 1; fi; \
	echo "check-all: test, test-asan, test-tsan, valgrind and mutate-fast passed"

# ---- fuzzing ---------------------------------------------------------------

# The library is rebuilt with clang and the fuzzer's coverage
# instrumentation; each tests/fuzz/fuzz_X.c links with libFuzzer's main into
# $(FUZZ_BUILD)/fuzz/fuzz_X. Only fuzz_query needs server code, and only the
# two pure files it tests: the rest of src/server stays out of the fuzz build
# (and cannot break it).
FUZZ_SRC := $(wildcard tests/fuzz/fuzz_*.c)
FUZZ_BIN := $(FUZZ_SRC:tests/fuzz/%.c=$(BUILD)/fuzz/%)
FUZZ_QUERY_OBJ := $(BUILD)/obj/src/server/query.o $(BUILD)/obj/src/server/http_util.o

fuzz-build:
	@$(MAKE) --no-print-directory BUILD=$(FUZZ_BUILD) CC=$(FUZZ_CC) OPT=-O1 \
		SAN="$(FUZZ_SAN)" _fuzz-bins

fuzz: fuzz-build
	@scripts/check-fuzz.sh $(FUZZ_BUILD) $(FUZZ_SECONDS) $(FUZZ_TARGETS)

# Internal: only meaningful with the BUILD/CC/SAN of fuzz-build.
_fuzz-bins: $(FUZZ_BIN)

$(BUILD)/fuzz/fuzz_query: $(FUZZ_QUERY_OBJ)

$(BUILD)/fuzz/%: $(BUILD)/obj/tests/fuzz/%.o $(BUILD)/libcuboid.a
	@mkdir -p $(dir $@)
	$(CC) $(LDFLAGS) -fsanitize=fuzzer -o $@ $(filter %.o,$^) $(BUILD)/libcuboid.a $(LIB_LIBS)

.PRECIOUS: $(BUILD)/obj/tests/fuzz/%.o
