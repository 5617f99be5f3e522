# Builds the theta_hand firmware for an Arduino Mega 2560 and the simavr host that runs it, into build/:
#   build/theta_hand.elf    the sketch linked against Debian's Arduino AVR core (package arduino-core-avr)
#   build/theta_hand.hex    the same for avrdude (`make hex`)
#   build/theta_sim_host    runs the ELF in simavr, the UART on a pty, servo pulses measured (sim/theta_sim_host.c)
# Needs the Debian packages gcc-avr binutils-avr avr-libc arduino-core-avr libsimavr-dev
# (scripts/install-system-deps.sh installs them). `make -C firmware` from the repository root.

ARDUINO_AVR ?= /usr/share/arduino/hardware/arduino/avr
SIMAVR_INCLUDE ?= /usr/include/simavr
CORE := $(ARDUINO_AVR)/cores/arduino
VARIANT := $(ARDUINO_AVR)/variants/mega
SKETCH := theta_hand
BUILD := build

MCU := atmega2560
F_CPU := 16000000L
AVR_CC := avr-gcc
AVR_CXX := avr-g++
AVR_SIZE := avr-size

# The flags of the Arduino IDE's platform.txt for the Mega, without LTO. WString.cpp needs DECIMAL_DIG, which
# Debian's avr-libc leaves undefined.
AVR_FLAGS := -mmcu=$(MCU) -DF_CPU=$(F_CPU) -DARDUINO=10807 -DARDUINO_AVR_MEGA2560 -DARDUINO_ARCH_AVR \
	-Os -g -ffunction-sections -fdata-sections -MMD -I$(CORE) -I$(VARIANT)
AVR_CFLAGS := $(AVR_FLAGS) -std=gnu11
AVR_CXXFLAGS := $(AVR_FLAGS) -std=gnu++11 -fno-exceptions -fno-threadsafe-statics -DDECIMAL_DIG=17
CORE_WARNINGS := -w
SKETCH_WARNINGS := -Wall -Wextra

HOST_CC ?= gcc
HOST_CFLAGS := -O2 -g -Wall -Wextra -std=gnu11 -I$(SIMAVR_INCLUDE) -I$(SKETCH)
HOST_LIBS := -lsimavr -lutil

CORE_SOURCES := $(wildcard $(CORE)/*.c $(CORE)/*.cpp $(CORE)/*.S)
CORE_OBJECTS := $(patsubst $(CORE)/%,$(BUILD)/core/%.o,$(CORE_SOURCES))
SKETCH_SOURCES := $(wildcard $(SKETCH)/*.cpp)
SKETCH_OBJECTS := $(BUILD)/sketch/$(SKETCH).ino.o $(patsubst $(SKETCH)/%,$(BUILD)/sketch/%.o,$(SKETCH_SOURCES))

.PHONY: all firmware hex host size clean

all: firmware host

firmware: $(BUILD)/$(SKETCH).elf

host: $(BUILD)/theta_sim_host

# For a real Mega: avrdude -p atmega2560 -c wiring -P /dev/ttyACM0 -b 115200 -D -U flash:w:build/theta_hand.hex:i
hex: $(BUILD)/$(SKETCH).hex

$(BUILD)/$(SKETCH).hex: $(BUILD)/$(SKETCH).elf
	avr-objcopy -O ihex -R .eeprom $< $@

size: $(BUILD)/$(SKETCH).elf
	$(AVR_SIZE) -C --mcu=$(MCU) $<

$(BUILD)/core/%.c.o: $(CORE)/%.c
	@mkdir -p $(@D)
	$(AVR_CC) -c $(AVR_CFLAGS) $(CORE_WARNINGS) $< -o $@

$(BUILD)/core/%.cpp.o: $(CORE)/%.cpp
	@mkdir -p $(@D)
	$(AVR_CXX) -c $(AVR_CXXFLAGS) $(CORE_WARNINGS) $< -o $@

$(BUILD)/core/%.S.o: $(CORE)/%.S
	@mkdir -p $(@D)
	$(AVR_CC) -c $(AVR_CFLAGS) -x assembler-with-cpp $< -o $@

$(BUILD)/core.a: $(CORE_OBJECTS)
	rm -f $@
	avr-ar rcs $@ $^

# The .ino is C++ with Arduino.h included first, as the Arduino IDE compiles it.
$(BUILD)/sketch/$(SKETCH).ino.o: $(SKETCH)/$(SKETCH).ino
	@mkdir -p $(@D)
	$(AVR_CXX) -c $(AVR_CXXFLAGS) $(SKETCH_WARNINGS) -I$(SKETCH) -x c++ -include Arduino.h $< -o $@

$(BUILD)/sketch/%.cpp.o: $(SKETCH)/%.cpp
	@mkdir -p $(@D)
	$(AVR_CXX) -c $(AVR_CXXFLAGS) $(SKETCH_WARNINGS) -I$(SKETCH) $< -o $@

$(BUILD)/$(SKETCH).elf: $(SKETCH_OBJECTS) $(BUILD)/core.a
	$(AVR_CC) -mmcu=$(MCU) -Os -Wl,--gc-sections -o $@ $(SKETCH_OBJECTS) $(BUILD)/core.a -lm

$(BUILD)/theta_sim_host: sim/theta_sim_host.c $(SKETCH)/hand_config.h
	@mkdir -p $(@D)
	$(HOST_CC) $(HOST_CFLAGS) $< -o $@ $(HOST_LIBS)

clean:
	rm -rf $(BUILD)

-include $(wildcard $(BUILD)/core/*.d $(BUILD)/sketch/*.d)
