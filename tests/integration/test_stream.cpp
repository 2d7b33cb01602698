// `phonemenet stream` and `listen`: a sentence streamed over UDP on the loopback is decoded packet by
// packet, and what arrives equals `synthesize` + the ARKit solve for the same text and seed.
#include <fcntl.h>
#include <gtest/gtest.h>
#include <nlohmann/json.hpp>
#include <sys/stat.h>
#include <sys/wait.h>
#include <torch/torch.h>
#include <unistd.h>

#include <array>
#include <chrono>
#include <csignal>
#include <thread>

#include "datasets/rig.h"
#include "datasets/synthetic/corpus_writer.h"
#include "phonemenet/config/experiment.h"
#include "phonemenet/core/config.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/core/runtime.h"
#include "phonemenet/core/sound.h"
#include "phonemenet/core/strings.h"
#include "phonemenet/core/udp.h"
#include "phonemenet/export/arkit_solve.h"
#include "phonemenet/formats/arkit.h"
#include "phonemenet/formats/livelink.h"
#include "phonemenet/formats/wav.h"
#include "phonemenet/infer/stream.h"
#include "phonemenet/infer/synthesize.h"
#include "phonemenet/train/family.h"
#include "phonemenet/train/run_loader.h"
#include "tests/support.h"

namespace phonemenet {
namespace {

// A tiny trained run (2 subjects, procedural rig, a few steps of each stage).
std::string tiny_run(const test::TempDir& dir, bool causal = false) {
  synth::SynthOptions so;
  so.out = dir.file("corpus");
  so.subjects = 2;
  so.sentences = 4;
  so.audio = false;
  so.progress = false;
  synth::synthesize_corpus(so);
  const std::string yaml =
      R"(
data: {root: )" +
      so.out + R"(, format: arkit, rig: procedural, max_frames: 60, split_ratios: [0.5, 0.25, 0.25]}
model:
  mode: multi
  text_encoder: {d_model: 16, layers: 1, heads: 2, ffn: 32}
  vqvae: {hidden: 16, layers: 1, heads: 2, mlp: 32, face_quan_num: 2, n_embed: 16, dropout: 0.0, causal: )" +
      (causal ? "true" : "false") + R"(}
  aligner: {d_model: 16, layers: 1, heads: 2, ffn: 32}
  modulation: {latent_dim: 4, mlp_hidden: 8, local_layers: 1, local_heads: 2, local_ffn: 16}
train:
  vqvae: {epochs: 1, max_steps: 3, val_every: 1}
  phonemenet: {epochs: 1, max_steps: 3, val_every: 1}
run: {dir: )" +
      dir.file("run") + R"(, seed: 0, threads: 1}
)";
  const ExperimentConfig cfg = experiment_from_source(load_config_string(yaml, "tiny.yaml"));
  TrainRunOptions o;
  o.progress = false;
  o.handle_signals = false;
  for (const char* stage : {"vqvae", "phonemenet"}) {
    o.stage = stage;
    train_experiment(cfg, o, false);
  }
  return dir.file("run");
}

// The speech track keeps samples and frames in step with integer arithmetic: at 30 fps a frame is
// 533.33 samples, so frames [0, 1) span 533 and [1, 3) 1067 (3 frames: exactly 1600); a clip of the
// wrong length is refused; without collecting only frames are counted.
TEST(Stream, SpeechTrackSpansExactlyTheFramesSamples) {
  StreamSpeech s(30, true);
  s.append_silence(1);
  s.append(std::vector<float>(1067, 0.5f), 2);
  EXPECT_EQ(s.frames(), 3);
  const Audio a = s.audio();
  EXPECT_EQ(a.sample_rate, 16000);
  ASSERT_EQ(a.samples.size(1), 1600);
  EXPECT_EQ(a.samples[0][532].item<float>(), 0.0f);
  EXPECT_EQ(a.samples[0][533].item<float>(), 0.5f);
  PN_EXPECT_THROW_WITH(s.append(std::vector<float>(10), 1), DataError,
                       "a clip of 10 samples for 1 frame(s) that span 533");
  StreamSpeech counted(60, false);
  counted.append({}, 7);
  counted.append_silence(2);
  EXPECT_EQ(counted.frames(), 9);
  PN_EXPECT_THROW_WITH(counted.audio(), DataError, "not collected");
  PN_EXPECT_THROW_WITH(StreamSpeech(0, true), DataError, "frame rate must be positive, got 0");
}

TEST(Stream, LoopbackPacketsEqualSynthesizeAndListenDecodesThem) {
  test::TempDir dir("stream");
  const std::string run = tiny_run(dir);
  const std::vector<std::string> texts = {"Bob met Pam.", "Hello there, world."};

  // What synthesize and the csv export's solve give (one thread, as the CLI below).
  set_threads(1);
  const LoadedRun loaded = load_run(run);
  std::vector<torch::Tensor> want;
  int64_t frames = 0;
  for (const auto& t : texts) {
    const SynthesisResult r = synthesize_text(loaded, t, SynthesisOptions().subject("S02").seed(7));
    want.push_back(solve_arkit_weights(r.deltas[0], *loaded.rig, ExportOptions().solve).weights);
    frames += want.back().size(0);
  }

  UdpReceiver rx(0);
  std::vector<std::string> got;
  std::thread listener([&] {
    std::string d;
    while (static_cast<int64_t>(got.size()) < frames && rx.receive(&d, 20000)) got.push_back(d);
  });
  const test::CliResult s = test::run_cli(
      {"--threads", "1", "stream", "--run", run, "--text", texts[0], "--text", texts[1], "--subject", "S02",
       "--seed", "7", "--live-link", "127.0.0.1:" + std::to_string(rx.port()), "--no-pace", "--json"});
  listener.join();
  ASSERT_EQ(s.code, 0) << s.err;
  ASSERT_EQ(static_cast<int64_t>(got.size()), frames);
  int64_t k = 0;
  std::string capture;
  for (size_t u = 0; u < want.size(); ++u) {
    for (int64_t t = 0; t < want[u].size(0); ++t, ++k) {
      const LiveLinkPacket p = parse_livelink_packet(got[static_cast<size_t>(k)], "packet");
      capture += got[static_cast<size_t>(k)];
      ASSERT_EQ(p.frame, k);  // in order, numbered across sentences
      EXPECT_EQ(p.subject, "S02");
      EXPECT_EQ(p.rate_numerator, loaded.fps);
      for (int w = 0; w < kArkitCount; ++w)
        ASSERT_EQ(p.values[static_cast<size_t>(w)], want[u][t][w].item<float>())
            << "frame " << k << " shape " << w;
      for (int r = kArkitCount; r < kLiveLinkValues; ++r) EXPECT_EQ(p.values[static_cast<size_t>(r)], 0.0f);
    }
  }
  // stdout: one JSON line per frame, then the summary.
  const auto lines = split_lines(s.out);
  int64_t json_frames = 0;
  nlohmann::json summary;
  for (const auto& l : lines) {
    if (trim(l).empty()) continue;
    const auto j = nlohmann::json::parse(l);
    if (j.contains("summary")) {
      summary = j["summary"];
    } else {
      EXPECT_EQ(j["frame"], json_frames);
      EXPECT_EQ(j["weights"].size(), 52u);
      ++json_frames;
    }
  }
  EXPECT_EQ(json_frames, frames);
  ASSERT_EQ(summary["sentences"].size(), 2u);
  EXPECT_EQ(summary["frames"], frames);
  EXPECT_GT(summary["sentences"][0]["first_frame_ms"].get<double>(), 0.0);

  // --wav: the speech, exactly as long as the frames (in sync frame for frame).
  const test::CliResult w = test::run_cli({"--threads", "1", "stream", "--run", run, "--text", texts[0],
                                           "--text", texts[1], "--no-pace", "--wav", dir.file("speech.wav")});
  ASSERT_EQ(w.code, 0) << w.err;
  const Audio speech = read_wav(dir.file("speech.wav"));
  EXPECT_EQ(speech.sample_rate, 16000);
  EXPECT_EQ(speech.samples.size(1), frames * 16000 / loaded.fps);
  EXPECT_GT(speech.samples.abs().max().item<float>(), 0.05f);

  // listen decodes a raw capture of the same datagrams.
  test::write_file(dir.file("capture.udp"), capture);
  const test::CliResult l = test::run_cli({"listen", "--file", dir.file("capture.udp")});
  ASSERT_EQ(l.code, 0) << l.err;
  EXPECT_NE(l.out.find("\"packets\":" + std::to_string(frames)), std::string::npos) << l.out;
  test::write_file(dir.file("cut.udp"), capture.substr(0, capture.size() - 3));
  const test::CliResult cut = test::run_cli({"listen", "--file", dir.file("cut.udp")});
  EXPECT_NE(cut.code, 0);
  EXPECT_NE(cut.err.find("cut.udp"), std::string::npos) << cut.err;
  EXPECT_NE(cut.err.find("truncated Live Link packet"), std::string::npos) << cut.err;
}

// A causal decoder: every frame goes out as the loop makes it (before the sentence is finished), and
// its deltas are synthesize's; each frame's weights are solved on their own (no smoothing).
TEST(Stream, CausalRunsHandFramesOutAsTheyAreMade) {
  test::TempDir dir("stream_causal");
  const std::string run = tiny_run(dir, true);
  set_threads(1);
  const LoadedRun loaded = load_run(run);
  ASSERT_TRUE(loaded.model->options.vqvae.causal());
  const std::string text = "Bob met Pam at the park.";
  const SynthesisResult offline = synthesize_text(loaded, text, SynthesisOptions().seed(3));
  ArkitSolveOptions each = ExportOptions().solve;
  each.smoothing = 0;
  const torch::Tensor want = solve_arkit_weights(offline.deltas[0], *loaded.rig, each).weights;

  StreamOptions o;
  o.synthesis.seed(3);
  o.pace = false;
  TextStreamer streamer(loaded, o);
  std::vector<std::array<float, kLiveLinkValues>> got;
  std::chrono::steady_clock::time_point first{};
  const auto start = std::chrono::steady_clock::now();
  const SentenceReport r = streamer.stream(text, [&](const StreamedFrame& f) {
    if (got.empty()) first = std::chrono::steady_clock::now();
    got.push_back(f.packet.values);
  });
  const auto end = std::chrono::steady_clock::now();
  EXPECT_TRUE(r.streamed);
  ASSERT_EQ(static_cast<int64_t>(got.size()), want.size(0));
  for (int64_t t = 0; t < want.size(0); ++t)
    for (int k = 0; k < kArkitCount; ++k)
      ASSERT_NEAR(got[static_cast<size_t>(t)][static_cast<size_t>(k)], want[t][k].item<float>(), 2e-4)
          << "frame " << t << " shape " << k;
  // The first frame went out while the rest were still being made.
  EXPECT_LT(first - start, (end - start) / 2);
  // A sentence longer than data.max_frames (60) is generated in cross-faded pieces: after it.
  const SentenceReport long_one = streamer.stream(
      "Bob met Pam at the park, and then they walked all the way home along the river in the rain.",
      [](const StreamedFrame&) {});
  EXPECT_GT(long_one.frames, 60);
  EXPECT_FALSE(long_one.streamed);
}

TEST(Stream, PacedFramesKeepTheFrameRateAndBadUsageIsOneError) {
  test::TempDir dir("stream_pace");
  const std::string run = tiny_run(dir);
  const LoadedRun loaded = load_run(run);
  TextStreamer streamer(loaded, StreamOptions());
  std::vector<std::chrono::steady_clock::time_point> at;
  const SentenceReport r = streamer.stream(
      "Bob met Pam.", [&](const StreamedFrame&) { at.push_back(std::chrono::steady_clock::now()); });
  ASSERT_EQ(static_cast<int64_t>(at.size()), r.frames);
  ASSERT_GT(r.frames, 10);
  const double span = std::chrono::duration<double>(at.back() - at.front()).count();
  EXPECT_GE(span, (static_cast<double>(r.frames) - 1.5) / loaded.fps);  // paced, not all at once
  EXPECT_LT(span, (static_cast<double>(r.frames) + 10) / loaded.fps);

  const test::CliResult none = test::run_cli({"stream", "--run", run, "--text", "Hi."});
  EXPECT_EQ(none.code, 1);
  EXPECT_NE(none.err.find("nothing to stream to"), std::string::npos) << none.err;
  const test::CliResult addr =
      test::run_cli({"stream", "--run", run, "--text", "Hi.", "--live-link", "localhost"});
  EXPECT_NE(addr.code, 0);
  EXPECT_NE(addr.err.find("expected HOST:PORT"), std::string::npos) << addr.err;
  const test::CliResult port =
      test::run_cli({"stream", "--run", run, "--text", "Hi.", "--live-link", "127.0.0.1:70000"});
  EXPECT_NE(port.err.find("the port must be a number in 1..65535"), std::string::npos) << port.err;
  // Stage 2 cannot ask for a causal decoder its stage-1 run lacks (it would silently be non-causal).
  const test::CliResult causal2 =
      test::run_cli({"-q", "train", "--config", run + "/phonemenet/config.yaml", "--stage", "phonemenet",
                     "--set", "model.vqvae.causal=true", "--set", "run.dir=" + dir.file("run2"), "--set",
                     "model.vqvae_run=" + run + "/vqvae"});
  EXPECT_NE(causal2.code, 0);
  EXPECT_NE(causal2.err.find("was trained with the paper's (non-causal) decoder"), std::string::npos)
      << causal2.err;
  UdpReceiver taken(0);
  PN_EXPECT_THROW_WITH(UdpReceiver(taken.port()), DataError,
                       "cannot listen on UDP 127.0.0.1:" + std::to_string(taken.port()));
}

/// The phonemenet binary as a child process with stdin, stdout and stderr on pipes.
struct Child {
  pid_t pid = -1;
  int in = -1, out = -1, err = -1;
  explicit Child(const std::vector<std::string>& args) {
    int pi[2], po[2], pe[2];
    if (::pipe(pi) != 0 || ::pipe(po) != 0 || ::pipe(pe) != 0) throw std::runtime_error("pipe");
    pid = ::fork();
    if (pid == 0) {
      ::dup2(pi[0], 0), ::dup2(po[1], 1), ::dup2(pe[1], 2);
      for (int fd : {pi[0], pi[1], po[0], po[1], pe[0], pe[1]}) ::close(fd);
      std::vector<std::string> all = {test::phonemenet_bin()};
      all.insert(all.end(), args.begin(), args.end());
      std::vector<char*> argv;
      for (auto& a : all) argv.push_back(a.data());
      argv.push_back(nullptr);
      ::execv(argv[0], argv.data());
      ::_exit(127);
    }
    ::close(pi[0]), ::close(po[1]), ::close(pe[1]);
    in = pi[1], out = po[0], err = pe[0];
  }
  void write(const std::string& s) const {
    ASSERT_EQ(::write(in, s.data(), s.size()), static_cast<ssize_t>(s.size()));
  }
  void close_in() {
    ::close(in);
    in = -1;
  }
  /// Reads stdout until `what` appears (or EOF); returns what was read.
  std::string read_until(const std::string& what) const {
    std::string got;
    char buf[4096];
    while (got.find(what) == std::string::npos) {
      const ssize_t n = ::read(out, buf, sizeof buf);
      if (n <= 0) break;
      got.append(buf, static_cast<size_t>(n));
    }
    return got;
  }
  static std::string drain(int fd) {
    std::string got;
    char buf[4096];
    ssize_t n;
    while ((n = ::read(fd, buf, sizeof buf)) > 0) got.append(buf, static_cast<size_t>(n));
    return got;
  }
  int wait() const {
    int status = 0;
    ::waitpid(pid, &status, 0);
    return WIFEXITED(status) ? WEXITSTATUS(status) : 128 + WTERMSIG(status);
  }
};

nlohmann::json summary_of(const std::string& out) {
  for (const auto& l : split_lines(out)) {
    if (trim(l).empty()) continue;
    const auto j = nlohmann::json::parse(l, nullptr, false);
    if (j.is_object() && j.contains("summary")) return j["summary"];
  }
  return nullptr;
}

// A stdin session keeps what it streamed: a line G2P cannot read (an emoji) is reported and skipped,
// the sentences around it are streamed, and the WAV and the summary are written (then exit 1, naming
// the failure). Ctrl-C (the way such a session ends) keeps the same and exits 130. --wav into a FIFO
// or a device node writes into it and never replaces it; a folder is refused before any work.
TEST(Stream, KeepsWhatItStreamedOnABadLineAndOnCtrlC) {
  test::TempDir dir("stream_keep");
  const std::string run = tiny_run(dir);
  const LoadedRun loaded = load_run(run);
  {
    Child c(
        {"--threads", "1", "-q", "stream", "--run", run, "--no-pace", "--json", "--wav", dir.file("a.wav")});
    c.write(
        "Bob met Pam.\n\xF0\x9F\x98\x80\n\xff\xfe\nHi Bob.\n");  // an emoji, then bytes that are not UTF-8
    c.close_in();
    const std::string out = Child::drain(c.out), err = Child::drain(c.err);
    EXPECT_EQ(c.wait(), 1) << err;
    EXPECT_NE(err.find("2 sentence(s) could not be streamed"), std::string::npos) << err;
    const nlohmann::json summary = summary_of(out);
    ASSERT_TRUE(summary.is_object()) << out;
    ASSERT_EQ(summary["sentences"].size(), 2u);
    ASSERT_EQ(summary["failed"].size(), 2u);
    EXPECT_EQ(summary["failed"][1]["text"], "\\xff\\xfe");  // escaped, so the summary is valid JSON
    const int64_t frames = summary["frames"].get<int64_t>();
    EXPECT_EQ(frames, summary["sentences"][0]["frames"].get<int64_t>() +
                          summary["sentences"][1]["frames"].get<int64_t>());
    const Audio speech = read_wav(dir.file("a.wav"));
    EXPECT_EQ(speech.samples.size(1), frames * 16000 / loaded.fps);
  }
  {
    Child c(
        {"--threads", "1", "-q", "stream", "--run", run, "--no-pace", "--json", "--wav", dir.file("b.wav")});
    c.write("Bob met Pam.\n");
    const std::string first = c.read_until("\"sentence\":0");  // a frame is out; stdin stays open
    ASSERT_NE(first.find("\"frame\""), std::string::npos);
    // Wait for the whole first sentence (its last JSON line) before the interrupt.
    std::this_thread::sleep_for(std::chrono::milliseconds(500));
    ::kill(c.pid, SIGINT);
    const std::string out = first + Child::drain(c.out), err = Child::drain(c.err);
    EXPECT_EQ(c.wait(), 130) << err;
    const nlohmann::json summary = summary_of(out);
    ASSERT_TRUE(summary.is_object()) << out;
    EXPECT_TRUE(summary["interrupted"].get<bool>());
    const int64_t frames = summary["frames"].get<int64_t>();
    EXPECT_GT(frames, 0);
    const Audio speech = read_wav(dir.file("b.wav"));
    EXPECT_EQ(speech.samples.size(1), frames * 16000 / loaded.fps);
  }
  {
    // The reader of stdout goes away after one line (`| head -1`): no SIGPIPE death, the WAV of what
    // was streamed is written and the exit is 1, naming stdout.
    Child c({"--threads", "1", "-q", "stream", "--run", run, "--no-pace", "--json", "--text", "Bob met Pam.",
             "--text", "Hello there, world.", "--wav", dir.file("p.wav")});
    c.close_in();
    const std::string first = c.read_until("\n");
    ASSERT_NE(first.find("\"frame\""), std::string::npos) << first;
    ::close(c.out);
    const std::string err = Child::drain(c.err);
    EXPECT_EQ(c.wait(), 1) << err;
    EXPECT_NE(err.find("stdout stopped taking the output"), std::string::npos) << err;
    EXPECT_GT(read_wav(dir.file("p.wav")).samples.size(1), 0);
  }
  {
    const std::string fifo = dir.file("speech.fifo");
    ASSERT_EQ(::mkfifo(fifo.c_str(), 0600), 0);
    std::string got;
    std::thread reader([&] {
      const int fd = ::open(fifo.c_str(), O_RDONLY);
      got = Child::drain(fd);
      ::close(fd);
    });
    const test::CliResult f = test::run_cli(
        {"--threads", "1", "stream", "--run", run, "--text", "Hi.", "--no-pace", "--wav", fifo});
    reader.join();
    ASSERT_EQ(f.code, 0) << f.err;
    struct stat st {};
    ASSERT_EQ(::lstat(fifo.c_str(), &st), 0);
    EXPECT_TRUE(S_ISFIFO(st.st_mode));  // written into, not replaced
    EXPECT_EQ(got.substr(0, 4), "RIFF");
    const test::CliResult null = test::run_cli(
        {"--threads", "1", "stream", "--run", run, "--text", "Hi.", "--no-pace", "--wav", "/dev/null"});
    EXPECT_EQ(null.code, 0) << null.err;
    ASSERT_EQ(::stat("/dev/null", &st), 0);
    EXPECT_TRUE(S_ISCHR(st.st_mode));
    const test::CliResult full = test::run_cli(
        {"--threads", "1", "stream", "--run", run, "--text", "Hi.", "--no-pace", "--wav", "/dev/full"});
    EXPECT_EQ(full.code, 1);
    EXPECT_NE(full.err.find("/dev/full: write failed"), std::string::npos) << full.err;
    ASSERT_EQ(::stat("/dev/full", &st), 0);
    EXPECT_TRUE(S_ISCHR(st.st_mode));
    const test::CliResult folder = test::run_cli({"--threads", "1", "stream", "--run", run, "--text", "Hi.",
                                                  "--no-pace", "--wav", dir.path().string()});
    EXPECT_EQ(folder.code, 1);
    EXPECT_NE(folder.err.find("is a folder"), std::string::npos) << folder.err;
    // Unreal's Live Link source drops datagrams over 774 bytes: a subject name that makes them longer
    // is refused before anything is sent (it used to send 1,280-byte packets and exit 0).
    UdpReceiver rx(0);
    const test::CliResult longname = test::run_cli(
        {"--threads", "1", "stream", "--run", run, "--text", "Hi.", "--no-pace", "--live-link",
         "127.0.0.1:" + std::to_string(rx.port()), "--livelink-subject", std::string(1000, 'S')});
    EXPECT_EQ(longname.code, 1);
    EXPECT_NE(longname.err.find("774"), std::string::npos) << longname.err;
    std::string d;
    EXPECT_FALSE(rx.receive(&d, 200));
  }
}

// --play: each sentence's speech is queued at its first frame's slot and played from there; a clip
// queued after its moment loses its late start (counted) instead of lagging the frames. ALSA's `null`
// device stands in for a sound card (none here).
TEST(Stream, PlayStartsEachSentenceAtItsFirstFrameOnTheSoundDevice) {
  using clock = std::chrono::steady_clock;
  const auto t0 = clock::now();
  EXPECT_EQ(samples_until(t0 + std::chrono::milliseconds(250), t0, 16000), 4000);
  EXPECT_EQ(samples_until(t0, t0 + std::chrono::milliseconds(50), 16000), -800);
  test::TempDir dir("stream_play");
  const std::string run = tiny_run(dir, true);
  if (!SoundPlayer::available()) {
    const test::CliResult off = test::run_cli({"stream", "--run", run, "--text", "Hi.", "--play"});
    EXPECT_EQ(off.code, 1);
    EXPECT_NE(off.err.find("install libasound2-dev"), std::string::npos) << off.err;
    PN_SKIP_MISSING_DEPENDENCY("built without ALSA");
  }
  {
    SoundPlayer p("null", 16000);
    const auto now = clock::now();
    p.play_at(std::vector<float>(1600, 0.25f), now + std::chrono::milliseconds(60));  // ahead: on time
    p.play_at(std::vector<float>(1600, 0.25f), now - std::chrono::milliseconds(50));  // 50 ms late
    const SoundStats st = p.finish();
    EXPECT_EQ(st.clips, 2);
    EXPECT_EQ(st.samples_queued, 3200);
    EXPECT_EQ(st.samples_played + st.late_samples, 3200);
    // The second was due 50 ms before it was queued and could start only after the first (due 60 ms
    // ahead): over 100 ms late, so all of its 1600 samples are dropped rather than heard behind the frames.
    EXPECT_GE(st.late_samples, 1600 - 1);
    EXPECT_EQ(st.underruns, 0);
  }
  const test::CliResult s =
      test::run_cli({"--threads", "1", "stream", "--run", run, "--text", "Hi.", "--text", "Bob met Pam.",
                     "--play", "--sound-device", "null", "--wav", dir.file("speech.wav")});
  ASSERT_EQ(s.code, 0) << s.err;
  const nlohmann::json summary = nlohmann::json::parse(s.out.substr(s.out.rfind("{\"summary\"")))["summary"];
  const nlohmann::json& play = summary["play"];
  EXPECT_EQ(play["device"], "null");
  EXPECT_EQ(play["clips"], 2);
  const Audio speech = read_wav(dir.file("speech.wav"));
  EXPECT_EQ(play["samples"].get<int64_t>(), speech.samples.size(1));  // the same speech as --wav
  EXPECT_EQ(play["samples"].get<int64_t>(),
            summary["frames"].get<int64_t>() * 16000 / summary["fps"].get<int64_t>());
  EXPECT_EQ(play["samples_played"].get<int64_t>() + play["late_samples"].get<int64_t>(), play["samples"]);
  EXPECT_LT(play["max_late_ms"].get<double>(), 40.0);  // each sentence queued at its first frame
  EXPECT_EQ(play["underruns"], 0);

  const test::CliResult fast = test::run_cli(
      {"stream", "--run", run, "--text", "Hi.", "--play", "--sound-device", "null", "--no-pace"});
  EXPECT_EQ(fast.code, 1);
  EXPECT_NE(fast.err.find("cannot be combined with --no-pace"), std::string::npos) << fast.err;
  const test::CliResult none =
      test::run_cli({"stream", "--run", run, "--text", "Hi.", "--play", "--sound-device", "nosuch"});
  EXPECT_EQ(none.code, 1);
  EXPECT_NE(none.err.find("sound output 'nosuch': cannot open the ALSA device"), std::string::npos)
      << none.err;
  EXPECT_EQ(none.err.find("ALSA lib"), std::string::npos) << none.err;  // one message, ours
}

}  // namespace
}  // namespace phonemenet
