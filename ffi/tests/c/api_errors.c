/* Exercises every error path of libmmvae from C: NULL arguments, short buffers, bad and
 * truncated files, unknown words, wrong image sizes, NaN inputs. Run under ASan/UBSan by
 * ffi/tests/c_programs.rs; any failed CHECK exits non-zero and names the line.
 * Usage: api_errors MODEL TRUNCATED_MODEL GARBAGE_FILE */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "mmvae.h"

static int failures = 0;

#define CHECK(cond)                                                   \
    do {                                                              \
        if (!(cond)) {                                                \
            fprintf(stderr, "%s:%d: CHECK failed: %s\n", __FILE__,    \
                    __LINE__, #cond);                                 \
            failures++;                                               \
        }                                                             \
    } while (0)

/* The call returned `code` and left a non-empty message mentioning `needle`. */
static void expect(mmvae_result got, mmvae_result want, const char *needle, int line) {
    char msg[512];
    size_t n = 0;
    if (got != want) {
        fprintf(stderr, "line %d: got %s, want %s\n", line, mmvae_result_name(got),
                mmvae_result_name(want));
        failures++;
        return;
    }
    if (mmvae_last_error_message(msg, sizeof msg, &n) != MMVAE_RESULT_OK || n == 0 ||
        (needle && !strstr(msg, needle))) {
        fprintf(stderr, "line %d: message \"%s\" lacks \"%s\"\n", line, msg,
                needle ? needle : "");
        failures++;
    }
}
#define EXPECT(call, code, needle) expect((call), (code), (needle), __LINE__)

static unsigned char *read_file(const char *path, size_t *len) {
    FILE *f = fopen(path, "rb");
    if (!f) return NULL;
    fseek(f, 0, SEEK_END);
    long size = ftell(f);
    fseek(f, 0, SEEK_SET);
    unsigned char *buf = malloc((size_t)size + 1);
    *len = fread(buf, 1, (size_t)size, f);
    fclose(f);
    return buf;
}

int main(int argc, char **argv) {
    if (argc != 4) {
        fprintf(stderr, "usage: %s MODEL TRUNCATED GARBAGE\n", argv[0]);
        return 2;
    }
    mmvae_model *model = NULL;
    mmvae_session *session = NULL;

    /* Loading: NULLs, missing, truncated and garbage files. */
    EXPECT(mmvae_model_load_file(NULL, &model), MMVAE_RESULT_NULL_ARGUMENT, "path");
    EXPECT(mmvae_model_load_file(argv[1], NULL), MMVAE_RESULT_NULL_ARGUMENT, "model_out");
    EXPECT(mmvae_model_load_file("/nonexistent/model.safetensors", &model), MMVAE_RESULT_IO,
           "nonexistent");
    EXPECT(mmvae_model_load_file(argv[2], &model), MMVAE_RESULT_CONTAINER, NULL);
    EXPECT(mmvae_model_load_file(argv[3], &model), MMVAE_RESULT_CONTAINER, NULL);
    EXPECT(mmvae_model_load_buffer(NULL, 10, &model), MMVAE_RESULT_NULL_ARGUMENT, "data");
    EXPECT(mmvae_model_load_buffer(NULL, 0, &model), MMVAE_RESULT_CONTAINER, NULL);
    CHECK(model == NULL); /* outputs are written only on success */

    /* A good model, from a buffer. */
    size_t len = 0;
    unsigned char *bytes = read_file(argv[1], &len);
    CHECK(bytes != NULL);
    CHECK(mmvae_model_load_buffer(bytes, len, &model) == MMVAE_RESULT_OK);
    free(bytes); /* the library copied what it needs */
    CHECK(model != NULL);

    mmvae_model_info info;
    EXPECT(mmvae_model_info_get(NULL, &info), MMVAE_RESULT_NULL_ARGUMENT, "model");
    EXPECT(mmvae_model_info_get(model, NULL), MMVAE_RESULT_NULL_ARGUMENT, "info_out");
    CHECK(mmvae_model_info_get(model, &info) == MMVAE_RESULT_OK);
    CHECK(info.max_steps > 0 && info.step_dim == 4 && info.vocab_size > 1);
    CHECK(info.image_channels == 3);
    CHECK(mmvae_abi_version() == MMVAE_ABI_VERSION);

    /* Tokenizing: unknown words, short buffers. */
    uint32_t tokens[8];
    size_t n_tokens = 0;
    EXPECT(mmvae_model_tokenize(model, "move left the banana", tokens, 8, &n_tokens),
           MMVAE_RESULT_UNKNOWN_WORD, "banana");
    EXPECT(mmvae_model_tokenize(model, "move left the soap", tokens, 2, &n_tokens),
           MMVAE_RESULT_BUFFER_TOO_SMALL, NULL);
    /* Longer than the model's max_tokens (4): the sentence is wrong, not the buffer. */
    EXPECT(mmvae_model_tokenize(model, "move left the soap the", tokens, 8, &n_tokens),
           MMVAE_RESULT_INVALID_INPUT, "max_len");
    EXPECT(mmvae_model_tokenize(model, NULL, tokens, 8, &n_tokens), MMVAE_RESULT_NULL_ARGUMENT,
           "text");
    CHECK(mmvae_model_tokenize(model, "move left the soap", tokens, 8, &n_tokens) ==
          MMVAE_RESULT_OK);
    CHECK(n_tokens == 4);

    char word[16];
    size_t wlen = 0;
    CHECK(mmvae_model_word(model, tokens[0], word, sizeof word, &wlen) == MMVAE_RESULT_OK);
    CHECK(strcmp(word, "move") == 0 && wlen == 4);
    EXPECT(mmvae_model_word(model, tokens[0], word, 3, &wlen), MMVAE_RESULT_BUFFER_TOO_SMALL,
           NULL);
    EXPECT(mmvae_model_word(model, 9999, word, sizeof word, &wlen), MMVAE_RESULT_INVALID_INPUT,
           "9999");

    /* Sessions. */
    EXPECT(mmvae_session_new(NULL, &session), MMVAE_RESULT_NULL_ARGUMENT, "model");
    EXPECT(mmvae_session_new(model, NULL), MMVAE_RESULT_NULL_ARGUMENT, "session_out");
    CHECK(mmvae_session_new(model, &session) == MMVAE_RESULT_OK);
    size_t ws = 0;
    CHECK(mmvae_session_workspace_bytes(session, &ws) == MMVAE_RESULT_OK && ws > 0);

    size_t image_len = info.image_size * info.image_size * 3;
    unsigned char *image = calloc(image_len, 1);
    size_t cap = info.max_steps * info.step_dim;
    float *traj = calloc(cap, sizeof(float));
    size_t steps = 0;

    EXPECT(mmvae_session_generate(NULL, image, image_len, tokens, n_tokens, NULL, traj, cap,
                                  &steps),
           MMVAE_RESULT_NULL_ARGUMENT, "session");
    EXPECT(mmvae_session_generate(session, NULL, image_len, tokens, n_tokens, NULL, traj, cap,
                                  &steps),
           MMVAE_RESULT_NULL_ARGUMENT, "image");
    EXPECT(mmvae_session_generate(session, image, image_len - 1, tokens, n_tokens, NULL, traj,
                                  cap, &steps),
           MMVAE_RESULT_INVALID_INPUT, "image");
    EXPECT(mmvae_session_generate(session, image, image_len, tokens, n_tokens, NULL, traj,
                                  cap - 1, &steps),
           MMVAE_RESULT_BUFFER_TOO_SMALL, NULL);
    EXPECT(mmvae_session_generate(session, image, image_len, tokens, n_tokens, NULL, traj, cap,
                                  NULL),
           MMVAE_RESULT_NULL_ARGUMENT, "steps_out");
    uint32_t bad_tokens[1] = {9999};
    EXPECT(mmvae_session_generate(session, image, image_len, bad_tokens, 1, NULL, traj, cap,
                                  &steps),
           MMVAE_RESULT_INVALID_INPUT, NULL);
    CHECK(mmvae_session_generate(session, image, image_len, tokens, n_tokens, NULL, traj, cap,
                                 &steps) == MMVAE_RESULT_OK);
    CHECK(steps == info.max_steps);
    for (size_t i = 0; i < steps * info.step_dim; i++) CHECK(isfinite(traj[i]));

    /* Instruction-scored draws: the same seed gives the same trajectory. */
    mmvae_generate_options scored = {0};
    scored.scored_draws = 16;
    scored.seed = 7;
    float *again = calloc(cap, sizeof(float));
    CHECK(mmvae_session_generate(session, image, image_len, tokens, n_tokens, &scored, traj, cap,
                                 &steps) == MMVAE_RESULT_OK);
    CHECK(mmvae_session_generate(session, image, image_len, tokens, n_tokens, &scored, again,
                                 cap, &steps) == MMVAE_RESULT_OK);
    CHECK(memcmp(traj, again, cap * sizeof(float)) == 0);
    free(again);

    /* Captioning and encoding. */
    uint32_t caption[8];
    size_t n_caption = 0;
    EXPECT(mmvae_session_caption(session, traj, steps, image, image_len, caption, 1, &n_caption),
           MMVAE_RESULT_BUFFER_TOO_SMALL, NULL);
    CHECK(mmvae_session_caption(session, traj, steps, image, image_len, caption, 8,
                                &n_caption) == MMVAE_RESULT_OK);
    CHECK(n_caption <= info.max_tokens);
    traj[0] = NAN;
    EXPECT(mmvae_session_caption(session, traj, steps, image, image_len, caption, 8, &n_caption),
           MMVAE_RESULT_INVALID_INPUT, NULL);
    traj[0] = 0.0f;

    float mu[64], var[64];
    EXPECT(mmvae_session_encode(session, NULL, 0, NULL, 0, NULL, 0, mu, var, 64),
           MMVAE_RESULT_MODALITY_MISSING, NULL);
    EXPECT(mmvae_session_encode(session, image, image_len, NULL, 0, NULL, 0, mu, var, 1),
           MMVAE_RESULT_BUFFER_TOO_SMALL, NULL);
    CHECK(mmvae_session_encode(session, image, image_len, NULL, 0, tokens, n_tokens, mu, var,
                               64) == MMVAE_RESULT_OK);
    for (size_t i = 0; i < info.latent_dim; i++) CHECK(var[i] > 0.0f);

    /* Short message buffer: truncated, still NUL-terminated. */
    char tiny[4];
    size_t full = 0;
    (void)mmvae_model_tokenize(model, "zzz", tokens, 8, &n_tokens);
    CHECK(mmvae_last_error_message(tiny, sizeof tiny, &full) == MMVAE_RESULT_BUFFER_TOO_SMALL);
    CHECK(strlen(tiny) == 3 && full > 3);

    /* Freeing: the model first is fine (the session holds its own reference); NULL is fine. */
    mmvae_model_free(model);
    CHECK(mmvae_session_generate(session, image, image_len, tokens, n_tokens, NULL, traj, cap,
                                 &steps) == MMVAE_RESULT_OK);
    mmvae_session_free(session);
    mmvae_session_free(NULL);
    mmvae_model_free(NULL);
    free(image);
    free(traj);

    if (failures) {
        fprintf(stderr, "%d check(s) failed\n", failures);
        return 1;
    }
    printf("api_errors: all checks passed\n");
    return 0;
}
