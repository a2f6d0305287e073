# firmware/Makefile: the host build of the vibrotex device firmware, and its checks.
#
#   make                   build/vibrotex-device (the POSIX host build); capabilities other
#                          than the defaults: make DEFS="-DVT_SLOTS=4 -DVT_MAX_TABLE=16384"

#   make lib               build/libvibrotex_core.so (the core for the ctypes tests)
#   make warnings          the core and the host layer with gcc and clang, -std=c11
#                          -Wall -Wextra -Wpedantic -Werror (each compiler that is installed)
#   make fuzz              build/fuzz_frame (libFuzzer + ASan + UBSan; needs clang)
#   make bench             build/bench_refresh (one rendering step, timed)
#   make size              the core's flash and static RAM (size) and stack (-fstack-usage)
#
#   make rp2040 PICO_SDK_PATH=...   the RP2040 board (CMake, the Pico SDK, arm-none-eabi-gcc):
#                          build/rp2040/vibrotex_rp2040.uf2 and .elf (see README.md)

CC      ?= cc
CLANG   ?= clang
BUILD   ?= build
STD     := -std=c11
WARN    := -Wall -Wextra -Wpedantic -Werror -Wshadow -Wstrict-prototypes -Wmissing-prototypes
OPT     ?= -O2
DEFS    ?=
CFLAGS_CORE := $(STD) $(WARN) $(OPT) $(DEFS) -Icore
HOST_FLAGS  := $(CFLAGS_CORE) -ffp-contract=off
CORE_SRC := core/vt_crc.c core/vt_cobs.c core/vt_device.c
CORE_HDR := core/vt_config.h core/vt_wire.h core/vt_crc.h core/vt_cobs.h core/vt_device.h
HOST_SRC := host/main.c host/hand.c host/record.c
HOST_HDR := host/hand.h host/record.h

.PHONY: all lib warnings fuzz bench size rp2040 clean

all: $(BUILD)/vibrotex-device

$(BUILD):
	mkdir -p $(BUILD)

$(BUILD)/vibrotex-device: $(CORE_SRC) $(CORE_HDR) $(HOST_SRC) $(HOST_HDR) | $(BUILD)
	$(CC) $(HOST_FLAGS) -Ihost -o $@ $(CORE_SRC) $(HOST_SRC) -lm

lib: $(BUILD)/libvibrotex_core.so

$(BUILD)/libvibrotex_core.so: $(CORE_SRC) $(CORE_HDR) host/testlib.c | $(BUILD)
	$(CC) $(CFLAGS_CORE) -fPIC -shared -o $@ $(CORE_SRC) host/testlib.c

# Every C file with each compiler found (WARN_CCS), objects thrown away.
WARN_CCS ?= gcc clang
warnings: | $(BUILD)
	@set -e; found=0; for cc in $(WARN_CCS); do \
	  if command -v $$cc >/dev/null 2>&1; then found=1; \
	    for f in $(CORE_SRC) $(HOST_SRC) host/testlib.c bench/bench_refresh.c bench/size_probe.c \
	             fuzz/fuzz_frame.c; do \
	      $$cc $(STD) $(WARN) -O2 $(DEFS) -Icore -Ihost -c $$f -o $(BUILD)/warn.o; \
	    done; echo "$$cc: -std=c11 $(WARN): clean"; fi; done; \
	  rm -f $(BUILD)/warn.o; test $$found = 1

fuzz: $(BUILD)/fuzz_frame

$(BUILD)/fuzz_frame: $(CORE_SRC) $(CORE_HDR) fuzz/fuzz_frame.c | $(BUILD)
	$(CLANG) $(STD) -g -O1 -Icore -fsanitize=fuzzer,address,undefined \
	  -fno-sanitize-recover=undefined -o $@ $(CORE_SRC) fuzz/fuzz_frame.c

bench: $(BUILD)/bench_refresh

$(BUILD)/bench_refresh: $(CORE_SRC) $(CORE_HDR) bench/bench_refresh.c | $(BUILD)
	$(CC) $(CFLAGS_CORE) -o $@ $(CORE_SRC) bench/bench_refresh.c

# The core alone, as a board links it: -Os, one object per source, stack usage and call
# graph per function (gcc's -fstack-usage, -fcallgraph-info), and bench/size_probe.c whose
# .bss is one vt_device. For a target: make size CROSS=arm-none-eabi- \
#   TARGET_FLAGS="-mcpu=cortex-m0plus -mthumb" (the RP2040). benchmarks/bench_firmware.py
# reads the result.
CROSS        ?=
TARGET_FLAGS ?=
SIZE_DIR     ?= $(BUILD)/size$(if $(CROSS),-$(CROSS:%-=%))
size: | $(BUILD)
	@mkdir -p $(SIZE_DIR)
	@for f in $(CORE_SRC) bench/size_probe.c; do \
	  $(CROSS)gcc $(STD) $(WARN) $(TARGET_FLAGS) $(DEFS) -Os -Icore -fstack-usage -fcallgraph-info=su \
	    -c $$f -o $(SIZE_DIR)/$$(basename $$f .c).o || exit 1; \
	done
	$(CROSS)size $(SIZE_DIR)/*.o

# The board build, with the vendor's toolchain. RP2040_CMAKE_FLAGS=-DVT_UF2=OFF skips the .uf2
# (it needs picotool, which the SDK otherwise downloads and builds).
RP2040_CMAKE_FLAGS ?=
rp2040:
	@test -n "$(PICO_SDK_PATH)" || { echo "set PICO_SDK_PATH to a Pico SDK (2.x) checkout"; exit 2; }
	cmake -S board/rp2040 -B $(BUILD)/rp2040 -DPICO_SDK_PATH=$(PICO_SDK_PATH) $(RP2040_CMAKE_FLAGS)
	cmake --build $(BUILD)/rp2040

clean:
	rm -rf $(BUILD)
