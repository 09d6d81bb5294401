# The simavr harness for firmware-in-the-loop tests (docs/firmware.md).
#
#   apt-get install simavr libsimavr-dev libsimavrparts1   (Debian 12: simavr 1.6)
#   make -C sim/simavr            # -> sim/simavr/build/airsled-simavr
#
# Our code compiles with -Wall -Wextra -Werror; simavr's headers are third-party and included
# as system headers (-isystem), so their own warnings do not fail our build. simavr.pc names
# libelf in Requires.private, which Debian's libelf-dev would be needed to resolve: the flags
# are given directly instead of through pkg-config.
CC        ?= cc
SIMAVR_INC ?= /usr/include/simavr
BUILD     ?= build
CFLAGS    ?= -O2 -g
CFLAGS    += -std=gnu11 -Wall -Wextra -Werror
CPPFLAGS  += -isystem $(SIMAVR_INC)
LDLIBS    += -lsimavr

HARNESS := $(BUILD)/airsled-simavr

.PHONY: all clean check-deps

all: $(HARNESS)

check-deps:
	@test -f $(SIMAVR_INC)/sim_avr.h || { \
	  echo "sim/simavr: no simavr headers in $(SIMAVR_INC); apt-get install libsimavr-dev" >&2; \
	  exit 2; }

$(HARNESS): harness.c Makefile | check-deps
	@mkdir -p $(BUILD)
	$(CC) $(CPPFLAGS) $(CFLAGS) -o $@ harness.c $(LDFLAGS) $(LDLIBS)

clean:
	rm -rf $(BUILD)
