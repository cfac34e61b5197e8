/* C ABI test of libstructformer.a: the golden cases (PyTorch reference, tests/golden/cases,
 * flattened by `cargo run --release --example capi_cases`) within the tolerance of
 * tests/golden_conformance.rs, plus bad inputs (null pointers, short buffers, misaligned
 * model bytes, bad enum values, bad strings). Built and run by .ci/capi.sh:
 *
 *   cc -std=c11 -Wall -Wextra -Werror -I include tests/golden.c target/release/libstructformer.a -lm -o golden
 *   ./golden MODEL.sfw CASES.bin
 *
 * Prints `digest f32 <crc32>` over the output bits (same order as examples/golden_digest.rs),
 * so the script can check that the C ABI passes the runtime's bits through unchanged. */
#include <math.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "structformer.h"

#ifndef TOL
#define TOL 1e-3f /* tests/golden_conformance.rs */
#endif

static int failures = 0;

#define CHECK(cond, ...)                                   \
    do {                                                   \
        if (!(cond)) {                                     \
            failures++;                                    \
            fprintf(stderr, "FAIL %s:%d: ", __FILE__, __LINE__); \
            fprintf(stderr, __VA_ARGS__);                  \
            fprintf(stderr, "\n");                         \
        }                                                  \
    } while (0)

#define EXPECT_STATUS(call, want)                                                   \
    do {                                                                            \
        int32_t got_ = (call);                                                      \
        CHECK(got_ == (want), "%s: got %d (%s), want %d (%s)", #call, got_,         \
              sf_status_message(got_), (int)(want), sf_status_message(want));       \
    } while (0)

/* ---- CRC-32 (IEEE, as runtime/src/crc32.rs) ---- */
static uint32_t crc_update(uint32_t crc, const void *data, size_t n) {
    const uint8_t *p = data;
    crc = ~crc;
    for (size_t i = 0; i < n; i++) {
        crc ^= p[i];
        for (int k = 0; k < 8; k++) crc = (crc >> 1) ^ (0xEDB88320u & (0u - (crc & 1u)));
    }
    return ~crc;
}

static uint32_t crc_floats(uint32_t crc, const float *v, size_t n) {
    for (size_t i = 0; i < n; i++) {
        uint32_t b;
        memcpy(&b, &v[i], 4);
        uint8_t le[4] = {(uint8_t)b, (uint8_t)(b >> 8), (uint8_t)(b >> 16), (uint8_t)(b >> 24)};
        crc = crc_update(crc, le, 4);
    }
    return crc;
}

/* ---- reading files ---- */
static uint8_t *read_file(const char *path, size_t *len) {
    FILE *f = fopen(path, "rb");
    if (!f) { perror(path); exit(2); }
    fseek(f, 0, SEEK_END);
    long n = ftell(f);
    fseek(f, 0, SEEK_SET);
    /* 64-byte aligned, as a model in flash would be; +64 for the misaligned copy below */
    uint8_t *buf = aligned_alloc(64, ((size_t)n + 64 + 63) / 64 * 64);
    if (!buf || fread(buf, 1, (size_t)n, f) != (size_t)n) { fprintf(stderr, "cannot read %s\n", path); exit(2); }
    fclose(f);
    *len = (size_t)n;
    return buf;
}

typedef struct { const uint8_t *p, *end; } Reader;

static void need(Reader *r, size_t n) {
    if ((size_t)(r->end - r->p) < n) { fprintf(stderr, "cases file truncated\n"); exit(2); }
}
static uint32_t rd_u32(Reader *r) { uint32_t v; need(r, 4); memcpy(&v, r->p, 4); r->p += 4; return v; }
static uint64_t rd_u64(Reader *r) { uint64_t v; need(r, 8); memcpy(&v, r->p, 8); r->p += 8; return v; }
static float *rd_f32(Reader *r, size_t n) {
    float *v = malloc(n * sizeof(float) + 4);
    need(r, n * 4);
    memcpy(v, r->p, n * 4);
    r->p += n * 4;
    return v;
}

/* largest |got - want|; non-finite counts as infinitely wrong */
static float max_err(const float *got, const float *want, size_t n) {
    float worst = 0.0f;
    for (size_t i = 0; i < n; i++) {
        float d = fabsf(got[i] - want[i]);
        if (!isfinite(d)) return INFINITY;
        if (d > worst) worst = d;
    }
    return worst;
}

static void objects_of(SfObject *o, const float *xyz, const float *rgb, uint32_t n, uint32_t p) {
    for (uint32_t i = 0; i < n; i++) {
        o[i].xyz = xyz + (size_t)i * p * 3;
        o[i].rgb = rgb ? rgb + (size_t)i * p * 3 : NULL;
        o[i].num_points = p;
    }
}

/* ---- state shared by the checks ---- */
static const SfModel *model;
static uint8_t *arena;
static size_t arena_len;
static uint32_t digest = 0;
static int cases_run = 0, sel_cases = 0, det_cases = 0, sampled_cases = 0;

/* first selection case's inputs, kept for the bad-input checks */
static float *sel_xyz, *sel_rgb;
static uint32_t sel_n, sel_p, sel_sentence[9];
static char sel_name[128];
static int have_red = 0, cluttered = 0;
static uint32_t red_expected; /* sel_single_object's query feature, color:red (tests/golden/README.md) */

/* The context objects sf_rearrange documents when more than 5 stay unselected, computed
   here independently (double precision, a sort): the 5 unselected objects whose centres are
   nearest to the mean centre of the selected ones, ties to the lower index; ascending. */
static uint32_t nearest_context(const float *xyz, const uint8_t *selected, uint32_t n, uint32_t p, uint32_t max, uint8_t *out) {
    double c[SF_MAX_OBJECTS][3] = {{0}}, ref[3] = {0, 0, 0}, d2[SF_MAX_OBJECTS];
    uint32_t ns = 0, cand[SF_MAX_OBJECTS], nc = 0;
    for (uint32_t i = 0; i < n; i++) {
        for (uint32_t k = 0; k < p; k++)
            for (int a = 0; a < 3; a++) c[i][a] += xyz[((size_t)i * p + k) * 3 + a];
        for (int a = 0; a < 3; a++) c[i][a] /= p;
        if (selected[i]) { ns++; for (int a = 0; a < 3; a++) ref[a] += c[i][a]; }
    }
    for (int a = 0; a < 3; a++) ref[a] /= ns ? ns : 1;
    for (uint32_t i = 0; i < n; i++) {
        if (selected[i]) continue;
        d2[i] = 0;
        for (int a = 0; a < 3; a++) d2[i] += (c[i][a] - ref[a]) * (c[i][a] - ref[a]);
        uint32_t j = nc++; /* insertion sort by (distance, index) */
        while (j > 0 && d2[cand[j - 1]] > d2[i]) { cand[j] = cand[j - 1]; j--; }
        cand[j] = i;
    }
    uint32_t m = nc < max ? nc : max;
    uint8_t keep[SF_MAX_OBJECTS] = {0};
    for (uint32_t j = 0; j < m; j++) keep[cand[j]] = 1;
    uint32_t w = 0;
    for (uint32_t i = 0; i < n; i++) if (keep[i]) out[w++] = (uint8_t)i;
    return w;
}

/* An 11-object scene with more than 5 objects unselected: sf_rearrange takes the documented
   context objects, and its poses are sf_generate_poses' bits with exactly those. */
static void cluttered_rearrange(const char *name, const SfObject *objs, const float *xyz, uint32_t n, uint32_t p, const uint32_t *sentence) {
    SfRearrangeOutput ro;
    SfPoseOutput rp, gp;
    int32_t st = sf_rearrange(model, arena, arena_len, objs, n, sentence, SF_SAMPLING_DETERMINISTIC, 0, &rp, 1, &ro);
    CHECK(st == SF_STATUS_OK, "%s: sf_rearrange: %s", name, sf_status_message(st));
    if (st != SF_STATUS_OK) return;
    uint32_t unselected = n - ro.num_query;
    CHECK(unselected > 5, "%s: only %u objects unselected", name, unselected);
    uint8_t want[SF_MAX_OBJECTS];
    uint32_t nw = nearest_context(xyz, ro.selection.selected, n, p, 5, want);
    CHECK(ro.num_context == 5 && nw == 5 && memcmp(ro.context, want, 5) == 0,
          "%s: context %u objects [%u %u %u %u %u], want [%u %u %u %u %u]", name, ro.num_context,
          ro.context[0], ro.context[1], ro.context[2], ro.context[3], ro.context[4], want[0], want[1], want[2], want[3], want[4]);
    SfObject q[SF_MAX_OBJECTS], o[SF_MAX_OBJECTS];
    for (uint32_t k = 0; k < ro.num_query; k++) q[k] = objs[ro.query[k]];
    for (uint32_t k = 0; k < ro.num_context; k++) o[k] = objs[ro.context[k]];
    EXPECT_STATUS(sf_generate_poses(model, arena, arena_len, q, ro.num_query, o, ro.num_context, sentence, SF_SAMPLING_DETERMINISTIC, 0, &gp, 1, NULL), SF_STATUS_OK);
    CHECK(memcmp(rp.structure, gp.structure, sizeof gp.structure) == 0 && memcmp(rp.objects, gp.objects, sizeof gp.objects) == 0,
          "%s: sf_rearrange's poses differ from sf_generate_poses' with its context objects", name);
    /* every unselected object as context is more than the pose network takes */
    for (uint32_t i = 0, k = 0; i < n; i++) if (!ro.selection.selected[i]) o[k++] = objs[i];
    EXPECT_STATUS(sf_generate_poses(model, arena, arena_len, q, ro.num_query, o, unselected, sentence, SF_SAMPLING_DETERMINISTIC, 0, &gp, 1, NULL), SF_STATUS_TOO_MANY_OBJECTS);
    printf("%-36s rearrange with %u unselected: context %u %u %u %u %u\n", name, unselected, ro.context[0], ro.context[1], ro.context[2], ro.context[3], ro.context[4]);
}

static void run_selection(const char *name, Reader *r) {
    uint32_t n = rd_u32(r), p = rd_u32(r);
    float *xyz = rd_f32(r, (size_t)n * p * 3), *rgb = rd_f32(r, (size_t)n * p * 3);
    uint32_t sentence[9];
    for (int i = 0; i < 9; i++) sentence[i] = rd_u32(r);
    float *want = rd_f32(r, n);
    SfObject objs[SF_MAX_OBJECTS];
    CHECK(n <= SF_MAX_OBJECTS, "%s: %u objects", name, n);
    objects_of(objs, xyz, rgb, n, p);
    SfSelectionOutput out;
    int32_t st = sf_select(model, arena, arena_len, objs, n, sentence, &out);
    CHECK(st == SF_STATUS_OK, "%s: sf_select: %s", name, sf_status_message(st));
    if (st == SF_STATUS_OK) {
        CHECK(out.num_objects == n, "%s: %u logits for %u objects", name, out.num_objects, n);
        float err = max_err(out.logits, want, n);
        int flipped = 0;
        for (uint32_t i = 0; i < n; i++) {
            flipped += (out.logits[i] > 0.0f) != (want[i] > 0.0f);
            CHECK(out.selected[i] == (out.logits[i] > 0.0f), "%s: selected[%u] disagrees with its logit", name, i);
        }
        CHECK(err <= TOL, "%s: logits max |err| %g > %g", name, err, TOL);
        CHECK(flipped == 0, "%s: %d selection decisions differ", name, flipped);
        printf("%-36s logits max|err| %.3g\n", name, err);
        digest = crc_floats(digest, out.logits, n);
    }
    cases_run++;
    sel_cases++;
    if (strcmp(name, "sel_max_objects_relational") == 0) {
        cluttered_rearrange(name, objs, xyz, n, p, sentence);
        cluttered++;
    }
    if (strcmp(name, "sel_single_object") == 0) {
        have_red = 1;
        red_expected = sentence[5];
    }
    if (!sel_xyz) {
        sel_xyz = xyz; sel_rgb = rgb; sel_n = n; sel_p = p;
        memcpy(sel_sentence, sentence, sizeof sentence);
        snprintf(sel_name, sizeof sel_name, "%s", name);
    } else {
        free(xyz); free(rgb);
    }
    free(want);
}

static void run_pose(const char *name, Reader *r) {
    uint32_t nq = rd_u32(r), no = rd_u32(r), p = rd_u32(r), hq = rd_u32(r), ho = rd_u32(r);
    float *qx = rd_f32(r, (size_t)nq * p * 3), *ox = rd_f32(r, (size_t)no * p * 3);
    float *qc = hq ? rd_f32(r, (size_t)nq * p * 3) : NULL, *oc = ho ? rd_f32(r, (size_t)no * p * 3) : NULL;
    uint32_t sentence[5];
    for (int i = 0; i < 5; i++) sentence[i] = rd_u32(r);
    uint32_t sampled = rd_u32(r);
    uint64_t seed = rd_u64(r);
    uint32_t b = rd_u32(r);
    float *want_s = rd_f32(r, (size_t)b * 12), *want_o = rd_f32(r, (size_t)b * nq * 12);
    SfObject q[SF_MAX_OBJECTS], o[SF_MAX_OBJECTS];
    CHECK(nq <= SF_MAX_OBJECTS && no <= SF_MAX_OBJECTS, "%s: too many objects", name);
    objects_of(q, qx, qc, nq, p);
    objects_of(o, ox, oc, no, p);
    SfPoseOutput *out = calloc(b, sizeof *out);
    size_t written = 0;
    int32_t st = sf_generate_poses(model, arena, arena_len, q, nq, no ? o : NULL, no, sentence,
                                   sampled ? SF_SAMPLING_SAMPLED : SF_SAMPLING_DETERMINISTIC, seed, out, b, &written);
    CHECK(st == SF_STATUS_OK, "%s: sf_generate_poses: %s", name, sf_status_message(st));
    if (st == SF_STATUS_OK) {
        CHECK(written == b, "%s: %zu samples written, want %u", name, written, b);
        float es = 0.0f, eo = 0.0f;
        for (uint32_t s = 0; s < b; s++) {
            CHECK(out[s].num_objects == nq, "%s: sample %u has %u objects, want %u", name, s, out[s].num_objects, nq);
            float e1 = max_err(out[s].structure, want_s + (size_t)s * 12, 12);
            float e2 = max_err(&out[s].objects[0][0], want_o + (size_t)s * nq * 12, (size_t)nq * 12);
            es = e1 > es ? e1 : es;
            eo = e2 > eo ? e2 : eo;
            digest = crc_floats(digest, out[s].structure, 12);
            digest = crc_floats(digest, &out[s].objects[0][0], (size_t)nq * 12);
        }
        CHECK(es <= TOL, "%s: struct_pose max |err| %g > %g", name, es, TOL);
        CHECK(eo <= TOL, "%s: obj_poses max |err| %g > %g", name, eo, TOL);
        printf("%-36s struct_pose max|err| %.3g  obj_poses max|err| %.3g  (B = %u)\n", name, es, eo, b);
        if (sampled) {
            /* same seed again: the same bits */
            SfPoseOutput *again = calloc(b, sizeof *again);
            EXPECT_STATUS(sf_generate_poses(model, arena, arena_len, q, nq, no ? o : NULL, no, sentence, SF_SAMPLING_SAMPLED, seed, again, b, NULL), SF_STATUS_OK);
            CHECK(memcmp(again, out, b * sizeof *out) == 0, "%s: a second sampled run differs", name);
            free(again);
        }
        if (!sampled && nq > 0) {
            /* closed loop: a history of the output's own first k poses gives the same bits;
               a moved first object changes the objects decoded after it */
            SfHistory h;
            memset(&h, 0, sizeof h);
            memcpy(h.structure, out[0].structure, sizeof h.structure);
            memcpy(h.objects, out[0].objects, sizeof h.objects);
            for (uint32_t k = 0; k <= nq; k++) {
                SfPoseOutput cl;
                h.num_placed = k;
                EXPECT_STATUS(sf_generate_poses_placed(model, arena, arena_len, q, nq, no ? o : NULL, no, sentence, SF_SAMPLING_DETERMINISTIC, 0, &h, &cl, 1, NULL), SF_STATUS_OK);
                CHECK(memcmp(&cl, &out[0], sizeof cl) == 0, "%s: %u placed poses of its own change the output", name, k);
            }
            if (nq > 1) {
                SfPoseOutput cl;
                h.num_placed = 1;
                h.objects[0][0] += 0.05f;
                EXPECT_STATUS(sf_generate_poses_placed(model, arena, arena_len, q, nq, no ? o : NULL, no, sentence, SF_SAMPLING_DETERMINISTIC, 0, &h, &cl, 1, NULL), SF_STATUS_OK);
                CHECK(cl.objects[0][0] == h.objects[0][0], "%s: the placed pose is not repeated", name);
                CHECK(memcmp(cl.objects[1], out[0].objects[1], sizeof cl.objects[1]) != 0, "%s: a moved first object changes nothing after it", name);
            }
            h.num_placed = nq + 1;
            SfPoseOutput bad;
            EXPECT_STATUS(sf_generate_poses_placed(model, arena, arena_len, q, nq, no ? o : NULL, no, sentence, SF_SAMPLING_DETERMINISTIC, 0, &h, &bad, 1, NULL), SF_STATUS_BAD_PLAN);
            h.num_placed = 1;
            h.objects[0][3] = NAN;
            EXPECT_STATUS(sf_generate_poses_placed(model, arena, arena_len, q, nq, no ? o : NULL, no, sentence, SF_SAMPLING_DETERMINISTIC, 0, &h, &bad, 1, NULL), SF_STATUS_BAD_PLAN);
            EXPECT_STATUS(sf_generate_poses_placed(model, arena, arena_len, q, nq, no ? o : NULL, no, sentence, SF_SAMPLING_DETERMINISTIC, 0, NULL, &bad, 1, NULL), SF_STATUS_NULL_POINTER);
        }
    }
    if (sampled) sampled_cases++; else det_cases++;
    cases_run++;
    free(out); free(qx); free(ox); free(qc); free(oc); free(want_s); free(want_o);
}

static SfStr s(const char *str) { SfStr v = {str, strlen(str)}; return v; }

static void bad_inputs(const uint8_t *bytes, size_t len, void *storage, size_t storage_len) {
    const SfModel *m2 = (const SfModel *)1;
    /* ---- load ---- */
    EXPECT_STATUS(sf_model_load(NULL, len, storage, storage_len, &m2), SF_STATUS_NULL_POINTER);
    CHECK(m2 == NULL, "failed load must null the model pointer");
    EXPECT_STATUS(sf_model_load(bytes, len, NULL, storage_len, &m2), SF_STATUS_NULL_POINTER);
    EXPECT_STATUS(sf_model_load(bytes, len, storage, storage_len, NULL), SF_STATUS_NULL_POINTER);
    EXPECT_STATUS(sf_model_load(bytes, len, storage, sf_model_storage_size() - 1, &m2), SF_STATUS_BAD_STORAGE);
    if (sf_model_storage_align() > 1)
        EXPECT_STATUS(sf_model_load(bytes, len, (uint8_t *)storage + 1, storage_len - 1, &m2), SF_STATUS_BAD_STORAGE);
    EXPECT_STATUS(sf_model_load(bytes, len / 2, storage, storage_len, &m2), SF_STATUS_TRUNCATED);
    EXPECT_STATUS(sf_model_load(bytes, 4, storage, storage_len, &m2), SF_STATUS_BAD_MAGIC);
    uint8_t *copy = aligned_alloc(64, (len + 64 + 63) / 64 * 64);
    memcpy(copy + 1, bytes, len); /* misaligned model bytes */
    EXPECT_STATUS(sf_model_load(copy + 1, len, storage, storage_len, &m2), SF_STATUS_MISALIGNED);
    memcpy(copy, bytes, len);
    copy[0] ^= 0xFF;
    EXPECT_STATUS(sf_model_load(copy, len, storage, storage_len, &m2), SF_STATUS_BAD_MAGIC);
    copy[0] ^= 0xFF;
    copy[len - 1] ^= 0x01; /* a weight byte: caught by the CRC */
    EXPECT_STATUS(sf_model_load(copy, len, storage, storage_len, &m2), SF_STATUS_CRC_MISMATCH);
    free(copy);

    /* ---- configuration and sizes ---- */
    SfNetworkConfig cs, cp;
    EXPECT_STATUS(sf_model_config(model, SF_NETWORK_SELECTION, &cs), SF_STATUS_OK);
    EXPECT_STATUS(sf_model_config(model, SF_NETWORK_POSE, &cp), SF_STATUS_OK);
    CHECK(cs.kind == SF_NETWORK_SELECTION && cs.use_rgb == 1 && cs.max_objects == 11 && cs.sentence_len == 9 && cs.num_pts == 1024,
          "selection config: kind %u rgb %u max %u len %u pts %u", cs.kind, cs.use_rgb, cs.max_objects, cs.sentence_len, cs.num_pts);
    CHECK(cp.kind == SF_NETWORK_POSE && cp.use_rgb == 0 && cp.max_objects == 7 && cp.max_other_objects == 5 && cp.sentence_len == 5 && cp.num_layers == 2,
          "pose config: kind %u rgb %u max %u/%u len %u layers %u", cp.kind, cp.use_rgb, cp.max_objects, cp.max_other_objects, cp.sentence_len, cp.num_layers);
    EXPECT_STATUS(sf_model_config(model, 7, &cs), SF_STATUS_INVALID_ARGUMENT);
    EXPECT_STATUS(sf_model_config(NULL, SF_NETWORK_POSE, &cs), SF_STATUS_NULL_POINTER);
    EXPECT_STATUS(sf_model_config(model, SF_NETWORK_POSE, NULL), SF_STATUS_NULL_POINTER);
    CHECK(sf_model_arena_bytes(NULL) == 0, "arena bytes of a null model");

    /* ---- selection ---- */
    SfObject objs[SF_MAX_OBJECTS + 1];
    objects_of(objs, sel_xyz, sel_rgb, sel_n, sel_p);
    for (int i = (int)sel_n; i < SF_MAX_OBJECTS + 1; i++) objs[i] = objs[0];
    SfSelectionOutput so;
    EXPECT_STATUS(sf_select(NULL, arena, arena_len, objs, sel_n, sel_sentence, &so), SF_STATUS_NULL_POINTER);
    EXPECT_STATUS(sf_select(model, NULL, arena_len, objs, sel_n, sel_sentence, &so), SF_STATUS_NULL_POINTER);
    EXPECT_STATUS(sf_select(model, arena, 64, objs, sel_n, sel_sentence, &so), SF_STATUS_ARENA_TOO_SMALL);
    EXPECT_STATUS(sf_select(model, arena, 0, objs, sel_n, sel_sentence, &so), SF_STATUS_ARENA_TOO_SMALL);
    EXPECT_STATUS(sf_select(model, arena, arena_len, NULL, sel_n, sel_sentence, &so), SF_STATUS_NULL_POINTER);
    EXPECT_STATUS(sf_select(model, arena, arena_len, objs, sel_n, NULL, &so), SF_STATUS_NULL_POINTER);
    EXPECT_STATUS(sf_select(model, arena, arena_len, objs, sel_n, sel_sentence, NULL), SF_STATUS_NULL_POINTER);
    EXPECT_STATUS(sf_select(model, arena, arena_len, objs, SF_MAX_OBJECTS + 1, sel_sentence, &so), SF_STATUS_TOO_MANY_OBJECTS);
    EXPECT_STATUS(sf_select(model, arena, arena_len, objs, SIZE_MAX, sel_sentence, &so), SF_STATUS_TOO_MANY_OBJECTS);
    SfObject bad = objs[0];
    bad.num_points = SIZE_MAX / 4; /* no array is that long */
    EXPECT_STATUS(sf_select(model, arena, arena_len, &bad, 1, sel_sentence, &so), SF_STATUS_INVALID_ARGUMENT);
    bad.num_points = sel_p - 1;
    EXPECT_STATUS(sf_select(model, arena, arena_len, &bad, 1, sel_sentence, &so), SF_STATUS_POINT_COUNT);
    bad = objs[0];
    bad.rgb = NULL;
    EXPECT_STATUS(sf_select(model, arena, arena_len, &bad, 1, sel_sentence, &so), SF_STATUS_MISSING_RGB);
    bad = objs[0];
    bad.xyz = NULL;
    EXPECT_STATUS(sf_select(model, arena, arena_len, &bad, 1, sel_sentence, &so), SF_STATUS_NULL_POINTER);
    bad = objs[0];
    bad.xyz = (const float *)((const uint8_t *)objs[0].xyz + 1); /* misaligned float array */
    EXPECT_STATUS(sf_select(model, arena, arena_len, &bad, 1, sel_sentence, &so), SF_STATUS_INVALID_ARGUMENT);
    float *nan_xyz = malloc((size_t)sel_p * 3 * sizeof(float));
    memcpy(nan_xyz, objs[0].xyz, (size_t)sel_p * 3 * sizeof(float));
    nan_xyz[7] = NAN;
    bad = objs[0];
    bad.xyz = nan_xyz;
    EXPECT_STATUS(sf_select(model, arena, arena_len, &bad, 1, sel_sentence, &so), SF_STATUS_NON_FINITE_POINT);
    nan_xyz[7] = INFINITY;
    EXPECT_STATUS(sf_select(model, arena, arena_len, &bad, 1, sel_sentence, &so), SF_STATUS_NON_FINITE_POINT);
    free(nan_xyz);
    uint32_t vocab = 0, bad_sentence[9];
    EXPECT_STATUS(sf_vocab_size(model, &vocab), SF_STATUS_OK);
    CHECK(vocab == cs.vocab_size, "vocabulary %u tokens, selection network %u", vocab, cs.vocab_size);
    memcpy(bad_sentence, sel_sentence, sizeof bad_sentence);
    bad_sentence[2] = vocab;
    EXPECT_STATUS(sf_select(model, arena, arena_len, objs, sel_n, bad_sentence, &so), SF_STATUS_TOKEN_OUT_OF_RANGE);

    /* ---- pose generation ---- */
    uint32_t st5[5];
    memcpy(st5, sel_sentence, sizeof st5);
    SfPoseOutput po[2];
    SfObject q1[1];
    objects_of(q1, sel_xyz, NULL, 1, sel_p);
    size_t written = 99;
    EXPECT_STATUS(sf_generate_poses(model, arena, arena_len, q1, 1, NULL, 0, st5, SF_SAMPLING_SAMPLED, 1, po, 0, &written), SF_STATUS_OUTPUT_TOO_SMALL);
    EXPECT_STATUS(sf_generate_poses(model, arena, arena_len, q1, 1, NULL, 0, st5, 2, 1, po, 1, &written), SF_STATUS_INVALID_ARGUMENT);
    EXPECT_STATUS(sf_generate_poses(model, arena, arena_len, q1, 1, NULL, 0, st5, SF_SAMPLING_DETERMINISTIC, 0, NULL, 1, &written), SF_STATUS_NULL_POINTER);
    EXPECT_STATUS(sf_generate_poses(model, arena, arena_len, q1, 1, NULL, 1, st5, SF_SAMPLING_DETERMINISTIC, 0, po, 1, &written), SF_STATUS_NULL_POINTER);
    EXPECT_STATUS(sf_generate_poses(model, arena, 100, q1, 1, NULL, 0, st5, SF_SAMPLING_DETERMINISTIC, 0, po, 1, &written), SF_STATUS_ARENA_TOO_SMALL);
    EXPECT_STATUS(sf_generate_poses(model, arena, arena_len, objs, 8, NULL, 0, st5, SF_SAMPLING_DETERMINISTIC, 0, po, 1, &written), SF_STATUS_TOO_MANY_OBJECTS);
    EXPECT_STATUS(sf_generate_poses(model, arena, arena_len, q1, 1, NULL, 0, st5, SF_SAMPLING_DETERMINISTIC, 0, po, 2, &written), SF_STATUS_OK);
    CHECK(written == 1, "deterministic mode wrote %zu outputs", written);
    uint32_t pad5[5] = {0, 0, 0, 0, 0};
    EXPECT_STATUS(sf_generate_poses(model, arena, arena_len, NULL, 0, NULL, 0, pad5, SF_SAMPLING_DETERMINISTIC, 0, po, 1, NULL), SF_STATUS_EMPTY_SEQUENCE);

    /* ---- rearrange: its selection equals sf_select's, bit for bit ---- */
    SfRearrangeOutput ro;
    SfPoseOutput rp[2];
    int32_t st = sf_rearrange(model, arena, arena_len, objs, sel_n, sel_sentence, SF_SAMPLING_SAMPLED, 5, rp, 2, &ro);
    EXPECT_STATUS(sf_select(model, arena, arena_len, objs, sel_n, sel_sentence, &so), SF_STATUS_OK);
    CHECK(st == SF_STATUS_OK, "%s: sf_rearrange: %s", sel_name, sf_status_message(st));
    if (st == SF_STATUS_OK) {
        CHECK(memcmp(&ro.selection, &so, sizeof so) == 0, "rearrange's selection differs from sf_select's");
        uint32_t k = 0;
        for (uint32_t i = 0; i < sel_n; i++)
            if (so.selected[i]) { CHECK(k < ro.num_query && ro.query[k] == i, "query index %u", k); k++; }
        CHECK(k == ro.num_query && ro.samples == 2, "rearrange: %u query objects (want %u), %u samples", ro.num_query, k, ro.samples);
        CHECK(rp[0].num_objects == ro.num_query, "rearrange poses: %u objects", rp[0].num_objects);
    }
    EXPECT_STATUS(sf_rearrange(model, arena, arena_len, objs, sel_n, sel_sentence, SF_SAMPLING_DETERMINISTIC, 0, NULL, 1, &ro), SF_STATUS_NULL_POINTER);
    EXPECT_STATUS(sf_rearrange(model, arena, arena_len, objs, sel_n, sel_sentence, SF_SAMPLING_DETERMINISTIC, 0, rp, 1, NULL), SF_STATUS_NULL_POINTER);

    /* ---- best of 3 by the critic: candidate 0 is the deterministic plan, candidate b >= 1
       sf_rearrange's sample b ---- */
    SfTable tb;
    EXPECT_STATUS(sf_table_default(&tb), SF_STATUS_OK);
    CHECK(tb.z == 0.0f && tb.x_min == 0.0f && tb.x_max == 1.0f && tb.y_min == -0.5f && tb.y_max == 0.5f, "default table");
    SfPoseOutput rp3[3], bp, bp2;
    SfScore sc[3], sc2[3];
    SfRearrangeOutput bo;
    uint32_t bi = 99, bi2 = 98;
    EXPECT_STATUS(sf_rearrange(model, arena, arena_len, objs, sel_n, sel_sentence, SF_SAMPLING_SAMPLED, 5, rp3, 3, &ro), SF_STATUS_OK);
    EXPECT_STATUS(sf_rearrange(model, arena, arena_len, objs, sel_n, sel_sentence, SF_SAMPLING_DETERMINISTIC, 0, rp3, 1, &ro), SF_STATUS_OK);
    EXPECT_STATUS(sf_rearrange_best(model, arena, arena_len, objs, sel_n, sel_sentence, 5, 3, &tb, sc, 3, &bp, &bo, &bi), SF_STATUS_OK);
    CHECK(bi < 3 && bo.samples == 3 && memcmp(&bo.selection, &ro.selection, sizeof so) == 0, "best: index %u, %u samples", bi, bo.samples);
    if (bi < 3) {
        CHECK(memcmp(&bp, &rp3[bi], sizeof bp) == 0, "the best prediction is not candidate %u", bi);
        /* candidate 0 unless beaten on physical costs by more than SF_CRITIC_MARGIN; then
           the physically best of those, the lowest total among them, the first on a tie */
        float pbest = (sc[bi].table + sc[bi].collision) + sc[bi].support;
        float bar = ((sc[0].table + sc[0].collision) + sc[0].support) - (float)SF_CRITIC_MARGIN;
        CHECK(bi == 0 || pbest < bar, "candidate %u displaced the deterministic plan without physical costs lower by the margin", bi);
        for (uint32_t b = 0; b < 3; b++) {
            float p = (sc[b].table + sc[b].collision) + sc[b].support;
            CHECK(isfinite(sc[b].total) && (bi == 0 ? (b == 0 || p >= bar) : p >= pbest), "score %u: physical %g, chosen %g", b, p, pbest);
            CHECK(bi == 0 || b == bi || p > pbest || sc[b].total > sc[bi].total || (sc[b].total == sc[bi].total && b > bi), "candidate %u ties the chosen %u on physical costs with a lower total", b, bi);
            CHECK(sc[b].total == ((sc[b].table + sc[b].collision) + sc[b].support) + sc[b].structure, "score %u is not its terms' sum", b);
        }
    }
    EXPECT_STATUS(sf_rearrange_best(model, arena, arena_len, objs, sel_n, sel_sentence, 5, 3, NULL, sc2, 3, &bp2, &bo, &bi2), SF_STATUS_OK);
    CHECK(bi2 == bi && memcmp(sc, sc2, sizeof sc) == 0 && memcmp(&bp, &bp2, sizeof bp) == 0, "best: a second run (default table) differs");
    /* an arena with room to decode the 3 samples together: the same bits */
    size_t batched_len = sf_model_arena_bytes_batched(model, 3);
    CHECK(batched_len >= arena_len && sf_model_arena_bytes_batched(NULL, 3) == 0, "batched arena %zu bytes, minimum %zu", batched_len, arena_len);
    uint8_t *batched = malloc(batched_len);
    CHECK(batched != NULL, "malloc");
    if (batched) {
        bi2 = 98;
        EXPECT_STATUS(sf_rearrange_best(model, batched, batched_len, objs, sel_n, sel_sentence, 5, 3, &tb, sc2, 3, &bp2, &bo, &bi2), SF_STATUS_OK);
        CHECK(bi2 == bi && memcmp(sc, sc2, sizeof sc) == 0 && memcmp(&bp, &bp2, sizeof bp) == 0, "best: the batched arena gives other bits");
        free(batched);
    }
    EXPECT_STATUS(sf_rearrange_best(model, arena, arena_len, objs, sel_n, sel_sentence, 5, 0, &tb, sc, 3, &bp, &bo, NULL), SF_STATUS_OUTPUT_TOO_SMALL);
    EXPECT_STATUS(sf_rearrange_best(model, arena, arena_len, objs, sel_n, sel_sentence, 5, 3, &tb, sc, 2, &bp, &bo, NULL), SF_STATUS_OUTPUT_TOO_SMALL);
    EXPECT_STATUS(sf_rearrange_best(model, arena, arena_len, objs, sel_n, sel_sentence, 5, 3, &tb, NULL, 3, &bp, &bo, NULL), SF_STATUS_NULL_POINTER);
    SfTable flat = tb;
    flat.x_max = flat.x_min;
    EXPECT_STATUS(sf_rearrange_best(model, arena, arena_len, objs, sel_n, sel_sentence, 5, 3, &flat, sc, 3, &bp, &bo, NULL), SF_STATUS_BAD_TABLE);
    flat = tb;
    flat.z = NAN;
    EXPECT_STATUS(sf_rearrange_best(model, arena, arena_len, objs, sel_n, sel_sentence, 5, 3, &flat, sc, 3, &bp, &bo, NULL), SF_STATUS_BAD_TABLE);
    EXPECT_STATUS(sf_table_default(NULL), SF_STATUS_NULL_POINTER);

    /* ---- one object's encoding: deterministic, finite ---- */
    SfEncoded e1, e2;
    EXPECT_STATUS(sf_encode_object(model, arena, arena_len, SF_NETWORK_SELECTION, &objs[0], &e1), SF_STATUS_OK);
    memset(arena, 0xFF, arena_len); /* stale NaN patterns must not leak into results */
    EXPECT_STATUS(sf_encode_object(model, arena, arena_len, SF_NETWORK_SELECTION, &objs[0], &e2), SF_STATUS_OK);
    CHECK(memcmp(&e1, &e2, sizeof e1) == 0, "encode_object is not deterministic");
    int finite = 1;
    for (int i = 0; i < SF_FEATURE_DIM; i++) finite &= isfinite(e1.feature[i]);
    CHECK(finite, "encode_object gave a non-finite feature");
    EXPECT_STATUS(sf_encode_object(model, arena, arena_len, 9, &objs[0], &e1), SF_STATUS_INVALID_ARGUMENT);
    EXPECT_STATUS(sf_encode_object(model, arena, arena_len, SF_NETWORK_POSE, NULL, &e1), SF_STATUS_NULL_POINTER);
    EXPECT_STATUS(sf_encode_object(model, arena, arena_len, SF_NETWORK_POSE, &objs[0], NULL), SF_STATUS_NULL_POINTER);

    /* ---- tokenizer ---- */
    uint32_t id = 0, id2 = 0, bin = 0, red_id = 0;
    EXPECT_STATUS(sf_token_lookup(model, "color", 5, "red", 3, &id), SF_STATUS_OK);
    red_id = id;
    CHECK(have_red, "sel_single_object missing");
    CHECK(id == red_expected, "color:red is %u, the golden sentence has %u", id, red_expected);
    SfWord w = {SF_WORD_DISCRETE, s("color"), s("red"), 0.0};
    EXPECT_STATUS(sf_token_id(model, SF_COMPARATORS_FILE, &w, &id2), SF_STATUS_OK);
    CHECK(id2 == id, "token_id %u != lookup %u", id2, id);
    w.kind = SF_WORD_PAD;
    EXPECT_STATUS(sf_token_id(model, SF_COMPARATORS_FILE, &w, &id2), SF_STATUS_OK);
    CHECK(id2 == 0, "PAD is %u", id2);
    w.kind = 42;
    EXPECT_STATUS(sf_token_id(model, SF_COMPARATORS_FILE, &w, &id2), SF_STATUS_INVALID_ARGUMENT);
    w.kind = SF_WORD_DISCRETE;
    EXPECT_STATUS(sf_token_id(model, 9, &w, &id2), SF_STATUS_INVALID_ARGUMENT);
    EXPECT_STATUS(sf_token_lookup(model, "color", 5, "plaid", 5, &id), SF_STATUS_UNKNOWN_TOKEN);
    EXPECT_STATUS(sf_token_lookup(model, "colo\xff", 5, "red", 3, &id), SF_STATUS_INVALID_UTF8);
    EXPECT_STATUS(sf_token_lookup(model, NULL, 5, "red", 3, &id), SF_STATUS_NULL_POINTER);
    EXPECT_STATUS(sf_token_lookup(model, "color", 5, "red", 3, NULL), SF_STATUS_NULL_POINTER);
    EXPECT_STATUS(sf_token_bin(model, "radius", 6, 1e9, &bin), SF_STATUS_VALUE_OUT_OF_RANGE);
    EXPECT_STATUS(sf_token_bin(model, "radius", 6, NAN, &bin), SF_STATUS_VALUE_OUT_OF_RANGE);
    EXPECT_STATUS(sf_token_bin(model, "color", 5, 0.0, &bin), SF_STATUS_UNKNOWN_TOKEN);
    SfStructureInstruction tower = {s("tower"), 0.0, 0.5, 0.0, 0, 0.0};
    uint32_t st_ids[5], shape_id = 0;
    EXPECT_STATUS(sf_structure_sentence(model, &tower, st_ids), SF_STATUS_OK);
    EXPECT_STATUS(sf_token_lookup(model, "shape", 5, "tower", 5, &shape_id), SF_STATUS_OK);
    CHECK(st_ids[0] == shape_id && st_ids[4] == 0, "tower sentence: shape %u (want %u), radius %u (want PAD)", st_ids[0], shape_id, st_ids[4]);
    uint32_t sel_ids[9];
    SfWord q = {SF_WORD_DISCRETE, s("color"), s("red"), 0.0};
    SfWord anchors[4] = {{SF_WORD_PAD, s(""), s(""), 0.0}, {SF_WORD_PAD, s(""), s(""), 0.0}, {SF_WORD_PAD, s(""), s(""), 0.0}, {SF_WORD_PAD, s(""), s(""), 0.0}};
    EXPECT_STATUS(sf_selection_sentence(model, SF_COMPARATORS_FILE, &tower, &q, anchors, 3, sel_ids), SF_STATUS_OK);
    CHECK(memcmp(sel_ids, st_ids, sizeof st_ids) == 0 && sel_ids[5] == red_id && sel_ids[6] == 0 && sel_ids[8] == 0, "selection sentence layout");
    EXPECT_STATUS(sf_selection_sentence(model, SF_COMPARATORS_FILE, &tower, &q, anchors, 4, sel_ids), SF_STATUS_UNKNOWN_TOKEN);
    EXPECT_STATUS(sf_selection_sentence(model, SF_COMPARATORS_FILE, &tower, &q, NULL, 0, sel_ids), SF_STATUS_OK);
    EXPECT_STATUS(sf_selection_sentence(model, SF_COMPARATORS_FILE, &tower, NULL, NULL, 0, sel_ids), SF_STATUS_NULL_POINTER);
    tower.shape.ptr = NULL; /* a null string with a length */
    EXPECT_STATUS(sf_structure_sentence(model, &tower, st_ids), SF_STATUS_NULL_POINTER);
    /* comparator modes: original quirk maps `height less` to height:MASK */
    SfWord cmp = {SF_WORD_COMPARE, s("height"), s("less"), 0.0}, mask = {SF_WORD_MASK, s("height"), s(""), 0.0};
    uint32_t as_mask = 0, explicit_id = 0, mask_id = 0;
    EXPECT_STATUS(sf_token_id(model, SF_COMPARATORS_AS_MASK, &cmp, &as_mask), SF_STATUS_OK);
    EXPECT_STATUS(sf_token_id(model, SF_COMPARATORS_FILE, &mask, &mask_id), SF_STATUS_OK);
    CHECK(as_mask == mask_id, "comparator as mask: %u, height:MASK %u", as_mask, mask_id);
    int32_t ex = sf_token_id(model, SF_COMPARATORS_EXPLICIT, &cmp, &explicit_id);
    CHECK(ex == SF_STATUS_OK || ex == SF_STATUS_UNKNOWN_TOKEN, "explicit comparator: %s", sf_status_message(ex));

    /* ---- messages ---- */
    const char *unknown = sf_status_message(99);
    CHECK(unknown && strstr(unknown, "unknown"), "code 99 should be unknown");
    for (int c = 0; c <= SF_STATUS_LAST_RUNTIME; c++) CHECK(sf_status_message(c) && strcmp(sf_status_message(c), unknown) != 0, "code %d has no message", c);
    for (int c = 100; c <= 103; c++) CHECK(strcmp(sf_status_message(c), unknown) != 0, "code %d has no message", c);
}

int main(int argc, char **argv) {
    if (argc != 3) {
        fprintf(stderr, "usage: %s MODEL.sfw CASES.bin\n"
                        "  MODEL.sfw: weights-tool convert tests/golden/selection tests/golden/pose -o MODEL.sfw\n"
                        "  CASES.bin: cargo run --release --example capi_cases -- CASES.bin\n", argv[0]);
        return 2;
    }
    size_t len, clen;
    uint8_t *bytes = read_file(argv[1], &len);
    uint8_t *cases = read_file(argv[2], &clen);
    size_t align = sf_model_storage_align(), size = sf_model_storage_size();
    size_t storage_len = (size + align - 1) / align * align;
    void *storage = aligned_alloc(align, storage_len);
    int32_t st = sf_model_load(bytes, len, storage, storage_len, &model);
    if (st != SF_STATUS_OK) { fprintf(stderr, "sf_model_load: %s\n", sf_status_message(st)); return 1; }
    arena_len = sf_model_arena_bytes(model);
    arena = malloc(arena_len);
    printf("model %zu bytes, model storage %zu bytes (align %zu), arena %zu bytes\n", len, size, align, arena_len);

    Reader r = {cases, cases + clen};
    need(&r, 8);
    if (memcmp(r.p, "SFCASES1", 8) != 0) { fprintf(stderr, "%s: not a cases file\n", argv[2]); return 2; }
    r.p += 8;
    uint32_t n = rd_u32(&r);
    for (uint32_t i = 0; i < n; i++) {
        uint32_t nl = rd_u32(&r);
        char name[128];
        need(&r, nl);
        snprintf(name, sizeof name, "%.*s", (int)nl, (const char *)r.p);
        r.p += nl;
        uint32_t kind = rd_u32(&r);
        if (kind == 0) run_selection(name, &r); else run_pose(name, &r);
    }
    CHECK(r.p == r.end, "trailing bytes in the cases file");
    CHECK(sel_cases >= 6 && det_cases >= 6 && sampled_cases >= 2, "golden suite incomplete: %d/%d/%d", sel_cases, det_cases, sampled_cases);
    CHECK(cluttered == 1, "the 11-object case sel_max_objects_relational is missing");
    printf("digest f32 %08x\n", digest);
    bad_inputs(bytes, len, storage, storage_len);
    printf("%d golden cases, %s (%d failures)\n", cases_run, failures ? "FAILED" : "ok", failures);
    return failures ? 1 : 0;
}
