// Training on several processes, on one machine or several: a process group over libtorch's c10d
// (a TCPStore rendezvous at rank 0's address, then Gloo's collectives; the engine PyTorch's own
// DistributedDataParallel uses), and the gradient reducer that averages the ranks' gradients
// in buckets while the backward pass is still running.
//
// Data parallelism as the trainer uses it (trainer.h): every rank holds the same weights
// (broadcast from rank 0 at the start and after a resume), draws the same global batch with the
// same sampler state and computes the losses of its own slice of it; the gradients are averaged,
// so every rank applies the same update. --batch is per rank: W ranks at batch B train as one
// process at batch W x B does.
//
// Errors: a rank that dies closes its connections and the others' next collective fails at
// once; one that stops answering fails them after `timeout_s`. Either way each rank throws
// mocha::Error naming itself and the operation, never hangs.
//
// c10d's own Reducer (DistributedDataParallel's bucketing) is not used: its header needs the
// distributed-autograd headers Debian's libtorch-dev leaves out. GradientReducer does its job
// with public autograd hooks; the all-reduce itself is Gloo's.
#pragma once

#include <torch/torch.h>

#include <memory>
#include <string>
#include <vector>

namespace mocha::train {

struct DistributedOptions {
  int world_size = 1;                      // processes in all (1: no sockets at all)
  int rank = 0;                            // this process, 0 .. world_size - 1; rank 0 writes every file
  std::string master = "127.0.0.1:29500";  // HOST:PORT of rank 0, whose rendezvous store listens on PORT
  // The address (or hostname) this rank's Gloo connections bind and announce: "" = the address
  // this machine reaches `master` from (loopback when master is loopback).
  std::string address;
  double timeout_s = 1800;  // a collective, or the rendezvous, that waits longer than this fails
  double bucket_mb = 4;     // megabytes of gradients per all-reduce (the first bucket a quarter of it)
};

// Parses "HOST:PORT" (a bracketed IPv6 host too); throws mocha::Error naming `flag`.
void parseMaster(const std::string& text, std::string& host, int& port, const std::string& flag = "--master");

class ProcessGroup {
 public:
  // Joins the group (every rank calls it; rank 0 first opens the store): waits up to timeout_s
  // for the others. world_size 1 returns a group of one whose collectives copy nothing.
  static std::shared_ptr<ProcessGroup> connect(const DistributedOptions& options);
  ~ProcessGroup();

  int rank() const { return rank_; }
  int size() const { return size_; }
  bool distributed() const { return size_ > 1; }
  double timeoutSeconds() const { return timeout_s_; }

  // `what` names the operation in error messages ("averaging the gradients").
  // In place: the sum over the ranks (a contiguous tensor).
  void allReduceSum(torch::Tensor& t, const std::string& what);
  // Every rank's `t` (the same shape on each) concatenated along dimension 0, in rank order.
  torch::Tensor allGather(const torch::Tensor& t, const std::string& what);
  // Rank 0's values of `tensors` copied into every rank's (the same shapes and types on each).
  void broadcast(const std::vector<torch::Tensor>& tensors, const std::string& what);
  // Rank 0's bytes on every rank.
  std::string broadcastBytes(const std::string& bytes, const std::string& what);
  // Every rank's bytes, in rank order, on every rank; waits up to `timeout_s` (0: the group's).
  std::vector<std::string> allGatherBytes(const std::string& bytes, const std::string& what, double timeout_s = 0);
  void barrier(const std::string& what, double timeout_s = 0);
  // Every rank must hold the same `value`: otherwise an error on every rank naming `what` and the
  // first rank that differs from rank 0 (e.g. other training flags or another dataset).
  void requireSame(const std::string& what, const std::string& value);

  // After a failure: keeps `group` alive to the process's end. Its destructor would wait for
  // collectives that can no longer finish; the exit closes its connections, which tells the
  // other ranks at once.
  static void abandon(const std::shared_ptr<ProcessGroup>& group);
  double bucketMb() const { return bucket_mb_; }

  struct Impl;
  Impl* impl() const { return impl_.get(); }  // c10d's objects (distributed.cpp); null for a group of one

 private:
  ProcessGroup() = default;
  int rank_ = 0, size_ = 1;
  double timeout_s_ = 0, bucket_mb_ = 4;
  std::unique_ptr<Impl> impl_;
};

// Averages the gradients of `params` over the group. The parameters are put in buckets of about
// bucket_mb, last parameter first (the order a backward pass produces them in); a bucket's
// all-reduce starts as soon as its last gradient has been computed, while the rest of the
// backward pass goes on, in the same bucket order on every rank.
//   reducer.prepare(); loss.backward(); reducer.finish();   // .grad = the ranks' mean
class GradientReducer {
 public:
  GradientReducer(std::shared_ptr<ProcessGroup> group, std::vector<torch::Tensor> params, double bucket_mb);
  ~GradientReducer();
  GradientReducer(const GradientReducer&) = delete;
  GradientReducer& operator=(const GradientReducer&) = delete;
  void prepare();
  // Starts the buckets the backward pass did not complete (parameters it did not reach count
  // zero), waits for all, and writes the mean into each parameter's .grad; one that no rank's
  // backward pass reached keeps its .grad as it was.
  void finish();
  size_t buckets() const;

  struct State;

 private:
  std::unique_ptr<State> s_;
};

}  // namespace mocha::train
