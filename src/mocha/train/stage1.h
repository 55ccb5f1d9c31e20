// Stage-1 training (paper 5.1; reference spec 6): identity, cycle-consistency and patch
// contrastive losses for the generator, on windows of a dataset cache.
//
// One step, with source X_s and character X_c windows (normalised):
//   z_s = E(X_s), z_c = E(X_c)                                   (each input encoded once)
//   Y_tra = G(z_s, z_c), Y_id_s = G(z_s, z_s), Y_id_c = G(z_c, z_c)
//   X_tra = normalise(YtoX(Y_tra)), z_t = E(X_tra)
//   NCE: query = P(f(z_s)), key = P(f(z_t)) (detached), per patch
//   Y_cyc_s = G(z_t, z_s), Y_cyc_c = G(z_c, z_t)
//   L = lambda_id L_id + lambda_cyc L_cyc + lambda_ctr L_nce
// The reference encodes every input again in each of its six generator calls (twelve encodings
// of three distinct inputs); here each is encoded once, which is the same function.
#pragma once

#include <map>
#include <memory>

#include "mocha/data/dataset_cache.h"
#include "mocha/format/model_bundle.h"
#include "mocha/nn/generator.h"
#include "mocha/train/losses.h"
#include "mocha/train/trainer.h"

namespace mocha::train {

enum class PairSampling {
  DifferentCharacters,  // paper (Figure 4): source and character windows of different characters
  Independent,          // reference: two independent random windows
  SameContent,          // a different character's window of the source's content (action label), where
                        // one exists, else any of a different character's: what the style loss compares
};

// What the style loss compares the translation G(z_s, z_c) with.
enum class StyleTarget {
  CharacterWindow,  // the character input itself (with PairSampling::SameContent: of the source's content)
  SourceContent,    // another training window of the character input's character, of the source's
                    // content (samples without one are left out): the character input may show any
                    // content, so the decoder must carry the style over instead of copying the window
};

struct Stage1Options {
  nn::GeneratorOptions generator;  // its window must equal the cache's
  int batch = 16;
  double lambda_id = 1.0, lambda_cyc = 1.0, lambda_ctr = 0.1;  // paper = reference
  // Weight of the translation's style loss (momentsLoss of G(z_s, z_c) against a window of the
  // character; not in the paper or the reference: 0 = off). It asks the translation to take the
  // character's posture and liveliness, which identity and cycle terms leave to the source.
  double lambda_style = 0.0;
  StyleTarget style_target = StyleTarget::SourceContent;  // (the better of the two on the shipped model: docs/training/)
  // Train only the characterizer decoder and the output head: the body-patch embedding, the
  // encoder and the context mapping keep their initial weights (Stage1Task::initFrom), so the
  // context matchers of a bundle trained on them stay valid (`mocha model rebase`).
  bool freeze_encoder = false;
  bool average_pairs = true;       // reference: L_id and L_cyc are means of their two terms (paper: sums)
  double temperature = 0.07;
  NceNegatives negatives = NceNegatives::Minibatch;
  int projector_hidden = 1024, projector_dim = 1024;
  PairSampling sampling = PairSampling::DifferentCharacters;
  int window_stride = 20;          // training window starts (reference: 20)
  int validation_windows = 256;    // test-split windows for the validation figures
  bool normalize_6d = false;       // normalise predicted 6D's first column in the FK (reference: no)
  // bfloat16 autocast of the networks in training steps (train/autocast.h; validation stays
  // float32). Off: the reference's float32.
  bool autocast = false;
};

struct WindowRef {
  int entry, end;  // the window ends (inclusive) at frame `end` of cache entry `entry`
};

// Everything stage 1 needs from a dataset cache: training and validation windows, normalisation.
class Stage1Data {
 public:
  Stage1Data(const DatasetCache& cache, const Stage1Options& options);
  const DatasetCache& cache() const { return *cache_; }
  const std::vector<WindowRef>& train() const { return train_; }
  const std::vector<WindowRef>& validation() const { return validation_; }
  // A batch pair (source, character) drawn with `rng`.
  void samplePairs(std::mt19937_64& rng, int batch, std::vector<WindowRef>& src, std::vector<WindowRef>& cha) const;
  // Per pair, a training window of cha[b]'s character with src[b]'s content, drawn with `rng`
  // (entry -1 where the character has none).
  void sampleStyleTargets(std::mt19937_64& rng, const std::vector<WindowRef>& src, const std::vector<WindowRef>& cha,
                          std::vector<WindowRef>& out) const;
  // Normalised X (B, T, J, 15) and raw Y with the root prepended (B, T, J + 1, 15), on `device`.
  void batch(const std::vector<WindowRef>& refs, torch::Tensor& x_norm, torch::Tensor& y25,
             const torch::Device& device = torch::kCPU) const;
  torch::Tensor x_mean, x_std, y_mean, y_std;  // (J, 15)
  std::vector<int> parents25;

 private:
  const DatasetCache* cache_;
  Stage1Options opt_;
  std::vector<WindowRef> train_, validation_;
  std::vector<std::vector<int>> by_character_;  // indices into train_ per character
  std::vector<int> character_of_;               // per training window, its index into by_character_
  std::map<std::string, int> character_index_;  // character name -> index into by_character_
  std::map<std::pair<int, std::string>, std::vector<int>> by_character_content_;  // (character, content) -> windows
};

class Stage1Task : public TrainingTask {
 public:
  Stage1Task(const Stage1Data& data, const Stage1Options& options);
  std::string name() const override { return "stage1"; }
  std::vector<torch::Tensor> parameters() override;
  std::vector<torch::Tensor> clippedParameters() override;  // the generator's trainable ones
  torch::nn::Module& model() override { return *generator_; }
  torch::nn::Module& emaModel() override { return *ema_; }
  std::vector<std::pair<std::string, torch::nn::Module*>> extraModules() override { return {{"projector", projector_.get()}}; }
  void to(const torch::Device& device) override;
  std::map<std::string, torch::Tensor> step(std::mt19937_64& rng, int64_t step) override;
  // Mean joint position error (cm) of identity reconstruction and of a translate-and-back cycle on
  // test-split windows, with the EMA generator; and the style loss (momentsLoss) of 'normal'
  // windows translated with another character's window of the same content ("style_moments").
  std::map<std::string, double> validate() override;
  // Each rank computes its slice of the global batch (--batch windows of batch x ranks); the
  // contrastive loss's negatives are gathered from every rank.
  bool shard(ProcessGroup& group) override {
    group_ = &group;
    return true;
  }
  std::string fingerprint() const override;
  // Starts from `bundle`'s generator (a stage-1 model or a full bundle) instead of random weights;
  // `what` names it in messages. Its configuration and normalisation must be this task's.
  void initFrom(const ModelBundle& bundle, const std::string& what);

  nn::Generator& generator() { return generator_; }
  nn::Generator& ema() { return ema_; }

 private:
  torch::Tensor denormY(const torch::Tensor& y) const;
  torch::Tensor normaliseX(const torch::Tensor& x) const;
  torch::Tensor toX(const torch::Tensor& y_denorm, const torch::Tensor& y25_like) const;  // normalised X from Y~
  const Stage1Data& data_;
  Stage1Options opt_;
  nn::Generator generator_{nullptr}, ema_{nullptr};
  Projector projector_{nullptr};
  torch::Device device_ = torch::kCPU;
  torch::Tensor x_mean_, x_std_, y_mean_, y_std_;
  ProcessGroup* group_ = nullptr;  // data-parallel ranks (shard), or this process alone
  std::string init_;               // the bundle initFrom read ("" = random weights)
};

// Writes the EMA generator with everything needed to run it (configuration, profile, skeleton,
// normalisation statistics, `metadata_json`) as a model bundle.
void exportStage1Bundle(const std::string& path, Stage1Task& task, const DatasetCache& cache, const Stage1Options& options,
                        const std::string& metadata_json);

}  // namespace mocha::train
