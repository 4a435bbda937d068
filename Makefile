# terrafe — the two commands: `make demo` and `make test`. Both install missing
# Debian packages (scripts/install-deps), configure and build first.
#
#   make demo           build, then `terrafe reproduce --preset quick` (report in out/demo/report.md)
#   make test           build, then run the whole test suite (ctest)
#   make build          configure + build (Release) into build/
#   make bench          build, then run the benchmarks (results in out/bench/)
#   make test-sanitize  ASan + UBSan build in build-sanitize/, then the whole suite
#   make fuzz           clang + libFuzzer build in build-fuzz/, then every harness of fuzz/ for
#                       FUZZ_SECONDS (default 60) each, all at once; findings in build-fuzz/fuzz/campaign/
#   make clean          remove build directories

BUILD_DIR    ?= build
SANITIZE_DIR ?= build-sanitize
BUILD_TYPE   ?= Release
JOBS         ?= $(shell nproc)
DEMO_OUT     ?= out/demo
DEMO_ARGS    ?=
TERRAFE      := $(BUILD_DIR)/apps/terrafe/terrafe
CMAKE_ARGS   ?=
FUZZ_DIR     ?= build-fuzz
FUZZ_SECONDS ?= 60

.PHONY: all deps configure build test demo bench test-sanitize fuzz fuzz-build test-fuzz clean

all: build

deps:
	@scripts/install-deps

configure: deps
	@cmake -S . -B $(BUILD_DIR) -G Ninja -DCMAKE_BUILD_TYPE=$(BUILD_TYPE) $(CMAKE_ARGS) >/dev/null

build: configure
	@cmake --build $(BUILD_DIR) -j$(JOBS)

test: build
	@ctest --test-dir $(BUILD_DIR) --output-on-failure -j$(JOBS)
	@$(MAKE) --no-print-directory test-fuzz

demo: build
	@scripts/demo "$(TERRAFE)" "$(DEMO_OUT)" $(DEMO_ARGS)

bench: build
	@scripts/run-benchmarks "$(BUILD_DIR)" out/bench

test-sanitize: deps
	@cmake -S . -B $(SANITIZE_DIR) -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo -DTERRAFE_SANITIZE=ON \
	  -DBUILD_BENCHMARKS=OFF $(CMAKE_ARGS) >/dev/null
	@cmake --build $(SANITIZE_DIR) -j$(JOBS)
	@ASAN_OPTIONS=detect_leaks=1:abort_on_error=1 UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1 \
	  ctest --test-dir $(SANITIZE_DIR) --output-on-failure -j$(JOBS)

# The fuzz harnesses need only a few libraries: build just those (target `fuzzers`).
fuzz-build: deps
	@cmake -S . -B $(FUZZ_DIR) -G Ninja -DCMAKE_BUILD_TYPE=RelWithDebInfo -DCMAKE_CXX_COMPILER=clang++ \
	  -DTERRAFE_FUZZ=ON -DBUILD_TESTING=OFF -DBUILD_BENCHMARKS=OFF $(CMAKE_ARGS) >/dev/null
	@cmake --build $(FUZZ_DIR) -j$(JOBS) --target fuzzers

# A few seconds per harness from its committed seed corpus (part of `make test`).
test-fuzz: fuzz-build
	@ctest --test-dir $(FUZZ_DIR)/fuzz --output-on-failure -j$(JOBS)

fuzz: fuzz-build
	@fuzz/run-all $(FUZZ_DIR) $(FUZZ_SECONDS)

clean:
	rm -rf $(BUILD_DIR) $(SANITIZE_DIR) $(FUZZ_DIR)
