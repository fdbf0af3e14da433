/* A firmware-side consumer of a mavcal-generated table header, for tests/test_export_c.py.
 *
 * Build: gcc -std=c99|c11 -Wall -Wextra -Werror -pedantic -Wconversion \
 *            -DTABLE_HEADER='"path/to/table.h"' -DPREFIX=name -DUPREFIX=NAME consumer.c
 * stdin:  lines "r ANGLE" (float radians, decimal or hex) and "c COUNTS" (raw encoder counts).
 * stdout: one line per input, the lookup result as a hex float ("%a"), then
 *         "crc COMPUTED HEADER" with the CRC-32 the header's function computes and its #define.
 * Define NO_COUNTS when the header has no raw-count lookup (frame without cpr).
 */
#include <stdint.h>
#include <stdio.h>

#include TABLE_HEADER

#define CAT_(a, b) a##b
#define CAT(a, b) CAT_(a, b)

int main(void)
{
    char kind = 0;
    while (scanf(" %c", &kind) == 1) {
        if (kind == 'r') {
            float angle_rad = 0.0f;
            if (scanf("%f", &angle_rad) != 1) {
                return 2;
            }
            printf("%a\n", (double)CAT(PREFIX, _lookup_rad)(angle_rad));
        } else if (kind == 'c') {
            long counts = 0;
            if (scanf("%ld", &counts) != 1) {
                return 2;
            }
#ifdef NO_COUNTS
            return 3;
#else
            printf("%a\n", (double)CAT(PREFIX, _lookup_counts)((int32_t)counts));
#endif
        } else {
            return 2;
        }
    }
    printf("crc %08lx %08lx\n", (unsigned long)CAT(PREFIX, _crc32)(), (unsigned long)CAT(UPREFIX, _CRC32));
    return 0;
}
