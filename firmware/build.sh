#!/usr/bin/env bash
# Compile the airsled firmware for the Arduino Nano (ATmega328P, 16 MHz) with Debian's
# toolchain, without the Arduino IDE:
#
#   apt-get install gcc-avr avr-libc arduino-core-avr
#   firmware/build.sh            # -> firmware/build/nano/airsled.{elf,hex}
#
# Our own sources (the sketch, protocol.c, calibration.c) compile with -Wall -Wextra -Werror.
# The Arduino core is third-party code: it compiles with the same warnings on, and every
# warning it prints must match a line of firmware/known-warnings.txt, where each one is
# explained; anything else fails the build. Flash and RAM use are reported and checked
# against the Nano's limits with a margin (see FLASH_BUDGET / RAM_BUDGET below).
#
# Environment: AIRSLED_FIRMWARE_BUILD (output folder), AIRSLED_KNOWN_WARNINGS (another list),
# ARDUINO_AVR (another core: /usr/share/arduino/hardware/arduino/avr).
#
# Flash with:  avrdude -p atmega328p -c arduino -P /dev/ttyUSB0 -b 115200 \
#                      -U flash:w:firmware/build/nano/airsled.hex:i
# (old-bootloader Nano clones: -b 57600)
set -euo pipefail
export LC_ALL=C   # warning texts with plain quotes, as known-warnings.txt spells them

HERE="$(cd "$(dirname "${BASH_SOURCE[0]}")" && pwd)"
SKETCH="$HERE/airsled"
OUT="${AIRSLED_FIRMWARE_BUILD:-$HERE/build/nano}"
ARDUINO="${ARDUINO_AVR:-/usr/share/arduino/hardware/arduino/avr}"
CORE="$ARDUINO/cores/arduino"
VARIANT="$ARDUINO/variants/eightanaloginputs"   # boards.txt: nano.build.variant
KNOWN="${AIRSLED_KNOWN_WARNINGS:-$HERE/known-warnings.txt}"

# The Nano: 32 KiB flash less the 2 KiB Optiboot bootloader, 2 KiB SRAM (boards.txt).
FLASH_MAX=30720
RAM_MAX=2048
# Margin: at least 25 % of flash free, and 768 bytes of SRAM left for the stack (the deepest
# call chain, loop -> send_status -> Serial.write under an interrupt, needs well under 200).
FLASH_BUDGET=$((FLASH_MAX * 3 / 4))
RAM_BUDGET=$((RAM_MAX - 768))

for tool in avr-gcc avr-g++ avr-ar avr-objcopy avr-size; do
    command -v "$tool" >/dev/null || {
        echo "build.sh: $tool not found; apt-get install gcc-avr avr-libc arduino-core-avr" >&2
        exit 2
    }
done
[ -f "$CORE/Arduino.h" ] || {
    echo "build.sh: no Arduino core at $CORE; apt-get install arduino-core-avr" >&2
    exit 2
}

rm -rf "$OUT"
mkdir -p "$OUT/core" "$OUT/sketch"

MCU=(-mmcu=atmega328p -DF_CPU=16000000L -DARDUINO=10807 -DARDUINO_AVR_NANO -DARDUINO_ARCH_AVR)
COMMON=(-c -g -Os -Wall -Wextra -ffunction-sections -fdata-sections -MMD)
CFLAGS=("${COMMON[@]}" -std=gnu11)
# DECIMAL_DIG: Debian's arduino-core-avr with gcc-avr 5.4 uses it in C++ mode, where avr-libc's
# <float.h> does not define it; the compiler's own macro has the same value.
CXXFLAGS=("${COMMON[@]}" -std=gnu++11 -fpermissive -fno-exceptions -fno-threadsafe-statics
    -DDECIMAL_DIG=__DECIMAL_DIG__)
INCLUDES=(-I"$CORE" -I"$VARIANT")

# --- the Arduino core (third-party): warnings collected and checked against the list ------
core_log="$OUT/core-warnings.log"
: >"$core_log"
for src in "$CORE"/*.c "$CORE"/*.cpp "$CORE"/*.S; do
    obj="$OUT/core/$(basename "$src").o"
    case "$src" in
        *.c) avr-gcc "${CFLAGS[@]}" "${MCU[@]}" "${INCLUDES[@]}" "$src" -o "$obj" 2>>"$core_log" ;;
        *.cpp) avr-g++ "${CXXFLAGS[@]}" "${MCU[@]}" "${INCLUDES[@]}" "$src" -o "$obj" 2>>"$core_log" ;;
        *.S) avr-gcc -c -g -x assembler-with-cpp "${MCU[@]}" "${INCLUDES[@]}" "$src" -o "$obj" 2>>"$core_log" ;;
    esac
done
avr-ar rcs "$OUT/core.a" "$OUT"/core/*.o

# A warning line is "path:line:col: warning: text [-Wflag]". Compare "file: text [-Wflag]"
# (no line numbers, which move between core releases) with the explained list.
grep -E ': warning: ' "$core_log" \
    | sed -E 's#^.*/([^/:]+):[0-9]+:[0-9]+: warning: #\1: #' \
    | sort -u >"$OUT/core-warnings.txt" || true
{ grep -vE '^\s*(#|$)' "$KNOWN" || true; } | sed -E 's/\s+#.*$//' | sort -u >"$OUT/known.txt"
unexplained="$(comm -23 "$OUT/core-warnings.txt" "$OUT/known.txt")"
if [ -n "$unexplained" ]; then
    echo "build.sh: the Arduino core printed warnings that firmware/known-warnings.txt does not explain:" >&2
    echo "$unexplained" >&2
    exit 1
fi
n_core_warnings="$(wc -l <"$OUT/core-warnings.txt")"

# --- our sources: no warning allowed ----------------------------------------------------
{
    echo '#include <Arduino.h>'
    echo '#line 1 "airsled.ino"'
    cat "$SKETCH/airsled.ino"
} >"$OUT/sketch/airsled.ino.cpp"
OWN_INCLUDES=("${INCLUDES[@]}" -I"$SKETCH")
avr-g++ "${CXXFLAGS[@]}" -Werror "${MCU[@]}" "${OWN_INCLUDES[@]}" \
    "$OUT/sketch/airsled.ino.cpp" -o "$OUT/sketch/airsled.ino.o"
for src in "$SKETCH"/*.c; do
    avr-gcc "${CFLAGS[@]}" -Werror "${MCU[@]}" "${OWN_INCLUDES[@]}" \
        "$src" -o "$OUT/sketch/$(basename "$src").o"
done

# --- link, image, size --------------------------------------------------------------------
avr-gcc -Os -g -Wl,--gc-sections -mmcu=atmega328p -o "$OUT/airsled.elf" \
    "$OUT"/sketch/*.o "$OUT/core.a" -lm
avr-objcopy -O ihex -R .eeprom "$OUT/airsled.elf" "$OUT/airsled.hex"

read -r text data bss < <(avr-size -A "$OUT/airsled.elf" | awk '
    $1 == ".text" { t = $2 } $1 == ".data" { d = $2 } $1 == ".bss" { b = $2 } $1 == ".noinit" { n = $2 }
    END { print t + 0, d + 0, b + n }')
flash=$((text + data))
ram=$((data + bss))
printf 'airsled firmware for the Arduino Nano (ATmega328P): %s\n' "$OUT/airsled.hex"
printf '  flash %6d bytes of %d (%d %%), budget %d\n' "$flash" "$FLASH_MAX" $((100 * flash / FLASH_MAX)) "$FLASH_BUDGET"
printf '  RAM   %6d bytes of %d (%d %%) static, budget %d (the rest is stack)\n' "$ram" "$RAM_MAX" $((100 * ram / RAM_MAX)) "$RAM_BUDGET"
printf '  warnings: 0 in our sources, %d explained in the Arduino core\n' "$n_core_warnings"
if [ "$flash" -gt "$FLASH_BUDGET" ] || [ "$ram" -gt "$RAM_BUDGET" ]; then
    echo "build.sh: over budget (flash $flash > $FLASH_BUDGET or RAM $ram > $RAM_BUDGET)" >&2
    exit 1
fi
