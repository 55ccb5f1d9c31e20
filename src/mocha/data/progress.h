// A progress bar for long jobs: "label [######....]  45%  1234/2832  12.3 /s  ETA 0:45".
// Thread-safe; redraws at most a few times a second on a terminal, and every 10% otherwise
// (so CI logs stay readable).
#pragma once

#include <atomic>
#include <chrono>
#include <mutex>
#include <string>

namespace mocha {

class ProgressBar {
 public:
  ProgressBar(std::string label, long long total, bool enabled = true);
  ~ProgressBar();
  void add(long long n = 1);
  void setStatus(const std::string& status);  // extra text after the ETA (e.g. current losses)
  void finish();

 private:
  void draw(bool final);
  std::string label_, status_;
  long long total_;
  std::atomic<long long> done_{0};
  bool enabled_, tty_, finished_ = false;
  int last_decile_ = -1;
  std::chrono::steady_clock::time_point start_, last_draw_;
  std::mutex mu_;
};

}  // namespace mocha
