// Stage-2 training (paper 5.2 and Algorithm 1; reference spec 7 and 8): one Neural Context Matcher
// per target character, on nearest-neighbour targets with the same action label.
//
// Feature sets (encoded once with the frozen stage-1 EMA generator): the source set (test-free
// windows of the source style, `normal` in Bandai) and the character set (the character's own
// training windows), as sequences of `rollout` consecutive per-frame features (stride 1 inside a
// sequence, sequences every `sequence_stride` frames). Mirrored copies are left out: mirroring
// turns a left-hand action into a right-hand one without changing its label.
//
// One iteration (rollout - 1 optimiser steps, one per predicted frame, history detached):
//   action a uniform over the actions both sets have; B source sequences of action a;
//   noise (reference): c^ = c + noise (std_search / w + 1) u n, u ~ U(0,1) per sequence, n ~ N(0,1);
//   target: the character sequence of action a whose first context is nearest to c^[0];
//   prev = dropout_p(z_gt[0]); for k = 1 .. rollout-1:
//     c = [norm_src(c^[k]) ; prev], posterior q(s | c, z_gt[k]), prior p(s | c)
//     z~ = D(s, c) with s drawn from q (reference) or p (paper)
//     L = |z~ - z_gt[k]|_1 + a(it) lambda_kl KL(q || p) + lambda_dist |D~ - D_gt|
//     prev = dropout_p(student ? z~ : z_gt[k]) (scheduled sampling)
// D~ and D_gt are the per-token distances of the predicted / target contexts to c^[k].
// The reference's values are the defaults; the paper's choices are options (see the fields).
#pragma once

#include "mocha/data/dataset_cache.h"
#include "mocha/format/model_bundle.h"
#include "mocha/nn/character_model.h"
#include "mocha/nn/generator.h"
#include "mocha/train/trainer.h"

namespace mocha::train {

struct Stage2Options {
  std::string character;               // a character of the dataset cache
  std::string source_style = "normal"; // the neutral source motions (the paper's "Neutral")
  bool prior = true;                   // false: ablation without the prior net (s ~ N(0, I))
  bool autoregressive = true;          // false: ablation without z^(i-1) in the condition
  int batch = 32;                      // reference: 32
  int rollout = 10;                    // features per sequence (reference 10; the paper's s = 8 is rollout 9)
  int sequence_stride = 30;            // frames between sequence starts (reference: 5; 30 keeps memory and encoding time small)
  double temporal_weight_max = 3.0;    // reference 3 (tokens weighted 1 -> 3 towards now); paper 1
  double context_noise = 1.0;          // reference 1; 0 = off (paper)
  double condition_dropout = 0.8;      // dropout on the previous feature in the condition (reference 0.8; paper 0)
  bool decode_posterior = true;        // reference: decode the posterior's sample; false: the prior's (paper)
  double lambda_kl = 0.01;             // reference 0.01; paper 1
  double kl_warmup = 0.125;            // fraction of the iterations over which the KL weight ramps 0 -> 1 (reference 5k of 40k)
  double lambda_dist = 0.1;            // reference's distance-preservation loss; paper 0
  double teacher_fraction = 0.25;      // iterations of teacher forcing (reference 10k of 40k; paper 0)
  double ramp_fraction = 0.25;         // then a linear ramp to pure student (reference 10k of 40k; paper 0)
  int database_windows = 128;          // character features kept in the bundle (nearest-neighbour baseline, first frame)
  int validation_sequences = 64;       // test-split source sequences for the validation figures
  int encode_batch = 64;
  // Folder for the encoded feature sets ("" = keep none): a resumed run or a run for another
  // character reads them back instead of encoding again. One file per set, named by a
  // fingerprint of the stage-1 generator, the normalisation and the windows the set holds.
  std::string feature_cache_dir;
  bool progress = true;
};

// Encoded features of one set: z (M, N, C) on the CPU, and per feature its entry and action.
struct FeatureSet {
  torch::Tensor z;
  std::vector<int> action;      // index into Stage2Data::actions
  std::vector<int> seq_start;   // first feature of each sequence
  int rollout = 0;
  size_t sequences() const { return seq_start.size(); }
};

// Float64 per-(token, channel) sums over n features and of their squares (for statistics).
struct FeatureSums {
  torch::Tensor sum, sq;
  double n = 0;
};

// Which cache entries feed each set, encoding, statistics.
class Stage2Data {
 public:
  // `shared_source`: another character's data with the same source style, whose source and
  // validation sets are reused instead of encoded again (several characters in one run).
  Stage2Data(const DatasetCache& cache, const ModelBundle& stage1, nn::Generator& generator, const Stage2Options& options,
             const Stage2Data* shared_source = nullptr);
  FeatureSet source, character, validation;  // validation: test-split source sequences
  std::vector<std::string> actions;          // content labels
  nn::FeatureNorm norm;                      // statistics of the sets (see character_model.h)
  Skeleton character_skeleton;               // network joints, the character's bone lengths
  const Character* character_def = nullptr;
  std::string source_style;

 private:
  FeatureSums src_cnt_sums_;  // float64 sums of the source contexts (the search statistics pool them with the character's)
};

class Stage2Task : public TrainingTask {
 public:
  Stage2Task(const Stage2Data& data, nn::Generator& generator, const Stage2Options& options, int64_t total_steps);
  std::string name() const override { return "stage2"; }
  std::string identity() const override { return "stage2, character '" + opt_.character + "'"; }
  std::vector<torch::Tensor> parameters() override { return ncm_->parameters(); }
  std::vector<torch::Tensor> clippedParameters() override { return ncm_->parameters(); }
  torch::nn::Module& model() override { return *ncm_; }
  torch::nn::Module& emaModel() override { return *ema_; }
  void to(const torch::Device& device) override;
  std::map<std::string, torch::Tensor> step(std::mt19937_64& rng, int64_t step) override;
  // Start from a trained matcher (a bundle's character, `what` names it in messages): its
  // weights replace the initial ones. Refuses one of another configuration.
  void initFrom(const nn::CharacterModel& trained, const std::string& what);
  // With the EMA matcher on test-split source sequences: rollout L1 error against the
  // nearest-neighbour targets (prior mean, autoregressive), and the mean per-token context
  // distance of the prediction to the source next to that of the per-frame nearest neighbour.
  std::map<std::string, double> validate() override;
  void saveState(torch::serialize::OutputArchive& ar) override;
  void loadState(torch::serialize::InputArchive& ar) override;
  // Each rank rolls out its slice of the global batch (--batch sequences of batch x ranks, one
  // action for all).
  bool shard(ProcessGroup& group) override {
    group_ = &group;
    return true;
  }
  std::string fingerprint() const override;

  nn::NeuralContextMatcher& ema() { return ema_; }
  // Student probability and KL weight at an iteration.
  double studentProbability(int64_t iteration) const;
  double klWeight(int64_t iteration) const;
  int64_t iterations() const { return iterations_; }

 private:
  void drawBatch(std::mt19937_64& rng);
  torch::Tensor context(const torch::Tensor& z_raw) const { return generator_->context(z_raw); }
  torch::Tensor dropoutCondition(const torch::Tensor& z) const;
  const Stage2Data& data_;
  nn::Generator& generator_;
  Stage2Options opt_;
  nn::NeuralContextMatcher ncm_{nullptr}, ema_{nullptr};
  torch::Device device_ = torch::kCPU;
  int64_t iterations_ = 0;
  std::string init_;  // initFrom's `what` ("" = fresh weights)
  torch::Tensor char_keys_;  // (character sequences, N * C): search-normalised first contexts
  std::vector<std::vector<int>> src_by_action_, char_by_action_;  // sequence indices
  std::vector<int> usable_actions_;
  // The rollout in progress.
  torch::Tensor src_cn_, z_gt_, c_hat_s_, c_gt_s_, prev_;  // (B, R, N, C) / (B, N, C)
  nn::FeatureNorm norm_;  // data_.norm on the training device
  ProcessGroup* group_ = nullptr;  // data-parallel ranks (shard), or this process alone
};

// The trained character as the runtime stores it (EMA matcher, statistics, a database of
// `database_windows` character features) with its metadata.
nn::CharacterModel makeCharacterModel(Stage2Task& task, const Stage2Data& data, const Stage2Options& options,
                                      const std::string& training_json);
// Adds (or replaces) the character in the bundle at `bundle_path`, creating it from `stage1`
// when absent. Refuses a bundle whose generator differs from `stage1`'s.
void addCharacterToBundle(const std::string& bundle_path, const ModelBundle& stage1, nn::CharacterModel& character);
// The same for a character already serialised (CharacterModel::headerJson and sectionBytes, as
// another rank sends it).
void addCharacterToBundle(const std::string& bundle_path, const ModelBundle& stage1, const std::string& name,
                          const std::string& header_json, const std::string& section);

}  // namespace mocha::train
