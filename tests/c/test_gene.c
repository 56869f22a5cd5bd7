/* C tests of gene's C ABI (include/gene.h): normal use and every bad input.
 * Each test is a `bool test_x(void)`; the runner at the bottom runs them all and exits non-zero
 * if one fails. Built with -std=c99 -Wall -Wextra -Werror, run under ASan + UBSan by
 * gene-ffi/tests/c_tests.rs and under valgrind by tests/c/run_valgrind.sh. */
#include "gene.h"

#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define CHECK(cond)                                                              \
    do {                                                                         \
        if (!(cond)) {                                                           \
            fprintf(stderr, "  %s:%d: CHECK failed: %s\n", __FILE__, __LINE__, #cond); \
            return false;                                                        \
        }                                                                        \
    } while (0)

#define CHECK_RESULT(expr, expected)                                              \
    do {                                                                          \
        gene_result r_ = (expr);                                                  \
        if (r_ != (expected)) {                                                   \
            char msg_[256];                                                       \
            size_t n_ = 0;                                                        \
            if (gene_last_error_message(msg_, sizeof msg_, &n_) != GENE_RESULT_OK) \
                msg_[0] = 0;                                                      \
            fprintf(stderr, "  %s:%d: %s gave %s, expected %s (%s)\n", __FILE__,  \
                    __LINE__, #expr, gene_result_str(r_), gene_result_str(expected), msg_); \
            return false;                                                         \
        }                                                                         \
    } while (0)

/* A deterministic uniform in [0, 1) (xorshift64*), so the tests need no libc rand. */
static uint64_t rng_state = 88172645463325252ull;
static float unit(void) {
    rng_state ^= rng_state >> 12;
    rng_state ^= rng_state << 25;
    rng_state ^= rng_state >> 27;
    return (float)((rng_state * 2685821657736338717ull) >> 40) / (float)(1u << 24);
}

/* A small online config for 2-D states: refits every `period` episodes. */
static gene_config small_config(size_t period, uint64_t seed) {
    gene_config cfg;
    if (gene_config_default(2, &cfg) != GENE_RESULT_OK) abort();
    cfg.period = period;
    cfg.buffer_capacity = 2000;
    cfg.seed = seed;
    return cfg;
}

/* Run `episodes` episodes of 30 states along the diagonal of [0, 1]^2; every third succeeds. */
static bool run_episodes(gene_generator *g, int episodes) {
    for (int e = 0; e < episodes; e++) {
        bool success = e % 3 == 0;
        for (int i = 0; i < 30; i++) {
            float x = success ? 0.5f + 0.5f * unit() : 0.6f * unit();
            float s[2] = {x + 0.01f * (unit() - 0.5f), x - 0.01f * (unit() - 0.5f)};
            CHECK_RESULT(gene_generator_observe(g, s, 2), GENE_RESULT_OK);
        }
        CHECK_RESULT(gene_generator_end_episode(g, success), GENE_RESULT_OK);
    }
    return true;
}

/* A model blob from one refit of a small online generator. Caller frees. */
static uint8_t *make_model(size_t *len) {
    gene_config cfg = small_config(30, 3);
    gene_generator *g = NULL;
    if (gene_generator_new(&cfg, &g) != GENE_RESULT_OK) return NULL;
    if (!run_episodes(g, 30)) {
        gene_generator_free(g);
        return NULL;
    }
    size_t need = 0;
    if (gene_generator_save_model(g, NULL, 0, &need) != GENE_RESULT_BUFFER_TOO_SMALL) {
        gene_generator_free(g);
        return NULL;
    }
    uint8_t *blob = malloc(need);
    size_t written = 0;
    gene_result r = gene_generator_save_model(g, blob, need, &written);
    gene_generator_free(g);
    if (r != GENE_RESULT_OK || written != need) {
        free(blob);
        return NULL;
    }
    *len = written;
    return blob;
}

/* ---------------------------------------------------------------- version, results, errors */

bool test_version_matches_header(void) {
    char expected[64];
    snprintf(expected, sizeof expected, "%d.%d.%d", GENE_VERSION_MAJOR, GENE_VERSION_MINOR,
             GENE_VERSION_PATCH);
    CHECK(strcmp(gene_version(), expected) == 0);
    return true;
}

bool test_result_str_names_every_code(void) {
    CHECK(strcmp(gene_result_str(GENE_RESULT_OK), "GENE_RESULT_OK") == 0);
    CHECK(strcmp(gene_result_str(GENE_RESULT_NULL_ARGUMENT), "GENE_RESULT_NULL_ARGUMENT") == 0);
    CHECK(strcmp(gene_result_str(GENE_RESULT_MODEL_CHECKSUM_MISMATCH),
                 "GENE_RESULT_MODEL_CHECKSUM_MISMATCH") == 0);
    CHECK(strcmp(gene_result_str(GENE_RESULT_INTERNAL), "GENE_RESULT_INTERNAL") == 0);
    CHECK(strcmp(gene_result_str(999), "GENE_RESULT_UNKNOWN") == 0);
    /* Fixed values: these must never change. */
    CHECK(GENE_RESULT_OK == 0 && GENE_RESULT_NULL_ARGUMENT == 1 && GENE_RESULT_BUFFER_TOO_SMALL == 5);
    CHECK(GENE_RESULT_MODEL_BAD_MAGIC == 10 && GENE_RESULT_PANIC == 17 && GENE_RESULT_INTERNAL == 18);
    CHECK(GENE_RESULT_TRAINING_DIVERGED == 19 && GENE_RESULT_REENTRANT_CALL == 20);
    CHECK(strcmp(gene_result_str(GENE_RESULT_REENTRANT_CALL), "GENE_RESULT_REENTRANT_CALL") == 0);
    CHECK(GENE_RESULT_INTERRUPTED == 21);
    CHECK(strcmp(gene_result_str(GENE_RESULT_INTERRUPTED), "GENE_RESULT_INTERRUPTED") == 0);
    return true;
}

bool test_last_error_message_is_copied_and_sized(void) {
    CHECK_RESULT(gene_config_default(0, NULL), GENE_RESULT_NULL_ARGUMENT);
    size_t need = 0;
    CHECK_RESULT(gene_last_error_message(NULL, 0, &need), GENE_RESULT_BUFFER_TOO_SMALL);
    CHECK(need == strlen("argument `out` is NULL") + 1);
    char small[4] = {'x', 'x', 'x', 'x'};
    size_t w = 12345;
    CHECK_RESULT(gene_last_error_message(small, sizeof small, &w), GENE_RESULT_BUFFER_TOO_SMALL);
    CHECK(w == need && small[0] == 'x');
    char buf[128];
    CHECK_RESULT(gene_last_error_message(buf, sizeof buf, &w), GENE_RESULT_OK);
    CHECK(strcmp(buf, "argument `out` is NULL") == 0 && w == need - 1);
    CHECK_RESULT(gene_last_error_message(buf, sizeof buf, NULL), GENE_RESULT_NULL_ARGUMENT);
    /* A NULL buffer with a length is refused whether or not the message would fit in it. */
    w = 12345;
    CHECK_RESULT(gene_last_error_message(NULL, 5, &w), GENE_RESULT_NULL_ARGUMENT);
    CHECK_RESULT(gene_last_error_message(NULL, 1000, &w), GENE_RESULT_NULL_ARGUMENT);
    CHECK(w == 12345);
    /* The failed call above did not replace the message. */
    CHECK_RESULT(gene_last_error_message(buf, sizeof buf, &w), GENE_RESULT_OK);
    CHECK(strcmp(buf, "argument `out` is NULL") == 0);
    return true;
}

/* ---------------------------------------------------------------- config and handle */

bool test_config_default_values_and_bad_state_dim(void) {
    gene_config cfg;
    CHECK_RESULT(gene_config_default(3, &cfg), GENE_RESULT_OK);
    CHECK(cfg.state_dim == 3 && cfg.period == 200 && cfg.p == 0.8 && cfg.latent_dim == 1);
    CHECK(cfg.bandwidth == 0.05f && cfg.epsilon == 0.1f && cfg.mode == GENE_MODE_GENE);
    CHECK(cfg.output == GENE_OUTPUT_DECODED && cfg.vae_epochs == 3 && cfg.vae_batch_size == 16);
    gene_config untouched = cfg;
    CHECK_RESULT(gene_config_default(0, &cfg), GENE_RESULT_INVALID_ARGUMENT);
    CHECK_RESULT(gene_config_default(65, &cfg), GENE_RESULT_INVALID_ARGUMENT);
    /* Field by field: Rust may leave the struct's padding bytes uninitialised. */
    CHECK(cfg.state_dim == untouched.state_dim && cfg.period == untouched.period);
    CHECK(cfg.seed == untouched.seed && cfg.vae_kl_weight == untouched.vae_kl_weight);
    CHECK_RESULT(gene_config_default(64, &cfg), GENE_RESULT_OK);
    return true;
}

bool test_generator_new_refuses_every_bad_setting(void) {
    gene_generator *g = (gene_generator *)(uintptr_t)0x1; /* must stay untouched */
    gene_config base = small_config(10, 0), c;
#define BAD(field, value)                                                          \
    c = base;                                                                      \
    c.field = value;                                                               \
    CHECK_RESULT(gene_generator_new(&c, &g), GENE_RESULT_INVALID_ARGUMENT);        \
    CHECK(g == (gene_generator *)(uintptr_t)0x1)
    BAD(state_dim, 0);
    BAD(state_dim, 65);
    BAD(period, 0);
    BAD(p, 1.5);
    BAD(p, -0.1);
    BAD(p, NAN);
    BAD(latent_dim, 0);
    BAD(latent_dim, 9);
    BAD(bandwidth, 0.0f);
    BAD(bandwidth, NAN);
    BAD(epsilon, -1.0f);
    BAD(epsilon, INFINITY);
    BAD(buffer_capacity, 0);
    BAD(mode, 2);
    BAD(output, 7);
    BAD(vae_learning_rate, 0.0);
    BAD(vae_learning_rate, NAN);
    BAD(vae_epochs, 0);
    BAD(vae_batch_size, 0);
    BAD(vae_kl_weight, -1.0f);
    /* Issue 15: each of these aborted, panicked, wrapped or ran for minutes. */
    BAD(candidates, (size_t)1 << 40);
    BAD(candidates, SIZE_MAX);
    BAD(candidates, 1000001);
    BAD(period, 100001);
    BAD(period, SIZE_MAX);
    BAD(buffer_capacity, 1000001);
    BAD(buffer_capacity, SIZE_MAX);
    BAD(max_tries_per_state, 0);
    BAD(max_tries_per_state, 100001);
    BAD(max_tries_per_state, SIZE_MAX);
    BAD(replacement_rounds, 101);
    BAD(replacement_rounds, SIZE_MAX - 1);
    BAD(replacement_rounds, SIZE_MAX);
    BAD(bandwidth, 1e-45f);
    BAD(bandwidth, 1e-7f);
    BAD(bandwidth, 1e4f);
    BAD(epsilon, 1e10f);
    BAD(vae_learning_rate, 1e300);
    BAD(vae_learning_rate, 1.5);
    BAD(vae_learning_rate, INFINITY);
    BAD(vae_epochs, 1001);
    BAD(vae_epochs, SIZE_MAX);
    BAD(vae_batch_size, 65537);
    BAD(vae_batch_size, SIZE_MAX);
    BAD(vae_kl_weight, 1e4f);
    /* The product period · max_tries_per_state is bounded too. */
    c = base;
    c.period = 100000;
    c.max_tries_per_state = 100000;
    CHECK_RESULT(gene_generator_new(&c, &g), GENE_RESULT_INVALID_ARGUMENT);
    CHECK(g == (gene_generator *)(uintptr_t)0x1);
#undef BAD
    /* The VAE settings' messages name the C fields. */
    {
        char msg[160];
        size_t n = 0;
#define BAD_NAMED(field, value)                                                    \
    c = base;                                                                      \
    c.field = value;                                                               \
    CHECK_RESULT(gene_generator_new(&c, &g), GENE_RESULT_INVALID_ARGUMENT);        \
    CHECK_RESULT(gene_last_error_message(msg, sizeof msg, &n), GENE_RESULT_OK);    \
    CHECK(strstr(msg, #field) != NULL)
        BAD_NAMED(vae_learning_rate, 1.5);
        BAD_NAMED(vae_epochs, 1001);
        BAD_NAMED(vae_batch_size, 65537);
        BAD_NAMED(vae_kl_weight, 1e4f);
#undef BAD_NAMED
        CHECK(g == (gene_generator *)(uintptr_t)0x1);
    }
    /* Every bound itself is accepted. */
    c = base;
    c.period = 100000;
    c.candidates = 1000000;
    c.max_tries_per_state = 1000;
    c.replacement_rounds = 100;
    c.bandwidth = 1e-6f;
    c.epsilon = 1e9f;
    c.vae_learning_rate = 1.0;
    c.vae_epochs = 1000;
    c.vae_batch_size = 65536;
    c.vae_kl_weight = 1e3f;
    CHECK_RESULT(gene_generator_new(&c, &g), GENE_RESULT_OK);
    gene_generator_free(g);
    g = (gene_generator *)(uintptr_t)0x1;
    c = base;
    c.buffer_capacity = 1000000;
    c.bandwidth = 1e3f;
    c.max_tries_per_state = 100000;
    CHECK_RESULT(gene_generator_new(&c, &g), GENE_RESULT_OK);
    gene_generator_free(g);
    g = (gene_generator *)(uintptr_t)0x1;
    CHECK_RESULT(gene_generator_new(NULL, &g), GENE_RESULT_NULL_ARGUMENT);
    CHECK_RESULT(gene_generator_new(&base, NULL), GENE_RESULT_NULL_ARGUMENT);
    CHECK(g == (gene_generator *)(uintptr_t)0x1);
    CHECK_RESULT(gene_generator_new(&base, &g), GENE_RESULT_OK);
    CHECK(g != NULL && g != (gene_generator *)(uintptr_t)0x1);
    gene_generator_free(g);
    gene_generator_free(NULL); /* NULL-safe */
    return true;
}

static bool refuse_all(const float *state, size_t len, void *user) {
    (void)state;
    (void)len;
    (void)user;
    return false;
}

static bool go_on(void *user) {
    (void)user;
    return true;
}

bool test_every_generator_function_refuses_null(void) {
    gene_config cfg = small_config(10, 0);
    gene_generator *g = NULL;
    CHECK_RESULT(gene_generator_new(&cfg, &g), GENE_RESULT_OK);
    float s[2] = {0.1f, 0.2f};
    bool generated = true;
    size_t written = 0;
    uint8_t buf[8];
    gene_stats stats;
    gene_refit_report report;
    CHECK_RESULT(gene_generator_observe(NULL, s, 2), GENE_RESULT_NULL_ARGUMENT);
    CHECK_RESULT(gene_generator_observe(g, NULL, 2), GENE_RESULT_NULL_ARGUMENT);
    CHECK_RESULT(gene_generator_end_episode(NULL, true), GENE_RESULT_NULL_ARGUMENT);
    CHECK_RESULT(gene_generator_next_start(NULL, s, 2, &generated), GENE_RESULT_NULL_ARGUMENT);
    CHECK_RESULT(gene_generator_next_start(g, NULL, 2, &generated), GENE_RESULT_NULL_ARGUMENT);
    CHECK_RESULT(gene_generator_next_start(g, s, 2, NULL), GENE_RESULT_NULL_ARGUMENT);
    CHECK_RESULT(gene_generator_save_model(NULL, buf, 8, &written), GENE_RESULT_NULL_ARGUMENT);
    CHECK_RESULT(gene_generator_save_model(g, buf, 8, NULL), GENE_RESULT_NULL_ARGUMENT);
    /* Before any refit too: the arguments are checked before the handle's state. */
    CHECK_RESULT(gene_generator_save_model(g, NULL, 8, &written), GENE_RESULT_NULL_ARGUMENT);
    CHECK_RESULT(gene_generator_set_validity(NULL, refuse_all, NULL), GENE_RESULT_NULL_ARGUMENT);
    CHECK_RESULT(gene_generator_set_validity(g, NULL, NULL), GENE_RESULT_NULL_ARGUMENT);
    CHECK_RESULT(gene_generator_set_interrupt(NULL, go_on, NULL), GENE_RESULT_NULL_ARGUMENT);
    CHECK_RESULT(gene_generator_set_interrupt(g, NULL, NULL), GENE_RESULT_NULL_ARGUMENT);
    CHECK_RESULT(gene_generator_stats(NULL, &stats), GENE_RESULT_NULL_ARGUMENT);
    CHECK_RESULT(gene_generator_stats(g, NULL), GENE_RESULT_NULL_ARGUMENT);
    CHECK_RESULT(gene_generator_last_refit(NULL, &report), GENE_RESULT_NULL_ARGUMENT);
    CHECK_RESULT(gene_generator_last_refit(g, NULL), GENE_RESULT_NULL_ARGUMENT);
    CHECK(generated == true && written == 0); /* no output written on errors */
    /* Still usable. */
    CHECK_RESULT(gene_generator_observe(g, s, 2), GENE_RESULT_OK);
    CHECK_RESULT(gene_generator_end_episode(g, false), GENE_RESULT_OK);
    CHECK_RESULT(gene_generator_stats(g, &stats), GENE_RESULT_OK);
    CHECK(stats.episodes == 1 && stats.failed_buffered == 1);
    gene_generator_free(g);
    return true;
}

bool test_bad_states_are_refused_and_change_nothing(void) {
    gene_config cfg = small_config(10, 0);
    gene_generator *g = NULL;
    CHECK_RESULT(gene_generator_new(&cfg, &g), GENE_RESULT_OK);
    float ok[3] = {0.1f, 0.2f, 0.3f};
    float nan_state[2] = {0.5f, NAN};
    float inf_state[2] = {INFINITY, 0.5f};
    CHECK_RESULT(gene_generator_observe(g, ok, 3), GENE_RESULT_DIMENSION_MISMATCH);
    CHECK_RESULT(gene_generator_observe(g, ok, 1), GENE_RESULT_DIMENSION_MISMATCH);
    CHECK_RESULT(gene_generator_observe(g, ok, 0), GENE_RESULT_DIMENSION_MISMATCH);
    /* However large the length (nothing is read). */
    CHECK_RESULT(gene_generator_observe(g, ok, SIZE_MAX), GENE_RESULT_DIMENSION_MISMATCH);
    CHECK_RESULT(gene_generator_observe(g, ok, SIZE_MAX / 4 + 1), GENE_RESULT_DIMENSION_MISMATCH);
    CHECK_RESULT(gene_generator_observe(g, nan_state, 2), GENE_RESULT_NON_FINITE_STATE);
    CHECK_RESULT(gene_generator_observe(g, inf_state, 2), GENE_RESULT_NON_FINITE_STATE);
    char msg[128];
    size_t n;
    CHECK_RESULT(gene_last_error_message(msg, sizeof msg, &n), GENE_RESULT_OK);
    CHECK(strstr(msg, "component 0") != NULL);
    CHECK_RESULT(gene_generator_end_episode(g, false), GENE_RESULT_OK);
    gene_stats stats;
    CHECK_RESULT(gene_generator_stats(g, &stats), GENE_RESULT_OK);
    CHECK(stats.episodes == 1 && stats.failed_buffered == 0 && stats.successful_buffered == 0);
    float out[2] = {-7.0f, -7.0f};
    bool generated = true;
    CHECK_RESULT(gene_generator_next_start(g, out, 3, &generated), GENE_RESULT_DIMENSION_MISMATCH);
    CHECK(generated == true && out[0] == -7.0f);
    gene_generator_free(g);
    return true;
}

bool test_before_first_refit_starts_are_initial_and_there_is_no_model(void) {
    gene_config cfg = small_config(10, 0);
    gene_generator *g = NULL;
    CHECK_RESULT(gene_generator_new(&cfg, &g), GENE_RESULT_OK);
    float out[2] = {-7.0f, -7.0f};
    for (int i = 0; i < 20; i++) {
        bool generated = true;
        CHECK_RESULT(gene_generator_next_start(g, out, 2, &generated), GENE_RESULT_OK);
        CHECK(!generated && out[0] == -7.0f);
    }
    uint8_t buf[16];
    size_t written = 99;
    CHECK_RESULT(gene_generator_save_model(g, buf, sizeof buf, &written), GENE_RESULT_NO_MODEL);
    CHECK(written == 99);
    gene_refit_report r;
    CHECK_RESULT(gene_generator_last_refit(g, &r), GENE_RESULT_NO_MODEL);
    gene_generator_free(g);
    return true;
}

/* ---------------------------------------------------------------- the online loop */

bool test_online_loop_refits_and_hands_out_generated_starts(void) {
    gene_config cfg = small_config(30, 1);
    gene_generator *g = NULL;
    CHECK_RESULT(gene_generator_new(&cfg, &g), GENE_RESULT_OK);
    CHECK(run_episodes(g, 30));
    gene_stats stats;
    CHECK_RESULT(gene_generator_stats(g, &stats), GENE_RESULT_OK);
    CHECK(stats.episodes == 30 && stats.refits == 1 && stats.starts == 30);
    CHECK(stats.failed_buffered == 0 && stats.successful_buffered == 0); /* cleared */
    gene_refit_report r;
    CHECK_RESULT(gene_generator_last_refit(g, &r), GENE_RESULT_OK);
    CHECK(r.refit == 1 && r.episode == 30 && r.failed == 20 * 30 && r.successful == 10 * 30);
    CHECK(r.starts == 30 && r.tries >= 30 && r.checked == 0 && r.refused == 0);
    CHECK(isfinite(r.reconstruction_mse) && r.spread_in_bandwidths > 0.0f);
    int generated_count = 0;
    for (int i = 0; i < 1000; i++) {
        float s[2];
        bool generated = false;
        CHECK_RESULT(gene_generator_next_start(g, s, 2, &generated), GENE_RESULT_OK);
        if (generated) {
            generated_count++;
            CHECK(isfinite(s[0]) && isfinite(s[1]));
            /* Decoded states lie near the data (the diagonal of [0, 1]^2). */
            CHECK(s[0] > -0.5f && s[0] < 1.5f && fabsf(s[0] - s[1]) < 0.3f);
        }
    }
    CHECK(generated_count > 740 && generated_count < 860); /* p = 0.8 */
    gene_generator_free(g);
    return true;
}

bool test_save_model_reports_needed_size_and_writes_only_on_success(void) {
    gene_config cfg = small_config(30, 2);
    gene_generator *g = NULL;
    CHECK_RESULT(gene_generator_new(&cfg, &g), GENE_RESULT_OK);
    CHECK(run_episodes(g, 30));
    size_t need = 0;
    CHECK_RESULT(gene_generator_save_model(g, NULL, 0, &need), GENE_RESULT_BUFFER_TOO_SMALL);
    CHECK(need > 100);
    uint8_t *buf = malloc(need + 8);
    memset(buf, 0xAB, need + 8);
    size_t written = 0;
    CHECK_RESULT(gene_generator_save_model(g, buf, need - 1, &written), GENE_RESULT_BUFFER_TOO_SMALL);
    CHECK(written == need && buf[0] == 0xAB);
    CHECK_RESULT(gene_generator_save_model(g, NULL, need, &written), GENE_RESULT_NULL_ARGUMENT);
    CHECK_RESULT(gene_generator_save_model(g, buf, need + 8, &written), GENE_RESULT_OK);
    CHECK(written == need && memcmp(buf, "GENE", 4) == 0 && buf[need] == 0xAB);
    gene_model_info info;
    CHECK_RESULT(gene_model_info_get(buf, written, &info), GENE_RESULT_OK);
    CHECK(info.state_dim == 2 && info.latent_dim == 1 && info.hidden[0] == 32);
    CHECK(info.bandwidth == 0.05f);
    free(buf);
    gene_generator_free(g);
    return true;
}

struct half_plane {
    int calls;
    size_t bad_len;
};

/* Refuses every state right of x = 0.3 (and counts calls). */
static bool left_of_0_3(const float *state, size_t len, void *user) {
    struct half_plane *h = user;
    h->calls++;
    if (len != 2) h->bad_len++;
    return state[0] <= 0.3f;
}

bool test_validity_callback_refusals_are_counted_and_never_handed_out(void) {
    gene_config cfg = small_config(30, 4);
    gene_generator *g = NULL;
    CHECK_RESULT(gene_generator_new(&cfg, &g), GENE_RESULT_OK);
    struct half_plane h = {0, 0};
    CHECK_RESULT(gene_generator_set_validity(g, left_of_0_3, &h), GENE_RESULT_OK);
    CHECK(run_episodes(g, 30));
    CHECK(h.calls > 0 && h.bad_len == 0);
    gene_refit_report r;
    CHECK_RESULT(gene_generator_last_refit(g, &r), GENE_RESULT_OK);
    CHECK(r.refused > 0 && r.checked >= r.refused && r.starts > 0);
    gene_stats stats;
    CHECK_RESULT(gene_generator_stats(g, &stats), GENE_RESULT_OK);
    CHECK(stats.refused == r.refused && stats.checked == r.checked);
    CHECK(fabs(stats.refusal_rate - (double)r.refused / (double)r.checked) < 1e-12);
    for (int i = 0; i < 300; i++) {
        float s[2];
        bool generated = false;
        CHECK_RESULT(gene_generator_next_start(g, s, 2, &generated), GENE_RESULT_OK);
        if (generated) CHECK(s[0] <= 0.3f);
    }
    gene_generator_free(g);
    return true;
}

struct clamp {
    int calls;
    size_t bad_len;
    int nan_written;
};

/* Clamps x into [0, 0.3] (true when it moved the state); writes NaN into y of every state it
 * sees with x in (0.25, 0.3], which must then be refused. */
static bool clamp_x_and_poison(float *state, size_t len, void *user) {
    struct clamp *c = user;
    c->calls++;
    if (len != 2) c->bad_len++;
    bool moved = state[0] > 0.3f;
    if (moved) state[0] = 0.3f;
    else if (state[0] > 0.25f) {
        state[1] = NAN;
        c->nan_written++;
    }
    return moved;
}

bool test_projection_moves_states_counts_them_and_refuses_non_finite_ones(void) {
    gene_config cfg = small_config(30, 4);
    gene_generator *g = NULL;
    CHECK_RESULT(gene_generator_new(&cfg, &g), GENE_RESULT_OK);
    CHECK_RESULT(gene_generator_set_projection(NULL, clamp_x_and_poison, NULL), GENE_RESULT_NULL_ARGUMENT);
    CHECK_RESULT(gene_generator_set_projection(g, NULL, NULL), GENE_RESULT_NULL_ARGUMENT);
    struct clamp c = {0, 0, 0};
    CHECK_RESULT(gene_generator_set_projection(g, clamp_x_and_poison, &c), GENE_RESULT_OK);
    CHECK(run_episodes(g, 30));
    CHECK(c.calls > 0 && c.bad_len == 0);
    gene_refit_report r;
    CHECK_RESULT(gene_generator_last_refit(g, &r), GENE_RESULT_OK);
    /* Every decoded state was seen by the projection and counted as checked; the moved ones
     * are counted as projected, the poisoned ones as refused. */
    CHECK(r.checked == (uint64_t)c.calls && r.projected > 0 && r.projected <= r.checked);
    CHECK(r.refused == (uint64_t)c.nan_written && r.starts == 30);
    gene_stats stats;
    CHECK_RESULT(gene_generator_stats(g, &stats), GENE_RESULT_OK);
    CHECK(stats.projected == r.projected && stats.refused == r.refused && stats.checked == r.checked);
    int on_border = 0;
    for (int i = 0; i < 300; i++) {
        float s[2];
        bool generated = false;
        CHECK_RESULT(gene_generator_next_start(g, s, 2, &generated), GENE_RESULT_OK);
        if (generated) {
            CHECK(isfinite(s[0]) && isfinite(s[1]) && s[0] <= 0.3f && !(s[0] > 0.25f && s[0] < 0.3f));
            on_border += s[0] == 0.3f;
        }
    }
    CHECK(on_border > 0);
    gene_generator_free(g);
    return true;
}

bool test_same_seed_same_starts_other_seed_other_starts(void) {
    float starts[3][50][2];
    uint64_t seeds[3] = {9, 9, 10};
    for (int run = 0; run < 3; run++) {
        rng_state = 42; /* same episodes each run */
        gene_config cfg = small_config(30, seeds[run]);
        gene_generator *g = NULL;
        CHECK_RESULT(gene_generator_new(&cfg, &g), GENE_RESULT_OK);
        CHECK(run_episodes(g, 30));
        for (int i = 0; i < 50; i++) {
            bool generated = false;
            starts[run][i][0] = starts[run][i][1] = -1.0f;
            CHECK_RESULT(gene_generator_next_start(g, starts[run][i], 2, &generated), GENE_RESULT_OK);
        }
        gene_generator_free(g);
    }
    CHECK(memcmp(starts[0], starts[1], sizeof starts[0]) == 0);
    CHECK(memcmp(starts[0], starts[2], sizeof starts[0]) != 0);
    return true;
}

bool test_failed_refit_is_typed_and_the_next_period_retries(void) {
    gene_config cfg = small_config(2, 5);
    gene_generator *g = NULL;
    CHECK_RESULT(gene_generator_new(&cfg, &g), GENE_RESULT_OK);
    /* Two episodes without a single state: the refit has nothing to train on. */
    CHECK_RESULT(gene_generator_end_episode(g, false), GENE_RESULT_OK);
    CHECK_RESULT(gene_generator_end_episode(g, true), GENE_RESULT_TRAINING_FAILED);
    gene_stats stats;
    CHECK_RESULT(gene_generator_stats(g, &stats), GENE_RESULT_OK);
    CHECK(stats.episodes == 2 && stats.refits == 0 && stats.starts == 0);
    size_t written = 0;
    CHECK_RESULT(gene_generator_save_model(g, NULL, 0, &written), GENE_RESULT_NO_MODEL);
    /* The handle stays usable: the next period refits. */
    CHECK(run_episodes(g, 2));
    CHECK_RESULT(gene_generator_stats(g, &stats), GENE_RESULT_OK);
    CHECK(stats.episodes == 4 && stats.refits == 1 && stats.starts == 2);
    gene_generator_free(g);
    return true;
}

/* A validity callback that calls every function on its own handle: each must refuse with
 * GENE_RESULT_REENTRANT_CALL and change nothing (free must do nothing). */
struct reenter {
    gene_generator *g;
    int calls, wrong;
};

static bool reenter_everything(const float *state, size_t len, void *user) {
    struct reenter *r = user;
    (void)state;
    (void)len;
    r->calls++;
    float s[2] = {0.1f, 0.1f};
    bool generated = false;
    gene_stats st;
    gene_refit_report rep;
    size_t written = 0;
    r->wrong += gene_generator_observe(r->g, s, 2) != GENE_RESULT_REENTRANT_CALL;
    r->wrong += gene_generator_end_episode(r->g, true) != GENE_RESULT_REENTRANT_CALL;
    r->wrong += gene_generator_next_start(r->g, s, 2, &generated) != GENE_RESULT_REENTRANT_CALL;
    r->wrong += gene_generator_stats(r->g, &st) != GENE_RESULT_REENTRANT_CALL;
    r->wrong += gene_generator_last_refit(r->g, &rep) != GENE_RESULT_REENTRANT_CALL;
    r->wrong += gene_generator_save_model(r->g, NULL, 0, &written) != GENE_RESULT_REENTRANT_CALL;
    r->wrong += gene_generator_set_validity(r->g, refuse_all, NULL) != GENE_RESULT_REENTRANT_CALL;
    r->wrong += gene_generator_set_projection(r->g, clamp_x_and_poison, NULL) != GENE_RESULT_REENTRANT_CALL;
    r->wrong += gene_generator_set_interrupt(r->g, go_on, NULL) != GENE_RESULT_REENTRANT_CALL;
    r->wrong += written != 0 || generated || s[0] != 0.1f;
    gene_generator_free(r->g); /* does nothing while a call on the handle runs */
    return true;
}

bool test_reentrant_calls_from_the_callback_are_refused_and_change_nothing(void) {
    gene_config cfg = small_config(30, 6);
    gene_generator *g = NULL;
    CHECK_RESULT(gene_generator_new(&cfg, &g), GENE_RESULT_OK);
    struct reenter r = {g, 0, 0};
    CHECK_RESULT(gene_generator_set_validity(g, reenter_everything, &r), GENE_RESULT_OK);
    CHECK(run_episodes(g, 30)); /* the outer end_episode of the refit completes with OK */
    CHECK(r.calls > 0 && r.wrong == 0);
    gene_stats stats;
    CHECK_RESULT(gene_generator_stats(g, &stats), GENE_RESULT_OK);
    /* The callback's end_episode and observe did not count; its set_validity replaced nothing
     * (refuse_all would have refused every state). */
    CHECK(stats.episodes == 30 && stats.refits == 1 && stats.refused == 0 && stats.starts == 30);
    CHECK(stats.failed_buffered == 0 && stats.successful_buffered == 0);
    /* The handle stays usable, the callback still registered. */
    int calls = r.calls;
    CHECK(run_episodes(g, 30));
    CHECK(r.calls > calls && r.wrong == 0);
    float s[2];
    bool generated = false;
    CHECK_RESULT(gene_generator_next_start(g, s, 2, &generated), GENE_RESULT_OK);
    gene_generator_free(g);
    return true;
}

/* One episode of `run_episodes`; `*last` gets end_episode's result. */
static bool one_episode(gene_generator *g, int e, gene_result *last) {
    bool success = e % 3 == 0;
    for (int i = 0; i < 30; i++) {
        float x = success ? 0.5f + 0.5f * unit() : 0.6f * unit();
        float s[2] = {x, x};
        CHECK_RESULT(gene_generator_observe(g, s, 2), GENE_RESULT_OK);
    }
    *last = gene_generator_end_episode(g, success);
    return true;
}

/* An interrupt callback that lets `allow` calls go on and then stops the refit; each call
 * also tries a call on its own handle, which must be refused. */
struct stopper {
    gene_generator *g;
    int calls, allow, wrong;
};

static bool stop_after(void *user) {
    struct stopper *st = user;
    st->calls++;
    gene_stats stats;
    st->wrong += gene_generator_stats(st->g, &stats) != GENE_RESULT_REENTRANT_CALL;
    return st->calls <= st->allow;
}

bool test_interrupt_callback_stops_a_refit_and_the_next_period_retries(void) {
    gene_config cfg = small_config(30, 5);
    gene_generator *g = NULL;
    CHECK_RESULT(gene_generator_new(&cfg, &g), GENE_RESULT_OK);
    struct stopper st = {g, 0, 10, 0};
    CHECK_RESULT(gene_generator_set_interrupt(g, stop_after, &st), GENE_RESULT_OK);
    gene_result last = GENE_RESULT_OK;
    for (int e = 0; e < 30; e++) {
        CHECK(one_episode(g, e, &last));
        CHECK(e == 29 || last == GENE_RESULT_OK);
    }
    CHECK_RESULT(last, GENE_RESULT_INTERRUPTED);
    CHECK(st.calls == 11 && st.wrong == 0);
    char msg[128];
    size_t n = 0;
    CHECK_RESULT(gene_last_error_message(msg, sizeof msg, &n), GENE_RESULT_OK);
    CHECK(strstr(msg, "interrupted") != NULL);
    /* The episode was recorded; nothing was generated; the states wait for the retry. */
    gene_stats stats;
    CHECK_RESULT(gene_generator_stats(g, &stats), GENE_RESULT_OK);
    CHECK(stats.episodes == 30 && stats.refits == 0 && stats.starts == 0);
    CHECK(stats.failed_buffered + stats.successful_buffered == 900);
    float s[2] = {-1.0f, -1.0f};
    bool generated = true;
    CHECK_RESULT(gene_generator_next_start(g, s, 2, &generated), GENE_RESULT_OK);
    CHECK(!generated);
    /* Replaced by one that goes on: the next period's refit trains on both periods' states. */
    CHECK_RESULT(gene_generator_set_interrupt(g, go_on, NULL), GENE_RESULT_OK);
    CHECK(run_episodes(g, 30));
    gene_refit_report report;
    CHECK_RESULT(gene_generator_last_refit(g, &report), GENE_RESULT_OK);
    CHECK(report.failed + report.successful == 1800 && report.starts == 30);
    gene_generator_free(g);

    /* The last call of a refit comes after generation's scoring: stopping there stops the
     * refit too. Count one refit's calls, then stop a fresh run at its last. */
    int calls_of_a_refit = 0;
    for (int run = 0; run < 2; run++) {
        rng_state = 7;
        cfg = small_config(30, 5);
        CHECK_RESULT(gene_generator_new(&cfg, &g), GENE_RESULT_OK);
        struct stopper counter = {g, 0, run == 0 ? 1 << 30 : calls_of_a_refit - 1, 0};
        CHECK_RESULT(gene_generator_set_interrupt(g, stop_after, &counter), GENE_RESULT_OK);
        for (int e = 0; e < 30; e++) CHECK(one_episode(g, e, &last));
        CHECK_RESULT(last, run == 0 ? GENE_RESULT_OK : GENE_RESULT_INTERRUPTED);
        CHECK_RESULT(gene_generator_stats(g, &stats), GENE_RESULT_OK);
        CHECK(stats.refits == (run == 0 ? 1u : 0u) && counter.wrong == 0);
        if (run == 0) {
            calls_of_a_refit = counter.calls;
            CHECK(calls_of_a_refit > 1);
        } else {
            CHECK(counter.calls == calls_of_a_refit);
            CHECK(stats.starts == 0 && stats.failed_buffered + stats.successful_buffered == 900);
        }
        gene_generator_free(g);
    }

    /* A callback that always goes on changes no bit: the same starts as without one. */
    float starts[2][30][2];
    for (int run = 0; run < 2; run++) {
        rng_state = 7;
        cfg = small_config(30, 8);
        CHECK_RESULT(gene_generator_new(&cfg, &g), GENE_RESULT_OK);
        if (run == 1) CHECK_RESULT(gene_generator_set_interrupt(g, go_on, NULL), GENE_RESULT_OK);
        CHECK(run_episodes(g, 30));
        for (int i = 0; i < 30; i++) {
            /* Not written when the coin says the initial state. */
            starts[run][i][0] = starts[run][i][1] = -1.0f;
            CHECK_RESULT(gene_generator_next_start(g, starts[run][i], 2, &generated), GENE_RESULT_OK);
        }
        gene_generator_free(g);
    }
    CHECK(memcmp(starts[0], starts[1], sizeof starts[0]) == 0);
    return true;
}

bool test_diverged_training_is_its_own_code_and_the_handle_stays_usable(void) {
    int diverged = 0;
    /* The largest learning rate accepted diverges on some seeds: find one. */
    for (uint64_t seed = 0; seed < 16 && diverged == 0; seed++) {
        gene_config cfg = small_config(30, seed);
        cfg.vae_learning_rate = 1.0;
        cfg.vae_batch_size = 4;
        gene_generator *g = NULL;
        CHECK_RESULT(gene_generator_new(&cfg, &g), GENE_RESULT_OK);
        gene_result last = GENE_RESULT_OK;
        for (int e = 0; e < 30; e++) CHECK(one_episode(g, e, &last));
        CHECK(last == GENE_RESULT_OK || last == GENE_RESULT_TRAINING_DIVERGED);
        if (last == GENE_RESULT_TRAINING_DIVERGED) {
            diverged++;
            gene_stats stats;
            CHECK_RESULT(gene_generator_stats(g, &stats), GENE_RESULT_OK);
            CHECK(stats.episodes == 30 && stats.refits == 0 && stats.starts == 0);
            size_t written = 0;
            CHECK_RESULT(gene_generator_save_model(g, NULL, 0, &written), GENE_RESULT_NO_MODEL);
            /* Usable: the next episodes are recorded and the next period retries. */
            CHECK(one_episode(g, 0, &last));
            CHECK(last == GENE_RESULT_OK);
            CHECK_RESULT(gene_generator_stats(g, &stats), GENE_RESULT_OK);
            CHECK(stats.episodes == 31);
        }
        gene_generator_free(g);
    }
    CHECK(diverged > 0);
    return true;
}

/* ---------------------------------------------------------------- inference only (no heap) */

/* Failed states on [0, 0.6] of the diagonal, successful ones on [0.5, 1]. */
static void fill_states(float *failed, size_t n_failed, float *successful, size_t n_successful) {
    for (size_t i = 0; i < n_failed; i++) {
        float x = 0.6f * unit();
        failed[2 * i] = x;
        failed[2 * i + 1] = x;
    }
    for (size_t i = 0; i < n_successful; i++) {
        float x = 0.5f + 0.5f * unit();
        successful[2 * i] = x;
        successful[2 * i + 1] = x;
    }
}

enum { NF = 400, NS = 200, COUNT = 50 };

bool test_sampler_generates_into_caller_storage(void) {
    size_t blob_len = 0;
    uint8_t *blob = make_model(&blob_len);
    CHECK(blob != NULL);
    static float failed[NF * 2], successful[NS * 2];
    fill_states(failed, NF, successful, NS);
    gene_sampler_config cfg;
    CHECK_RESULT(gene_sampler_config_default(COUNT, &cfg), GENE_RESULT_OK);
    CHECK(cfg.count == COUNT && cfg.bandwidth == 0.0f && cfg.candidates == 0);
    size_t ws_len = 0;
    CHECK_RESULT(gene_sampler_workspace_size(blob, blob_len, NF, NS, &cfg, &ws_len), GENE_RESULT_OK);
    CHECK(ws_len > (NF + NS) * 2 * sizeof(float));
    uint8_t *ws = malloc(ws_len + 1);
    float out[2][COUNT * 2];
    gene_sampler_report rep[2];
    for (int run = 0; run < 2; run++) {
        /* An odd offset: the workspace may have any alignment. */
        CHECK_RESULT(gene_sampler_generate(blob, blob_len, failed, NF * 2, successful, NS * 2, 2, &cfg,
                                           ws + 1, ws_len, out[run], COUNT * 2, &rep[run]),
                     GENE_RESULT_OK);
    }
    CHECK(rep[0].failed == NF && rep[0].successful == NS && rep[0].candidates == 10 * COUNT);
    CHECK(rep[0].tries >= COUNT && rep[0].max_score > 0.0);
    CHECK(memcmp(out[0], out[1], sizeof out[0]) == 0); /* deterministic */
    for (int i = 0; i < COUNT; i++) CHECK(isfinite(out[0][2 * i]) && isfinite(out[0][2 * i + 1]));
    /* Another seed, other states; nearest-buffered output gives buffered states exactly. */
    cfg.seed = 1;
    CHECK_RESULT(gene_sampler_generate(blob, blob_len, failed, NF * 2, successful, NS * 2, 2, &cfg, ws,
                                       ws_len, out[1], COUNT * 2, NULL),
                 GENE_RESULT_OK);
    CHECK(memcmp(out[0], out[1], sizeof out[0]) != 0);
    cfg.output = GENE_OUTPUT_NEAREST_BUFFERED;
    CHECK_RESULT(gene_sampler_generate(blob, blob_len, failed, NF * 2, successful, NS * 2, 2, &cfg, ws,
                                       ws_len, out[1], COUNT * 2, &rep[1]),
                 GENE_RESULT_OK);
    int from_successful = 0;
    for (int i = 0; i < COUNT; i++) {
        bool found = false;
        for (int j = 0; j < NF && !found; j++)
            found = failed[2 * j] == out[1][2 * i] && failed[2 * j + 1] == out[1][2 * i + 1];
        for (int j = 0; j < NS && !found; j++)
            if (successful[2 * j] == out[1][2 * i] && successful[2 * j + 1] == out[1][2 * i + 1]) {
                found = true;
                from_successful++;
            }
        CHECK(found);
    }
    CHECK((size_t)from_successful >= rep[1].from_successful);
    /* Only successful states (B0 empty, NULL allowed with length 0). */
    cfg.output = GENE_OUTPUT_DECODED;
    size_t ws_only = 0;
    CHECK_RESULT(gene_sampler_workspace_size(blob, blob_len, 0, NS, &cfg, &ws_only), GENE_RESULT_OK);
    CHECK(ws_only < ws_len);
    CHECK_RESULT(gene_sampler_generate(blob, blob_len, NULL, 0, successful, NS * 2, 2, &cfg, ws, ws_only,
                                       out[1], COUNT * 2, NULL),
                 GENE_RESULT_OK);
    free(ws);
    free(blob);
    return true;
}

bool test_sampler_bad_inputs_get_typed_errors_and_outputs_stay_untouched(void) {
    size_t blob_len = 0;
    uint8_t *blob = make_model(&blob_len);
    CHECK(blob != NULL);
    static float failed[NF * 2], successful[NS * 2];
    fill_states(failed, NF, successful, NS);
    gene_sampler_config cfg;
    CHECK_RESULT(gene_sampler_config_default(COUNT, &cfg), GENE_RESULT_OK);
    size_t ws_len = 0;
    CHECK_RESULT(gene_sampler_workspace_size(blob, blob_len, NF, NS, &cfg, &ws_len), GENE_RESULT_OK);
    uint8_t *ws = malloc(ws_len);
    float out[COUNT * 2];
    for (int i = 0; i < COUNT * 2; i++) out[i] = -7.0f;
    gene_sampler_report rep;
    memset(&rep, 0x5A, sizeof rep);
    gene_sampler_report rep_before = rep;
    const float *F = failed, *S = successful;
#define GEN(blob_, blen, f, flen, s, slen, dim, cfg_, w, wlen, o, olen) \
    gene_sampler_generate(blob_, blen, f, flen, s, slen, dim, cfg_, w, wlen, o, olen, &rep)
    /* NULL in each pointer. */
    CHECK_RESULT(GEN(NULL, blob_len, F, NF * 2, S, NS * 2, 2, &cfg, ws, ws_len, out, COUNT * 2), GENE_RESULT_NULL_ARGUMENT);
    CHECK_RESULT(GEN(blob, blob_len, NULL, NF * 2, S, NS * 2, 2, &cfg, ws, ws_len, out, COUNT * 2), GENE_RESULT_NULL_ARGUMENT);
    CHECK_RESULT(GEN(blob, blob_len, F, NF * 2, NULL, NS * 2, 2, &cfg, ws, ws_len, out, COUNT * 2), GENE_RESULT_NULL_ARGUMENT);
    CHECK_RESULT(GEN(blob, blob_len, F, NF * 2, S, NS * 2, 2, NULL, ws, ws_len, out, COUNT * 2), GENE_RESULT_NULL_ARGUMENT);
    CHECK_RESULT(GEN(blob, blob_len, F, NF * 2, S, NS * 2, 2, &cfg, NULL, ws_len, out, COUNT * 2), GENE_RESULT_NULL_ARGUMENT);
    CHECK_RESULT(GEN(blob, blob_len, F, NF * 2, S, NS * 2, 2, &cfg, ws, ws_len, NULL, COUNT * 2), GENE_RESULT_NULL_ARGUMENT);
    /* Wrong lengths. */
    CHECK_RESULT(GEN(blob, blob_len, F, NF * 2 - 1, S, NS * 2, 2, &cfg, ws, ws_len, out, COUNT * 2), GENE_RESULT_DIMENSION_MISMATCH);
    CHECK_RESULT(GEN(blob, blob_len, F, NF * 2, S, NS * 2 + 1, 2, &cfg, ws, ws_len, out, COUNT * 2), GENE_RESULT_DIMENSION_MISMATCH);
    CHECK_RESULT(GEN(blob, blob_len, F, NF * 2, S, NS * 2, 1, &cfg, ws, ws_len, out, COUNT * 2), GENE_RESULT_DIMENSION_MISMATCH);
    CHECK_RESULT(GEN(blob, blob_len, F, NF * 2, S, NS * 2, 0, &cfg, ws, ws_len, out, COUNT * 2), GENE_RESULT_DIMENSION_MISMATCH);
    CHECK_RESULT(GEN(blob, blob_len, F, NF * 2, S, NS * 2, 2, &cfg, ws, ws_len, out, COUNT * 2 - 1), GENE_RESULT_BUFFER_TOO_SMALL);
    CHECK_RESULT(GEN(blob, blob_len, F, NF * 2, S, NS * 2, 2, &cfg, ws, ws_len - 1, out, COUNT * 2), GENE_RESULT_WORKSPACE_TOO_SMALL);
    CHECK_RESULT(GEN(blob, blob_len, F, 0, S, 0, 2, &cfg, ws, ws_len, out, COUNT * 2), GENE_RESULT_EMPTY_BUFFERS);
    /* NaN and infinite states. */
    failed[2 * 17 + 1] = NAN;
    CHECK_RESULT(GEN(blob, blob_len, F, NF * 2, S, NS * 2, 2, &cfg, ws, ws_len, out, COUNT * 2), GENE_RESULT_NON_FINITE_STATE);
    failed[2 * 17 + 1] = 0.3f;
    successful[0] = -INFINITY;
    CHECK_RESULT(GEN(blob, blob_len, F, NF * 2, S, NS * 2, 2, &cfg, ws, ws_len, out, COUNT * 2), GENE_RESULT_NON_FINITE_STATE);
    successful[0] = 0.7f;
    /* Bad settings. */
    gene_sampler_config bad = cfg;
    bad.count = 0;
    CHECK_RESULT(GEN(blob, blob_len, F, NF * 2, S, NS * 2, 2, &bad, ws, ws_len, out, COUNT * 2), GENE_RESULT_INVALID_ARGUMENT);
    bad = cfg;
    bad.mode = 5;
    CHECK_RESULT(GEN(blob, blob_len, F, NF * 2, S, NS * 2, 2, &bad, ws, ws_len, out, COUNT * 2), GENE_RESULT_INVALID_ARGUMENT);
    bad = cfg;
    bad.output = 5;
    CHECK_RESULT(GEN(blob, blob_len, F, NF * 2, S, NS * 2, 2, &bad, ws, ws_len, out, COUNT * 2), GENE_RESULT_INVALID_ARGUMENT);
    bad = cfg;
    bad.epsilon = -1.0f;
    CHECK_RESULT(GEN(blob, blob_len, F, NF * 2, S, NS * 2, 2, &bad, ws, ws_len, out, COUNT * 2), GENE_RESULT_INVALID_ARGUMENT);
    bad = cfg;
    bad.bandwidth = -0.5f;
    CHECK_RESULT(GEN(blob, blob_len, F, NF * 2, S, NS * 2, 2, &bad, ws, ws_len, out, COUNT * 2), GENE_RESULT_INVALID_ARGUMENT);
    bad = cfg;
    bad.max_tries_per_state = 0; /* outside 1..=100,000 (was TOO_MANY_REJECTIONS at the first draw) */
    CHECK_RESULT(GEN(blob, blob_len, F, NF * 2, S, NS * 2, 2, &bad, ws, ws_len, out, COUNT * 2), GENE_RESULT_INVALID_ARGUMENT);
    bad = cfg;
    bad.candidates = 100000; /* more than the workspace was sized for */
    CHECK_RESULT(GEN(blob, blob_len, F, NF * 2, S, NS * 2, 2, &bad, ws, ws_len, out, COUNT * 2), GENE_RESULT_WORKSPACE_TOO_SMALL);
    /* workspace_size: NULLs and overflow. */
    size_t sz = 77;
    CHECK_RESULT(gene_sampler_workspace_size(NULL, blob_len, NF, NS, &cfg, &sz), GENE_RESULT_NULL_ARGUMENT);
    CHECK_RESULT(gene_sampler_workspace_size(blob, blob_len, NF, NS, NULL, &sz), GENE_RESULT_NULL_ARGUMENT);
    CHECK_RESULT(gene_sampler_workspace_size(blob, blob_len, NF, NS, &cfg, NULL), GENE_RESULT_NULL_ARGUMENT);
    CHECK_RESULT(gene_sampler_workspace_size(blob, blob_len, SIZE_MAX / 2, NS, &cfg, &sz), GENE_RESULT_INVALID_ARGUMENT);
    CHECK(sz == 77);
    CHECK_RESULT(gene_sampler_config_default(0, &bad), GENE_RESULT_INVALID_ARGUMENT);
    CHECK_RESULT(gene_sampler_config_default(5, NULL), GENE_RESULT_NULL_ARGUMENT);
    gene_model_info info;
    CHECK_RESULT(gene_model_info_get(NULL, blob_len, &info), GENE_RESULT_NULL_ARGUMENT);
    CHECK_RESULT(gene_model_info_get(blob, blob_len, NULL), GENE_RESULT_NULL_ARGUMENT);
#undef GEN
    for (int i = 0; i < COUNT * 2; i++) CHECK(out[i] == -7.0f);
    CHECK(memcmp(&rep, &rep_before, sizeof rep) == 0);
    /* After all of that, a good call works. */
    CHECK_RESULT(gene_sampler_generate(blob, blob_len, F, NF * 2, S, NS * 2, 2, &cfg, ws, ws_len, out,
                                       COUNT * 2, &rep),
                 GENE_RESULT_OK);
    CHECK(out[0] != -7.0f);
    free(ws);
    free(blob);
    return true;
}

static bool is_model_error(gene_result r) {
    return r == GENE_RESULT_MODEL_BAD_MAGIC || r == GENE_RESULT_MODEL_UNSUPPORTED_VERSION ||
           r == GENE_RESULT_MODEL_TRUNCATED || r == GENE_RESULT_MODEL_CHECKSUM_MISMATCH ||
           r == GENE_RESULT_MODEL_SHAPE_MISMATCH || r == GENE_RESULT_MODEL_MALFORMED;
}

/* Byte stride of the truncation and corruption loops: 1 (every byte) unless
 * GENE_C_TESTS_BLOB_STRIDE says otherwise (the valgrind run, ~50x slower, checks every 7th). */
/* CRC-32 (IEEE, reflected, as the model format's checksum). */
static uint32_t crc32_ieee(const uint8_t *p, size_t n) {
    uint32_t c = 0xFFFFFFFFu;
    for (size_t i = 0; i < n; i++) {
        c ^= p[i];
        for (int k = 0; k < 8; k++) c = (c >> 1) ^ (0xEDB88320u & (0u - (c & 1u)));
    }
    return ~c;
}

static size_t blob_stride(void) {
    const char *s = getenv("GENE_C_TESTS_BLOB_STRIDE");
    long v = s ? strtol(s, NULL, 10) : 1;
    return v >= 1 ? (size_t)v : 1;
}

bool test_sampler_config_out_of_range_is_invalid(void) {
    size_t blob_len = 0;
    uint8_t *blob = make_model(&blob_len);
    CHECK(blob != NULL);
    gene_sampler_config base, c;
    CHECK_RESULT(gene_sampler_config_default(COUNT, &base), GENE_RESULT_OK);
    CHECK_RESULT(gene_sampler_config_default(1000001, &c), GENE_RESULT_INVALID_ARGUMENT);
    CHECK_RESULT(gene_sampler_config_default(SIZE_MAX, &c), GENE_RESULT_INVALID_ARGUMENT);
    size_t size = 12345;
#define BAD(field, value)                                                                      \
    c = base;                                                                                  \
    c.field = value;                                                                           \
    CHECK_RESULT(gene_sampler_workspace_size(blob, blob_len, NF, NS, &c, &size),               \
                 GENE_RESULT_INVALID_ARGUMENT);                                                \
    CHECK(size == 12345)
    BAD(count, 0);
    BAD(count, 1000001);
    BAD(count, SIZE_MAX);
    BAD(bandwidth, 1e-45f);
    BAD(bandwidth, 1e4f);
    BAD(bandwidth, NAN);
    BAD(epsilon, -1.0f);
    BAD(epsilon, 1e10f);
    BAD(epsilon, NAN);
    BAD(candidates, 10000001);
    BAD(candidates, SIZE_MAX);
    BAD(max_tries_per_state, 0);
    BAD(max_tries_per_state, 100001);
    BAD(max_tries_per_state, SIZE_MAX);
    BAD(kde_grid_nodes, ((size_t)1 << 20) + 1);
    BAD(kde_grid_nodes, SIZE_MAX);
    c = base;
    c.count = 1000000;
    c.max_tries_per_state = 1001;
    CHECK_RESULT(gene_sampler_workspace_size(blob, blob_len, NF, NS, &c, &size),
                 GENE_RESULT_INVALID_ARGUMENT);
#undef BAD
    /* generate checks the same way, before touching anything. */
    static float failed[NF * 2], successful[NS * 2];
    fill_states(failed, NF, successful, NS);
    uint8_t ws[16];
    float out[COUNT * 2];
    gene_sampler_report rep;
    c = base;
    c.candidates = SIZE_MAX;
    CHECK_RESULT(gene_sampler_generate(blob, blob_len, failed, NF * 2, successful, NS * 2, 2, &c,
                                       ws, sizeof ws, out, COUNT * 2, &rep),
                 GENE_RESULT_INVALID_ARGUMENT);
    CHECK_RESULT(gene_sampler_workspace_size(blob, blob_len, NF, NS, &base, &size), GENE_RESULT_OK);
    free(blob);
    return true;
}

bool test_every_truncated_and_corrupted_blob_is_refused(void) {
    const size_t stride = blob_stride();
    size_t blob_len = 0;
    uint8_t *blob = make_model(&blob_len);
    CHECK(blob != NULL);
    static float failed[NF * 2], successful[NS * 2];
    fill_states(failed, NF, successful, NS);
    gene_sampler_config cfg;
    CHECK_RESULT(gene_sampler_config_default(10, &cfg), GENE_RESULT_OK);
    size_t ws_len = 0;
    CHECK_RESULT(gene_sampler_workspace_size(blob, blob_len, NF, NS, &cfg, &ws_len), GENE_RESULT_OK);
    uint8_t *ws = malloc(ws_len);
    float out[20];
    gene_model_info info;
    /* Every truncation: a heap copy of exactly that length, so ASan sees any over-read. */
    for (size_t n = 0; n < blob_len; n += stride) {
        uint8_t *cut = malloc(n ? n : 1);
        memcpy(cut, blob, n);
        gene_result r = gene_model_info_get(cut, n, &info);
        if (!is_model_error(r)) {
            fprintf(stderr, "  truncation to %zu bytes gave %s\n", n, gene_result_str(r));
            return false;
        }
        r = gene_sampler_generate(cut, n, failed, NF * 2, successful, NS * 2, 2, &cfg, ws, ws_len, out,
                                  20, NULL);
        CHECK(is_model_error(r));
        free(cut);
    }
    /* Every corrupted byte (each bit pattern flip 0x01 and 0x80). */
    for (size_t i = 0; i < blob_len; i += stride) {
        for (int m = 0; m < 2; m++) {
            uint8_t mask = m ? 0x80 : 0x01;
            blob[i] ^= mask;
            gene_result r = gene_model_info_get(blob, blob_len, &info);
            gene_result r2 = gene_sampler_generate(blob, blob_len, failed, NF * 2, successful, NS * 2, 2,
                                                   &cfg, ws, ws_len, out, 20, NULL);
            blob[i] ^= mask;
            if (!is_model_error(r) || !is_model_error(r2)) {
                fprintf(stderr, "  byte %zu ^ 0x%02x gave %s / %s\n", i, mask, gene_result_str(r),
                        gene_result_str(r2));
                return false;
            }
        }
    }
    /* A bandwidth outside [1e-6, 1e3] under a valid checksum is a malformed model; both ends
     * of the range load. The bandwidth is the header's f32 (0.05 in this blob). */
    {
        const float dflt = 0.05f;
        size_t at = 0;
        while (at + 4 <= 32 && memcmp(blob + at, &dflt, 4) != 0) at++;
        CHECK(at + 4 <= 32);
        const float bad_h[] = {0.0f, -0.05f, NAN, 1e-45f, 9e-7f, 1.5e3f, 3e38f};
        const float good_h[] = {1e-6f, 1e3f};
        uint8_t *copy = malloc(blob_len);
        for (size_t j = 0; j < sizeof bad_h / sizeof bad_h[0] + 2; j++) {
            bool good = j >= sizeof bad_h / sizeof bad_h[0];
            float h = good ? good_h[j - sizeof bad_h / sizeof bad_h[0]] : bad_h[j];
            memcpy(copy, blob, blob_len);
            memcpy(copy + at, &h, 4);
            uint32_t crc = crc32_ieee(copy, blob_len - 4);
            for (int b = 0; b < 4; b++) copy[blob_len - 4 + b] = (uint8_t)(crc >> (8 * b));
            gene_result r = gene_model_info_get(copy, blob_len, &info);
            if (good) {
                CHECK_RESULT(r, GENE_RESULT_OK);
                CHECK(info.bandwidth == h);
                continue;
            }
            if (r != GENE_RESULT_MODEL_MALFORMED) {
                fprintf(stderr, "  bandwidth %g gave %s\n", (double)h, gene_result_str(r));
                return false;
            }
            CHECK_RESULT(gene_sampler_generate(copy, blob_len, failed, NF * 2, successful, NS * 2, 2,
                                               &cfg, ws, ws_len, out, 20, NULL),
                         GENE_RESULT_MODEL_MALFORMED);
        }
        free(copy);
    }
    /* Garbage and a trailing byte. */
    uint8_t junk[64];
    memset(junk, 0x42, sizeof junk);
    CHECK_RESULT(gene_model_info_get(junk, sizeof junk, &info), GENE_RESULT_MODEL_BAD_MAGIC);
    uint8_t *longer = malloc(blob_len + 1);
    memcpy(longer, blob, blob_len);
    longer[blob_len] = 0;
    CHECK(is_model_error(gene_model_info_get(longer, blob_len + 1, &info)));
    free(longer);
    /* The intact blob still works. */
    CHECK_RESULT(gene_sampler_generate(blob, blob_len, failed, NF * 2, successful, NS * 2, 2, &cfg, ws,
                                       ws_len, out, 20, NULL),
                 GENE_RESULT_OK);
    free(ws);
    free(blob);
    return true;
}

/* Other compiled shapes: 5 components with k = 3 (compiled 16), 40 with k = 8 (compiled 64). */
bool test_sampler_loads_models_of_other_state_sizes_and_k(void) {
    const size_t dims[2] = {5, 40}, ks[2] = {3, 8};
    for (int c = 0; c < 2; c++) {
        const size_t dim = dims[c];
        gene_config cfg;
        CHECK_RESULT(gene_config_default(dim, &cfg), GENE_RESULT_OK);
        cfg.period = 10;
        cfg.latent_dim = ks[c];
        gene_generator *g = NULL;
        CHECK_RESULT(gene_generator_new(&cfg, &g), GENE_RESULT_OK);
        float *states = malloc(20 * dim * sizeof(float));
        for (int e = 0; e < 10; e++) {
            for (int i = 0; i < 20; i++) {
                for (size_t d = 0; d < dim; d++) states[i * dim + d] = (float)d / (float)dim + 0.5f * unit();
                CHECK_RESULT(gene_generator_observe(g, states + i * dim, dim), GENE_RESULT_OK);
            }
            CHECK_RESULT(gene_generator_end_episode(g, e % 2 == 0), GENE_RESULT_OK);
        }
        size_t len = 0;
        CHECK_RESULT(gene_generator_save_model(g, NULL, 0, &len), GENE_RESULT_BUFFER_TOO_SMALL);
        uint8_t *blob = malloc(len);
        CHECK_RESULT(gene_generator_save_model(g, blob, len, &len), GENE_RESULT_OK);
        gene_generator_free(g);
        gene_model_info info;
        CHECK_RESULT(gene_model_info_get(blob, len, &info), GENE_RESULT_OK);
        CHECK(info.state_dim == dim && info.latent_dim == ks[c]);
        gene_sampler_config sc;
        CHECK_RESULT(gene_sampler_config_default(8, &sc), GENE_RESULT_OK);
        size_t ws_len = 0;
        CHECK_RESULT(gene_sampler_workspace_size(blob, len, 10, 10, &sc, &ws_len), GENE_RESULT_OK);
        uint8_t *ws = malloc(ws_len);
        float *out = malloc(8 * dim * sizeof(float));
        /* The last 20 states observed, as 10 failed and 10 successful. */
        CHECK_RESULT(gene_sampler_generate(blob, len, states, 10 * dim, states + 10 * dim, 10 * dim, dim,
                                           &sc, ws, ws_len, out, 8 * dim, NULL),
                     GENE_RESULT_OK);
        for (size_t i = 0; i < 8 * dim; i++) CHECK(isfinite(out[i]));
        /* Lengths that fit dim - 1 components: refused because the model has dim. */
        CHECK_RESULT(gene_sampler_generate(blob, len, states, 10 * (dim - 1), states + 10 * dim, 10 * (dim - 1), dim - 1,
                                           &sc, ws, ws_len, out, 8 * dim, NULL),
                     GENE_RESULT_DIMENSION_MISMATCH);
        free(out);
        free(ws);
        free(blob);
        free(states);
    }
    return true;
}

/* ---------------------------------------------------------------- runner */

typedef bool (*test_fn)(void);
struct test {
    const char *name;
    test_fn fn;
};
#define T(name) {#name, name}

int main(int argc, char **argv) {
    static const struct test tests[] = {
        T(test_version_matches_header),
        T(test_result_str_names_every_code),
        T(test_last_error_message_is_copied_and_sized),
        T(test_config_default_values_and_bad_state_dim),
        T(test_generator_new_refuses_every_bad_setting),
        T(test_every_generator_function_refuses_null),
        T(test_bad_states_are_refused_and_change_nothing),
        T(test_before_first_refit_starts_are_initial_and_there_is_no_model),
        T(test_online_loop_refits_and_hands_out_generated_starts),
        T(test_save_model_reports_needed_size_and_writes_only_on_success),
        T(test_validity_callback_refusals_are_counted_and_never_handed_out),
        T(test_projection_moves_states_counts_them_and_refuses_non_finite_ones),
        T(test_same_seed_same_starts_other_seed_other_starts),
        T(test_failed_refit_is_typed_and_the_next_period_retries),
        T(test_reentrant_calls_from_the_callback_are_refused_and_change_nothing),
        T(test_diverged_training_is_its_own_code_and_the_handle_stays_usable),
        T(test_interrupt_callback_stops_a_refit_and_the_next_period_retries),
        T(test_sampler_generates_into_caller_storage),
        T(test_sampler_bad_inputs_get_typed_errors_and_outputs_stay_untouched),
        T(test_sampler_config_out_of_range_is_invalid),
        T(test_every_truncated_and_corrupted_blob_is_refused),
        T(test_sampler_loads_models_of_other_state_sizes_and_k),
    };
    int failed = 0, run = 0;
    for (size_t i = 0; i < sizeof tests / sizeof tests[0]; i++) {
        if (argc > 1 && strstr(tests[i].name, argv[1]) == NULL) continue;
        bool ok = tests[i].fn();
        run++;
        failed += !ok;
        printf("%s %s\n", ok ? "ok  " : "FAIL", tests[i].name);
    }
    printf("%d of %d C tests passed\n", run - failed, run);
    return failed == 0 && run > 0 ? 0 : 1;
}
