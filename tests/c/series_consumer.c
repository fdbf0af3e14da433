/* A firmware-side consumer of a mavcal c-series header, for tests/test_export_c_series.py.
 *
 * Build: gcc -std=c99 -Wall -Wextra -Werror -pedantic -Wconversion \
 *            -DSERIES_HEADER='"path/to/series.h"' -DPREFIX=name series_consumer.c [other.c]
 * stdin:  lines "r ANGLE" (float radians), "c COUNTS" (raw counts, float path),
 *         "q COUNTS" (raw counts, integer path), "p PHASE" (integer path at a phase).
 * stdout: one line per input: "%a" of the float result, or the integer result.
 */
#include <stdint.h>
#include <stdio.h>

#include SERIES_HEADER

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
            printf("%a\n", (double)CAT(PREFIX, _effort)(angle_rad));
        } else if (kind == 'c' || kind == 'q' || kind == 'p') {
            long long value = 0;
            if (scanf("%lld", &value) != 1) {
                return 2;
            }
            if (kind == 'c') {
                printf("%a\n", (double)CAT(PREFIX, _effort_counts)((int32_t)value));
            } else if (kind == 'q') {
                printf("%ld\n", (long)CAT(PREFIX, _effort_q)((int32_t)value));
            } else {
                printf("%ld\n", (long)CAT(PREFIX, _effort_q_phase)((uint32_t)value));
            }
        } else {
            return 2;
        }
    }
    return 0;
}
