/* generate, caption and encode make no system call. After loading the model, creating the
 * session and one call of each, the process enters seccomp's strict mode: from then on only
 * read, write, _exit and sigreturn are allowed, and any other system call (mmap, futex, brk,
 * clock_nanosleep, ...) kills it with SIGKILL. It then calls each function 100 times, writes
 * "no-syscalls: N calls, checksum C" and exits through the raw exit system call.
 *
 * Usage: no_syscalls MODEL [--load-after] [--traced]
 *   --load-after: also load the model once in strict mode, which opens a file and must be
 *   killed: the check that the sandbox is in force.
 *   --traced: no sandbox (qemu-user refuses seccomp); the section that strict mode would cover
 *   is marked by a getppid system call at each end instead, for a tracer (qemu-aarch64 -strace)
 *   to count the system calls between them. With --load-after the load happens inside it. */
#define _GNU_SOURCE
#include <linux/seccomp.h>
#include <stdio.h>
#include <string.h>
#include <sys/prctl.h>
#include <sys/syscall.h>
#include <unistd.h>

#include "mmvae.h"

#define CALLS 100

static void say(const char *text) { (void)!write(1, text, strlen(text)); }

static void finish(int code) { syscall(SYS_exit, code); }

/* One end of the traced section: a system call nothing else here makes. */
static void mark(void) { (void)syscall(SYS_getppid); }

int main(int argc, char **argv) {
    if (argc < 2) {
        fprintf(stderr, "usage: no_syscalls MODEL [--load-after]\n");
        return 2;
    }
    int load_after = 0, traced = 0;
    for (int i = 2; i < argc; i++) {
        if (strcmp(argv[i], "--load-after") == 0) {
            load_after = 1;
        } else if (strcmp(argv[i], "--traced") == 0) {
            traced = 1;
        } else {
            fprintf(stderr, "no_syscalls: unknown option %s\n", argv[i]);
            return 2;
        }
    }
    mmvae_model *model = NULL;
    mmvae_session *session = NULL;
    mmvae_model_info info;
    if (mmvae_model_load_file(argv[1], &model) != MMVAE_RESULT_OK ||
        mmvae_model_info_get(model, &info) != MMVAE_RESULT_OK ||
        mmvae_session_new(model, &session) != MMVAE_RESULT_OK) {
        fprintf(stderr, "setup failed\n");
        return 1;
    }
    /* Buffers on the stack, sized for the test model, so nothing here allocates either. */
    static unsigned char image[64 * 64 * 3];
    static float traj[128 * 4], mu[64], var[64];
    uint32_t tokens[8], caption[8];
    size_t image_len = info.image_size * info.image_size * info.image_channels, n = 0, steps = 0;
    if (image_len > sizeof image || info.max_steps * info.step_dim > 128 * 4 ||
        info.latent_dim > 64 || info.max_tokens > 8) {
        fprintf(stderr, "the model is larger than this test's buffers\n");
        return 1;
    }
    for (size_t i = 0; i < image_len; i++) image[i] = (unsigned char)(i * 37 % 251);
    if (mmvae_model_tokenize(model, "move left the soap", tokens, 8, &n) != MMVAE_RESULT_OK) {
        fprintf(stderr, "tokenize failed\n");
        return 1;
    }
    fflush(NULL);

    double checksum = 0.0;
    int calls = 0;
    for (int round = 0; round <= CALLS; round++) {
        if (round == 1 && traced) {
            mark();
        } else if (round == 1 && prctl(PR_SET_SECCOMP, SECCOMP_MODE_STRICT) != 0) {
            perror("prctl(PR_SET_SECCOMP)");
            return 1;
        }
        size_t words = 0;
        if (mmvae_session_generate(session, image, image_len, tokens, n, NULL, traj,
                                   info.max_steps * info.step_dim, &steps) != MMVAE_RESULT_OK ||
            mmvae_session_caption(session, traj, steps, image, image_len, caption, 8, &words) !=
                MMVAE_RESULT_OK ||
            mmvae_session_encode(session, image, image_len, traj, steps, tokens, n, mu, var,
                                 info.latent_dim) != MMVAE_RESULT_OK) {
            say("no-syscalls: a call failed\n");
            finish(1);
        }
        checksum += (double)traj[steps * info.step_dim - 1] + (double)mu[0] + (double)words;
        calls += 3;
        if (round == 1 && load_after) {
            mmvae_model *again = NULL;
            (void)mmvae_model_load_file(argv[1], &again);
            if (!traced) {
                say("no-syscalls: loading a model in strict mode was not stopped\n");
                finish(1);
            }
            mmvae_model_free(again);
        }
    }
    if (traced) mark();
    char line[96];
    int len = snprintf(line, sizeof line, "no-syscalls: %d calls, checksum %.6g\n", calls - 3,
                       checksum);
    if (len > 0) (void)!write(1, line, (size_t)len);
    finish(0);
    return 0;
}
