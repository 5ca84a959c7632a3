# Build, test and simulate the servo-mirror firmware.  Debian packages:
#   gcc-avr avr-libc      the Uno firmware (.elf, .hex)
#   gcc                   the host unit tests of the protocol core
#   libsimavr-dev         the simulator harness (pkg-config + libelf-dev let pkg-config
#                         answer for simavr; without them it falls back to -lsimavr)
#   avrdude               make flash
#
#   make                  firmware + host tests + simulator harness, into build/
#   make firmware         build/ik_servo.elf and build/ik_servo.hex (ATmega328P, 16 MHz)
#   make host-test        compile test/test_core.c with gcc and run it
#   make sim              build/ikfw_sim (needs the firmware: run it with build/ik_servo.elf)
#   make flash PORT=/dev/ttyACM0    upload with avrdude (Uno bootloader, 115200)
#   make arduino          build/arduino/ik_servo/: the sketch + core, ready for the Arduino IDE
#
# BUILD=dir puts everything elsewhere; FW_DEFS adds -D options to the firmware,
# e.g. FW_DEFS='-DIKFW_FAILSAFE=IKFW_RELEASE -DIKFW_CHANNELS=4'.

BUILD    ?= build
FW_DEFS  ?=
MCU      := atmega328p
F_CPU    := 16000000UL
PORT     ?= /dev/ttyACM0

AVR_CC      ?= avr-gcc
AVR_CXX     ?= avr-g++
AVR_OBJCOPY ?= avr-objcopy
AVR_SIZE    ?= avr-size
CC          ?= gcc
PKG_CONFIG  ?= pkg-config

HERE    := $(dir $(abspath $(lastword $(MAKEFILE_LIST))))
SKETCH  := $(HERE)ik_servo
CORE    := $(HERE)ikfw_core.c
FW_SRC  := $(SKETCH)/ik_servo.ino $(SKETCH)/servo_timer.cpp $(SKETCH)/uart.cpp $(SKETCH)/avr_main.cpp
FW_HDR  := $(HERE)ikfw_core.h $(SKETCH)/servo_timer.h $(SKETCH)/uart.h

AVR_FLAGS := -mmcu=$(MCU) -DF_CPU=$(F_CPU) -Os -Wall -Wextra -Werror \
             -ffunction-sections -fdata-sections -I$(HERE) -I$(SKETCH) $(FW_DEFS)
AVR_CFLAGS   := $(AVR_FLAGS) -std=gnu99
AVR_CXXFLAGS := $(AVR_FLAGS) -std=gnu++11 -fno-exceptions -fno-rtti -fno-threadsafe-statics
AVR_LDFLAGS  := -mmcu=$(MCU) -Wl,--gc-sections

HOST_CFLAGS := -std=c99 -Wall -Wextra -Werror -pedantic -O1 -g -I$(HERE)
# The sanitizers catch out-of-bounds writes in the parser; drop them with SANITIZE=.
SANITIZE    ?= -fsanitize=address,undefined -fno-sanitize-recover=all

SIM_CFLAGS  = -std=gnu99 -Wall -Wextra -O2 $(shell $(PKG_CONFIG) --cflags simavr 2>/dev/null || echo -I/usr/include/simavr)
SIM_LIBS    = $(shell $(PKG_CONFIG) --libs simavr 2>/dev/null || echo -lsimavr)

FW_OBJ := $(BUILD)/obj/ikfw_core.o $(BUILD)/obj/ik_servo.o $(BUILD)/obj/servo_timer.o \
          $(BUILD)/obj/uart.o $(BUILD)/obj/avr_main.o

.PHONY: all firmware host-test sim arduino flash size clean

all: firmware host-test sim

firmware: $(BUILD)/ik_servo.hex size

$(BUILD)/obj:
	mkdir -p $@

# Every object depends on every header and on FW_DEFS through this stamp.
$(BUILD)/obj/defs.stamp: FORCE | $(BUILD)/obj
	@echo '$(FW_DEFS)' | cmp -s - $@ || echo '$(FW_DEFS)' > $@

$(BUILD)/obj/ikfw_core.o: $(CORE) $(FW_HDR) $(BUILD)/obj/defs.stamp
	$(AVR_CC) $(AVR_CFLAGS) -c $< -o $@

$(BUILD)/obj/ik_servo.o: $(SKETCH)/ik_servo.ino $(FW_HDR) $(BUILD)/obj/defs.stamp
	$(AVR_CXX) $(AVR_CXXFLAGS) -x c++ -c $< -o $@

$(BUILD)/obj/%.o: $(SKETCH)/%.cpp $(FW_HDR) $(BUILD)/obj/defs.stamp
	$(AVR_CXX) $(AVR_CXXFLAGS) -c $< -o $@

$(BUILD)/ik_servo.elf: $(FW_OBJ)
	$(AVR_CXX) $(AVR_LDFLAGS) $^ -o $@

$(BUILD)/ik_servo.hex: $(BUILD)/ik_servo.elf
	$(AVR_OBJCOPY) -O ihex -R .eeprom $< $@

size: $(BUILD)/ik_servo.elf
	$(AVR_SIZE) $<

$(BUILD)/test_core: $(HERE)test/test_core.c $(CORE) $(HERE)ikfw_core.h | $(BUILD)/obj
	$(CC) $(HOST_CFLAGS) $(SANITIZE) $(HERE)test/test_core.c $(CORE) -o $@

host-test: $(BUILD)/test_core
	$(BUILD)/test_core

sim: $(BUILD)/ikfw_sim

$(BUILD)/ikfw_sim: $(HERE)sim/ikfw_sim.c | $(BUILD)/obj
	$(CC) $(SIM_CFLAGS) $< -o $@ $(SIM_LIBS)

arduino: | $(BUILD)/obj
	rm -rf $(BUILD)/arduino/ik_servo
	mkdir -p $(BUILD)/arduino/ik_servo
	cp $(FW_SRC) $(FW_HDR) $(CORE) $(BUILD)/arduino/ik_servo/
	@echo "open $(BUILD)/arduino/ik_servo/ik_servo.ino in the Arduino IDE"

flash: $(BUILD)/ik_servo.hex
	avrdude -p $(MCU) -c arduino -P $(PORT) -b 115200 -D -U flash:w:$<:i

clean:
	rm -rf $(BUILD)

FORCE:
