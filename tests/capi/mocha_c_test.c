/* The C API from a C program that links libmocha.so and nothing else: a model's joints and
 * characters, a characterizer fed a walk frame by frame, reproducible output, and every error
 * path returning an error with a message rather than crashing. argv[1]: a model bundle. */
#include <math.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#include "mocha.h"

static int failures = 0;

#define CHECK(cond)                                                              \
  do {                                                                           \
    if (!(cond)) {                                                               \
      fprintf(stderr, "%s:%d: CHECK(%s) failed; last error: %s\n", __FILE__, __LINE__, #cond, \
              mocha_last_error());                                               \
      ++failures;                                                                \
    }                                                                            \
  } while (0)

static int contains(const char* text, const char* part) { return text && strstr(text, part) != NULL; }

/* A source walk on the model's joints: rest offsets, every joint turning a little with time, the
 * hips going forward along +Z at 1.2 m/s. */
static void sourcePose(const mocha_model* m, int frame, float* rot, float* pos) {
  const int J = mocha_model_joint_count(m);
  const double t = frame / mocha_model_fps(m);
  for (int j = 0; j < J; ++j) {
    const double a = 0.25 * sin(2.0 * 3.14159265 * t + 0.3 * j);
    rot[4 * j] = (float)cos(a / 2), rot[4 * j + 1] = (float)sin(a / 2), rot[4 * j + 2] = 0, rot[4 * j + 3] = 0;
    mocha_model_joint_offset(m, j, pos + 3 * j);
  }
  rot[0] = 1, rot[1] = rot[2] = rot[3] = 0;
  pos[2] = (float)(1.2 * t);
}

/* Pushes `frames` frames; returns the hips' travel along Z and fills `last` with the last pose's
 * rotations. */
static double walk(mocha_characterizer* c, const mocha_model* m, int frames, float* rot, float* pos, float* out_rot,
                   float* out_pos) {
  double z0 = 0, z1 = 0;
  for (int f = 0; f < frames; ++f) {
    sourcePose(m, f, rot, pos);
    CHECK(mocha_characterizer_push(c, rot, pos) == 0);
    CHECK(mocha_characterizer_pose(c, out_rot, out_pos) == 0);
    if (f == 0) z0 = out_pos[2];
    z1 = out_pos[2];
  }
  return z1 - z0;
}

int main(int argc, char** argv) {
  if (argc < 2) {
    fprintf(stderr, "usage: %s MODEL.mocha\n", argv[0]);
    return 2;
  }
  CHECK(mocha_api_version() == MOCHA_API_VERSION);
  CHECK(strlen(mocha_version()) > 0);

  CHECK(mocha_model_load("/nonexistent/model.mocha") == NULL);
  CHECK(contains(mocha_last_error(), "/nonexistent/model.mocha"));
  CHECK(mocha_model_load(NULL) == NULL);
  CHECK(mocha_model_joint_count(NULL) == -1 && contains(mocha_last_error(), "NULL"));

  mocha_model* m = mocha_model_load(argv[1]);
  if (!m) {
    fprintf(stderr, "cannot load %s: %s\n", argv[1], mocha_last_error());
    return 1;
  }
  CHECK(strcmp(mocha_last_error(), "") == 0);
  const int J = mocha_model_joint_count(m);
  CHECK(J > 1);
  CHECK(mocha_model_joint_parent(m, 0) == -1);
  for (int j = 1; j < J; ++j) CHECK(mocha_model_joint_parent(m, j) >= 0 && mocha_model_joint_parent(m, j) < j);
  CHECK(mocha_model_joint_name(m, J) == NULL && contains(mocha_last_error(), "out of range"));
  CHECK(mocha_model_fps(m) > 0);
  const int n = mocha_model_character_count(m);
  CHECK(n > 0);
  int has_feminine = 0;
  for (int i = 0; i < n; ++i) {
    CHECK(mocha_model_character_name(m, i) != NULL && mocha_model_character_description(m, i) != NULL);
    if (strcmp(mocha_model_character_name(m, i), "feminine") == 0) has_feminine = 1;
  }
  CHECK(has_feminine);

  mocha_options o;
  mocha_options_init(&o);
  CHECK(o.struct_size == sizeof(mocha_options));
  CHECK(mocha_characterizer_create(m, &o) == NULL && contains(mocha_last_error(), "character"));
  o.character = "no-such-character";
  CHECK(mocha_characterizer_create(m, &o) == NULL && contains(mocha_last_error(), "feminine"));
  o.character = "feminine";
  o.method = 7;
  CHECK(mocha_characterizer_create(m, &o) == NULL && contains(mocha_last_error(), "method"));
  o.method = MOCHA_METHOD_NCM;
  CHECK(o.style_strength == -1);
  o.style_strength = NAN;
  CHECK(mocha_characterizer_create(m, &o) == NULL && contains(mocha_last_error(), "style_strength"));
  o.style_strength = -1;
  CHECK(o.stride_gain == 0);
  o.stride_gain = 9;
  CHECK(mocha_characterizer_create(m, &o) == NULL && contains(mocha_last_error(), "stride_gain"));
  o.stride_gain = 0;

  mocha_characterizer* a = mocha_characterizer_create(m, &o);
  mocha_characterizer* b = mocha_characterizer_create(m, &o);
  CHECK(a != NULL && b != NULL);
  if (!a || !b) return 1;
  CHECK(mocha_characterizer_joint_count(a) == J);
  CHECK(mocha_characterizer_stream_fps(a) == mocha_model_fps(m));
  float* rot = malloc(sizeof(float) * 4 * J), *pos = malloc(sizeof(float) * 3 * J);
  float* ra = malloc(sizeof(float) * 4 * J), *pa = malloc(sizeof(float) * 3 * J);
  float* rb = malloc(sizeof(float) * 4 * J), *pb = malloc(sizeof(float) * 3 * J);
  CHECK(mocha_characterizer_pose(a, ra, pa) == -1 && contains(mocha_last_error(), "push"));

  const int frames = 90;
  const double travel = walk(a, m, frames, rot, pos, ra, pa);
  walk(b, m, frames, rot, pos, rb, pb);
  /* Unit quaternions, finite positions, the hips carried forward, the same seed the same pose. */
  for (int j = 0; j < J; ++j) {
    const float* q = ra + 4 * j;
    CHECK(fabs(q[0] * q[0] + q[1] * q[1] + q[2] * q[2] + q[3] * q[3] - 1.0) < 1e-3);
    for (int k = 0; k < 3; ++k) CHECK(isfinite(pa[3 * j + k]));
  }
  CHECK(travel > 0.5 && travel < 4.0);
  CHECK(memcmp(ra, rb, sizeof(float) * 4 * J) == 0 && memcmp(pa, pb, sizeof(float) * 3 * J) == 0);
  float off[3];
  CHECK(mocha_characterizer_output_offset(a, 1, off) == 0 && (off[0] != 0 || off[1] != 0 || off[2] != 0));

  /* Bad frames are refused and leave the stream as it was. */
  CHECK(mocha_characterizer_push(a, NULL, pos) == -1 && contains(mocha_last_error(), "rotations"));
  rot[4 * 3 + 1] = NAN;
  CHECK(mocha_characterizer_push(a, rot, pos) == -1 && contains(mocha_last_error(), "not finite"));
  CHECK(mocha_characterizer_pose(a, rb, pb) == 0 && memcmp(ra, rb, sizeof(float) * 4 * J) == 0);

  /* After a reset the stream starts again: the same first frames give the same poses. */
  CHECK(mocha_characterizer_reset(a) == 0);
  CHECK(mocha_characterizer_reset(b) == 0);
  walk(a, m, 5, rot, pos, ra, pa);
  walk(b, m, 5, rot, pos, rb, pb);
  CHECK(memcmp(ra, rb, sizeof(float) * 4 * J) == 0);

  /* Style strength 0 decodes the source's own feature: another pose than the character's. */
  o.style_strength = 0;
  mocha_characterizer* z = mocha_characterizer_create(m, &o);
  CHECK(z != NULL);
  if (z) {
    walk(z, m, 5, rot, pos, rb, pb);
    CHECK(memcmp(ra, rb, sizeof(float) * 4 * J) != 0);
    mocha_characterizer_free(z);
  }

  mocha_characterizer_free(a);
  mocha_characterizer_free(b);
  mocha_characterizer_free(NULL);
  mocha_model_free(m);
  mocha_model_free(NULL);
  free(rot), free(pos), free(ra), free(pa), free(rb), free(pb);
  if (failures) fprintf(stderr, "%d check(s) failed\n", failures);
  else printf("C API: all checks passed (%d joints, %d characters)\n", J, n);
  return failures ? 1 : 0;
}
