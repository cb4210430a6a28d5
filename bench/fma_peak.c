/* The FP32 multiply-add peak of one core, measured: 12 independent AVX2 multiply-add chains
 * (enough to cover the units' latency on every x86-64 core with two of them), each step one
 * vfmadd of 8 lanes, 2 FLOP per lane. docs/performance.md's shares of peak divide by this.
 *
 *   cc -O2 -mavx2 -mfma bench/fma_peak.c -o fma_peak && taskset -c 1 ./fma_peak
 */
#include <immintrin.h>
#include <stdio.h>
#include <time.h>

#define CHAINS 12
#define STEPS 200000000L

int main(void) {
    __m256 acc[CHAINS];
    const __m256 x = _mm256_set1_ps(1.0000001f), y = _mm256_set1_ps(0.9999999f);
    for (int i = 0; i < CHAINS; i++) acc[i] = _mm256_set1_ps((float)i);
    struct timespec t0, t1;
    clock_gettime(CLOCK_MONOTONIC, &t0);
    for (long k = 0; k < STEPS; k++) {
#pragma GCC unroll 12
        for (int i = 0; i < CHAINS; i++) acc[i] = _mm256_fmadd_ps(acc[i], x, y);
    }
    clock_gettime(CLOCK_MONOTONIC, &t1);
    double s = (double)(t1.tv_sec - t0.tv_sec) + (double)(t1.tv_nsec - t0.tv_nsec) * 1e-9;
    /* the chains' values are printed so the loop cannot be dropped */
    float sum = 0.0f, lanes[8];
    for (int i = 0; i < CHAINS; i++) {
        _mm256_storeu_ps(lanes, acc[i]);
        sum += lanes[0];
    }
    printf("%.1f GFLOP/s (%.3f s; %g)\n", (double)STEPS * CHAINS * 16 / s / 1e9, s, sum);
    return 0;
}
