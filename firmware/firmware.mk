# firmware build rules: gatedd, its static library, the cmocka tests in three flavours
# (host, ASan+UBSan, aarch64 under qemu-user), cppcheck and the bounded libFuzzer runs.
#
#   make firmware                  build/firmware/<arch>/gatedd for the host (uname -m)
#   make firmware ARCH=aarch64     cross build: build/firmware/aarch64/gatedd
#   make test-firmware             every firmware check CI runs
#   make bench-firmware            worst-case fault -> laser-off time, gatedd CPU and loop jitter at 120 Hz
#   make fuzz                      the fuzzers (CAN receive, configuration parser, frame ring), longer
#
# Conventions: every firmware/src/*.c except gatedd.c goes into libgatedd.a; gatedd is
# gatedd.c + the library + the cantools-generated codec; each firmware/tests/test_*.c is one
# cmocka program linked with the library; outputs live in build/firmware/<flavour>/.
# firmware/can.mk (the CAN work) adds the generated codec: it appends its generated sources to
# FW_GEN_SRCS and its generated headers to FW_GEN_HDRS, with rules that make them in $(GEN_DIR).
# Sources define _GNU_SOURCE themselves where they need it (no global -D, so no redefinitions).

FW_DIR := firmware
FW_BUILD := build/firmware
GEN_DIR := $(FW_BUILD)/gen
FW_HOST_ARCH := $(shell uname -m)
ARCH ?= $(FW_HOST_ARCH)
FW_FUZZ_SECONDS ?= 20
FW_FUZZ_LONG_SECONDS ?= 600

FW_GEN_SRCS :=
FW_GEN_HDRS :=
-include firmware/can.mk

# The shipped calibration's gate settings as C macros (GD_CAL_*), so the tests name the calibration
# instead of repeating its numbers; made at build time from the calibration, never committed.
FW_CALIBRATION := hw/profiles/calibration.json
FW_GEN_HDRS += $(GEN_DIR)/gatedepth_calibration.h
$(GEN_DIR)/gatedepth_calibration.h: $(FW_CALIBRATION) runtime/gatedepth/gate_files.py runtime/gatedepth/gates.py \
		| $(SETUP_STAMP)
	@mkdir -p $(GEN_DIR)
	PYTHONPATH=$(ROOT)/runtime $(PY) -m gatedepth.gate_files --c-header $@ $(FW_CALIBRATION)

FW_LIB_SRCS := $(filter-out $(FW_DIR)/src/gatedd.c,$(sort $(wildcard $(FW_DIR)/src/*.c)))
FW_TEST_SRCS := $(sort $(wildcard $(FW_DIR)/tests/test_*.c))
FW_AUX_SRCS := $(filter-out $(FW_TEST_SRCS),$(sort $(wildcard $(FW_DIR)/tests/*.c)))
FW_BENCH_SRCS := $(sort $(wildcard $(FW_DIR)/bench/*.c))
FW_FUZZ_SRCS := $(sort $(wildcard $(FW_DIR)/fuzz/fuzz_*.c))
FW_LIBS := -lgpiod -lcrypto -lm -lrt -lpthread
FW_WARN := -std=c11 -Wall -Wextra -Werror
FW_CPPFLAGS := -I$(FW_DIR)/include -I$(GEN_DIR) -MMD -MP

# fw_flavour(name, cc, cflags, ldflags): objects, library, gatedd, tests and tools of one flavour.
define fw_flavour
FW_$(1)_DIR := $(FW_BUILD)/$(1)
FW_$(1)_LIB_OBJS := $$(patsubst $(FW_DIR)/src/%.c,$(FW_BUILD)/$(1)/obj/%.o,$(FW_LIB_SRCS)) \
	$$(patsubst $(GEN_DIR)/%.c,$(FW_BUILD)/$(1)/obj/gen_%.o,$$(FW_GEN_SRCS))
FW_$(1)_LIB := $(FW_BUILD)/$(1)/libgatedd.a
FW_$(1)_TESTS := $$(patsubst $(FW_DIR)/tests/%.c,$(FW_BUILD)/$(1)/tests/%,$(FW_TEST_SRCS))
FW_$(1)_TOOLS := $$(patsubst $(FW_DIR)/tests/%.c,$(FW_BUILD)/$(1)/tests/%,$(FW_AUX_SRCS)) \
	$$(patsubst $(FW_DIR)/bench/%.c,$(FW_BUILD)/$(1)/bench/%,$(FW_BENCH_SRCS))

$(FW_BUILD)/$(1)/obj/%.o: $(FW_DIR)/src/%.c | $$(FW_GEN_HDRS)
	@mkdir -p $$(@D)
	$(2) $(FW_WARN) $(3) $(FW_CPPFLAGS) -c $$< -o $$@

$(FW_BUILD)/$(1)/obj/gen_%.o: $(GEN_DIR)/%.c | $$(FW_GEN_HDRS)
	@mkdir -p $$(@D)
	$(2) -std=c11 -Wall -Wextra -Werror $(3) $(FW_CPPFLAGS) -c $$< -o $$@

$$(FW_$(1)_LIB): $$(FW_$(1)_LIB_OBJS)
	@rm -f $$@
	$(if $(findstring clang,$(2)),llvm-ar-14,$(subst gcc,gcc-ar,$(2))) rcs $$@ $$^

$(FW_BUILD)/$(1)/gatedd: $(FW_DIR)/src/gatedd.c $$(FW_$(1)_LIB) | $$(FW_GEN_HDRS)
	$(2) $(FW_WARN) $(3) $(FW_CPPFLAGS) $$< $$(FW_$(1)_LIB) -o $$@ $(4) $(FW_LIBS)

$(FW_BUILD)/$(1)/tests/%: $(FW_DIR)/tests/%.c $$(FW_$(1)_LIB) | $$(FW_GEN_HDRS)
	@mkdir -p $$(@D)
	$(2) $(FW_WARN) $(3) $(FW_CPPFLAGS) $$< $$(FW_$(1)_LIB) -o $$@ $(4) -lcmocka $(FW_LIBS)

$(FW_BUILD)/$(1)/bench/%: $(FW_DIR)/bench/%.c $$(FW_$(1)_LIB) | $$(FW_GEN_HDRS)
	@mkdir -p $$(@D)
	$(2) $(FW_WARN) $(3) $(FW_CPPFLAGS) $$< $$(FW_$(1)_LIB) -o $$@ $(4) $(FW_LIBS)

-include $$(wildcard $(FW_BUILD)/$(1)/obj/*.d $(FW_BUILD)/$(1)/tests/*.d $(FW_BUILD)/$(1)/bench/*.d $(FW_BUILD)/$(1)/*.d)
endef

# libgdseqlock.so: the rings' seqlock (seqlock.c) as a shared library for the Python runtime, which
# loads it with ctypes (gatedepth.seqlock) so its ring reads have acquire/release ordering on aarch64.
# libgdinput.so: the network's input transform on raw frames (gated_input.c, gatedepth.gated_input).
# -O3 because only there does GCC vectorise its arithmetic passes (1280x720, one run: float form 5.5 ms
# against 15.0 ms, quantised-sum form 3.3 against 8.7 ms).
# libgdrefine.so: the guided weighted median of the network's depth (depth_refine.c, gatedepth.depth_refine).
define fw_shlib
$(FW_BUILD)/$(1)/libgdseqlock.so: $(FW_DIR)/src/seqlock.c $(FW_DIR)/include/gatedepth/seqlock.h
	@mkdir -p $$(@D)
	$(2) $(FW_WARN) $(3) -fPIC -shared -I$(FW_DIR)/include $$< -o $$@
$(FW_BUILD)/$(1)/libgdinput.so: $(FW_DIR)/src/gated_input.c $(FW_DIR)/include/gatedepth/gated_input.h
	@mkdir -p $$(@D)
	$(2) $(FW_WARN) $(3) -O3 -fPIC -shared -I$(FW_DIR)/include $$< -o $$@ -lm
$(FW_BUILD)/$(1)/libgdrefine.so: $(FW_DIR)/src/depth_refine.c $(FW_DIR)/include/gatedepth/depth_refine.h
	@mkdir -p $$(@D)
	$(2) $(FW_WARN) $(3) -O3 -fPIC -shared -I$(FW_DIR)/include $$< -o $$@ -lpthread
endef

FW_OPT := -O2 -g -fno-strict-aliasing
FW_SAN := -O1 -g -fno-omit-frame-pointer -fsanitize=address,undefined -fno-sanitize-recover=all
$(eval $(call fw_flavour,$(FW_HOST_ARCH),gcc,$(FW_OPT),))
$(eval $(call fw_flavour,$(FW_HOST_ARCH)-san,gcc,$(FW_SAN),-fsanitize=address,undefined))
$(eval $(call fw_shlib,$(FW_HOST_ARCH),gcc,$(FW_OPT)))
ifneq ($(FW_HOST_ARCH),aarch64)
$(eval $(call fw_flavour,aarch64,aarch64-linux-gnu-gcc,$(FW_OPT),))
$(eval $(call fw_shlib,aarch64,aarch64-linux-gnu-gcc,$(FW_OPT)))
endif
# The fuzz flavour builds the library with fuzzer instrumentation (no main) for clang.
FW_FUZZ_FLAGS := -O1 -g -fno-omit-frame-pointer -fsanitize=fuzzer-no-link,address,undefined -fno-sanitize-recover=all
$(eval $(call fw_flavour,fuzz,clang,$(FW_FUZZ_FLAGS),-fsanitize=address,undefined))

FW_FUZZERS := $(patsubst $(FW_DIR)/fuzz/%.c,$(FW_BUILD)/fuzz/%,$(FW_FUZZ_SRCS))
$(FW_BUILD)/fuzz/fuzz_%: $(FW_DIR)/fuzz/fuzz_%.c $(FW_fuzz_LIB) | $(FW_GEN_HDRS)
	@mkdir -p $(@D)
	clang $(FW_WARN) -O1 -g -fsanitize=fuzzer,address,undefined -fno-sanitize-recover=all \
	  $(FW_CPPFLAGS) $< $(FW_fuzz_LIB) -o $@ $(FW_LIBS)

# qemu-user loads the arm64 libraries from the multiarch root when libc6:arm64 is installed: the
# cross libc under /usr/aarch64-linux-gnu hangs in pthread_create under qemu 7.2 (measured here).
FW_QEMU := qemu-aarch64-static -L $(if $(wildcard /lib/ld-linux-aarch64.so.1),/,/usr/aarch64-linux-gnu)
FW_A := $(FW_HOST_ARCH)
FW_S := $(FW_HOST_ARCH)-san
FW_RUNNER_$(FW_A) :=
FW_RUNNER_$(FW_S) :=
FW_RUNNER_aarch64 := $(if $(filter aarch64,$(FW_HOST_ARCH)),,$(FW_QEMU))
FW_TEST_FLAVOURS := $(FW_A) $(FW_S) $(if $(filter aarch64,$(FW_HOST_ARCH)),,aarch64)

.PHONY: firmware firmware-all test-firmware test-firmware-unit cppcheck-firmware fuzz-firmware-bounded \
	bench-firmware fuzz ring-writer ring-tools ring-tools-aarch64

FW_RUNTIME_LIBS := libgdseqlock.so libgdinput.so libgdrefine.so
firmware: setup $(FW_BUILD)/$(ARCH)/gatedd $(addprefix $(FW_BUILD)/$(ARCH)/,$(FW_RUNTIME_LIBS)) ## build gatedd (+ the runtime's libgdseqlock.so, libgdinput.so, libgdrefine.so) for the host (ARCH=aarch64 to cross-compile)
	@echo "firmware: $(FW_BUILD)/$(ARCH)/gatedd $(addprefix $(FW_BUILD)/$(ARCH)/,$(FW_RUNTIME_LIBS))"

firmware-all: setup $(foreach f,$(FW_TEST_FLAVOURS),$(FW_BUILD)/$(f)/gatedd $(FW_$(f)_TESTS) $(FW_$(f)_TOOLS)) \
	$(addprefix $(FW_BUILD)/$(FW_A)/,$(FW_RUNTIME_LIBS)) \
	$(if $(filter aarch64,$(FW_HOST_ARCH)),,$(addprefix $(FW_BUILD)/aarch64/,$(FW_RUNTIME_LIBS)))

# The ring test-vector writer the Python ring tests run (prints nothing; builds quietly).
ring-writer: $(FW_BUILD)/$(FW_A)/tests/ring_writer

# What the Python ring tests need besides: the seqlock library, the racing writer, the depth-ring checker.
ring-tools: $(FW_BUILD)/$(FW_A)/libgdseqlock.so $(FW_BUILD)/$(FW_A)/tests/ring_writer \
	$(FW_BUILD)/$(FW_A)/tests/ring_hammer $(FW_BUILD)/$(FW_A)/tests/depth_ring_check
# The same for aarch64 (tests/unit/test_ring_aarch64.py runs them and the Python side under qemu-user).
ring-tools-aarch64: $(FW_BUILD)/aarch64/libgdseqlock.so $(FW_BUILD)/aarch64/tests/ring_hammer \
	$(FW_BUILD)/aarch64/tests/depth_ring_check

# Run every cmocka test of every flavour; any failure fails the target after all ran.
test-firmware-unit: firmware-all
	@fail=0; total=0; \
	for f in $(FW_TEST_FLAVOURS); do \
	  case $$f in aarch64) run="$(FW_RUNNER_aarch64)";; *) run="";; esac; \
	  for t in $(FW_BUILD)/$$f/tests/test_*; do \
	    case $$t in *.d|*.log) continue;; esac; total=$$((total+1)); \
	    if CMOCKA_MESSAGE_OUTPUT=stdout $$run $$t > $$t.log 2>&1; then \
	      echo "  PASS [$$f] $$(basename $$t) ($$(grep -c '^\[       OK \]' $$t.log) cases)"; \
	    else echo "  FAIL [$$f] $$(basename $$t) (log: $$t.log)"; tail -20 $$t.log; fail=$$((fail+1)); fi; \
	  done; done; \
	echo "firmware unit tests: $$((total-fail))/$$total programs passed"; test $$fail = 0

cppcheck-firmware: setup $(GEN_DIR)/gatedepth_calibration.h
	cppcheck -q --std=c11 --enable=warning,style,performance,portability --error-exitcode=1 \
	  --inline-suppr --suppress=missingIncludeSystem -I$(FW_DIR)/include -I$(GEN_DIR) \
	  $(FW_DIR)/src $(FW_DIR)/tests $(wildcard $(FW_DIR)/bench $(FW_DIR)/fuzz)

# New corpus units go to .cache/fuzz/<target> (the first corpus dir); the committed seeds in
# firmware/fuzz/seeds/<target> are read only.
fuzz-firmware-bounded: setup $(FW_FUZZERS)
	@for z in $(FW_FUZZERS); do mkdir -p $(CACHE)/fuzz/$$(basename $$z); \
	  echo "fuzz: $$(basename $$z) for $(FW_FUZZ_SECONDS) s"; \
	  $$z -max_total_time=$(FW_FUZZ_SECONDS) -print_final_stats=1 $(CACHE)/fuzz/$$(basename $$z) \
	    $$(ls -d $(FW_DIR)/fuzz/seeds/$$(basename $$z) 2>/dev/null) > $(CACHE)/fuzz/$$(basename $$z).log 2>&1 \
	    || { tail -40 $(CACHE)/fuzz/$$(basename $$z).log; exit 1; }; \
	  echo "fuzz: $$(basename $$z): $$(sed -n 's/^stat::number_of_executed_units: *//p' \
	    $(CACHE)/fuzz/$$(basename $$z).log) executions, 0 crashes"; done

test-firmware: setup test-firmware-unit cppcheck-firmware fuzz-firmware-bounded ## firmware unit tests: sanitizers, cppcheck, qemu-aarch64, bounded fuzz

# gatedepth bench's depth-service figures run the real gatedd in host mode.
bench-python: $(FW_BUILD)/$(FW_A)/gatedd $(FW_BUILD)/$(FW_A)/libgdseqlock.so $(FW_BUILD)/$(FW_A)/libgdrefine.so

# The loop-jitter figures: the native gatedd and (off aarch64 hosts) the aarch64 one under qemu-user.
FW_JITTER_ARGS := --gatedd $(FW_BUILD)/$(FW_A)/gatedd \
	$(if $(filter aarch64,$(FW_HOST_ARCH)),,--gatedd-aarch64 $(FW_BUILD)/aarch64/gatedd --qemu "$(FW_QEMU)")

bench-firmware: setup $(FW_BUILD)/$(FW_A)/bench/bench_interlock $(FW_BUILD)/$(FW_A)/gatedd \
	$(if $(filter aarch64,$(FW_HOST_ARCH)),,$(FW_BUILD)/aarch64/gatedd) ## worst-case fault->laser-off time, gatedd CPU and loop jitter at 120 Hz (host mode; native vs qemu-user)
	$(FW_BUILD)/$(FW_A)/bench/bench_interlock
	$(PY) $(FW_DIR)/bench/bench_gatedd_cpu.py --gatedd $(FW_BUILD)/$(FW_A)/gatedd
	$(PY) $(FW_DIR)/bench/bench_loop_jitter.py $(FW_JITTER_ARGS)

fuzz: setup $(FW_FUZZERS) ## run the fuzzers (CAN receive, configuration parser, frame ring) longer
	@for z in $(FW_FUZZERS); do mkdir -p $(CACHE)/fuzz/$$(basename $$z); \
	  nice $$z -max_total_time=$(FW_FUZZ_LONG_SECONDS) -print_final_stats=1 $(CACHE)/fuzz/$$(basename $$z) \
	    $$(ls -d $(FW_DIR)/fuzz/seeds/$$(basename $$z) 2>/dev/null) || exit 1; done
