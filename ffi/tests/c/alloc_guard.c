/* LD_PRELOAD shim for tests: counts the calls to the allocator (malloc, calloc, realloc, free,
 * memalign, aligned_alloc, posix_memalign) and to clock_nanosleep made by any thread, and by
 * the threads whose name (prctl PR_GET_NAME) is ALLOC_GUARD_THREAD; prints both at exit:
 *   alloc-guard: thread rt-follow: A allocator calls, S sleeps; all threads: T allocator calls
 * The sleeps show that the watched thread ran; the total shows that the shim is in place.
 *
 *   gcc -shared -fPIC -O2 -DALLOC_GUARD_THREAD='"rt-follow"' alloc_guard.c -o alloc_guard.so
 *   LD_PRELOAD=./alloc_guard.so program ...
 * or compiled into the program (no_allocs.c), whose definitions interpose glibc's just as well.
 * glibc only: it forwards to glibc's __libc_* entry points. */
#define _GNU_SOURCE
#include <errno.h>
#include <stdatomic.h>
#include <stddef.h>
#include <stdio.h>
#include <string.h>
#include <sys/prctl.h>
#include <sys/syscall.h>
#include <time.h>
#include <unistd.h>

#ifndef ALLOC_GUARD_THREAD
#error "define ALLOC_GUARD_THREAD as the watched thread's name"
#endif

extern void *__libc_malloc(size_t);
extern void *__libc_calloc(size_t, size_t);
extern void *__libc_realloc(void *, size_t);
extern void __libc_free(void *);
extern void *__libc_memalign(size_t, size_t);

static atomic_long watched_calls, watched_sleeps, all_calls;

static int in_watched_thread(void) {
    char name[16] = {0};
    prctl(PR_GET_NAME, name, 0, 0, 0);
    return strcmp(name, ALLOC_GUARD_THREAD) == 0;
}

static void count(void) {
    atomic_fetch_add(&all_calls, 1);
    if (in_watched_thread()) atomic_fetch_add(&watched_calls, 1);
}

void *malloc(size_t n) {
    count();
    return __libc_malloc(n);
}
void *calloc(size_t n, size_t size) {
    count();
    return __libc_calloc(n, size);
}
void *realloc(void *p, size_t n) {
    count();
    return __libc_realloc(p, n);
}
void free(void *p) {
    if (p) count();
    __libc_free(p);
}
void *memalign(size_t align, size_t n) {
    count();
    return __libc_memalign(align, n);
}
void *aligned_alloc(size_t align, size_t n) {
    count();
    return __libc_memalign(align, n);
}
int posix_memalign(void **out, size_t align, size_t n) {
    count();
    void *p = __libc_memalign(align, n);
    if (!p) return ENOMEM;
    *out = p;
    return 0;
}

int clock_nanosleep(clockid_t clock, int flags, const struct timespec *t, struct timespec *rem) {
    if (in_watched_thread()) atomic_fetch_add(&watched_sleeps, 1);
    return syscall(SYS_clock_nanosleep, clock, flags, t, rem) == 0 ? 0 : errno;
}

__attribute__((destructor)) static void report(void) {
    char line[160];
    int n = snprintf(line, sizeof line,
                     "alloc-guard: thread %s: %ld allocator calls, %ld sleeps; all threads: %ld "
                     "allocator calls\n",
                     ALLOC_GUARD_THREAD, atomic_load(&watched_calls),
                     atomic_load(&watched_sleeps), atomic_load(&all_calls));
    if (n > 0) (void)!write(2, line, (size_t)n);
}
