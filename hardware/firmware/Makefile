# Builds the UNO firmware with Debian's avr-gcc and arduino-core-avr (no arduino-cli).
#   make            -> build/smajoint_fw.elf, build/smajoint_fw.hex, prints avr-size
#   make flash PORT=/dev/ttyACM0   (avrdude, the UNO's optiboot bootloader at 115200)
#   make clean
ARDUINO_DIR ?= /usr/share/arduino/hardware/arduino/avr
CORE_DIR    := $(ARDUINO_DIR)/cores/arduino
VARIANT_DIR := $(ARDUINO_DIR)/variants/standard
BUILD       ?= build
MCU         := atmega328p
F_CPU       := 16000000L
PORT        ?= /dev/ttyACM0

CC      := avr-gcc
CXX     := avr-g++
AR      := avr-gcc-ar
OBJCOPY := avr-objcopy
SIZE    := avr-size

# -DDECIMAL_DIG: gcc-avr 5.4 defines it only for C, WString.cpp needs it in C++ (upstream issue).
DEFS  := -mmcu=$(MCU) -DF_CPU=$(F_CPU) -DARDUINO=10807 -DARDUINO_AVR_UNO -DARDUINO_ARCH_AVR \
         -DDECIMAL_DIG=__DECIMAL_DIG__
OPT   := -Os -flto -ffunction-sections -fdata-sections
INC   := -I$(CORE_DIR) -I$(VARIANT_DIR)
CFLAGS   := $(DEFS) $(OPT) $(INC) -std=gnu11 -w
CXXFLAGS := $(DEFS) $(OPT) $(INC) -std=gnu++11 -fno-exceptions -fno-threadsafe-statics -fpermissive -w
SKETCH_FLAGS := $(DEFS) $(OPT) $(INC) -std=gnu++11 -fno-exceptions -fno-threadsafe-statics -Wall -Wextra
LDFLAGS  := -mmcu=$(MCU) -Os -flto -fuse-linker-plugin -Wl,--gc-sections

CORE_C   := $(wildcard $(CORE_DIR)/*.c)
CORE_CPP := $(wildcard $(CORE_DIR)/*.cpp)
CORE_S   := $(wildcard $(CORE_DIR)/*.S)
CORE_OBJ := $(patsubst $(CORE_DIR)/%,$(BUILD)/core/%.o,$(CORE_C) $(CORE_CPP) $(CORE_S))

.PHONY: all size flash clean
all: $(BUILD)/smajoint_fw.hex size

$(BUILD)/core/%.c.o: $(CORE_DIR)/%.c | $(BUILD)/core
	$(CC) $(CFLAGS) -c $< -o $@
$(BUILD)/core/%.cpp.o: $(CORE_DIR)/%.cpp | $(BUILD)/core
	$(CXX) $(CXXFLAGS) -c $< -o $@
$(BUILD)/core/%.S.o: $(CORE_DIR)/%.S | $(BUILD)/core
	$(CC) $(DEFS) $(INC) -x assembler-with-cpp -c $< -o $@

$(BUILD)/core.a: $(CORE_OBJ)
	rm -f $@
	$(AR) rcs $@ $^

# The sketch is plain C++: Arduino.h included explicitly, functions defined before use
# (no prototype generation as the IDE does).
$(BUILD)/smajoint_fw.o: smajoint_fw.ino onboard_params.h Makefile | $(BUILD)
	$(CXX) $(SKETCH_FLAGS) -x c++ -include Arduino.h -c $< -o $@

$(BUILD)/smajoint_fw.elf: $(BUILD)/smajoint_fw.o $(BUILD)/core.a
	$(CC) $(LDFLAGS) $^ -o $@ -lm

$(BUILD)/smajoint_fw.hex: $(BUILD)/smajoint_fw.elf
	$(OBJCOPY) -O ihex -R .eeprom $< $@

size: $(BUILD)/smajoint_fw.elf
	$(SIZE) --mcu=$(MCU) -C $< 2>/dev/null || $(SIZE) $<

flash: $(BUILD)/smajoint_fw.hex
	avrdude -p $(MCU) -c arduino -P $(PORT) -b 115200 -D -U flash:w:$<:i

$(BUILD) $(BUILD)/core:
	mkdir -p $@

clean:
	rm -rf $(BUILD)
