#include "mocha/eval/classifier.h"

#include <cstring>
#include <map>
#include <nlohmann/json.hpp>
#include <set>
#include <tuple>
#include <sstream>

#include "mocha/core/error.h"
#include "mocha/core/file.h"
#include "mocha/format/container.h"
#include "mocha/nn/serialize.h"
#include "mocha/nn/transformer.h"

namespace mocha::eval {

using json = nlohmann::json;

const char* labelKindName(LabelKind k) { return k == LabelKind::Style ? "style" : "content"; }

nn::GeneratorOptions ClassifierOptions::smallNet() {
  nn::GeneratorOptions o;
  o.channels = 64;
  o.heads = 4;
  o.depth = 2;
  o.encoder_dim_head = 32;
  o.decoder_dim_head = 32;
  o.mlp_dim = 128;
  return o;
}

MotionClassifierImpl::MotionClassifierImpl(const nn::GeneratorOptions& o, const SkeletonMap& map, int classes) {
  o.validate();
  embedding = register_module("embedding", nn::PatchEmbedding(o, map));
  pos_emb = register_parameter("pos_emb", torch::randn({1, o.tokens(), o.channels}) * 0.02);
  encoder = register_module("encoder", torch::nn::ModuleList());
  for (int i = 0; i < o.depth; ++i) encoder->push_back(nn::EncoderLayer(o));
  head = register_module("head", torch::nn::Linear(o.channels, classes));
}

torch::Tensor MotionClassifierImpl::features(const torch::Tensor& x) {
  auto z = embedding->forward(x) + pos_emb;
  for (const auto& layer : *encoder) z = layer->as<nn::EncoderLayer>()->forward(z);
  return z.mean(1);
}

torch::Tensor Classifier::logits(const torch::Tensor& x_raw) { return model->forward((x_raw - x_mean) / x_std); }
torch::Tensor Classifier::features(const torch::Tensor& x_raw) { return model->features((x_raw - x_mean) / x_std); }

namespace {
const char kMagic[8] = {'M', 'O', 'C', 'H', 'A', 'C', 'L', 'S'};
}  // namespace

void writeClassifier(const std::string& path, Classifier& c) {
  torch::serialize::OutputArchive ar, model_ar;
  c.model->to(torch::kCPU);
  c.model->save(model_ar);
  ar.write("model", model_ar);
  ar.write("x_mean", c.x_mean.cpu());
  ar.write("x_std", c.x_std.cpu());
  std::ostringstream blob;
  ar.save_to(blob);
  const std::string body = blob.str();
  json h = {{"format", "mocha-classifier"}, {"label", labelKindName(c.label)}, {"classes", c.classes},
            {"net", json::parse(c.net.toJson())}, {"profile", json::parse(c.map.profile.toJson())},
            {"skeleton", json::parse(c.map.skeleton.toJson())}};
  writeContainer(path, kMagic, kClassifierVersion, h.dump(), blob.str());
}

Classifier readClassifier(const std::string& path) {
  const Container file = readContainer(path, kMagic, kClassifierVersion, "classifier");
  Classifier c;
  try {
    const json h = json::parse(file.header);
    if (h.at("format") != "mocha-classifier") fail(path + ": not a mocha classifier");
    c.label = h.at("label") == "style" ? LabelKind::Style : LabelKind::Content;
    c.classes = h.at("classes").get<std::vector<std::string>>();
    c.net = nn::GeneratorOptions::fromJson(h.at("net").dump(), path);
    const SkeletonProfile profile = SkeletonProfile::fromJson(h.at("profile").dump(), path + " (profile)");
    const Skeleton sk = Skeleton::fromJson(h.at("skeleton").dump(), path + " (skeleton)");
    c.map = mapSkeleton(profile, sk, path);
    c.map.skeleton = sk;
  } catch (const json::exception& e) {
    fail(path + ": corrupt classifier header (" + e.what() + ")");
  }
  if (c.classes.size() < 2) fail(path + ": a classifier needs at least 2 classes");
  c.model = MotionClassifier(c.net, c.map, int(c.classes.size()));
  try {
    std::istringstream in(file.body);
    torch::serialize::InputArchive ar, model_ar;
    ar.load_from(in);
    ar.read("model", model_ar);
    nn::loadModuleChecked(*c.model, model_ar, path);
    ar.read("x_mean", c.x_mean);
    ar.read("x_std", c.x_std);
  } catch (const c10::Error& e) {
    fail(path + ": unreadable classifier weights (" + std::string(e.what_without_backtrace()).substr(0, 300) + ")");
  }
  c.model->eval();
  return c;
}

double topKAccuracy(const torch::Tensor& logits, const torch::Tensor& labels, int k) {
  if (logits.size(0) == 0) return 0.0;
  k = std::min<int>(k, int(logits.size(1)));
  auto top = std::get<1>(logits.topk(k, 1));
  return top.eq(labels.unsqueeze(1)).any(1).to(torch::kFloat64).mean().item<double>();
}

ClassifierTask::ClassifierTask(const DatasetCache& cache, const ClassifierOptions& opt, int batch, int stride)
    : cache_(cache), opt_(opt), batch_(batch) {
  std::set<std::string> names;
  for (const CacheEntry& e : cache.entries) names.insert(opt.label == LabelKind::Style ? e.clip.style : e.clip.content);
  classes_.assign(names.begin(), names.end());
  if (classes_.size() < 2) fail(std::string("classifier: the cache has fewer than 2 ") + labelKindName(opt.label) + " labels");
  std::map<std::string, int> index;
  for (size_t i = 0; i < classes_.size(); ++i) index[classes_[i]] = int(i);
  const int T = opt.net.window;
  if (T != cache.features.window) fail("classifier: the window must equal the cache's (" + std::to_string(cache.features.window) + ")");
  // One copy of each clip (and of its mirror image): the copy at the data's own proportions where
  // there is one (a character without bone scales, or none), so that a style is learnt on the
  // body it was captured on; with every_copy, every character's copy.
  std::map<std::string, bool> scaled;
  for (const Character& c : cache.characters) scaled[c.name] = c.hasProportions();
  auto ownBody = [&](int e) {
    auto it = scaled.find(cache.entries[e].character);
    return it == scaled.end() || !it->second;
  };
  std::map<std::pair<std::string, bool>, int> chosen;
  for (int e = 0; e < int(cache.entries.size()); ++e) {
    auto [it, fresh] = chosen.emplace(std::make_pair(cache.entries[e].clip.path, cache.entries[e].mirrored), e);
    if (!fresh && !ownBody(it->second) && ownBody(e)) it->second = e;
  }
  for (int e = 0; e < int(cache.entries.size()); ++e) {
    const CacheEntry& en = cache.entries[e];
    if (!opt.every_copy && chosen.at({en.clip.path, en.mirrored}) != e) continue;
    entries_.push_back(e);
    const int label = index.at(opt.label == LabelKind::Style ? en.clip.style : en.clip.content);
    for (int s : windowStarts(en.frames.frames, T, stride)) {
      if (en.clip.split == Split::Train) train_.push_back({e, s + T - 1, label});
      else if (!en.mirrored) test_.push_back({e, s + T - 1, label});
    }
  }
  if (train_.empty()) fail("classifier: no training windows");
  const int J = cache.map.joints();
  x_mean_ = nn::jointStats(cache.stats.x_mean, J);
  x_std_ = nn::jointStats(cache.stats.x_std, J);
  model_ = MotionClassifier(opt.net, cache.map, int(classes_.size()));
  ema_ = MotionClassifier(opt.net, cache.map, int(classes_.size()));
}

void ClassifierTask::to(const torch::Device& device) {
  device_ = device;
  model_->to(device);
  ema_->to(device);
  x_mean_ = x_mean_.to(device);
  x_std_ = x_std_.to(device);
}

void ClassifierTask::batch(const std::vector<Ref>& refs, torch::Tensor& x, torch::Tensor& y) const {
  const int T = opt_.net.window, J = cache_.map.joints();
  auto xs = torch::empty({int64_t(refs.size()), T, J, kJointChannels});
  std::vector<int64_t> labels;
  WindowFeatures w;
  for (size_t i = 0; i < refs.size(); ++i) {
    computeWindow(cache_.entries[refs[i].entry].frames, refs[i].end, T, w);
    std::memcpy(xs[int64_t(i)].data_ptr<float>(), w.X.data(), w.X.size() * sizeof(float));
    labels.push_back(refs[i].label);
  }
  x = ((xs.to(device_) - x_mean_) / x_std_);
  y = torch::tensor(labels).to(device_);
}

std::map<std::string, torch::Tensor> ClassifierTask::step(std::mt19937_64& rng, int64_t) {
  std::vector<Ref> refs;
  std::uniform_int_distribution<size_t> pick(0, train_.size() - 1);
  for (int b = 0; b < batch_; ++b) refs.push_back(train_[pick(rng)]);
  torch::Tensor x, y;
  batch(refs, x, y);
  auto logits = model_->forward(x);
  auto loss = torch::nn::functional::cross_entropy(logits, y);
  return {{"total", loss}, {"accuracy", logits.argmax(1).eq(y).to(torch::kFloat32).mean().detach()}};
}

std::map<std::string, double> ClassifierTask::validate() {
  torch::NoGradGuard ng;
  ema_->eval();
  std::vector<torch::Tensor> all_logits, all_labels;
  for (size_t i = 0; i < test_.size(); i += 64) {
    std::vector<Ref> part(test_.begin() + i, test_.begin() + std::min(test_.size(), i + 64));
    torch::Tensor x, y;
    batch(part, x, y);
    all_logits.push_back(ema_->forward(x));
    all_labels.push_back(y);
  }
  if (all_logits.empty()) return {};
  auto l = torch::cat(all_logits), y = torch::cat(all_labels);
  return {{"top1", topKAccuracy(l, y, 1)}, {"top5", topKAccuracy(l, y, 5)}};
}

Classifier ClassifierTask::result() {
  Classifier c;
  c.label = opt_.label;
  c.classes = classes_;
  c.net = opt_.net;
  c.map = cache_.map;
  c.x_mean = x_mean_.cpu();
  c.x_std = x_std_.cpu();
  ema_->to(torch::kCPU);
  c.model = ema_;
  c.model->eval();
  return c;
}

}  // namespace mocha::eval
