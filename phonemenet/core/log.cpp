#include "phonemenet/core/log.h"

#include <spdlog/sinks/basic_file_sink.h>
#include <spdlog/sinks/stdout_color_sinks.h>
#include <spdlog/spdlog.h>
#include <unistd.h>

#include <cmath>
#include <cstdio>

#include "phonemenet/core/errors.h"

namespace phonemenet {

void init_logging(int verbosity) {
  auto logger = spdlog::get("phonemenet");
  if (!logger) {
    logger = spdlog::stderr_color_mt("phonemenet");
    spdlog::set_default_logger(logger);
  }
  spdlog::level::level_enum level = spdlog::level::info;
  if (verbosity < 0) level = spdlog::level::warn;
  if (verbosity == 1) level = spdlog::level::debug;
  if (verbosity >= 2) level = spdlog::level::trace;
  logger->set_level(level);
  logger->set_pattern("[%H:%M:%S.%e] [%^%l%$] %v");
}

void add_log_file(const std::string& path) {
  auto logger = spdlog::default_logger();
  try {
    auto sink = std::make_shared<spdlog::sinks::basic_file_sink_mt>(path, false);
    sink->set_pattern("[%Y-%m-%d %H:%M:%S.%e] [%l] %v");
    logger->sinks().push_back(sink);
  } catch (const spdlog::spdlog_ex& e) {
    throw DataError(path + ": cannot open log file: " + e.what());
  }
}

std::string format_duration(double seconds) {
  if (!std::isfinite(seconds) || seconds < 0) return "?";
  long s = std::lround(seconds);
  char buf[32];
  if (s >= 3600) {
    std::snprintf(buf, sizeof(buf), "%ld:%02ld:%02ld", s / 3600, (s / 60) % 60, s % 60);
  } else {
    std::snprintf(buf, sizeof(buf), "%ld:%02ld", s / 60, s % 60);
  }
  return buf;
}

Progress::Progress(std::string label, int64_t total, std::chrono::milliseconds log_interval)
    : label_(std::move(label)),
      total_(total),
      tty_(isatty(fileno(stderr)) != 0),
      log_interval_(log_interval),
      start_(std::chrono::steady_clock::now()),
      last_draw_(start_) {}

Progress::~Progress() {
  if (!finished_ && done_ > start_done_) finish();
}

std::string Progress::render(int width) const {
  const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  const double rate = elapsed > 0 ? static_cast<double>(done_ - start_done_) / elapsed : 0.0;
  std::string out = label_ + " ";
  const std::string note = note_.empty() ? "" : " " + note_;
  char buf[256];
  if (total_ > 0) {
    const double frac = std::min(1.0, static_cast<double>(done_) / total_);
    const int fill = static_cast<int>(frac * width);
    out += "[";
    for (int i = 0; i < width; ++i) out += i < fill ? '=' : (i == fill ? '>' : ' ');
    out += "] ";
    const double eta = rate > 0 ? (total_ - done_) / rate : NAN;
    std::snprintf(buf, sizeof(buf), "%lld/%lld%s %.1f/s ETA %s", static_cast<long long>(done_),
                  static_cast<long long>(total_), note.c_str(), rate, format_duration(eta).c_str());
  } else {
    std::snprintf(buf, sizeof(buf), "%lld%s %.1f/s elapsed %s", static_cast<long long>(done_), note.c_str(),
                  rate, format_duration(elapsed).c_str());
  }
  return out + buf;
}

void Progress::draw(bool final) {
  if (tty_) {
    std::fprintf(stderr, "\r%s\x1b[K%s", render().c_str(), final ? "\n" : "");
    std::fflush(stderr);
  } else {
    spdlog::info("{}", render());
  }
  last_draw_ = std::chrono::steady_clock::now();
  drawn_ = true;
}

void Progress::advance(int64_t n) {
  done_ += n;
  auto now = std::chrono::steady_clock::now();
  const auto interval = tty_ ? std::chrono::milliseconds(100) : log_interval_;
  if (now - last_draw_ >= interval) draw(false);
}

void Progress::update(int64_t done) {
  advance(done - done_);
}

void Progress::start_at(int64_t done) {
  done_ = start_done_ = done;
}

void Progress::close() {
  if (finished_) return;
  finished_ = true;
  if (tty_ && drawn_) draw(true);
}

void Progress::finish() {
  if (finished_) return;
  finished_ = true;
  draw(true);
}

}  // namespace phonemenet
