# libs/rprop_c -- the C library on its own (the Python extension is built by
# ../../setup.py through build_ffi.py; this Makefile is for C users and tests).
#
#   make            build/librprop.a and build/librprop.so (fast: -O3, -march=native if it runs here)
#   make test       the C tests, fast and portable builds
#   make sanitize   the C tests under AddressSanitizer + UndefinedBehaviorSanitizer
#                   (portable and native vector paths)
#   make tsan       the C tests under ThreadSanitizer (the worker threads' hand-over)
#   make portable   build/librprop_portable.so: the reference build the Python tests compare against
#   make clean      (also the in-place extension; `make install` at the root rebuilds it)

CC      ?= cc
BUILD   := build
SRC     := src/rprop.c
DEPS    := rprop.h src/kernel.h src/rprop.c
WARN    := -Wall -Wextra -Wshadow -Wno-unused-function
COMMON  := -std=gnu11 -pthread -fPIC $(WARN)
# -march=native only if this compiler accepts it and a binary built with it runs here.
NATIVE  := $(shell printf 'int main(void){return 0;}' > $(BUILD).probe.c 2>/dev/null && \
             $(CC) -march=native $(BUILD).probe.c -o $(BUILD).probe >/dev/null 2>&1 && ./$(BUILD).probe && \
             echo -march=native; rm -f $(BUILD).probe $(BUILD).probe.c)
FAST    := -O3 -ffp-contract=fast -fno-math-errno $(NATIVE)
PORTABLE := -O2 -ffp-contract=off
# -O0: compiles 2-3x faster than -O1 (the kernels are inlined either way); the tests are small.
SAN     := -O0 -g -fno-omit-frame-pointer -fsanitize=address,undefined -fno-sanitize-recover=all
SAN_ENV := ASAN_OPTIONS=detect_leaks=1:abort_on_error=0:strict_string_checks=1 \
           UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1

.PHONY: all test sanitize tsan portable clean

all: $(BUILD)/librprop.a $(BUILD)/librprop.so

$(BUILD):
	mkdir -p $(BUILD)

$(BUILD)/rprop.o: $(DEPS) | $(BUILD)
	$(CC) $(COMMON) $(FAST) -DRP_BUILD_FLAGS='"$(FAST)"' -c $(SRC) -o $@

$(BUILD)/librprop.a: $(BUILD)/rprop.o
	ar rcs $@ $^

$(BUILD)/librprop.so: $(BUILD)/rprop.o
	$(CC) -shared -pthread $^ -o $@ -lm

portable: $(BUILD)/librprop_portable.so

$(BUILD)/librprop_portable.so: $(DEPS) | $(BUILD)
	$(CC) $(COMMON) $(PORTABLE) -DRP_BUILD_FLAGS='"$(PORTABLE)"' -shared $(SRC) -o $@ -lm

$(BUILD)/test_fast: tests/test_rprop.c $(DEPS) | $(BUILD)
	$(CC) $(COMMON) $(FAST) -DRP_BUILD_FLAGS='"$(FAST)"' tests/test_rprop.c $(SRC) -o $@ -lm

$(BUILD)/test_portable: tests/test_rprop.c $(DEPS) | $(BUILD)
	$(CC) $(COMMON) $(PORTABLE) -DRP_BUILD_FLAGS='"$(PORTABLE)"' tests/test_rprop.c $(SRC) -o $@ -lm

$(BUILD)/test_san_portable: tests/test_rprop.c $(DEPS) | $(BUILD)
	$(CC) $(COMMON) $(SAN) -ffp-contract=off -DRP_BUILD_FLAGS='"sanitize portable"' tests/test_rprop.c $(SRC) -o $@ -lm

$(BUILD)/test_san_native: tests/test_rprop.c $(DEPS) | $(BUILD)
	$(CC) $(COMMON) $(SAN) $(NATIVE) -DRP_BUILD_FLAGS='"sanitize $(NATIVE)"' tests/test_rprop.c $(SRC) -o $@ -lm

test: $(BUILD)/test_fast $(BUILD)/test_portable
	$(BUILD)/test_fast
	$(BUILD)/test_portable

sanitize: $(BUILD)/test_san_portable $(if $(NATIVE),$(BUILD)/test_san_native)
	$(SAN_ENV) $(BUILD)/test_san_portable
	$(if $(NATIVE),$(SAN_ENV) $(BUILD)/test_san_native)

$(BUILD)/test_tsan: tests/test_rprop.c $(DEPS) | $(BUILD)
	$(CC) $(COMMON) -O1 -g -fsanitize=thread $(NATIVE) -DRP_BUILD_FLAGS='"tsan"' tests/test_rprop.c $(SRC) -o $@ -lm

tsan: $(BUILD)/test_tsan
	TSAN_OPTIONS=halt_on_error=1 $(BUILD)/test_tsan

clean:
	rm -rf $(BUILD) python/_rprop*.so python/_rprop*.so.tmp python/__pycache__
