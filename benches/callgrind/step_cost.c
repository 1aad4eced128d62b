/*
 * Runs snmnn_step N times on a real input stream, for instruction counts
 * under valgrind's callgrind (see benches/bench_cexport.py and
 * docs/flight_controller.md).
 *
 *   cc -std=c99 -O2 -DNET_HEADER='"snmnn_f32.h"' -I DIR step_cost.c -o step_cost -lm
 *   valgrind --tool=callgrind --callgrind-out-file=/dev/null ./step_cost INPUTS N
 *
 * NET_HEADER is a header exported with the default name "snmnn".
 * INPUTS: u32 rows, then rows x SNMNN_N_IN raw float64 inputs (little-endian),
 * used cyclically. Prints the sum of every output so nothing is optimised
 * away. Reading the file is start-up cost: it cancels in the difference of
 * two runs with different N.
 */
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>

#ifndef NET_HEADER
#define NET_HEADER "snmnn.h"
#endif
#define SNMNN_IMPLEMENTATION
#include NET_HEADER

int main(int argc, char **argv)
{
    FILE *f;
    uint32_t rows;
    double *raw;
    snmnn_real *x;
    snmnn_real y[SNMNN_N_OUT];
    snmnn_state s;
    long k, steps;
    size_t i, n;
    double sum = 0.0;

    if (argc != 3) {
        fprintf(stderr, "usage: %s INPUTS N\n", argv[0]);
        return 2;
    }
    steps = strtol(argv[2], NULL, 10);
    f = fopen(argv[1], "rb");
    if (f == NULL || fread(&rows, sizeof rows, 1, f) != 1 || rows == 0) {
        fprintf(stderr, "cannot read %s\n", argv[1]);
        return 1;
    }
    n = (size_t)rows * SNMNN_N_IN;
    raw = malloc(n * sizeof *raw);
    x = malloc(n * sizeof *x);
    if (raw == NULL || x == NULL || fread(raw, sizeof *raw, n, f) != n) {
        fprintf(stderr, "cannot read %lu rows from %s\n", (unsigned long)rows, argv[1]);
        return 1;
    }
    fclose(f);
    for (i = 0; i < n; ++i) x[i] = (snmnn_real)raw[i];

    snmnn_init(&s);
    for (k = 0; k < steps; ++k) {
        snmnn_step(&s, x + (size_t)(k % (long)rows) * SNMNN_N_IN, y);
        for (i = 0; i < SNMNN_N_OUT; ++i) sum += (double)y[i];
    }
    printf("%.17e\n", sum);
    free(raw);
    free(x);
    return 0;
}
