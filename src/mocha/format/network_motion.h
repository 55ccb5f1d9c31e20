// A BVH file onto a model's network joints, and a characterized motion back onto the file's rig.
//
// Two ways in: where the model's skeleton profile fits the file (Bandai's BVH for a Bandai model),
// its joints are taken as they are (core/profile.h: read, map, extract, resample); any other
// humanoid (CMU, Mixamo, Unreal, Unity, Rokoko, Xsens, Rigify, ...) is found by its humanoid roles
// (core/humanoid.h) and retargeted (core/retarget.h) onto the model's training skeleton.
#pragma once

#include <string>

#include "mocha/core/foot_ik.h"
#include "mocha/core/humanoid.h"
#include "mocha/core/profile.h"
#include "mocha/core/retarget.h"
#include "mocha/format/bvh.h"
#include "mocha/format/model_bundle.h"

namespace mocha {

// A BVH file on the profile's network joints, resampled to `fps` (0: at the file's own rate);
// `map` receives the mapping.
// Units: `metres_per_unit` when non-zero, else the profile's if it names them, else detected.
// Throws mocha::Error naming the file (unreadable BVH, a skeleton the profile does not fit, fewer
// than 2 frames, a frame rate outside 1-1000 fps).
Motion loadNetworkMotion(const std::string& path, const SkeletonProfile& profile, double fps, SkeletonMap& map,
                         double metres_per_unit = 0);

// The model's side of a retarget: `skeleton` (the model's training skeleton, or a character's:
// the same joints, other offsets), its humanoid roles, and the standing pose of the model's
// statistics: each network joint's mean rotation over the training windows (Bandai's BVH rest
// pose is a line, so the rest says nothing of how the body stands).
HumanoidRig modelRig(const ModelBundle& model, const Skeleton& skeleton);

// The floor of the model's training data: the median over its training clips of each clip's
// floor (the median over frames of the lower toe's height; Bandai's toe joint stands 4.3 cm
// above the sole), as `mocha train stage1` and `mocha model calibrate` record it ("floor_m" in
// the metadata); NaN where none is recorded. Throws mocha::Error on a recorded value that is not
// a height.
double modelFloor(const ModelBundle& model);
void setModelFloor(ModelBundle& model, double floor_m);

// A motion's floor on a humanoid rig (core/motion_ops.h: floorHeight) from its toes, its feet
// where it has none.
double floorHeight(const Motion& m, const HumanoidMap& map, const Vec3& up);

// How a retarget onto `model`'s skeleton keeps the source's planted feet (ContactRetarget): a
// source toe stands below the model's contact speed (core/features.h) over its frame time.
ContactRetargetOptions modelContacts(const ModelBundle& model);

struct ModelInputOptions {
  double metres_per_unit = 0;   // 0: the profile's units where the profile fits, else detected
  double fps = 0;               // the network motion's rate; 0: the file's own
  HumanoidMapOptions humanoid;  // role overrides (`--map FILE.json`) for files the profile does not fit
  // A retarget keeps the source's planted feet planted (modelContacts); false: the plain
  // retarget, whose feet slide where the rigs' legs differ (a Xia jump's crouch).
  bool keep_contacts = true;
};

// A BVH file as a model's input.
struct ModelInput {
  BvhClip clip;             // the file as read
  Motion net;               // on the model's network joints; retargeted, on the model's floor (modelFloor, where recorded)
  bool retargeted = false;  // false: the profile fits (`profile_map`); true: by humanoid roles (`rig`)
  SkeletonMap profile_map;
  HumanoidRig rig;          // the file's rig: roles and standing pose (the rest where it stands)
  std::string how() const;  // "profile 'bandai'" or "humanoid roles, retargeted onto the model's skeleton"
};

// Throws mocha::Error naming the file: unreadable, fewer than 2 frames, a rate outside 1-1000
// fps, or a skeleton neither the profile fits nor a humanoid (with the roles that are missing).
ModelInput loadModelInput(const std::string& path, const ModelBundle& model, const ModelInputOptions& options = {});

// Which skeleton the characterized motion is written on.
enum class OutputRig {
  Character,  // the character's: the model's network joints, the character's bone lengths
  Input,      // the input's own (onInputRig)
};
bool parseOutputRig(const std::string& name, OutputRig& out);  // "character", "input"
const char* outputRigName(OutputRig r);

struct InputRigOptions {
  // Keep the input's bone lengths; false: each bone takes the character's proportions (its length
  // on the character over its length on the model's training skeleton), on the input's offsets.
  bool keep_proportions = false;
  // A retargeted input's legs are not the character's legs scaled (other thighs, shins, feet and
  // toe joints), so the feet the characterizer locked on the character's rig slide again on the
  // input's: foot IK runs once more there, on its own legs, with the source's contacts taken
  // from the input's toes (CharacterizerOptions::foot_ik and ::foot, as the characterizer ran).
  // An input the profile fits needs none: its bones are the character's.
  bool foot_ik = true;
  FootIkOptions foot;
  // Before that IK, on a retarget: the root carried by the planted feet of the input's own legs
  // (core/foot_ik.h: PlantedRoot, the character's output's root step where no foot is down), as
  // CharacterizerOptions::root's Feet does on the character's (set where the characterizer ran
  // so); false: the root path of the character's output, scaled to the input's legs.
  bool planted_root = true;
  PlantedRootOptions planted;  // its floor: the placed motion's own
};

// A characterized motion (on a character's skeleton, frame for frame with the input's network
// motion) on the input's own rig: every joint of the input, the joints without a role (and those
// the profile drops) carrying the input's rotations, the feet on the input's floor (the hips
// raised or lowered by one height for the clip: the median of the lowest toe's height over the
// frames, the input's against the output's; rigs put their toe joints at other heights above
// the sole), and on a retarget the feet locked again (InputRigOptions::foot_ik). Write it with
// input.clip.channels to keep the file's channel layout.
Motion onInputRig(const Motion& characterized, const ModelBundle& model, const ModelInput& input, const InputRigOptions& options = {});

}  // namespace mocha
