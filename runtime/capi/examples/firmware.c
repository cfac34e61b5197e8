/* Firmware use of the StructFormer C ABI: every buffer static, sized at compile time by
 * structformer.h and the model's generated header. On a board the model is in flash and
 * the clouds come from the camera; this host build reads them from files (main, below).
 *
 *   weights-tool header models/default.sfw --prefix SF_DEFAULT -o default_model.h
 *   cc -std=c11 -Wall -Wextra -Werror -pedantic -I runtime/capi/include -I runtime/capi/examples \
 *      runtime/capi/examples/firmware.c libstructformer.a -o firmware
 *   ./firmware models/default.sfw SCENE.bin     (capi_cases --scene writes SCENE.bin) */
#include <inttypes.h>
#include <stdint.h>
#include <stdio.h>

#include "structformer.h"
#include "default_model.h"

#define MAX_OBJECTS SF_DEFAULT_SELECTION_MAX_OBJECTS
#define NUM_POINTS SF_DEFAULT_SELECTION_NUM_POINTS
#define SAMPLES 4 /* pose samples per instruction; the arena does not depend on it */
_Static_assert(SF_DEFAULT_POSE_NUM_POINTS == NUM_POINTS, "sf_rearrange gives both networks the same clouds");

static _Alignas(64) uint8_t model_bytes[SF_DEFAULT_MODEL_BYTES]; /* in flash on a board */
static _Alignas(SF_MODEL_STORAGE_ALIGN) uint8_t model_storage[SF_MODEL_STORAGE_SIZE];
static uint8_t arena[SF_DEFAULT_ARENA_BYTES];
static float xyz[MAX_OBJECTS][NUM_POINTS][3], rgb[MAX_OBJECTS][NUM_POINTS][3];
static SfObject objects[MAX_OBJECTS];
static SfPoseOutput poses[SAMPLES];
static SfRearrangeOutput out;
static const SfModel *model;

/* Once at boot: checks the file (CRC, every tensor's shape, bounds, alignment). */
static int32_t boot(void) {
    return sf_model_load(model_bytes, sizeof model_bytes, model_storage, sizeof model_storage, &model);
}

/* Is the flashed model the one this image was sized for? (its CRC, stored at byte 24) */
static int sized_for(void) {
    uint32_t crc = (uint32_t)model_bytes[24] | (uint32_t)model_bytes[25] << 8 | (uint32_t)model_bytes[26] << 16 | (uint32_t)model_bytes[27] << 24;
    return crc == SF_DEFAULT_MODEL_CRC32 && sf_model_arena_bytes(model) <= sizeof arena;
}

/* "put the green objects in a tower": the structure, then the objects it applies to */
static int32_t instruction(uint32_t sentence[SF_SELECTION_SENTENCE]) {
    SfStructureInstruction tower = {{"tower", 5}, /* yaw */ 2.5, /* x, y (m) */ 0.5, 0.0, /* no radius */ 0, 0.0};
    SfWord green = {SF_WORD_DISCRETE, {"color", 5}, {"green", 5}, 0.0};
    return sf_selection_sentence(model, SF_COMPARATORS_FILE, &tower, &green, NULL, 0, sentence);
}

/* One instruction on the objects seen: selection, then SAMPLES pose samples (seed 7). */
static int32_t rearrange(size_t num_objects, const uint32_t sentence[SF_SELECTION_SENTENCE]) {
    for (size_t i = 0; i < num_objects; i++) objects[i] = (SfObject){&xyz[i][0][0], &rgb[i][0][0], NUM_POINTS};
    return sf_rearrange(model, arena, sizeof arena, objects, num_objects, sentence, SF_SAMPLING_SAMPLED, 7, poses, SAMPLES, &out);
    /* out.selection.selected[i]: object i is moved; pose object k is input object
     * out.query[k]; poses[b].world[k] moves its points (p' = R p + t) in sample b */
}

/* Host stand-in for flash and camera: the model file, then a scene of n objects of
 * NUM_POINTS points (u32 n, u32 points, xyz, rgb). */
static int read_exactly(FILE *f, void *dst, size_t n) { return fread(dst, 1, n, f) == n; }

int main(int argc, char **argv) {
    FILE *m = argc == 3 ? fopen(argv[1], "rb") : NULL, *s = argc == 3 ? fopen(argv[2], "rb") : NULL;
    uint32_t head[2];
    if (!m || !s || !read_exactly(m, model_bytes, sizeof model_bytes) || fgetc(m) != EOF || !read_exactly(s, head, sizeof head) ||
        head[0] > MAX_OBJECTS || head[1] != NUM_POINTS || !read_exactly(s, xyz, head[0] * sizeof xyz[0]) || !read_exactly(s, rgb, head[0] * sizeof rgb[0])) {
        fprintf(stderr, "usage: firmware MODEL.sfw SCENE.bin (the model this example was built for, a scene of at most %u objects of %u points)\n", MAX_OBJECTS, NUM_POINTS);
        return 2;
    }
    uint32_t sentence[SF_SELECTION_SENTENCE];
    int32_t st = boot();
    if (st == SF_STATUS_OK && !sized_for()) {
        fprintf(stderr, "%s is not the model default_model.h was written for\n", argv[1]);
        return 1;
    }
    if (st == SF_STATUS_OK) st = instruction(sentence);
    if (st == SF_STATUS_OK) st = rearrange(head[0], sentence);
    if (st != SF_STATUS_OK) {
        fprintf(stderr, "status %" PRId32 ": %s\n", st, sf_status_message(st));
        return 1;
    }
    printf("sentence");
    for (int i = 0; i < SF_SELECTION_SENTENCE; i++) printf(" %" PRIu32, sentence[i]);
    printf("\nselected");
    for (uint32_t k = 0; k < out.num_query; k++) printf(" %u", (unsigned)out.query[k]);
    printf("\n%" PRIu32 " samples\n", out.samples);
    for (uint32_t k = 0; k < out.num_query; k++)
        printf("sample 0: object %u moves by (%.3f, %.3f, %.3f) m\n", (unsigned)out.query[k], poses[0].world[k].translation[0],
               poses[0].world[k].translation[1], poses[0].world[k].translation[2]);
    return 0;
}
