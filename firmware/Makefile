# gflow's Nano firmware: AVR build, host tests of the protocol core, simavr harness.
#
#   make               build build/gflow_linx.elf and .hex for the Nano, print flash/RAM use,
#                      fail if over the limits below
#   make host-test     compile the protocol core with g++ and run it against the shared vectors
#   make sim           build the simavr harness build/sim/harness (needs libsimavr-dev)
#   make check         host-test, deployed-host-test, all and sim
#   make flash PORT=/dev/ttyUSB0 [UPLOAD_BAUD=57600]   upload with avrdude (Nano bootloader)
#   make deployed MODEL_DIR=DIR [DEPLOY_OUT=DIR]   build the deployed image (gflow_deployed/)
#                      around DIR/model.h and DIR/model.c into DEPLOY_OUT (build/deployed),
#                      print flash/RAM use, fail over the limits
#   make flash-deployed MODEL_DIR=DIR PORT=...      upload the deployed image
#   make deployed-host-test   the deployed image's listener on the host (g++, fakes)
#   V=1                show the full compiler command lines
#
# Packages (Debian/Ubuntu): gcc-avr avr-libc arduino-core-avr simavr libsimavr-dev
# libsimavrparts1 (.ci/install-avr.sh). Debian's Arduino core cannot compile WString.cpp with
# gcc-avr 5.4, so the core is built here without it and the firmware does not use String.

# No built-in implicit rules: they would try to "remake" the core's extensionless header
# `new` from new.cpp when the dependency files list it.
MAKEFLAGS   += --no-builtin-rules
.SUFFIXES:

SKETCH      := gflow_linx
BUILD       := build
VECTORS     := ../tests/vectors/linx_frames.txt

ARDUINO_AVR ?= /usr/share/arduino/hardware/arduino/avr
CORE_DIR    := $(ARDUINO_AVR)/cores/arduino
VARIANT_DIR := $(ARDUINO_AVR)/variants/eightanaloginputs

MCU         := atmega328p
F_CPU       := 16000000L
# The Nano's limits: 32 KiB flash minus the 2 KiB bootloader; 2 KiB SRAM, of which the
# statically allocated part (.data + .bss) may use all but STACK_MARGIN bytes.
FLASH_LIMIT  := 30720
RAM_SIZE     := 2048
STACK_MARGIN := 512

AVR_CC      := avr-gcc
AVR_CXX     := avr-g++
AVR_AR      := avr-ar
AVR_OBJCOPY := avr-objcopy
AVR_SIZE    := avr-size
AVRDUDE     := avrdude

AVR_CPPFLAGS := -mmcu=$(MCU) -DF_CPU=$(F_CPU) -DARDUINO=10807 -DARDUINO_AVR_NANO \
                -DARDUINO_ARCH_AVR -I$(CORE_DIR) -I$(VARIANT_DIR)
AVR_COMMON   := -Os -g -ffunction-sections -fdata-sections -MMD -MP
AVR_CFLAGS   := $(AVR_COMMON) -std=gnu11
AVR_CXXFLAGS := $(AVR_COMMON) -std=gnu++11 -fno-exceptions -fno-threadsafe-statics \
                -fno-rtti
# Our own sources are held to warnings-as-errors; the Arduino core is not.
FW_WARNINGS  := -Wall -Wextra -Werror
AVR_LDFLAGS  := -mmcu=$(MCU) -Os -Wl,--gc-sections

CORE_SRCS := $(filter-out %/WString.cpp,$(wildcard $(CORE_DIR)/*.c $(CORE_DIR)/*.cpp $(CORE_DIR)/*.S))
CORE_OBJS := $(patsubst $(CORE_DIR)/%,$(BUILD)/core/%.o,$(CORE_SRCS))
FW_SRCS   := $(SKETCH)/$(SKETCH).ino $(SKETCH)/linx_core.cpp
FW_OBJS   := $(BUILD)/$(SKETCH)/$(SKETCH).ino.o $(BUILD)/$(SKETCH)/linx_core.cpp.o
ELF       := $(BUILD)/$(SKETCH).elf
HEX       := $(BUILD)/$(SKETCH).hex

HOST_CXX      ?= g++
# AddressSanitizer and UBSan when the host compiler has them (probed only by host-test).
HOST_SANITIZE ?= $(shell echo 'int main(){return 0;}' | $(HOST_CXX) -fsanitize=address,undefined \
                   -x c++ - -o /dev/null 2>/dev/null && echo -fsanitize=address,undefined -fno-omit-frame-pointer)
HOST_CXXFLAGS := -std=c++11 -O0 -g -Wall -Wextra -Werror -I$(SKETCH) $(HOST_SANITIZE)
HOST_TEST     := $(BUILD)/host/host_test

SIM_CC      ?= gcc
SIMAVR_INC  ?= /usr/include/simavr
SIM_CFLAGS  := -std=gnu11 -O2 -g -Wall -Wextra -Werror -I$(SIMAVR_INC) -Isim
SIM_LIBS    := -lsimavr -lsimavrparts -lpthread -lutil -lm
HARNESS     := $(BUILD)/sim/harness

UPLOAD_BAUD ?= 115200
PORT        ?= /dev/ttyUSB0

# Terse output unless V=1.
ifeq ($(V),1)
Q :=
say :=
else
Q := @
say = @echo "  $(1)	$(2)";
endif

.PHONY: all size host-test sim check flash clean deployed deployed-size deployed-host-test flash-deployed FORCE

all: $(HEX) size

$(BUILD)/core/%.c.o: $(CORE_DIR)/%.c
	@mkdir -p $(@D)
	$(call say,CC,$<)$(AVR_CC) $(AVR_CPPFLAGS) $(AVR_CFLAGS) -c $< -o $@

$(BUILD)/core/%.cpp.o: $(CORE_DIR)/%.cpp
	@mkdir -p $(@D)
	$(call say,CXX,$<)$(AVR_CXX) $(AVR_CPPFLAGS) $(AVR_CXXFLAGS) -c $< -o $@

$(BUILD)/core/%.S.o: $(CORE_DIR)/%.S
	@mkdir -p $(@D)
	$(call say,AS,$<)$(AVR_CC) $(AVR_CPPFLAGS) -x assembler-with-cpp -c $< -o $@

$(BUILD)/libcore.a: $(CORE_OBJS)
	$(call say,AR,$@)rm -f $@ && $(AVR_AR) rcs $@ $^

# An .ino is C++ once Arduino.h is included, which the sketch does itself.
$(BUILD)/$(SKETCH)/%.ino.o: $(SKETCH)/%.ino
	@mkdir -p $(@D)
	$(call say,CXX,$<)$(AVR_CXX) $(AVR_CPPFLAGS) $(AVR_CXXFLAGS) $(FW_WARNINGS) -x c++ -c $< -o $@

$(BUILD)/$(SKETCH)/%.cpp.o: $(SKETCH)/%.cpp
	@mkdir -p $(@D)
	$(call say,CXX,$<)$(AVR_CXX) $(AVR_CPPFLAGS) $(AVR_CXXFLAGS) $(FW_WARNINGS) -c $< -o $@

$(ELF): $(FW_OBJS) $(BUILD)/libcore.a
	$(call say,LD,$@)$(AVR_CC) $(AVR_LDFLAGS) $(FW_OBJS) $(BUILD)/libcore.a -lm -o $@

$(HEX): $(ELF)
	$(call say,HEX,$@)$(AVR_OBJCOPY) -O ihex -R .eeprom $< $@

# Flash = .text + .data (initial values are stored in flash); static RAM = .data + .bss +
# .noinit. Fails when either exceeds its budget. $(call size_check,ELF)
size_check = @$(AVR_SIZE) -A $(1) | awk -v flash_limit=$(FLASH_LIMIT) -v ram=$(RAM_SIZE) \
	    -v margin=$(STACK_MARGIN) -v elf=$(1) ' \
	  $$1 == ".text" || $$1 == ".data" { flash += $$2 } \
	  $$1 == ".data" || $$1 == ".bss" || $$1 == ".noinit" { sram += $$2 } \
	  END { \
	    ram_limit = ram - margin; \
	    printf "%s: flash %d of %d bytes (%.1f%%), RAM %d of %d bytes (%.1f%%; limit %d, %d kept for the stack)\n", \
	      elf, flash, flash_limit, 100.0 * flash / flash_limit, sram, ram, 100.0 * sram / ram, ram_limit, margin; \
	    if (flash > flash_limit) { print "error: flash use exceeds " flash_limit " bytes"; exit 1 } \
	    if (sram > ram_limit) { print "error: static RAM use exceeds " ram_limit " bytes"; exit 1 } \
	  }'

size: $(ELF)
	$(call size_check,$(ELF))

$(HOST_TEST): test/host_test.cpp $(SKETCH)/linx_core.cpp $(SKETCH)/linx_core.h $(SKETCH)/linx_protocol.h
	@mkdir -p $(@D)
	$(call say,HOSTCXX,$@)$(HOST_CXX) $(HOST_CXXFLAGS) test/host_test.cpp $(SKETCH)/linx_core.cpp -o $@

host-test: $(HOST_TEST)
	$(HOST_TEST) $(VECTORS)

$(HARNESS): sim/harness.c
	@mkdir -p $(@D)
	$(call say,CC,$<)$(SIM_CC) $(SIM_CFLAGS) $< -o $@ $(SIM_LIBS)

sim: $(HARNESS)

check: host-test deployed-host-test all sim

flash: $(HEX)
	$(AVRDUDE) -p $(MCU) -c arduino -P $(PORT) -b $(UPLOAD_BAUD) -D -U flash:w:$(HEX):i

# ---- The deployed image: a model (model.h, model.c) ticked from Timer2 -------------------
DEPLOY_SKETCH := gflow_deployed
DEPLOY_OUT    := $(BUILD)/deployed
DEPLOY_OBJ    := $(DEPLOY_OUT)/obj
DEPLOY_ELF    := $(DEPLOY_OUT)/$(DEPLOY_SKETCH).elf
DEPLOY_HEX    := $(DEPLOY_OUT)/$(DEPLOY_SKETCH).hex
DEPLOY_OBJS   := $(DEPLOY_OBJ)/$(DEPLOY_SKETCH).ino.o $(DEPLOY_OBJ)/deployed_core.cpp.o \
                 $(DEPLOY_OBJ)/model.c.o
# The model's id: the first 8 hex digits of sha256(model.h + model.c), in the device name.
MODEL_ID       = $(shell cat $(MODEL_DIR)/model.h $(MODEL_DIR)/model.c | sha256sum | cut -c1-8)
DEPLOY_STAMP  := $(DEPLOY_OUT)/model.id
DEPLOY_CPPFLAGS = $(AVR_CPPFLAGS) -I$(MODEL_DIR) -I$(DEPLOY_SKETCH) -DGF_MODEL_ID=0x$(MODEL_ID)UL

# Rewritten only when the model changes, so a switch of MODEL_DIR rebuilds what depends on it.
$(DEPLOY_STAMP): FORCE
	@test -n "$(MODEL_DIR)" -a -f "$(MODEL_DIR)/model.h" -a -f "$(MODEL_DIR)/model.c" || \
	  { echo "error: MODEL_DIR=... must name a folder holding model.h and model.c (got '$(MODEL_DIR)')"; exit 2; }
	@mkdir -p $(@D)
	@echo "$(MODEL_ID) $(abspath $(MODEL_DIR))" | cmp -s - $@ || echo "$(MODEL_ID) $(abspath $(MODEL_DIR))" > $@

$(DEPLOY_OBJ)/$(DEPLOY_SKETCH).ino.o: $(DEPLOY_SKETCH)/$(DEPLOY_SKETCH).ino $(DEPLOY_STAMP)
	@mkdir -p $(@D)
	$(call say,CXX,$<)$(AVR_CXX) $(DEPLOY_CPPFLAGS) $(AVR_CXXFLAGS) $(FW_WARNINGS) -x c++ -c $< -o $@

$(DEPLOY_OBJ)/deployed_core.cpp.o: $(DEPLOY_SKETCH)/deployed_core.cpp
	@mkdir -p $(@D)
	$(call say,CXX,$<)$(AVR_CXX) $(AVR_CPPFLAGS) $(AVR_CXXFLAGS) $(FW_WARNINGS) -c $< -o $@

# The generated C is held to -Wall, not to -Werror.
$(DEPLOY_OBJ)/model.c.o: $(DEPLOY_STAMP)
	@mkdir -p $(@D)
	$(call say,CC,$(MODEL_DIR)/model.c)$(AVR_CC) $(DEPLOY_CPPFLAGS) $(AVR_CFLAGS) -std=gnu99 -Wall \
	  -ffp-contract=off -c $(MODEL_DIR)/model.c -o $@

$(DEPLOY_ELF): $(DEPLOY_OBJS) $(BUILD)/libcore.a
	$(call say,LD,$@)$(AVR_CC) $(AVR_LDFLAGS) $(DEPLOY_OBJS) $(BUILD)/libcore.a -lm -o $@

$(DEPLOY_HEX): $(DEPLOY_ELF)
	$(call say,HEX,$@)$(AVR_OBJCOPY) -O ihex -R .eeprom $< $@

deployed: $(DEPLOY_HEX) deployed-size

deployed-size: $(DEPLOY_ELF)
	$(call size_check,$(DEPLOY_ELF))

DEPLOY_HOST_TEST := $(BUILD)/host/deployed_host_test

$(DEPLOY_HOST_TEST): test/deployed_host_test.cpp $(DEPLOY_SKETCH)/deployed_core.cpp $(DEPLOY_SKETCH)/deployed_core.h \
                     $(DEPLOY_SKETCH)/deployed_protocol.h $(SKETCH)/linx_protocol.h
	@mkdir -p $(@D)
	$(call say,HOSTCXX,$@)$(HOST_CXX) $(HOST_CXXFLAGS) test/deployed_host_test.cpp $(DEPLOY_SKETCH)/deployed_core.cpp -o $@

deployed-host-test: $(DEPLOY_HOST_TEST)
	$(DEPLOY_HOST_TEST)

flash-deployed: $(DEPLOY_HEX)
	$(AVRDUDE) -p $(MCU) -c arduino -P $(PORT) -b $(UPLOAD_BAUD) -D -U flash:w:$(DEPLOY_HEX):i

FORCE:

clean:
	rm -rf $(BUILD)

-include $(CORE_OBJS:.o=.d) $(FW_OBJS:.o=.d) $(DEPLOY_OBJS:.o=.d)
