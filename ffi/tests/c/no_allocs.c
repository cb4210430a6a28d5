/* generate, caption and encode call no allocator function, counted where a C program sees
 * them: alloc_guard.c is linked in, so its malloc, free, ... interpose glibc's for libmmvae too,
 * and it counts the calls made by the thread named "hot-path". This program's main thread
 * bears that name only around the calls, after the model is loaded, the session created and
 * every buffer allocated. It prints "no-allocs: N calls"; the guard prints its count at exit.
 *
 * Usage: no_allocs MODEL "INSTRUCTION" [--alloc-inside]
 *   --alloc-inside: also allocate once inside, the check that the count sees it. */
#define _GNU_SOURCE
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/prctl.h>

#include "mmvae.h"

#define ROUNDS 10

int main(int argc, char **argv) {
    if (argc < 3 || (argc > 3 && strcmp(argv[3], "--alloc-inside") != 0)) {
        fprintf(stderr, "usage: no_allocs MODEL \"INSTRUCTION\" [--alloc-inside]\n");
        return 2;
    }
    int alloc_inside = argc > 3;
    mmvae_model *model = NULL;
    mmvae_session *session = NULL;
    mmvae_model_info info;
    if (mmvae_model_load_file(argv[1], &model) != MMVAE_RESULT_OK ||
        mmvae_model_info_get(model, &info) != MMVAE_RESULT_OK ||
        mmvae_session_new(model, &session) != MMVAE_RESULT_OK) {
        fprintf(stderr, "setup failed\n");
        return 1;
    }
    size_t image_len = info.image_size * info.image_size * info.image_channels;
    size_t cap = info.max_steps * info.step_dim, n = 0, steps = 0, words = 0;
    unsigned char *image = malloc(image_len);
    float *traj = malloc(cap * sizeof *traj), *mu = malloc(info.latent_dim * sizeof *mu),
          *var = malloc(info.latent_dim * sizeof *var);
    uint32_t *tokens = malloc(info.max_tokens * sizeof *tokens),
             *caption = malloc(info.max_tokens * sizeof *caption);
    if (!image || !traj || !mu || !var || !tokens || !caption) return 1;
    for (size_t i = 0; i < image_len; i++) image[i] = (unsigned char)(i * 37 % 251);
    if (mmvae_model_tokenize(model, argv[2], tokens, info.max_tokens, &n) != MMVAE_RESULT_OK) {
        fprintf(stderr, "tokenize failed\n");
        return 1;
    }

    int calls = 0;
    double checksum = 0.0;
    prctl(PR_SET_NAME, "hot-path", 0, 0, 0);
    for (int round = 0; round < ROUNDS; round++) {
        if (mmvae_session_generate(session, image, image_len, tokens, n, NULL, traj, cap,
                                   &steps) != MMVAE_RESULT_OK ||
            mmvae_session_caption(session, traj, steps, image, image_len, caption,
                                  info.max_tokens, &words) != MMVAE_RESULT_OK ||
            mmvae_session_encode(session, image, image_len, traj, steps, tokens, n, mu, var,
                                 info.latent_dim) != MMVAE_RESULT_OK) {
            prctl(PR_SET_NAME, "no_allocs", 0, 0, 0);
            fprintf(stderr, "no-allocs: a call failed\n");
            return 1;
        }
        checksum += (double)traj[steps * info.step_dim - 1] + (double)mu[0] + (double)words;
        calls += 3;
    }
    if (alloc_inside) {
        void *volatile p = malloc(16); /* volatile: the pair is not optimised away */
        free(p);
    }
    prctl(PR_SET_NAME, "no_allocs", 0, 0, 0);

    printf("no-allocs: %d calls, %zu steps, checksum %.6g\n", calls, steps, checksum);
    mmvae_session_free(session);
    mmvae_model_free(model);
    free(image);
    free(traj);
    free(mu);
    free(var);
    free(tokens);
    free(caption);
    return 0;
}
