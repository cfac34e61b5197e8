/* Sizes and limits of models/default.sfw, written by `weights-tool header models/default.sfw --prefix SF_DEFAULT`;
 * do not edit. Include after structformer.h. */
#ifndef SF_DEFAULT_H
#define SF_DEFAULT_H

/* Bytes of the model file (4-byte aligned in memory; 64 is better). */
#define SF_DEFAULT_MODEL_BYTES 8995940u
/* Arena that suffices for every call on this model (any alignment): the worst case over all
 * calls (sf_select, sf_generate_poses, sf_rearrange, sf_rearrange_best, sf_encode_object) with
 * inputs up to the limits below; sf_model_arena_bytes() returns it. */
#define SF_DEFAULT_ARENA_BYTES 260611u
/* Arena with room to decode 8 pose samples together (sf_model_arena_bytes_batched(model, 8)):
 * faster sampled calls, the same bits. */
#define SF_DEFAULT_ARENA_BYTES_BATCHED 762147u
/* 1 if the file has this network. */
#define SF_DEFAULT_HAS_SELECTION 1u
/* Most objects of sf_select and sf_rearrange. */
#define SF_DEFAULT_SELECTION_MAX_OBJECTS 11u
/* Points every object must have (SfObject.num_points). */
#define SF_DEFAULT_SELECTION_NUM_POINTS 512u
/* 1 if every object needs colours (SfObject.rgb not null). */
#define SF_DEFAULT_SELECTION_USE_RGB 1u
/* Token ids must be below this. */
#define SF_DEFAULT_SELECTION_VOCAB_SIZE 111u
/* 1 if the file has this network. */
#define SF_DEFAULT_HAS_POSE 1u
/* Most query objects of sf_generate_poses; sf_rearrange fails if more are selected. */
#define SF_DEFAULT_POSE_MAX_OBJECTS 7u
/* Most context objects of sf_generate_poses; sf_rearrange keeps this many unselected objects
 * (the nearest). */
#define SF_DEFAULT_POSE_MAX_OTHERS 5u
/* Points every object must have (SfObject.num_points). */
#define SF_DEFAULT_POSE_NUM_POINTS 512u
/* 1 if every object needs colours (SfObject.rgb not null). */
#define SF_DEFAULT_POSE_USE_RGB 0u
/* Token ids must be below this. */
#define SF_DEFAULT_POSE_VOCAB_SIZE 111u
/* CRC-32 stored at byte 24 of the file (little-endian), over the bytes after its 32-byte
 * preamble: compare it to tell this model from another. */
#define SF_DEFAULT_MODEL_CRC32 0x33a247feu

#endif /* SF_DEFAULT_H */
