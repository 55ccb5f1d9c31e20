/* mocha's C API: the streaming characterizer for engines (Unity, Unreal), plug-ins and Python
 * (ctypes), in libmocha.so.
 *
 *   mocha_model* m = mocha_model_load("models/mocha-cpu.mocha");
 *   mocha_options o;
 *   mocha_options_init(&o);
 *   o.character = "feminine";
 *   mocha_characterizer* c = mocha_characterizer_create(m, &o);
 *   for each source frame:
 *     mocha_characterizer_push(c, rotations, positions);      (the source pose in)
 *     mocha_characterizer_pose(c, out_rotations, out_positions);  (the characterized pose out)
 *   mocha_characterizer_free(c);
 *   mocha_model_free(m);
 *
 * Poses are on the model's network joints, in the order mocha_model_joint_name() lists (the
 * model's skeleton profile): per joint a local rotation as a unit quaternion (w, x, y, z) and a
 * local translation in metres; joint 0 (the hips) carries its world rotation and position, with
 * Y up. Arrays are joint-major: rotations[4 * j + k], positions[3 * j + k]. Output poses are on
 * the character's skeleton (its bone lengths: mocha_characterizer_output_offset()).
 *
 * Errors: a function that fails returns NULL or a negative number, and mocha_last_error() then
 * says why in a sentence naming the file, joint or field (per thread; "" when the last call of
 * this thread succeeded). No C++ exception crosses this API. A NULL handle is refused with an
 * error, never dereferenced.
 *
 * Threads: a model may be shared by characterizers on any threads; one characterizer is used by
 * one thread at a time.
 */
#ifndef MOCHA_H
#define MOCHA_H

#include <stdint.h>

#ifdef __cplusplus
extern "C" {
#endif

/* The API's version: grows when a function or an options field is added. */
#define MOCHA_API_VERSION 3

/* The library's version ("0.1.0") and API version, for checking at run time against the header
 * an application was built with. */
const char* mocha_version(void);
int mocha_api_version(void);

/* Why the last failed call of this thread failed; "" when it succeeded. Valid until the thread's
 * next call into mocha. */
const char* mocha_last_error(void);

/* ---- models ------------------------------------------------------------------------------- */
typedef struct mocha_model mocha_model;

/* Loads and validates a model bundle (a .mocha file); NULL on error. */
mocha_model* mocha_model_load(const char* path);
void mocha_model_free(mocha_model* model); /* NULL is ignored */

/* The model's frame rate (its networks' frame spacing), and its network joints. */
double mocha_model_fps(const mocha_model* model);
int mocha_model_joint_count(const mocha_model* model);
const char* mocha_model_joint_name(const mocha_model* model, int joint);
int mocha_model_joint_parent(const mocha_model* model, int joint); /* -1 for the root */
/* The rest offset of `joint` from its parent in the model's training skeleton (metres; the
 * root's: its rest position). Returns 0, or -1 on error. */
int mocha_model_joint_offset(const mocha_model* model, int joint, float offset[3]);

/* The characters the model can characterize into, by index 0 .. count - 1. The strings live as
 * long as the model. */
int mocha_model_character_count(const mocha_model* model);
const char* mocha_model_character_name(const mocha_model* model, int index);
const char* mocha_model_character_description(const mocha_model* model, int index);

/* ---- characterizers ----------------------------------------------------------------------- */
typedef struct mocha_characterizer mocha_characterizer;

enum mocha_method {
  MOCHA_METHOD_NCM = 0,               /* the Neural Context Matcher (MOCHA) */
  MOCHA_METHOD_NEAREST_NEIGHBOUR = 1  /* the paper's baseline: the nearest database window */
};

/* Settings; mocha_options_init() fills in the library's defaults (the same as `mocha
 * characterize`'s), then set what you need. */
typedef struct mocha_options {
  uint32_t struct_size;     /* sizeof(mocha_options), set by mocha_options_init */
  const char* character;    /* required: one of the model's characters (copied at create) */
  int method;               /* enum mocha_method */
  uint64_t seed;            /* the matcher's random samples (the same seed, the same output) */
  int deterministic;        /* non-zero: the matcher decodes its prior's mean, not a sample */
  int foot_ik;              /* non-zero (the default): lock the feet while they are in contact */
  double smoothing_halflife; /* seconds; 0 = the network's output as it is */
  double stream_fps;        /* the rate poses are pushed at, 1 to 1000 Hz; 0 = the model's */
  double amplitude_gain;    /* the output's movement scaled about its running mean: 0 (the default) the
                             * character's gain calibrated in the model (1 where none), 1 none, or 0.25 to 4 */
  double stride_gain;       /* the legs' movement scaled alike (the stride the planted feet carry the body with):
                             * 0 (the default) the character's gain calibrated in the model (1 where
                             * none), 1 none, or 0.25 to 4 (API version 3) */
  double style_strength;    /* how far the decoded feature moves from the source's own toward the
                             * character's: -1 (the default) the character's own for the method,
                             * recorded in the model (1 where none; the shipped model 1.3 for the
                             * matcher, 1 for nn), 1 the character's, 0 the source's, 0 to 3 */
} mocha_options;

void mocha_options_init(mocha_options* options);

/* NULL on error (an unknown character: the message lists the model's). The model must outlive
 * the characterizer. */
mocha_characterizer* mocha_characterizer_create(const mocha_model* model, const mocha_options* options);
void mocha_characterizer_free(mocha_characterizer* characterizer); /* NULL is ignored */

/* Joints of its poses (in and out: the model's network joints), and the rate it is pushed at. */
int mocha_characterizer_joint_count(const mocha_characterizer* characterizer);
double mocha_characterizer_stream_fps(const mocha_characterizer* characterizer);
/* The output skeleton's rest offset of `joint` from its parent (metres): the character's
 * proportions. Returns 0, or -1 on error. */
int mocha_characterizer_output_offset(const mocha_characterizer* characterizer, int joint, float offset[3]);

/* One source frame in: rotations (4 floats per joint), positions (3 per joint). Returns 0, or
 * -1 on error (a NULL array, non-finite values); the stream is unchanged then. */
int mocha_characterizer_push(mocha_characterizer* characterizer, const float* rotations, const float* positions);
/* The characterized pose of the last pushed frame, into arrays of the same layout. Returns 0, or
 * -1 before the first push. */
int mocha_characterizer_pose(const mocha_characterizer* characterizer, float* rotations, float* positions);
/* Forgets the stream: the next push is a first frame. */
int mocha_characterizer_reset(mocha_characterizer* characterizer);

#ifdef __cplusplus
}
#endif

#endif /* MOCHA_H */
