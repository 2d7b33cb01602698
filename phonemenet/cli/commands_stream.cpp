// `phonemenet stream --run DIR [--text T]... [--text-file F] [--live-link HOST:PORT] [--json] [--wav F]
// [--play [--sound-device D]] [--no-pace]`: sentences (arguments, a file, or stdin lines as they arrive) to
// paced ARKit frames: Live Link Face UDP packets, JSON lines, and the speech in sync with the frames as a
// WAV and/or on the sound card; a summary line at the end.
// `phonemenet listen [--port 11111] [--host H] [--count N] [--timeout S] | --file CAPTURE`: decodes
// Live Link Face packets, one JSON line each; a packet that cannot be decoded or whose names are not UTF-8
// is listed on stderr (names escaped) and counted, never the end of the listener (exit 1 if any).
#include <CLI/CLI.hpp>
#include <nlohmann/json.hpp>
#include <spdlog/spdlog.h>

#include <algorithm>
#include <cerrno>
#include <cmath>
#include <csignal>
#include <filesystem>
#include <functional>
#include <iostream>
#include <memory>
#include <string>
#include <vector>

#include "phonemenet/cli/cli.h"
#include "phonemenet/core/bytes.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/core/output.h"
#include "phonemenet/core/runtime.h"
#include "phonemenet/core/sound.h"
#include "phonemenet/core/strings.h"
#include "phonemenet/core/udp.h"
#include "phonemenet/formats/arkit.h"
#include "phonemenet/formats/audio_input.h"
#include "phonemenet/formats/livelink.h"
#include "phonemenet/formats/wav.h"
#include "phonemenet/infer/stream.h"
#include "phonemenet/text/speech.h"

namespace phonemenet::cli {

namespace commands_stream_detail {

struct StreamArgs {
  std::string run, text_file, live_link, subject, livelink_subject, wav, which = "best";
  std::string sound_device = "default";
  std::vector<std::string> texts;
  bool json = false, no_pace = false, play = false;
  uint64_t seed = 0;
};

nlohmann::json packet_json(const LiveLinkPacket& p) {
  std::vector<float> w(p.values.begin(), p.values.begin() + kArkitCount);
  std::vector<float> rot(p.values.begin() + kArkitCount, p.values.end());
  return {{"device", p.device_id},
          {"subject", p.subject},
          {"frame", p.frame},
          {"subframe", p.subframe},
          {"rate", {p.rate_numerator, p.rate_denominator}},
          {"seconds", p.seconds()},
          {"weights", w},
          {"rotations", rot}};
}

/// SIGINT/SIGTERM during `stream`: the sentence being streamed stops at its next frame, stdin is no
/// longer read, and what was streamed is kept (the WAV and the summary), then exit 130.
volatile std::sig_atomic_t g_stream_stop = 0;
extern "C" void on_stream_signal(int) {
  g_stream_stop = 1;
}

struct StreamInterrupted {};

/// Installs the handlers without SA_RESTART (a blocked read of stdin returns) and restores the old ones.
class StreamSignals {
 public:
  StreamSignals() {
    g_stream_stop = 0;
    struct sigaction sa {};
    sa.sa_handler = on_stream_signal;
    sigemptyset(&sa.sa_mask);
    sa.sa_flags = 0;
    sigaction(SIGINT, &sa, &old_int_);
    sigaction(SIGTERM, &sa, &old_term_);
    // A reader that goes away (`| head -1`) makes writes fail with EPIPE instead of killing the
    // process before the WAV is written.
    struct sigaction ign {};
    ign.sa_handler = SIG_IGN;
    sigemptyset(&ign.sa_mask);
    sigaction(SIGPIPE, &ign, &old_pipe_);
  }
  ~StreamSignals() {
    sigaction(SIGINT, &old_int_, nullptr);
    sigaction(SIGTERM, &old_term_, nullptr);
    sigaction(SIGPIPE, &old_pipe_, nullptr);
  }
  StreamSignals(const StreamSignals&) = delete;
  StreamSignals& operator=(const StreamSignals&) = delete;

 private:
  struct sigaction old_int_ {
  }, old_term_{}, old_pipe_{};
};

/// stdout stopped taking the JSON lines (a closed pipe, a full disk): the session ends as on Ctrl-C,
/// keeping the WAV, and exits 1 naming it.
struct StdoutFailed {};

/// The option combinations stream refuses, and the WAV's path: checked before the model loads, so
/// a folder or a device that cannot take the WAV is reported now, not after the session.
void check_stream_args(const StreamArgs& a) {
  if (a.live_link.empty() && !a.json && a.wav.empty() && !a.play)
    throw ConfigError(
        "stream: nothing to stream to: give --live-link HOST:PORT, --json, --wav FILE and/or --play");
  if (!a.texts.empty() && !a.text_file.empty())
    throw ConfigError("stream: give --text or --text-file, not both");
  if (a.play && a.no_pace)
    throw ConfigError(
        "stream: --play plays the speech at the frame rate; it cannot be combined with --no-pace");
  if (!a.wav.empty()) check_output_path(a.wav, "stream --wav");
}

/// The exit of a session whose summary is printed: DataError when stdout failed or a sentence could
/// not be streamed (naming what was kept), 130 when interrupted, else 0.
int stream_exit(const StreamArgs& a, bool stdout_failed, int64_t frames, size_t streamed, size_t bad) {
  if (stdout_failed || !std::cout)
    throw DataError("stream: stdout stopped taking the output (closed pipe or full disk) after " +
                    std::to_string(frames) + " frame(s)" +
                    (a.wav.empty() ? std::string() : "; the speech of what was streamed is in " + a.wav));
  if (g_stream_stop) {
    spdlog::warn("stream: interrupted; {} frame(s) of {} sentence(s) kept{}", frames, streamed,
                 a.wav.empty() ? "" : " in " + a.wav);
    return 130;
  }
  if (bad > 0 && streamed == 0)
    throw DataError("stream: no sentence could be streamed (" + std::to_string(bad) + " listed above)");
  if (bad > 0)
    throw DataError("stream: " + std::to_string(bad) + " sentence(s) could not be streamed (listed above; " +
                    "the other " + std::to_string(streamed) + " were streamed" +
                    (a.wav.empty() ? "" : " and written to " + a.wav) + ")");
  return 0;
}

int run_stream(const StreamArgs& a, const Context& ctx) {
  check_stream_args(a);
  std::unique_ptr<UdpSender> udp;
  if (!a.live_link.empty()) udp = std::make_unique<UdpSender>(a.live_link);
  // The device is opened first: a missing sound card is reported before the model loads.
  std::unique_ptr<SoundPlayer> player;
  if (a.play) player = std::make_unique<SoundPlayer>(a.sound_device, kSpeechSampleRate);
  RunConfig rc;
  rc.threads = ctx.threads;
  rc.seed = static_cast<int64_t>(a.seed);
  setup_runtime(rc);
  const LoadedRun run = load_run(a.run, "cpu", a.which);
  StreamOptions o;
  o.synthesis.subject(a.subject).seed(a.seed);
  o.pace = !a.no_pace;
  o.subject_name = a.livelink_subject;
  TextStreamer streamer(run, o);
  // Unreal's Live Link source drops packets over 774 bytes: a long subject name is refused up front.
  if (udp) check_livelink_names(streamer.options().device_id, streamer.options().subject_name);
  nlohmann::json sentences = nlohmann::json::array(), failed = nlohmann::json::array();
  // The speech, frame for frame (StreamSpeech): --wav collects it; --play starts each sentence's
  // audio at its first frame's slot.
  StreamSpeech speech(run.fps, !a.wav.empty());
  std::vector<float> clip;
  std::function<void(const G2pResult&)> on_timing;
  if (player) on_timing = [&](const G2pResult& timing) { clip = speech.clip(timing); };
  StreamSignals signals;
  bool stdout_failed = false;
  auto one = [&](const std::string& text) {
    const int64_t sent_before = streamer.frames_sent();
    try {
      const SentenceReport r = streamer.stream(
          text,
          [&](const StreamedFrame& f) {
            if (g_stream_stop) throw StreamInterrupted{};
            if (player && f.index == 0) player->play_at(clip, f.slot);
            if (udp) udp->send(encode_livelink_packet(f.packet));
            if (a.json) {
              nlohmann::json j = packet_json(f.packet);
              j["sentence"] = f.sentence;
              std::cout << j.dump() << "\n";
              std::cout.flush();
              if (!std::cout) throw StdoutFailed{};
            }
          },
          on_timing);
      if (!a.wav.empty() && !player) clip = speech.clip(r.timing);
      speech.append(clip, r.frames);
      spdlog::info("stream: {} frames, first after {:.0f} ms, real-time factor {:.3f}{}: {}", r.frames,
                   r.first_frame_ms, r.real_time_factor,
                   r.late_frames ? fmt::format(", {} late", r.late_frames) : "", quote(text));
      sentences.push_back(sentence_report_json(r));
      return;
    } catch (const StreamInterrupted&) {
      spdlog::warn("stream: interrupted during {}", quote(escape_invalid_utf8(text)));
      failed.push_back({{"text", escape_invalid_utf8(text)}, {"error", "interrupted"}});
    } catch (const StdoutFailed&) {
      stdout_failed = true;
      failed.push_back({{"text", escape_invalid_utf8(text)}, {"error", "stdout write failed"}});
    } catch (const std::exception& e) {
      // One bad line (text G2P cannot read, say) does not end the session or lose what was streamed.
      spdlog::error("stream: sentence {} not streamed: {}", quote(escape_invalid_utf8(text)),
                    escape_invalid_utf8(e.what()));
      failed.push_back({{"text", escape_invalid_utf8(text)}, {"error", escape_invalid_utf8(e.what())}});
    }
    // Frames of the failed sentence that went out are kept in step with silence in the WAV.
    const int64_t partial = streamer.frames_sent() - sent_before;
    if (partial > 0) {
      speech.append_silence(partial);
      failed.back()["frames"] = partial;
    }
  };
  if (!a.texts.empty()) {
    for (const std::string& t : a.texts)
      if (!g_stream_stop && !stdout_failed) one(t);
  } else if (!a.text_file.empty()) {
    for (const std::string& line : read_text_lines(a.text_file))
      if (!g_stream_stop && !stdout_failed) one(line);
  } else {
    std::string line;
    while (!g_stream_stop && !stdout_failed && std::getline(std::cin, line))  // sentences as they arrive
      if (!trim(line).empty()) one(trim(line));
  }
  if (!a.wav.empty()) {
    const Audio out = speech.audio();
    write_output_with(a.wav, [&](const std::string& tmp) { write_wav(tmp, out); });  // complete or absent
  }
  nlohmann::json summary = {{"run", run.dir},
                            {"sentences", sentences},
                            {"frames", streamer.frames_sent()},
                            {"live_link", a.live_link},
                            {"wav", a.wav},
                            {"fps", run.fps},
                            {"failed", failed},
                            {"interrupted", g_stream_stop != 0}};
  if (player) {
    std::string warning;
    summary["play"] = sound_report_json(player->finish(), &warning);
    if (!warning.empty()) spdlog::warn("stream --play: {}", warning);
  }
  std::cout << nlohmann::json{{"summary", summary}}.dump(-1, ' ', false,
                                                         nlohmann::json::error_handler_t::replace)
            << "\n";
  std::cout.flush();
  return stream_exit(a, stdout_failed, streamer.frames_sent(), sentences.size(), failed.size());
}

/// "" when `v` is a finite number in [0, max], else the message CLI11 prints (exit 2), naming `v`.
std::string listen_number(const std::string& v, double max, const char* expected) {
  char* end = nullptr;
  errno = 0;
  const double x = std::strtod(v.c_str(), &end);
  if (v.empty() || end != v.c_str() + v.size() || errno == ERANGE || !std::isfinite(x) || x < 0 || x > max)
    return std::string("expected ") + expected + ", got " + quote(v);
  return "";
}

struct ListenArgs {
  std::string host = "127.0.0.1", file;
  int port = 11111, count = 0;
  double timeout = 0;
};

/// Prints one decoded packet (true), or lists it on stderr when its names are not UTF-8 (false: JSON
/// cannot hold them; the message shows them escaped).
bool print_packet(const LiveLinkPacket& p, const std::string& where) {
  const std::string problem = livelink_text_problem(p);
  if (!problem.empty()) {
    spdlog::error("listen: {}: {}", where, problem);
    return false;
  }
  std::cout << packet_json(p).dump() << "\n";
  std::cout.flush();
  return true;
}

int run_listen(const ListenArgs& a) {
  int64_t good = 0, bad = 0;
  // One packet: decoded, then printed (or listed as bad). Any error is that packet's, never the listener's.
  auto handle = [&](const std::string& where, const std::function<LiveLinkPacket()>& decode) {
    try {
      (print_packet(decode(), where) ? good : bad) += 1;
      return true;
    } catch (const std::exception& e) {
      spdlog::error("listen: {}", describe_exception(e));
      ++bad;
      return false;
    }
  };
  if (!a.file.empty()) {
    const std::string bytes = read_file_bytes(a.file);
    // A capture's packets follow from their strings: after one that cannot be decoded, where the next
    // starts is unknown, so decoding stops there.
    for (size_t at = 0, used = 0; at < bytes.size(); at += used) {
      const std::string where = a.file + ": packet " + std::to_string(good + bad + 1);
      if (!handle(where, [&] { return parse_livelink_packet(bytes, a.file, at, &used); })) break;
    }
  } else {
    UdpReceiver in(a.port, a.host);
    spdlog::info("listen: Live Link Face packets on UDP {}:{}", a.host, in.port());
    std::string d;
    // Milliseconds for receive(): at least 1 for any positive --timeout (checked finite, >= 0).
    const int wait =
        a.timeout > 0 ? static_cast<int>(std::min(std::ceil(a.timeout * 1000), 2147483647.0)) : -1;
    while (a.count <= 0 || good + bad < a.count) {
      if (!in.receive(&d, wait)) break;  // silent for --timeout seconds
      const std::string where = "packet " + std::to_string(good + bad + 1);
      handle(where, [&] { return parse_livelink_packet(d, where); });
    }
  }
  std::cout << nlohmann::json{{"summary", {{"packets", good}, {"bad_packets", bad}}}}.dump() << "\n";
  if (bad > 0)
    throw DataError("listen: " + std::to_string(bad) + " packet(s) could not be decoded (listed above)");
  return 0;
}

}  // namespace commands_stream_detail

void add_stream_commands(CLI::App& app, Context& ctx) {
  using namespace commands_stream_detail;
  auto s = std::make_shared<StreamArgs>();
  CLI::App* stream =
      app.add_subcommand("stream", "Text to paced ARKit frames: Live Link Face UDP and/or JSON lines");
  stream->add_option("--run", s->run, "A PhonemeNet run directory")->required();
  stream->add_option("--text", s->texts, "A sentence (repeatable; default: stdin lines as they arrive)");
  stream->add_option("--text-file", s->text_file, "One sentence per line");
  stream->add_option("--live-link", s->live_link, "Send Live Link Face packets to HOST:PORT (Unreal: 11111)");
  stream->add_flag("--json", s->json, "One JSON line per frame on stdout");
  stream->add_option("--wav", s->wav, "Write the speech of every sentence, in sync with the frames (16 kHz)");
  stream->add_flag("--play", s->play, "Play the speech on the sound card, in sync with the frames (ALSA)");
  stream
      ->add_option("--sound-device", s->sound_device,
                   "ALSA device for --play (default: the system's; `aplay -L` lists them)")
      ->capture_default_str();
  stream->add_flag("--no-pace", s->no_pace,
                   "Hand frames out as fast as they are made (not at the frame rate)");
  stream->add_option("--subject", s->subject, "Subject of a multi-subject run (default: the first)");
  stream->add_option("--livelink-subject", s->livelink_subject,
                     "Live Link subject name (default: the subject)");
  stream->add_option("--seed", s->seed, "Seed of the latent samples")
      ->check(CLI::NonNegativeNumber)
      ->capture_default_str();
  stream->add_option("--checkpoint", s->which, "best | last | a checkpoint file")->capture_default_str();
  stream->callback([&ctx, s] { ctx.action = [&ctx, s] { return run_stream(*s, ctx); }; });

  auto l = std::make_shared<ListenArgs>();
  CLI::App* listen = app.add_subcommand("listen", "Decode Live Link Face packets (UDP port or capture file)");
  listen->add_option("--port", l->port, "UDP port (0: any free one)")
      ->capture_default_str()
      ->check(CLI::Validator([](std::string& v) { return listen_number(v, 65535, "a UDP port 0..65535"); },
                             "0..65535"));
  listen->add_option("--host", l->host, "Address to bind (0.0.0.0: every interface)")->capture_default_str();
  listen->add_option("--count", l->count, "Stop after N packets (0 = no limit)")
      ->capture_default_str()
      ->check(CLI::Validator(
          [](std::string& v) { return listen_number(v, 2147483647.0, "a packet count >= 0 (0: no limit)"); },
          ""));
  listen->add_option("--timeout", l->timeout, "Stop after S seconds without a packet (0 = wait forever)")
      ->capture_default_str()
      ->check(CLI::Validator(
          [](std::string& v) {
            return listen_number(v, 1e9, "a number of seconds in 0..1e9 (0: wait forever)");
          },
          ""));
  listen->add_option("--file", l->file, "Decode a raw capture (datagrams back to back) instead of a port");
  listen->callback([&ctx, l] { ctx.action = [l] { return run_listen(*l); }; });
}

}  // namespace phonemenet::cli
