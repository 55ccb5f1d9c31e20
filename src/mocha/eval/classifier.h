// Motion classifiers for the evaluation (paper 6.3: a vision transformer recognises style and
// content; here a transformer over body patches, the bodypart encoder's architecture): the
// logits give the recognition accuracies (SRA, CRA), the penultimate features the FMD.
//
//   X (B, T, J, 15) normalised -> body-patch embedding + positional embedding -> encoder layers
//   -> mean over tokens (B, C) = features -> linear -> logits (B, classes)
//
// Saved as a versioned file: "MOCHACLS", u32 version, u64 header bytes, JSON header (label kind,
// class names, network options, the profile's joint count), u64 archive bytes, libtorch
// archive, u64 checksum, "MOCHAEND". Written atomically; validated on load.
#pragma once

#include <torch/torch.h>

#include <string>
#include <vector>

#include "mocha/data/dataset_cache.h"
#include "mocha/nn/body_patch.h"
#include "mocha/nn/generator_options.h"
#include "mocha/train/trainer.h"

namespace mocha::eval {

constexpr uint32_t kClassifierVersion = 1;

enum class LabelKind { Style, Content };
const char* labelKindName(LabelKind k);

struct ClassifierOptions {
  nn::GeneratorOptions net = smallNet();  // only the embedding and encoder settings are used
  LabelKind label = LabelKind::Style;
  // Windows of every character's copy of a clip (each with its proportions), not one copy per
  // clip. One copy is the clip at the data's own proportions where a character has it so (before
  // 2026-12-20 it was whichever character came first in the cache, and the shipped classifiers
  // saw `youthful` clips on `sprite`'s 0.7x body: they read real `youthful` clips as `normal`);
  // with every copy, a body only one style has becomes a cue for it (`ogre`'s reads as
  // `masculine` whatever the motion). docs/eval/README.md has both measured.
  bool every_copy = false;
  static nn::GeneratorOptions smallNet();  // C = 64, 2 layers, 4 heads, head size 32, MLP 128
};

class MotionClassifierImpl : public torch::nn::Module {
 public:
  MotionClassifierImpl(const nn::GeneratorOptions& net, const SkeletonMap& map, int classes);
  torch::Tensor features(const torch::Tensor& x);  // (B, C)
  torch::Tensor forward(const torch::Tensor& x) { return head->forward(features(x)); }
  nn::PatchEmbedding embedding{nullptr};
  torch::Tensor pos_emb;
  torch::nn::ModuleList encoder{nullptr};
  torch::nn::Linear head{nullptr};
};
TORCH_MODULE(MotionClassifier);

// A trained classifier with what it needs to run: class names and X normalisation.
struct Classifier {
  LabelKind label = LabelKind::Style;
  std::vector<std::string> classes;
  nn::GeneratorOptions net;
  SkeletonMap map;
  torch::Tensor x_mean, x_std;  // (J, 15)
  MotionClassifier model{nullptr};

  // Raw X windows (B, T, J, 15) -> logits and features.
  torch::Tensor logits(const torch::Tensor& x_raw);
  torch::Tensor features(const torch::Tensor& x_raw);
};

void writeClassifier(const std::string& path, Classifier& c);
Classifier readClassifier(const std::string& path);

// Training on a dataset cache's training windows (every character; labels from the clips).
class ClassifierTask : public train::TrainingTask {
 public:
  ClassifierTask(const DatasetCache& cache, const ClassifierOptions& options, int batch, int window_stride = 20);
  std::string name() const override { return std::string("classifier-") + labelKindName(opt_.label); }
  std::vector<torch::Tensor> parameters() override { return model_->parameters(); }
  std::vector<torch::Tensor> clippedParameters() override { return model_->parameters(); }
  torch::nn::Module& model() override { return *model_; }
  torch::nn::Module& emaModel() override { return *ema_; }
  void to(const torch::Device& device) override;
  std::map<std::string, torch::Tensor> step(std::mt19937_64& rng, int64_t step) override;
  // Top-1 and top-5 accuracy of the EMA model on the test split (unmirrored windows).
  std::map<std::string, double> validate() override;
  Classifier result();  // the EMA model with its class names and statistics (on the CPU)
  const std::vector<std::string>& classes() const { return classes_; }
  size_t trainingWindows() const { return train_.size(); }
  const std::vector<int>& entries() const { return entries_; }  // the cache entries its windows come from
  size_t testWindows() const { return test_.size(); }

 private:
  struct Ref {
    int entry, end, label;
  };
  void batch(const std::vector<Ref>& refs, torch::Tensor& x, torch::Tensor& y) const;
  const DatasetCache& cache_;
  ClassifierOptions opt_;
  int batch_;
  std::vector<std::string> classes_;
  std::vector<Ref> train_, test_;
  std::vector<int> entries_;
  MotionClassifier model_{nullptr}, ema_{nullptr};
  torch::Tensor x_mean_, x_std_;
  torch::Device device_ = torch::kCPU;
};

// Top-k accuracy (fraction of rows whose label is among the k largest logits).
double topKAccuracy(const torch::Tensor& logits, const torch::Tensor& labels, int k);

}  // namespace mocha::eval
