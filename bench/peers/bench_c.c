/* Latency of libmmvae's generate (or caption) through the C ABI: batch 1, one thread,
 * p50 / p99 / max over CALLS timed calls after 100 warm-up calls, on a seeded input.
 *
 *   cc -std=c11 -O2 -Wall -Wextra -Werror -pedantic -Iinclude bench/peers/bench_c.c \
 *      -Ltarget/release -Wl,-rpath,$PWD/target/release -lmmvae -lm -o bench_c
 *   taskset -c 1 ./bench_c MODEL.safetensors CALLS [generate|caption] [COLD_BYTES]
 *
 * COLD_BYTES > 0: before each timed call (outside its time), read one byte of every cache line
 * of a buffer that large, so the call finds its weights and buffers evicted, as after other
 * work of a controller: 8 MB leaves them in this CPU's 16 MiB L3, 32 MB evicts them to DRAM.
 *
 * Prints one line: "c-abi PATH p50_us=.. p99_us=.. max_us=.. calls=.. checksum=.. cpu_p50_us=..
 * cpu_max_us=.." (wall, then on-CPU time), then what
 * the tail is made of: the same percentiles (and p99.9) of each call's wall time and of its
 * on-CPU time (CLOCK_THREAD_CPUTIME_ID: the time this thread ran, so preemption by other
 * processes is left out), the minor / major page faults and the voluntary / involuntary context
 * switches of the (single-threaded) process during the timed calls (getrusage), how many slow calls (wall > 1.5 x p50) were
 * also slow on the CPU, and the host's steal on this CPU during the timed calls (/proc/stat: the
 * time a virtual machine's CPU waited for the host) beside the calls' wall time above p50.
 * Real-time scheduling (`chrt -f 50`) keeps the guest's other processes off the core; steal is
 * what is left.
 */
#define _GNU_SOURCE
#include <sched.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/resource.h>
#include <time.h>

#include "mmvae.h"

#define WARMUP 100

static int fail(const char *what, mmvae_result r) {
    char msg[512];
    mmvae_last_error_message(msg, sizeof msg, NULL);
    fprintf(stderr, "bench_c: %s failed (%s): %s\n", what, mmvae_result_name(r), msg);
    return 1;
}

static double clock_us(clockid_t id) {
    struct timespec t;
    clock_gettime(id, &t);
    return (double)t.tv_sec * 1e6 + (double)t.tv_nsec / 1e3;
}

static double now_us(void) { return clock_us(CLOCK_MONOTONIC); }

static double cpu_us(void) { return clock_us(CLOCK_THREAD_CPUTIME_ID); }

/* Steal of CPU `cpu` so far, in USER_HZ ticks (100 per second on every Linux ABI), from the
 * eighth number of its /proc/stat line; -1 where that cannot be read. */
static long long steal_ticks(int cpu) {
    FILE *f = fopen("/proc/stat", "r");
    if (!f) return -1;
    char line[512], want[16];
    snprintf(want, sizeof want, "cpu%d ", cpu);
    long long v[8], out = -1;
    while (fgets(line, sizeof line, f)) {
        if (strncmp(line, want, strlen(want)) == 0 &&
            sscanf(line + strlen(want), "%lld %lld %lld %lld %lld %lld %lld %lld", &v[0], &v[1],
                   &v[2], &v[3], &v[4], &v[5], &v[6], &v[7]) == 8) {
            out = v[7];
            break;
        }
    }
    fclose(f);
    return out;
}

static int cmp_double(const void *a, const void *b) {
    double x = *(const double *)a, y = *(const double *)b;
    return (x > y) - (x < y);
}

/* A fixed pseudo-random image (xorshift64 from a seed): the same bytes on every run. */
static void seeded_image(uint8_t *img, size_t n, uint64_t seed) {
    for (size_t i = 0; i < n; i++) {
        seed ^= seed << 13;
        seed ^= seed >> 7;
        seed ^= seed << 17;
        img[i] = (uint8_t)(seed >> 56);
    }
}

/* The value at quantile q of n sorted values. */
static double at(const double *sorted, long n, double q) {
    long i = (long)(q * (double)(n - 1) + 0.5);
    return sorted[i];
}

static void print_spread(const char *what, double *v, long n) {
    qsort(v, (size_t)n, sizeof(double), cmp_double);
    printf("  %s p50_us=%.1f p99_us=%.1f p99.9_us=%.1f max_us=%.1f max/p50=%.2f\n", what,
           at(v, n, 0.5), at(v, n, 0.99), at(v, n, 0.999), v[n - 1], v[n - 1] / at(v, n, 0.5));
}

struct bench {
    mmvae_session *session;
    mmvae_model_info info;
    uint8_t *image;
    float *traj;
    uint32_t tokens[2];
    size_t n_tokens;
    int caption;
};

/* One call of the benched path; *check receives a value of its output. */
static mmvae_result call(struct bench *b, double *check) {
    size_t n = 0;
    size_t image_len = b->info.image_size * b->info.image_size * 3;
    if (b->caption) {
        uint32_t words[64];
        mmvae_result r = mmvae_session_caption(b->session, b->traj, b->info.max_steps,
                                               b->image, image_len, words, 64, &n);
        *check = n > 0 ? (double)words[0] : 0.0;
        return r;
    }
    mmvae_result r = mmvae_session_generate(b->session, b->image, image_len, b->tokens,
                                            b->n_tokens, NULL, b->traj,
                                            b->info.max_steps * b->info.step_dim, &n);
    *check = (double)b->traj[(n - 1) * b->info.step_dim];
    return r;
}

int main(int argc, char **argv) {
    if (argc < 3) {
        fprintf(stderr, "usage: bench_c MODEL.safetensors CALLS [generate|caption] [COLD_BYTES]\n");
        return 2;
    }
    long calls = strtol(argv[2], NULL, 10);
    struct bench b = {0};
    b.caption = argc > 3 && strcmp(argv[3], "caption") == 0;
    long long cold = argc > 4 ? strtoll(argv[4], NULL, 10) : 0;
    if (calls < 1 || (argc > 3 && !b.caption && strcmp(argv[3], "generate") != 0) || cold < 0) {
        fprintf(stderr, "bench_c: CALLS must be >= 1, the path generate or caption and "
                        "COLD_BYTES >= 0\n");
        return 2;
    }
    mmvae_model *model = NULL;
    mmvae_result r = mmvae_model_load_file(argv[1], &model);
    if (r != MMVAE_RESULT_OK) return fail("mmvae_model_load_file", r);
    if ((r = mmvae_model_info_get(model, &b.info)) != MMVAE_RESULT_OK) return fail("info", r);
    if ((r = mmvae_session_new(model, &b.session)) != MMVAE_RESULT_OK) return fail("session", r);
    size_t image_len = b.info.image_size * b.info.image_size * 3;
    b.image = malloc(image_len ? image_len : 1);
    b.traj = calloc(b.info.max_steps * b.info.step_dim, sizeof(float));
    double *lat = malloc((size_t)calls * sizeof(double));
    double *cpu = malloc((size_t)calls * sizeof(double));
    double *wall = malloc((size_t)calls * sizeof(double));
    /* filled now, so its pages are mapped before the timed calls */
    volatile uint8_t *evict = calloc(cold > 0 ? (size_t)cold : 1, 1);
    if (!b.image || !b.traj || !lat || !cpu || !wall || !evict) return 1;
    for (long long k = 0; k < cold; k += 64) evict[k] = 1;
    /* touched now, so the page faults counted below are the library's own */
    memset(lat, 0, (size_t)calls * sizeof(double));
    memset(cpu, 0, (size_t)calls * sizeof(double));
    memset(wall, 0, (size_t)calls * sizeof(double));
    seeded_image(b.image, image_len, 7);
    /* Tokens 1 and 2 ("move left" in the simulator's vocabulary); none without language. */
    b.n_tokens = b.info.vocab_size > 2 ? 2 : 0;
    b.tokens[0] = 1;
    b.tokens[1] = 2;
    if (b.caption) { /* caption the trajectory this model generates */
        double c;
        b.caption = 0;
        if ((r = call(&b, &c)) != MMVAE_RESULT_OK) return fail("generate", r);
        b.caption = 1;
    }

    double check = 0.0, sum = 0.0;
    for (int i = 0; i < WARMUP; i++)
        if ((r = call(&b, &check)) != MMVAE_RESULT_OK) return fail("warm-up call", r);
    struct rusage before, after;
    int on_cpu = sched_getcpu();
    long long steal0 = steal_ticks(on_cpu);
    getrusage(RUSAGE_SELF, &before);
    for (long i = 0; i < calls; i++) {
        for (long long k = 0; k < cold; k += 64) (void)evict[k]; /* volatile: each is read */
        double t0 = now_us(), c0 = cpu_us();
        r = call(&b, &check);
        cpu[i] = cpu_us() - c0;
        lat[i] = now_us() - t0;
        if (r != MMVAE_RESULT_OK) return fail("timed call", r);
        sum += check;
    }
    getrusage(RUSAGE_SELF, &after);
    long long steal1 = steal_ticks(on_cpu);
    memcpy(wall, lat, (size_t)calls * sizeof(double));
    qsort(lat, (size_t)calls, sizeof(double), cmp_double);
    double *cpu_sorted = malloc((size_t)calls * sizeof(double));
    if (!cpu_sorted) return 1;
    memcpy(cpu_sorted, cpu, (size_t)calls * sizeof(double));
    qsort(cpu_sorted, (size_t)calls, sizeof(double), cmp_double);
    printf("c-abi %s p50_us=%.1f p99_us=%.1f max_us=%.1f calls=%ld checksum=%.6g "
           "cpu_p50_us=%.1f cpu_max_us=%.1f",
           b.caption ? "caption" : "generate", lat[calls / 2], lat[(calls * 99) / 100],
           lat[calls - 1], calls, sum / (double)calls, cpu_sorted[calls / 2],
           cpu_sorted[calls - 1]);
    if (cold > 0) printf(" cold_bytes=%lld", cold);
    printf("\n");
    /* slow calls: wall > 1.5 x p50; of those, how many also ran > 1.5 x the on-CPU p50 */
    double wall_p50 = lat[calls / 2], cpu_p50 = cpu_sorted[calls / 2];
    long slow = 0, slow_on_cpu = 0;
    double excess_us = 0.0;
    for (long i = 0; i < calls; i++) {
        if (wall[i] > wall_p50) excess_us += wall[i] - wall_p50;
        if (wall[i] > 1.5 * wall_p50) {
            slow++;
            slow_on_cpu += cpu[i] > 1.5 * cpu_p50;
        }
    }
    print_spread("wall  ", lat, calls);
    print_spread("on-cpu", cpu, calls);
    printf("  timed calls: minor faults %ld, major faults %ld, voluntary switches %ld, "
           "involuntary switches %ld; wall > 1.5 x p50: %ld calls, of which on-CPU > 1.5 x "
           "p50: %ld\n",
           after.ru_minflt - before.ru_minflt, after.ru_majflt - before.ru_majflt,
           after.ru_nvcsw - before.ru_nvcsw, after.ru_nivcsw - before.ru_nivcsw, slow,
           slow_on_cpu);
    if (steal0 >= 0 && steal1 >= 0)
        printf("  host steal on cpu%d during the timed calls: %.0f ms; the calls' wall time above "
               "p50: %.0f ms\n",
               on_cpu, (double)(steal1 - steal0) * 10.0, excess_us / 1000.0);
    free(cpu_sorted);
    free(wall);
    free(cpu);
    free(lat);
    free(b.traj);
    free(b.image);
    mmvae_session_free(b.session);
    mmvae_model_free(model);
    return 0;
}
