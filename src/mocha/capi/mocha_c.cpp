// The C API (mocha.h) over the C++ runtime: handles own C++ objects, every entry point catches
// everything and turns it into mocha_last_error().
#include "mocha.h"

#include <cmath>
#include <exception>
#include <memory>
#include <new>
#include <string>
#include <vector>

#include "mocha/core/error.h"
#include "mocha/runtime/characterizer.h"

struct mocha_model {
  mocha::ModelBundle bundle;
  std::vector<mocha::CharacterInfo> characters;
};

struct mocha_characterizer {
  explicit mocha_characterizer(mocha::Characterizer c) : impl(std::move(c)) {}
  mocha::Characterizer impl;
  mocha::Pose source, output;
  bool has_output = false;
};

namespace {

thread_local std::string g_error;

void setError(std::string message) { g_error = std::move(message); }

// Runs `f` with the error cleared; any exception becomes the thread's error and `failed`.
template <class R, class F>
R guarded(R failed, F&& f) {
  g_error.clear();
  try {
    return f();
  } catch (const std::bad_alloc&) {
    setError("out of memory");
  } catch (const std::exception& e) {
    setError(e.what());
  } catch (...) {
    setError("unknown error");
  }
  return failed;
}

// *p, or an error naming `what` for a NULL handle.
template <class T>
T& need(T* p, const char* what) {
  if (!p) mocha::fail(std::string(what) + " is NULL");
  return *p;
}

void copyVec(const mocha::Vec3& v, float* out) {
  out[0] = float(v.x), out[1] = float(v.y), out[2] = float(v.z);
}

void checkIndex(int i, int n, const char* what) {
  if (i < 0 || i >= n) mocha::fail(std::string(what) + " " + std::to_string(i) + " is out of range (0 to " + std::to_string(n - 1) + ")");
}

}  // namespace

extern "C" {

const char* mocha_version(void) { return MOCHA_VERSION_STRING; }
int mocha_api_version(void) { return MOCHA_API_VERSION; }
const char* mocha_last_error(void) { return g_error.c_str(); }

mocha_model* mocha_model_load(const char* path) {
  return guarded<mocha_model*>(nullptr, [&]() -> mocha_model* {
    if (!path) mocha::fail("the model path is NULL");
    auto m = std::make_unique<mocha_model>();
    m->bundle = mocha::readModelBundle(path);
    m->characters = mocha::listCharacters(m->bundle);
    return m.release();
  });
}

void mocha_model_free(mocha_model* model) { delete model; }

double mocha_model_fps(const mocha_model* model) {
  return guarded(-1.0, [&] { return need(model, "the model").bundle.features.fps; });
}

int mocha_model_joint_count(const mocha_model* model) {
  return guarded(-1, [&] { return need(model, "the model").bundle.skeleton.size(); });
}

const char* mocha_model_joint_name(const mocha_model* model, int joint) {
  return guarded<const char*>(nullptr, [&] {
    const auto& sk = need(model, "the model").bundle.skeleton;
    checkIndex(joint, sk.size(), "joint");
    return sk.names[size_t(joint)].c_str();
  });
}

int mocha_model_joint_parent(const mocha_model* model, int joint) {
  return guarded(-2, [&] {
    const auto& sk = need(model, "the model").bundle.skeleton;
    checkIndex(joint, sk.size(), "joint");
    return sk.parents[size_t(joint)];
  });
}

int mocha_model_joint_offset(const mocha_model* model, int joint, float offset[3]) {
  return guarded(-1, [&] {
    const auto& sk = need(model, "the model").bundle.skeleton;
    checkIndex(joint, sk.size(), "joint");
    if (!offset) mocha::fail("the offset array is NULL");
    copyVec(sk.offsets[size_t(joint)], offset);
    return 0;
  });
}

int mocha_model_character_count(const mocha_model* model) {
  return guarded(-1, [&] { return int(need(model, "the model").characters.size()); });
}

const char* mocha_model_character_name(const mocha_model* model, int index) {
  return guarded<const char*>(nullptr, [&] {
    const auto& c = need(model, "the model").characters;
    checkIndex(index, int(c.size()), "character index");
    return c[size_t(index)].name.c_str();
  });
}

const char* mocha_model_character_description(const mocha_model* model, int index) {
  return guarded<const char*>(nullptr, [&] {
    const auto& c = need(model, "the model").characters;
    checkIndex(index, int(c.size()), "character index");
    return c[size_t(index)].description.c_str();
  });
}

void mocha_options_init(mocha_options* options) {
  if (!options) return;
  const mocha::CharacterizerOptions d;  // the library's defaults, in one place
  options->struct_size = sizeof(mocha_options);
  options->character = nullptr;
  options->method = d.method == mocha::MatchMethod::NearestNeighbour ? MOCHA_METHOD_NEAREST_NEIGHBOUR : MOCHA_METHOD_NCM;
  options->seed = d.seed;
  options->deterministic = d.deterministic ? 1 : 0;
  options->foot_ik = d.foot_ik ? 1 : 0;
  options->smoothing_halflife = d.smoothing.halflife;
  options->stream_fps = d.stream_fps;
  options->amplitude_gain = d.amplitude_gain;
  options->stride_gain = d.stride_gain;
  options->style_strength = d.style_strength;
}

mocha_characterizer* mocha_characterizer_create(const mocha_model* model, const mocha_options* options) {
  return guarded<mocha_characterizer*>(nullptr, [&]() -> mocha_characterizer* {
    const mocha_model& m = need(model, "the model");
    const mocha_options& o = need(options, "the options");
    if (o.struct_size != sizeof(mocha_options))
      mocha::fail("options.struct_size is " + std::to_string(o.struct_size) + ", this library's is " +
                  std::to_string(sizeof(mocha_options)) + ": call mocha_options_init first");
    if (!o.character) mocha::fail("options.character is NULL: name one of the model's characters");
    mocha::CharacterizerOptions co;
    co.character = o.character;
    if (o.method == MOCHA_METHOD_NCM) {
      co.method = mocha::MatchMethod::Ncm;
    } else if (o.method == MOCHA_METHOD_NEAREST_NEIGHBOUR) {
      co.method = mocha::MatchMethod::NearestNeighbour;
    } else {
      mocha::fail("options.method " + std::to_string(o.method) + " is not a mocha_method (0: NCM, 1: nearest neighbour)");
    }
    co.seed = o.seed;
    co.deterministic = o.deterministic != 0;
    co.foot_ik = o.foot_ik != 0;
    if (!(o.smoothing_halflife >= 0 && o.smoothing_halflife <= 2))
      mocha::fail("options.smoothing_halflife " + std::to_string(o.smoothing_halflife) + " is outside 0 to 2 seconds");
    co.smoothing.halflife = o.smoothing_halflife;
    if (!(o.stream_fps == 0 || (o.stream_fps >= 1 && o.stream_fps <= 1000)))
      mocha::fail("options.stream_fps " + std::to_string(o.stream_fps) + " is outside 1 to 1000 Hz (0: the model's rate)");
    co.stream_fps = o.stream_fps;
    if (!(o.amplitude_gain == 0 || (o.amplitude_gain >= 0.25 && o.amplitude_gain <= 4)))
      mocha::fail("options.amplitude_gain " + std::to_string(o.amplitude_gain) + " is outside 0.25 to 4 (0: the model's calibration)");
    co.amplitude_gain = o.amplitude_gain;
    if (!(o.stride_gain == 0 || (o.stride_gain >= 0.25 && o.stride_gain <= 4)))
      mocha::fail("options.stride_gain " + std::to_string(o.stride_gain) + " is outside 0.25 to 4 (0: the model's calibration)");
    co.stride_gain = o.stride_gain;
    if (!(o.style_strength == mocha::kStyleStrengthAuto || (o.style_strength >= 0 && o.style_strength <= 3)))
      mocha::fail("options.style_strength " + std::to_string(o.style_strength) + " is outside 0 to 3 (-1: the character's own)");
    co.style_strength = o.style_strength;
    auto c = std::make_unique<mocha_characterizer>(mocha::Characterizer(m.bundle, co));
    const int J = c->impl.inputSkeleton().size();
    c->source.rotations.resize(size_t(J));
    c->source.positions.resize(size_t(J));
    return c.release();
  });
}

void mocha_characterizer_free(mocha_characterizer* characterizer) { delete characterizer; }

int mocha_characterizer_joint_count(const mocha_characterizer* characterizer) {
  return guarded(-1, [&] { return need(characterizer, "the characterizer").impl.inputSkeleton().size(); });
}

double mocha_characterizer_stream_fps(const mocha_characterizer* characterizer) {
  return guarded(-1.0, [&] { return need(characterizer, "the characterizer").impl.streamFps(); });
}

int mocha_characterizer_output_offset(const mocha_characterizer* characterizer, int joint, float offset[3]) {
  return guarded(-1, [&] {
    const auto& sk = need(characterizer, "the characterizer").impl.outputSkeleton();
    checkIndex(joint, sk.size(), "joint");
    if (!offset) mocha::fail("the offset array is NULL");
    copyVec(sk.offsets[size_t(joint)], offset);
    return 0;
  });
}

int mocha_characterizer_push(mocha_characterizer* characterizer, const float* rotations, const float* positions) {
  return guarded(-1, [&] {
    mocha_characterizer& c = need(characterizer, "the characterizer");
    if (!rotations || !positions) mocha::fail(std::string(!rotations ? "the rotations" : "the positions") + " array is NULL");
    const auto& names = c.impl.inputSkeleton().names;
    for (size_t j = 0; j < c.source.rotations.size(); ++j) {
      const float* q = rotations + 4 * j;
      const float* p = positions + 3 * j;
      for (int k = 0; k < 4; ++k)
        if (!std::isfinite(q[k])) mocha::fail("joint " + names[j] + ": rotation component " + std::to_string(k) + " is not finite");
      for (int k = 0; k < 3; ++k)
        if (!std::isfinite(p[k])) mocha::fail("joint " + names[j] + ": position component " + std::to_string(k) + " is not finite");
      c.source.rotations[j] = mocha::Quat(q[0], q[1], q[2], q[3]);
      c.source.positions[j] = mocha::Vec3(p[0], p[1], p[2]);
    }
    c.output = c.impl.push(c.source);
    c.has_output = true;
    return 0;
  });
}

int mocha_characterizer_pose(const mocha_characterizer* characterizer, float* rotations, float* positions) {
  return guarded(-1, [&] {
    const mocha_characterizer& c = need(characterizer, "the characterizer");
    if (!c.has_output) mocha::fail("no pose yet: push a source frame first");
    if (!rotations || !positions) mocha::fail(std::string(!rotations ? "the rotations" : "the positions") + " array is NULL");
    for (size_t j = 0; j < c.output.rotations.size(); ++j) {
      const mocha::Quat& q = c.output.rotations[j];
      rotations[4 * j] = float(q.w), rotations[4 * j + 1] = float(q.x), rotations[4 * j + 2] = float(q.y),
                    rotations[4 * j + 3] = float(q.z);
      copyVec(c.output.positions[j], positions + 3 * j);
    }
    return 0;
  });
}

int mocha_characterizer_reset(mocha_characterizer* characterizer) {
  return guarded(-1, [&] {
    mocha_characterizer& c = need(characterizer, "the characterizer");
    c.impl.reset();
    c.has_output = false;
    return 0;
  });
}

}  // extern "C"
