# cuboid - cuboid-order volume render server.
#   make            build library, tools and server into build/
#   make run        install missing Debian packages, build, make volumes, start cuboidd
#   make cluster    the same with REPLICAS (3) cuboidd behind HAProxy (scripts/cluster.sh)
#   make test       install missing packages, build, run every test
#   make test-asan / test-tsan / valgrind / fuzz / check-all: see README.md
#   make mutate / mutate-fast: mutation testing (mk/mutate.mk)

CC      ?= cc
BUILD   ?= build
OPT     ?= -O2
SAN     ?=
CFLAGS_BASE = -std=c11 -g $(OPT) -Wall -Wextra -Werror -Wshadow -Wvla \
	-ffp-contract=off -fno-strict-aliasing -D_GNU_SOURCE -Iinclude -Isrc \
	$(SAN)
# -ffp-contract=off: no fused multiply-add behind our back. Every traversal
# must perform exactly the same float operations on a ray, so the compiler
# may not contract a*b+c differently in different loops.
CFLAGS  += $(CFLAGS_BASE)
# The one C++ file, src/load_dicom.cpp (GDCM is C++): the same warnings,
# GDCM's headers as system headers (their own warnings are not ours).
CXX     ?= g++
GDCM_INC = /usr/include/gdcm-3.0
CXXFLAGS += -std=c++17 -g $(OPT) -Wall -Wextra -Werror -Wshadow \
	-ffp-contract=off -fno-strict-aliasing -D_GNU_SOURCE -Iinclude -Isrc \
	-isystem $(GDCM_INC) $(SAN)
LDFLAGS += $(SAN)
PKGS     = libpng zlib
PKG_CFLAGS := $(shell pkg-config --cflags $(PKGS) libturbojpeg libcjson 2>/dev/null)
CFLAGS  += $(PKG_CFLAGS) -I/usr/include/nifti
LIB_LIBS = -lpng -lz -lturbojpeg -lniftiio -lznz -lteem -lcjson \
	-lgdcmMSFF -lgdcmDSED -lgdcmDICT -lgdcmCommon -lstdc++ -lpthread -lm
SRV_LIBS = -lmicrohttpd
TEST_LIBS = -lcmocka

LIB_SRC    := $(wildcard src/*.c) $(wildcard src/*.cpp)
SERVER_SRC := $(filter-out src/server/main.c,$(wildcard src/server/*.c))
LIB_OBJ    := $(patsubst %.cpp,$(BUILD)/obj/%.o,$(LIB_SRC:%.c=$(BUILD)/obj/%.o))
SERVER_OBJ := $(SERVER_SRC:%.c=$(BUILD)/obj/%.o)
TEST_SRC   := $(wildcard tests/test_*.c)
TEST_BIN   := $(TEST_SRC:tests/%.c=$(BUILD)/tests/%)
# Code several tests share (every tests/*.c that is not a test_*.c: the
# cuboidd harness), archived so that each test links only what it calls.
TEST_LIB_SRC := $(filter-out $(TEST_SRC),$(wildcard tests/*.c)) $(wildcard tests/*.cpp)
TEST_LIB_OBJ := $(patsubst %.cpp,$(BUILD)/obj/%.o,$(TEST_LIB_SRC:%.c=$(BUILD)/obj/%.o))
TOOLS      := $(BUILD)/cuboid-render $(BUILD)/cuboid-bench $(BUILD)/cuboid-phantom
SERVER_BIN := $(if $(wildcard src/server/main.c),$(BUILD)/cuboidd)
BENCH_BIN  := $(BUILD)/schedule
# cuboid-render --mpi (docs/SCALING.md): built where Open MPI's mpicc is,
# with the same flags (-ffp-contract=off); without it the rest builds.
MPICC   ?= $(shell command -v mpicc 2>/dev/null)
MPI_BIN := $(if $(MPICC),$(BUILD)/cuboid-render-mpi $(if $(SERVER_BIN),$(BUILD)/cuboidd-mpi))

.PHONY: all tools tests test run cluster deps volumes clean format lint gallery lib-libs
all: $(BUILD)/libcuboid.a $(TOOLS) $(MPI_BIN) $(SERVER_BIN) $(TEST_BIN) $(BENCH_BIN)
tools: $(TOOLS)
tests: $(TEST_BIN)

$(BUILD)/obj/%.o: %.c
	@mkdir -p $(dir $@)
	$(CC) $(CFLAGS) -MMD -MP -c $< -o $@

$(BUILD)/obj/%.o: %.cpp
	@mkdir -p $(dir $@)
	$(CXX) $(CXXFLAGS) -MMD -MP -c $< -o $@

$(BUILD)/libcuboid.a: $(LIB_OBJ)
	@rm -f $@
	ar rcs $@ $^

$(BUILD)/libcuboidd.a: $(SERVER_OBJ)
	@rm -f $@
	ar rcs $@ $^

$(BUILD)/cuboid-%: $(BUILD)/obj/src/bin/cuboid-%.o $(BUILD)/libcuboid.a
	$(CC) $(LDFLAGS) -o $@ $^ $(LIB_LIBS)

# Every file that includes <mpi.h> is compiled with $(MPICC): the tool,
# and src/mpi/ (the slab pipeline both MPI binaries share, and cuboidd's
# MPI render backend, the only server files that touch MPI).
MPI_SRC := $(wildcard src/mpi/*.c)
$(BUILD)/obj/src/bin/cuboid-render-mpi.o $(MPI_SRC:%.c=$(BUILD)/obj/%.o): $(BUILD)/obj/%.o: %.c
	@mkdir -p $(dir $@)
	$(MPICC) $(CFLAGS) -MMD -MP -c $< -o $@

$(BUILD)/cuboid-render-mpi: $(BUILD)/obj/src/bin/cuboid-render-mpi.o $(BUILD)/obj/src/mpi/slab_pipeline.o $(BUILD)/libcuboid.a
	$(MPICC) $(LDFLAGS) -o $@ $^ $(LIB_LIBS)

# cuboidd --mpi: cuboidd execs this sibling (src/server/main.c), the
# server objects with main.c built as CUBOIDD_MPI and the MPI backend.
$(BUILD)/obj/src/server/main-mpi.o: src/server/main.c
	@mkdir -p $(dir $@)
	$(CC) $(CFLAGS) -DCUBOIDD_MPI -MMD -MP -c $< -o $@

MPI_SERVER_OBJ := $(patsubst %.c,$(BUILD)/obj/%.o,$(wildcard src/mpi/server_mpi*.c))
$(BUILD)/cuboidd-mpi: $(BUILD)/obj/src/server/main-mpi.o $(MPI_SERVER_OBJ) $(BUILD)/obj/src/mpi/slab_pipeline.o $(BUILD)/libcuboidd.a $(BUILD)/libcuboid.a
	$(MPICC) $(LDFLAGS) -o $@ $^ $(SRV_LIBS) $(LIB_LIBS)

# bench/schedule.c: the thread speed-up a frame's task split allows
# (docs/BENCHMARKS.md, section 6).
$(BUILD)/schedule: $(BUILD)/obj/bench/schedule.o $(BUILD)/libcuboid.a
	$(CC) $(LDFLAGS) -o $@ $^ $(LIB_LIBS)

$(BUILD)/cuboidd: $(BUILD)/obj/src/server/main.o $(BUILD)/libcuboidd.a $(BUILD)/libcuboid.a
	$(CC) $(LDFLAGS) -o $@ $^ $(SRV_LIBS) $(LIB_LIBS)

$(BUILD)/libcuboidtest.a: $(TEST_LIB_OBJ)
	@rm -f $@
	ar rcs $@ $^

$(BUILD)/tests/%: $(BUILD)/obj/tests/%.o $(BUILD)/libcuboidtest.a $(if $(SERVER_OBJ),$(BUILD)/libcuboidd.a) $(BUILD)/libcuboid.a
	@mkdir -p $(dir $@)
	$(CC) $(LDFLAGS) -o $@ $^ $(TEST_LIBS) $(SRV_LIBS) $(LIB_LIBS)

deps:
	@scripts/deps.sh

volumes: $(BUILD)/cuboid-render
	@scripts/make-volumes.sh

# The one test command (README): set-up, build, every test.
test: deps
	@$(MAKE) --no-print-directory all
	@scripts/run-tests.sh $(BUILD)

# The README's pictures (docs/img), from the real MRI ch2.
gallery: deps
	@$(MAKE) --no-print-directory all
	@scripts/make-gallery.sh

run: deps
	@$(MAKE) --no-print-directory all
	@scripts/make-volumes.sh
	@scripts/run-server.sh $(BUILD)

# REPLICAS cuboidd behind HAProxy on loopback (docs/SCALING.md); flags
# for every replica in CLUSTER_FLAGS. Ctrl-C stops them all.
REPLICAS ?= 3
cluster: deps
	@$(MAKE) --no-print-directory all
	@scripts/make-volumes.sh
	@scripts/cluster.sh $(REPLICAS) $(CLUSTER_FLAGS)

format:
	clang-format -i include/*.h src/*.c src/*.cpp src/*.h src/bin/*.c src/server/*.c src/server/*.h src/mpi/*.c src/mpi/*.h tests/*.c tests/*.cpp tests/*.h bench/schedule.c 2>/dev/null || true

# cppcheck, then the naming rule on the built library (docs/DESIGN.md,
# "Layering"): every global cb_ symbol declared in include/, cb__ in src/;
# then that every mutant of tests/mutants.txt still finds its snippet, so
# a change that moves one fails here rather than retiring it silently.
lint: $(BUILD)/libcuboid.a
	cppcheck --quiet --error-exitcode=1 --enable=warning,performance,portability \
		--inline-suppr --suppress=missingIncludeSystem -Iinclude -Isrc src tests \
		bench/schedule.c
	@scripts/check-symbols.sh $(BUILD)/libcuboid.a
	@scripts/mutate.sh -c

clean:
	rm -rf $(BUILD)

-include $(wildcard $(BUILD)/obj/*/*.d $(BUILD)/obj/*/*/*.d)

# Extra targets (sanitizers, valgrind, fuzzing): one file each under mk/.
-include $(wildcard mk/*.mk)

# The libraries a program linked against libcuboid.a needs (one list:
# bench/peers/run.sh links its volume dumper with them).
lib-libs:
	@echo $(LIB_LIBS)
