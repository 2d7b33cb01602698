// Speech input (formats/audio_input.h): mono mixdown, libsamplerate resampling against an analytic
// sine, the reference normalisation, and the report of what was converted.
#include <gtest/gtest.h>
#include <torch/torch.h>

#include <cmath>

#include "phonemenet/core/errors.h"
#include "phonemenet/formats/audio_input.h"
#include "phonemenet/formats/wav.h"
#include "tests/support.h"

namespace phonemenet {
namespace {

torch::Tensor sine(int64_t n, double hz, int rate, double amplitude = 0.5) {
  const torch::Tensor t = torch::arange(n, torch::kFloat64) / rate;
  return (amplitude * torch::sin(2 * M_PI * hz * t)).to(torch::kFloat);
}

TEST(AudioInput, ResampleMatchesAnalyticSine) {
  for (int from : {8000, 22050, 44100, 48000}) {
    const int64_t n = from;  // one second
    const torch::Tensor y = resample_audio(sine(n, 440, from), from, 16000);
    ASSERT_EQ(y.size(0), 16000) << from;
    const torch::Tensor want = sine(16000, 440, 16000);
    // Away from the edges (filter transients) the resampled sine is the analytic one.
    const double err = (y.slice(0, 400, 15600) - want.slice(0, 400, 15600)).abs().max().item<double>();
    EXPECT_LT(err, 5e-3) << from << " Hz";
  }
  const torch::Tensor same = sine(100, 440, 16000);
  EXPECT_TRUE(torch::equal(resample_audio(same, 16000, 16000), same));
  PN_EXPECT_THROW_WITH(resample_audio(same, 0, 16000, "x.wav"), DataError, "x.wav");
}

TEST(AudioInput, StereoFileIsMixedDownResampledNormalisedAndReported) {
  test::TempDir dir("audio_in");
  const int64_t n = 44100 / 2;
  Audio a;
  a.sample_rate = 44100;
  a.samples = torch::stack({sine(n, 300, 44100, 0.6), sine(n, 300, 44100, 0.2)});  // L, R in phase
  write_wav(dir.file("st.wav"), a, WavEncoding::kFloat32);
  const SpeechAudio s = load_speech(dir.file("st.wav"));
  EXPECT_TRUE(s.mixed_down);
  EXPECT_TRUE(s.resampled);
  EXPECT_EQ(s.source_channels, 2);
  EXPECT_EQ(s.source_rate, 44100);
  EXPECT_EQ(s.sample_rate, 16000);
  EXPECT_EQ(s.samples.size(0), 8000);
  EXPECT_NEAR(s.seconds(), 0.5, 1e-9);
  EXPECT_NEAR(s.samples.mean().item<double>(), 0.0, 1e-4);
  EXPECT_NEAR(s.samples.pow(2).mean().item<double>(), 1.0, 1e-3);
  EXPECT_NE(s.describe().find("2 channels mixed down to mono"), std::string::npos) << s.describe();
  EXPECT_NE(s.describe().find("44100 Hz resampled to 16000 Hz"), std::string::npos) << s.describe();
  // Un-normalised: the mixdown is the channel mean (amplitude 0.4).
  const SpeechAudio raw = load_speech(dir.file("st.wav"), 16000, false);
  EXPECT_NEAR(raw.samples.slice(0, 200, 7800).abs().max().item<double>(), 0.4, 5e-3);
  // A mono 16 kHz file is left alone and reports nothing.
  Audio m;
  m.sample_rate = 16000;
  m.samples = sine(1600, 200, 16000).unsqueeze(0);
  write_wav(dir.file("m.wav"), m, WavEncoding::kFloat32);
  const SpeechAudio sm = load_speech(dir.file("m.wav"));
  EXPECT_FALSE(sm.mixed_down || sm.resampled);
  EXPECT_EQ(sm.describe(), "");
}

// Channels in opposite polarity cancel when averaged: the mix is not called silence, the loudest
// channel is used alone and describe() says so.
TEST(AudioInput, ChannelsThatCancelWhenMixedUseTheLoudestChannel) {
  test::TempDir dir("audio_cancel");
  Audio a;
  a.sample_rate = 16000;
  const torch::Tensor x = sine(8000, 220, 16000, 0.5);
  a.samples = torch::stack({x, -x});
  write_wav(dir.file("inv.wav"), a, WavEncoding::kFloat32);
  const SpeechAudio s = load_speech(dir.file("inv.wav"), 16000, false);
  EXPECT_EQ(s.cancelled_channel, 0);
  EXPECT_NEAR(s.samples.abs().max().item<double>(), 0.5, 1e-3);
  EXPECT_NE(s.describe().find("2 channels cancel when mixed (opposite polarity): channel 1 used alone"),
            std::string::npos)
      << s.describe();
}

// A WAV cut in half (its header promises twice the audio the file holds) is an error naming both
// lengths, not half a recording read without a word; a streaming recorder's "unknown" size reads.
TEST(AudioInput, ACutWavIsRefusedWithBothLengths) {
  test::TempDir dir("audio_cut");
  Audio a;
  a.sample_rate = 16000;
  a.samples = sine(16000, 220, 16000, 0.5).unsqueeze(0);
  write_wav(dir.file("whole.wav"), a);  // 16-bit PCM: 32,000 bytes of data, 1 s
  const std::string whole = test::read_file(dir.file("whole.wav"));
  test::write_file(dir.file("cut.wav"), whole.substr(0, whole.size() / 2));
  PN_EXPECT_THROW_WITH(
      load_speech(dir.file("cut.wav")), FormatError,
      "the file is cut: its data chunk promises 32000 bytes of audio (1.00 s) but the file holds");
  std::string unknown = whole.substr(0, whole.size() / 2);
  const size_t data = unknown.find("data");
  ASSERT_NE(data, std::string::npos);
  for (int i = 0; i < 4; ++i) unknown[data + 4 + static_cast<size_t>(i)] = '\xff';
  test::write_file(dir.file("streamed.wav"), unknown);
  EXPECT_NO_THROW(load_speech(dir.file("streamed.wav")));
}

TEST(AudioInput, NormalisationAndBadBytes) {
  const torch::Tensor x = torch::tensor({1.f, 2.f, 3.f, 4.f});
  const torch::Tensor y = normalize_speech(x);
  const double sd = std::sqrt(1.25 + 1e-7);
  EXPECT_NEAR(y[0].item<double>(), -1.5 / sd, 1e-6);
  EXPECT_NEAR(y[3].item<double>(), 1.5 / sd, 1e-6);
  int rate = 0;
  PN_EXPECT_THROW_WITH(decode_audio("not audio at all", "junk.wav", &rate), FormatError, "junk.wav");
}

}  // namespace
}  // namespace phonemenet
