// Sound output on ALSA (see sound.h).
#include "phonemenet/core/sound.h"

#include <algorithm>
#include <cmath>
#include <condition_variable>
#include <deque>
#include <mutex>
#include <thread>

#include "phonemenet/core/errors.h"

#ifdef PHONEMENET_HAVE_ALSA
#include <alsa/asoundlib.h>
#endif

namespace phonemenet {

using Clock = std::chrono::steady_clock;

int64_t samples_until(Clock::time_point start, Clock::time_point heard_at, int64_t sample_rate) {
  const double s = std::chrono::duration<double>(start - heard_at).count();
  return static_cast<int64_t>(std::llround(s * static_cast<double>(sample_rate)));
}

#ifdef PHONEMENET_HAVE_ALSA

static void quiet_alsa(const char*, int, const char*, int, const char*, ...) {}

struct SoundPlayer::Impl {
  struct Clip {
    std::vector<int16_t> samples;
    Clock::time_point start;
    size_t pos = 0;
    bool started = false;
  };

  snd_pcm_t* pcm = nullptr;
  int64_t rate = 0;
  snd_pcm_uframes_t period = 160;
  SoundStats stats;
  std::deque<Clip> queue;
  std::mutex m;
  std::condition_variable cv;
  bool stop = false;    ///< finish(): play what is queued, then end
  bool cancel = false;  ///< the destructor: end now (the queue stays until the thread has joined)
  std::string error;    ///< set by the thread when the device failed
  std::thread thread;
  std::vector<int16_t> silence;

  std::string where() const { return "sound output " + quote(stats.device); }

  /// Frames written but not yet heard (0 when ALSA cannot tell, e.g. before the first write).
  int64_t delay() {
    snd_pcm_sframes_t d = 0;
    const int rc = snd_pcm_delay(pcm, &d);
    if (rc < 0) {
      if (rc == -EPIPE || rc == -ESTRPIPE) recover(rc);
      return 0;
    }
    return std::max<int64_t>(0, d);
  }

  void recover(int rc) {
    if (rc == -EPIPE) ++stats.underruns;
    const int r = snd_pcm_recover(pcm, rc, 1);
    if (r < 0) throw DataError(where() + ": " + snd_strerror(r));
  }

  /// Writes n frames (blocking while the device's buffer is full).
  void write(const int16_t* x, int64_t n) {
    while (n > 0) {
      const snd_pcm_sframes_t w = snd_pcm_writei(pcm, x, static_cast<snd_pcm_uframes_t>(n));
      if (w == -EAGAIN) continue;
      if (w < 0) {
        recover(static_cast<int>(w));
        continue;
      }
      x += w;
      n -= w;
    }
  }

  void write_silence(int64_t n) {
    while (n > 0) {
      const int64_t k = std::min<int64_t>(n, static_cast<int64_t>(silence.size()));
      write(silence.data(), k);
      stats.silence_samples += k;
      n -= k;
    }
  }

  std::chrono::duration<double> half_period() const {
    return std::chrono::duration<double>(0.5 * static_cast<double>(period) / static_cast<double>(rate));
  }

  void loop() {
    const int64_t low_water = 2 * static_cast<int64_t>(period);
    try {
      while (true) {
        std::unique_lock<std::mutex> lk(m);
        if (cancel) return;
        if (queue.empty()) {
          if (stop) return;
          lk.unlock();
          // Idle: a little silence keeps the device running, so the next clip's moment is known.
          const int64_t d = delay();
          if (d < low_water) write_silence(low_water - d);
          lk.lock();
          cv.wait_for(lk, half_period(), [&] { return stop || cancel || !queue.empty(); });
          continue;
        }
        Clip& c = queue.front();  // only this thread pops; push_back keeps references valid
        lk.unlock();
        if (!c.started) {
          const int64_t d = delay();
          const auto heard = Clock::now() + std::chrono::duration_cast<Clock::duration>(
                                                std::chrono::duration<double>(static_cast<double>(d) / rate));
          const int64_t n = samples_until(c.start, heard, rate);
          if (n > 0) {
            write_silence(std::min<int64_t>(n, static_cast<int64_t>(period)));
            if (delay() < low_water)
              std::this_thread::sleep_for(half_period());  // a device that does not buffer (null)
            continue;
          }
          const auto drop =
              static_cast<size_t>(std::min<int64_t>(-n, static_cast<int64_t>(c.samples.size())));
          c.pos = drop;
          stats.late_samples += static_cast<int64_t>(drop);
          stats.max_late_samples = std::max(stats.max_late_samples, static_cast<int64_t>(drop));
          c.started = true;
        }
        const int64_t k =
            std::min<int64_t>(static_cast<int64_t>(period), static_cast<int64_t>(c.samples.size() - c.pos));
        write(c.samples.data() + c.pos, k);
        c.pos += static_cast<size_t>(k);
        stats.samples_played += k;
        if (c.pos >= c.samples.size()) {
          lk.lock();
          queue.pop_front();
          cv.notify_all();
        }
      }
    } catch (const std::exception& e) {
      std::lock_guard<std::mutex> lk(m);
      error = e.what();
      queue.clear();
      cv.notify_all();
    }
  }
};

SoundPlayer::SoundPlayer(const std::string& device, int64_t sample_rate) : impl_(std::make_unique<Impl>()) {
  Impl& p = *impl_;
  p.rate = sample_rate;
  p.stats.device = device;
  p.stats.sample_rate = sample_rate;
  if (sample_rate < 1000) throw ConfigError(p.where() + ": sample rate " + std::to_string(sample_rate));
  // ALSA prints its own lines to stderr; the one error below says it all (with ALSA's reason).
  snd_lib_error_set_handler(&quiet_alsa);
  int rc = snd_pcm_open(&p.pcm, device.c_str(), SND_PCM_STREAM_PLAYBACK, 0);
  if (rc < 0) {
    p.pcm = nullptr;
    throw DataError(p.where() + ": cannot open the ALSA device: " + snd_strerror(rc) +
                    " (no sound card here? list them with `aplay -L`; --wav FILE writes the speech instead)");
  }
  rc = snd_pcm_set_params(p.pcm, SND_PCM_FORMAT_S16, SND_PCM_ACCESS_RW_INTERLEAVED, 1,
                          static_cast<unsigned>(sample_rate), 1, 40000);  // 40 ms of buffer
  snd_pcm_uframes_t buffer = 0;
  if (rc >= 0) rc = snd_pcm_get_params(p.pcm, &buffer, &p.period);
  // Start on the first write, not when the buffer is full: the idle silence keeps it short.
  snd_pcm_sw_params_t* sw = nullptr;
  if (rc >= 0) rc = snd_pcm_sw_params_malloc(&sw);
  if (rc >= 0) rc = snd_pcm_sw_params_current(p.pcm, sw);
  if (rc >= 0) rc = snd_pcm_sw_params_set_start_threshold(p.pcm, sw, 1);
  if (rc >= 0) rc = snd_pcm_sw_params(p.pcm, sw);
  if (sw) snd_pcm_sw_params_free(sw);
  if (rc < 0) {
    snd_pcm_close(p.pcm);
    p.pcm = nullptr;
    throw DataError(p.where() + ": cannot set mono 16-bit " + std::to_string(sample_rate) +
                    " Hz output: " + snd_strerror(rc));
  }
  p.period = std::max<snd_pcm_uframes_t>(p.period, 16);
  p.silence.assign(p.period, 0);
  p.thread = std::thread([&p] { p.loop(); });
}

SoundPlayer::~SoundPlayer() {
  if (!impl_) return;
  {
    std::lock_guard<std::mutex> lk(impl_->m);
    impl_->stop = true;
    impl_->cancel = true;  // the thread may be writing from the queue's front clip: it ends, then we free
  }
  impl_->cv.notify_all();
  if (impl_->thread.joinable()) impl_->thread.join();
  if (impl_->pcm) {
    snd_pcm_drop(impl_->pcm);
    snd_pcm_close(impl_->pcm);
  }
}

void SoundPlayer::play_at(std::vector<float> samples, Clock::time_point start) {
  Impl::Clip c;
  c.samples.resize(samples.size());
  for (size_t i = 0; i < samples.size(); ++i) {
    const float x = std::isfinite(samples[i]) ? std::clamp(samples[i], -1.0f, 1.0f) : 0.0f;
    c.samples[i] = static_cast<int16_t>(std::lrint(x * 32767.0f));
  }
  c.start = start;
  std::lock_guard<std::mutex> lk(impl_->m);
  if (!impl_->error.empty()) throw DataError(impl_->error);
  ++impl_->stats.clips;
  impl_->stats.samples_queued += static_cast<int64_t>(c.samples.size());
  impl_->queue.push_back(std::move(c));
  impl_->cv.notify_all();
}

SoundStats SoundPlayer::finish() {
  Impl& p = *impl_;
  {
    std::unique_lock<std::mutex> lk(p.m);
    p.cv.wait(lk, [&] { return p.queue.empty() || !p.error.empty(); });
    p.stop = true;
  }
  p.cv.notify_all();
  if (p.thread.joinable()) p.thread.join();
  if (!p.error.empty()) throw DataError(p.error);
  if (p.pcm) {
    const int rc = snd_pcm_drain(p.pcm);
    if (rc < 0 && rc != -EPIPE) throw DataError(p.where() + ": " + snd_strerror(rc));
  }
  return p.stats;
}

bool SoundPlayer::available() {
  return true;
}

#else  // no ALSA in this build

struct SoundPlayer::Impl {};

SoundPlayer::SoundPlayer(const std::string& device, int64_t) {
  throw ConfigError("sound output " + quote(device) +
                    ": this build has no sound output (ALSA's headers were missing when it was built: "
                    "install libasound2-dev and rebuild); --wav FILE writes the speech instead");
}
SoundPlayer::~SoundPlayer() = default;
void SoundPlayer::play_at(std::vector<float>, Clock::time_point) {}
SoundStats SoundPlayer::finish() {
  return {};
}
bool SoundPlayer::available() {
  return false;
}

#endif

}  // namespace phonemenet
