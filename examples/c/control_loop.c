/* A stand-in for a robot control loop linking libmmvae.
 *
 * Off the real-time path: load the model, create a session (all memory reserved here).
 * Then: generate the whole trajectory from one image and an instruction, and stream it step by
 * step at 25 Hz as a controller would, printing the time each library call took.
 *
 * Usage: control_loop MODEL IMAGE "INSTRUCTION" [--fast] [--bits] [--csv FILE]
 *   IMAGE: binary PPM (P6) or raw RGB bytes of image_size x image_size x 3
 *          (`mmvae scene` writes one: scene.ppm).
 *   --fast: do not sleep between steps.  --bits: print each value's IEEE-754 bits (for tests).
 *   --csv FILE: also write the generated trajectory as CSV (x,y,z,gripper per step), which
 *          `mmvae replay --scene scene.json --trajectory FILE` executes in the simulator.
 *
 * For a real 1 kHz controller, plan off the real-time thread and follow the waypoints in it:
 * examples/cpp/realtime_follow.cpp.
 */
#define _POSIX_C_SOURCE 199309L
#include <errno.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <time.h>

#include "mmvae.h"

static double now_us(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec * 1e6 + (double)t.tv_nsec / 1e3;
}

static int fail(const char *what, mmvae_result r) {
    char msg[512];
    mmvae_last_error_message(msg, sizeof msg, NULL);
    fprintf(stderr, "%s: %s: %s\n", what, mmvae_result_name(r), msg);
    return 1;
}

/* Read `len` RGB bytes from a P6 PPM (maxval 255) or a raw file of exactly `len` bytes.
 * Returns 0, or -1 when the file cannot be opened (errno says why), or -2 when it is not such
 * an image. */
static int read_image(const char *path, unsigned char *out, size_t len) {
    FILE *f = fopen(path, "rb");
    if (!f) return -1;
    char magic[3] = {0};
    int ok = -2;
    if (fread(magic, 1, 2, f) == 2 && magic[0] == 'P' && magic[1] == '6') {
        unsigned w, h, maxval;
        if (fscanf(f, "%u %u %u", &w, &h, &maxval) == 3 && maxval == 255 &&
            (size_t)w * h * 3 == len && fgetc(f) != EOF && fread(out, 1, len, f) == len)
            ok = 0;
    } else {
        rewind(f);
        if (fread(out, 1, len, f) == len && fgetc(f) == EOF) ok = 0;
    }
    fclose(f);
    return ok;
}

/* Write `steps` steps of `dim` values as CSV with the header `mmvae replay` reads. */
static int write_csv(const char *path, const float *traj, size_t steps, size_t dim) {
    FILE *f = fopen(path, "w");
    if (!f) return -1;
    fprintf(f, "x,y,z,gripper\n");
    for (size_t t = 0; t < steps; t++) {
        const float *s = traj + t * dim;
        fprintf(f, "%.9g,%.9g,%.9g,%.9g\n", s[0], s[1], s[2], s[3]);
    }
    return fclose(f) == 0 ? 0 : -1;
}

int main(int argc, char **argv) {
    const char *usage = "usage: %s MODEL IMAGE \"INSTRUCTION\" [--fast] [--bits] [--csv FILE]\n";
    if (argc < 4) {
        fprintf(stderr, usage, argv[0]);
        return 2;
    }
    int fast = 0, bits = 0;
    const char *csv = NULL;
    for (int i = 4; i < argc; i++) {
        if (strcmp(argv[i], "--fast") == 0) {
            fast = 1;
        } else if (strcmp(argv[i], "--bits") == 0) {
            bits = 1;
        } else if (strcmp(argv[i], "--csv") == 0 && i + 1 < argc) {
            csv = argv[++i];
        } else {
            fprintf(stderr, usage, argv[0]);
            return 2;
        }
    }
    if (mmvae_abi_version() != MMVAE_ABI_VERSION) {
        fprintf(stderr, "libmmvae implements ABI %u; this program was built for ABI %u\n",
                (unsigned)mmvae_abi_version(), (unsigned)MMVAE_ABI_VERSION);
        return 1;
    }
    printf("libmmvae %s\n", mmvae_version());

    mmvae_model *model = NULL;
    mmvae_session *session = NULL;
    mmvae_result r;
    double t0 = now_us();
    if ((r = mmvae_model_load_file(argv[1], &model)) != MMVAE_RESULT_OK) return fail("load", r);
    double t1 = now_us();
    if ((r = mmvae_session_new(model, &session)) != MMVAE_RESULT_OK) return fail("session", r);
    double t2 = now_us();
    mmvae_model_info info;
    mmvae_model_info_get(model, &info);
    size_t ws = 0;
    mmvae_session_workspace_bytes(session, &ws);
    printf("load %.0f us, session %.0f us, workspace %zu bytes\n", t1 - t0, t2 - t1, ws);

    size_t image_len = info.image_size * info.image_size * info.image_channels;
    size_t cap = info.max_steps * info.step_dim;
    unsigned char *image = malloc(image_len);
    float *traj = malloc(cap * sizeof(float));
    uint32_t tokens[16];
    size_t n_tokens = 0, steps = 0;
    if (!image || !traj) return 1;
    int read = read_image(argv[2], image, image_len);
    if (read == -1) {
        fprintf(stderr, "%s: %s\n", argv[2], strerror(errno));
        return 1;
    }
    if (read != 0) {
        fprintf(stderr, "%s: not a %zux%zu RGB image (binary PPM or raw bytes)\n", argv[2],
                info.image_size, info.image_size);
        return 1;
    }
    if ((r = mmvae_model_tokenize(model, argv[3], tokens, 16, &n_tokens)) != MMVAE_RESULT_OK)
        return fail("tokenize", r);

    /* The real-time part: no allocation inside the library from here on. */
    double g0 = now_us();
    r = mmvae_session_generate(session, image, image_len, tokens, n_tokens, NULL, traj, cap,
                               &steps);
    double g1 = now_us();
    if (r != MMVAE_RESULT_OK) return fail("generate", r);
    printf("generate %.1f us, %zu steps\n", g1 - g0, steps);
    if (csv && write_csv(csv, traj, steps, info.step_dim) != 0) {
        fprintf(stderr, "%s: cannot write the trajectory\n", csv);
        return 1;
    }

    struct timespec period = {0, 40 * 1000 * 1000}; /* 25 Hz */
    for (size_t t = 0; t < steps; t++) {
        const float *s = traj + t * info.step_dim;
        if (bits) {
            for (size_t k = 0; k < info.step_dim; k++) {
                uint32_t b;
                memcpy(&b, &s[k], sizeof b);
                printf("%08x%c", (unsigned)b, k + 1 == info.step_dim ? '\n' : ' ');
            }
        } else {
            printf("step %3zu: x %+.4f y %+.4f z %+.4f gripper %+.2f\n", t, s[0], s[1], s[2],
                   s[3]);
        }
        if (!fast) nanosleep(&period, NULL);
    }

    uint32_t caption[16];
    size_t n_caption = 0;
    double c0 = now_us();
    r = mmvae_session_caption(session, traj, steps, image, image_len, caption, 16, &n_caption);
    double c1 = now_us();
    if (r != MMVAE_RESULT_OK) return fail("caption", r);
    printf("caption %.1f us:", c1 - c0);
    for (size_t i = 0; i < n_caption; i++) {
        char word[32];
        if (mmvae_model_word(model, caption[i], word, sizeof word, NULL) == MMVAE_RESULT_OK)
            printf(" %s", word);
    }
    printf("\n");

    mmvae_session_free(session);
    mmvae_model_free(model);
    free(image);
    free(traj);
    return 0;
}
