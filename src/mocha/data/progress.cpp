#include "mocha/data/progress.h"

#include <unistd.h>

#include <cstdio>

namespace mocha {

ProgressBar::ProgressBar(std::string label, long long total, bool enabled)
    : label_(std::move(label)), total_(total > 0 ? total : 1), enabled_(enabled), tty_(::isatty(2) == 1),
      start_(std::chrono::steady_clock::now()), last_draw_(start_) {}

ProgressBar::~ProgressBar() { finish(); }

void ProgressBar::add(long long n) {
  done_ += n;
  if (!enabled_) return;
  auto now = std::chrono::steady_clock::now();
  std::lock_guard<std::mutex> lock(mu_);
  if (tty_ && now - last_draw_ < std::chrono::milliseconds(200)) return;
  draw(false);
}

void ProgressBar::setStatus(const std::string& s) {
  std::lock_guard<std::mutex> lock(mu_);
  status_ = s;
}

void ProgressBar::finish() {
  if (!enabled_) return;
  std::lock_guard<std::mutex> lock(mu_);
  if (finished_) return;
  finished_ = true;
  draw(true);
}

void ProgressBar::draw(bool final) {
  const long long done = done_.load();
  const double frac = std::min(1.0, double(done) / double(total_));
  const int decile = int(frac * 10);
  if (!tty_ && !final && (decile == last_decile_ || decile >= 10)) return;
  last_decile_ = decile;
  last_draw_ = std::chrono::steady_clock::now();
  const double secs = std::chrono::duration<double>(last_draw_ - start_).count();
  const double rate = secs > 0 ? done / secs : 0.0;
  const double eta = rate > 0 ? (total_ - done) / rate : 0.0;
  char bar[31];
  const int fill = int(frac * 30);
  for (int i = 0; i < 30; ++i) bar[i] = i < fill ? '#' : '.';
  bar[30] = '\0';
  const int e = int(final ? secs : eta);
  std::fprintf(stderr, "%s%s [%s] %3d%%  %lld/%lld  %.1f /s  %s %d:%02d  %s%s", tty_ ? "\r" : "", label_.c_str(), bar,
               int(frac * 100), done, total_, rate, final ? "took" : "ETA", e / 60, e % 60, status_.c_str(),
               (final || !tty_) ? "\n" : "\033[K");
  std::fflush(stderr);
}

}  // namespace mocha
