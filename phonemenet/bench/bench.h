#pragma once
/// Cost models and measurements behind `phonemenet bench` and `phonemenet model summary`
/// (docs/performance.md explains every number): wall-clock timing, one profiled run aggregated by op,
/// the machine's GEMM rate and memory bandwidth, and analytic FLOP / byte counts of the model's parts.
///
/// FLOP counts: matmul, conv and attention only, multiply-add = 2, batch 1; `t` frames, `s` phones.
#include <nlohmann/json.hpp>

#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include "phonemenet/modules/phonemenet.h"

namespace phonemenet::bench {

/// Wall times of `repeats` calls after `warmup` untimed ones: the minimum, the median and each.
struct Timing {
  double min = 0, median = 0;
  std::vector<double> all;
};
Timing time_it(const std::function<void()>& fn, int64_t repeats, int64_t warmup);
nlohmann::json timing_json(const Timing& t);

/// One run of `fn` under LibTorch's (legacy, CPU) autograd profiler: the `top` ops by self time (time
/// inside the op minus the ops it called), with calls and inclusive time, as JSON; also printed as a
/// table on stderr headed by `what`. `shapes` keys the ops by their input shapes too.
nlohmann::json profile_ops(const std::function<void()>& fn, int64_t top, const std::string& what,
                           bool shapes);

/// The machine's ceiling in this process (its thread count): sgemm rate (1536³) and the bandwidth of
/// a GEMV over a 256 MB matrix (what a sequential decoding step does with its weights).
struct Ceiling {
  double gemm_gflops = 0, gemv_gbs = 0;
};
Ceiling measure_ceiling();
nlohmann::json ceiling_json(const Ceiling& c);

/// The VQ decoder trunk over n frames (conv k5, linear, L pre-LN blocks; no output head).
double trunk_flops(const VqVaeOptions& o, double n);
/// The aligner teacher-forced over n frames with the cross-attention precomputed (self-attention, FFN, head).
double aligner_diag_flops(const AlignerOptions& o, double n);
/// Bytes of weights one exact decoding step reads (self-attention, FFN, norms, head, fused input embedding).
double aligner_step_bytes(PhonemeNetImpl& net);
/// Forward FLOPs of one half of the VQ-VAE (encoder or decoder: the same shape) over t frames.
double vqvae_half_flops(const VqVaeOptions& o, double t);
double quantizer_flops(const VqVaeOptions& o, double t);
/// The aligner's whole forward (both attentions) over t frames.
double aligner_flops(const AlignerOptions& o, double t);
double text_flops(const TextEncoderOptions& o, double s);
double modulation_flops(const ModulationOptions& o, double t);

/// Analytic GFLOP of one training step (batch 1, `frames` frames, ~3 frames a phone) of each stage:
/// backward = 2× forward for trained parts, 1× (the input gradient) for the frozen VQ decoder.
struct StepGflop {
  double stage1 = 0, stage2 = 0;
};
StepGflop step_gflop(const PhonemeNetOptions& options, bool text_encoder_frozen, double frames);

/// `phonemenet bench inference|train`: what to build (a config's model with random weights, or a
/// trained run) and how to time it.
struct BenchOptions {
  std::string config, run, modes = "exact,fast", stage = "both", optimizer = "fused";
  std::vector<std::string> overrides;
  int64_t vertices = 7474, frames = 150, samples = 1, sweeps = 2, chunk = 50, repeats = 3,
          reference_repeats = 1, profile = 0;
  int threads = 2;
  uint64_t seed = 0;
  bool profile_shapes = false;
};

/// generate() per mode (reference | exact | fast, `modes`) on a clip of `frames` frames: wall time
/// (min of `repeats`), the floor implied by the machine's ceiling, the deviation from exact; with
/// `profile` the top ops. Progress lines at info level. An unknown mode is an error naming it, before
/// any work.
nlohmann::json bench_inference(const BenchOptions& options);
/// One optimizer step of each `stage` (vqvae | phonemenet | both) as the Trainer runs it: wall time,
/// analytic GFLOP and the GEMM floor, and `phases` (each the minimum over the timed steps): loss_s
/// (the forward and the loss, stage 2's feed inside it), backward_s, optimizer_s (clip and update);
/// for stage 2 also feed_s (stage2_feed alone: the pre-pass and prefix decodes of feedback /
/// scheduled_sampling) and forward_and_loss_s = loss_s − feed_s.
nlohmann::json bench_train(const BenchOptions& options);

/// `phonemenet bench align`: forced-alignment accuracy, cross-voice (docs/alignment.md). Each of
/// `sentences` sentences (the synthetic corpus's material, drawn with `seed`) is spoken by every test
/// voice with its own durations at a random rate (stretch log-uniform in [1/`stretch`, `stretch`]),
/// time-warped randomly (time_warp, `max_speed`), given white noise at `snr_db` (0 = none), and
/// aligned with reference voices of other speakers: `aligner_voices`, or when empty, the default
/// AlignOptions voices less those of the test voice's speaker (kal and kal16 are one speaker; a
/// replacement from the other voices keeps the count). Scored against the test voice's own
/// boundaries, warped: word starts and ends, and phone boundaries where the phone sequences agree.
/// Also the alignment cost of each recording against the next sentence's transcript (mismatch).
struct AlignBenchOptions {
  int sentences = 30;
  uint64_t seed = 1;
  std::vector<std::string> test_voices = {"kal", "awb", "rms", "slt"};
  std::vector<std::string> aligner_voices;
  double max_speed = 1.4, stretch = 1.25, snr_db = 30;
  int threads = 2;
};
nlohmann::json bench_align(const AlignBenchOptions& options);

}  // namespace phonemenet::bench
