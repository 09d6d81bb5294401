# Host build of the firmware's plain-C protocol and calibration code, and its unit tests.
#   make -C firmware/tests test          gcc, warnings as errors, AddressSanitizer + UBSan
#   make -C firmware/tests test SANITIZE=   the same without sanitizers
CC ?= gcc
SRC_DIR := ../airsled
BUILD ?= ../build/host
SANITIZE ?= -fsanitize=address,undefined -fno-sanitize-recover=all
CFLAGS ?= -std=c99 -O2 -g -Wall -Wextra -Wpedantic -Wconversion -Werror
TEST := $(BUILD)/test_protocol

.PHONY: all test clean
all: $(TEST)

$(TEST): test_protocol.c $(SRC_DIR)/protocol.c $(SRC_DIR)/protocol.h \
         $(SRC_DIR)/calibration.c $(SRC_DIR)/calibration.h $(SRC_DIR)/config.h
	@mkdir -p $(BUILD)
	$(CC) $(CFLAGS) $(SANITIZE) -I$(SRC_DIR) test_protocol.c $(SRC_DIR)/protocol.c \
	    $(SRC_DIR)/calibration.c -lm -o $@

test: $(TEST)
	$(TEST)

clean:
	rm -rf $(BUILD)
