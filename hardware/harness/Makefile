# Builds the firmware-in-the-loop harness against Debian's libsimavr (simavr, libsimavr-dev).
#   make  -> build/smajoint-avr-harness
# simavr.pc names libelf.pc, which Debian does not ship, so the flags are given directly.
SIMAVR_INC ?= /usr/include/simavr
BUILD      ?= build
CC         ?= cc
CFLAGS     ?= -O2 -g -Wall -Wextra
LDLIBS     := -lsimavr -lutil

.PHONY: all clean
all: $(BUILD)/smajoint-avr-harness

$(BUILD)/smajoint-avr-harness: harness.c Makefile | $(BUILD)
	$(CC) $(CFLAGS) -I$(SIMAVR_INC) $< -o $@ $(LDLIBS)

$(BUILD):
	mkdir -p $@

clean:
	rm -rf $(BUILD)
