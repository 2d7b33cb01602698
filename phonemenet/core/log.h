#pragma once
/// Logging (spdlog to stderr, optional file sink in a run directory) and a progress
/// bar. Human logs go to stderr; machine-readable output (JSON) goes to stdout.
#include <chrono>
#include <cstdint>
#include <string>

namespace phonemenet {

/// Installs the default stderr logger. verbosity: 0 = info, 1 = debug, >=2 = trace,
/// negative = warnings only. Safe to call more than once.
void init_logging(int verbosity);

/// Adds a file sink (appending) so the run directory keeps a log of its own.
/// Throws DataError when the file cannot be opened.
void add_log_file(const std::string& path);

/// A progress bar with count, rate and ETA. On a TTY it redraws one stderr line;
/// otherwise (CI, pipes) it logs a line at most every `log_interval` and at the end.
///
///   Progress p("synth", n_utterances);
///   for (...) { ...; p.advance(); }
///   p.finish();
class Progress {
 public:
  Progress(std::string label, int64_t total,
           std::chrono::milliseconds log_interval = std::chrono::seconds(5));
  ~Progress();
  Progress(const Progress&) = delete;
  Progress& operator=(const Progress&) = delete;

  void advance(int64_t n = 1);
  /// Sets the count (drawn like advance). Work counted before start_at() is not in the rate.
  void update(int64_t done);
  /// The count at the start, e.g. the batches of a resumed epoch already done.
  void start_at(int64_t done);
  /// Text drawn after the count, e.g. "loss 0.0123".
  void set_note(std::string note) { note_ = std::move(note); }
  void finish();
  /// Ends the bar: on a TTY the last line is drawn when any was; otherwise nothing more is logged
  /// (the caller logs its own summary).
  void close();
  int64_t done() const { return done_; }

  /// The line that would be drawn now, e.g. "synth [=====>    ] 42/100 12.3/s ETA 0:05".
  std::string render(int width = 30) const;

  /// Forces TTY or non-TTY behaviour (tests).
  void set_tty(bool tty) { tty_ = tty; }

 private:
  void draw(bool final);
  std::string label_;
  int64_t total_;
  int64_t done_ = 0, start_done_ = 0;
  std::string note_;
  bool tty_;
  bool finished_ = false, drawn_ = false;
  std::chrono::milliseconds log_interval_;
  std::chrono::steady_clock::time_point start_, last_draw_;
};

/// "1:05" / "1:02:03" for a duration in seconds.
std::string format_duration(double seconds);

}  // namespace phonemenet
