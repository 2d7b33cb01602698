#include "phonemenet/train/trainer.h"

#include <spdlog/spdlog.h>
#include <torch/torch.h>
#include <yaml-cpp/yaml.h>

#include <chrono>
#include <cmath>
#include <csignal>
#include <cstdio>
#include <filesystem>
#include <fstream>
#include <limits>
#include <sstream>

#include "phonemenet/config/experiment.h"
#include "phonemenet/core/bytes.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/core/log.h"
#include "phonemenet/core/rng.h"
#include "phonemenet/core/strings.h"
#include "phonemenet/train/checkpoint.h"
#include "phonemenet/train/distributed.h"
#include "phonemenet/train/optimizer.h"

namespace phonemenet {

namespace trainer_detail {

std::atomic<bool> g_stop{false};

extern "C" void on_stop_signal(int) {
  g_stop.store(true);
}

/// Installs SIGINT/SIGTERM handlers for its lifetime and restores the previous ones.
class SignalScope {
 public:
  explicit SignalScope(bool enabled) : enabled_(enabled) {
    if (!enabled_) return;
    old_int_ = std::signal(SIGINT, on_stop_signal);
    old_term_ = std::signal(SIGTERM, on_stop_signal);
  }
  ~SignalScope() {
    if (!enabled_) return;
    std::signal(SIGINT, old_int_);
    std::signal(SIGTERM, old_term_);
  }
  SignalScope(const SignalScope&) = delete;
  SignalScope& operator=(const SignalScope&) = delete;

 private:
  bool enabled_;
  void (*old_int_)(int) = SIG_DFL;
  void (*old_term_)(int) = SIG_DFL;
};

double nan() {
  return std::numeric_limits<double>::quiet_NaN();
}

nlohmann::json number_or_null(double v) {
  return std::isfinite(v) ? nlohmann::json(v) : nlohmann::json();
}

std::string checkpoint_dir(const std::string& dir) {
  return dir + "/checkpoints";
}

void set_lr(torch::optim::Optimizer& opt, double lr) {
  for (auto& group : opt.param_groups()) group.options().set_lr(lr);
}

std::string sample_ids(const CorpusDataset& ds, const std::vector<size_t>& local) {
  std::string s;
  for (size_t i : local) {
    const Sample& smp = ds.sample(i);
    s += (s.empty() ? "" : ", ") + smp.utterance + "#" + std::to_string(smp.chunk);
  }
  return s;
}

bool generated(const StageTrainConfig& c) {
  return c.select == "generated_lve";
}

}  // namespace trainer_detail

GeneratedLipError TrainStage::generated_lip_error(const CorpusBatch&, uint64_t) {
  throw std::logic_error(name() + ": this stage has no generation pass (can_generate() is false)");
}

double scheduled_lr(const StageTrainConfig& cfg, int64_t step, int64_t steps_per_epoch, int64_t total_steps) {
  if (cfg.warmup_steps > 0 && step < cfg.warmup_steps)
    return cfg.lr * static_cast<double>(step + 1) / static_cast<double>(cfg.warmup_steps);
  if (cfg.schedule == "step") {
    const int64_t epoch = steps_per_epoch > 0 ? step / steps_per_epoch : 0;
    return cfg.lr * std::pow(cfg.step_gamma, static_cast<double>(epoch / cfg.step_size));
  }
  if (cfg.schedule == "cosine") {
    const int64_t span = std::max<int64_t>(1, total_steps - cfg.warmup_steps);
    const double progress = std::min(
        1.0, std::max(0.0, static_cast<double>(step - cfg.warmup_steps) / static_cast<double>(span)));
    return cfg.min_lr + (cfg.lr - cfg.min_lr) * 0.5 * (1.0 + std::cos(M_PI * progress));
  }
  return cfg.lr;
}

std::vector<std::vector<size_t>> epoch_batches(size_t n, size_t batch_size, uint64_t seed, int64_t epoch,
                                               bool shuffle) {
  const std::vector<size_t> order = epoch_order(n, seed, epoch, shuffle);
  std::vector<std::vector<size_t>> batches;
  for (size_t i = 0; i < order.size(); i += batch_size)
    batches.emplace_back(order.begin() + static_cast<std::ptrdiff_t>(i),
                         order.begin() + static_cast<std::ptrdiff_t>(std::min(order.size(), i + batch_size)));
  return batches;
}

std::vector<ShardBatch> shard_batches(size_t n, size_t batch_size, int world, int rank, uint64_t seed,
                                      int64_t epoch, bool shuffle, size_t offset) {
  const std::vector<size_t> order = epoch_order(n, seed, epoch, shuffle);
  const size_t w = static_cast<size_t>(world), r = static_cast<size_t>(rank);
  const size_t global = batch_size * w;
  std::vector<ShardBatch> out;
  for (size_t i = std::min(offset, order.size()); i < order.size(); i += global) {
    const size_t m = std::min(global, order.size() - i);
    ShardBatch b;
    b.global = m;
    for (size_t k = r * batch_size; k < std::min((r + 1) * batch_size, m); ++k)
      b.local.push_back(order[i + k]);
    out.push_back(std::move(b));
  }
  return out;
}

CorpusBatch batch_to(const CorpusBatch& b, const torch::Device& device) {
  if (device.is_cpu()) return b;
  CorpusBatch o = b;
  auto mv = [&device](torch::Tensor& t) {
    if (t.defined()) t = t.to(device);
  };
  mv(o.subject);
  mv(o.phone_ids);
  mv(o.durations);
  mv(o.phone_mask);
  mv(o.motion);
  mv(o.frame_mask);
  mv(o.loss_mask);
  mv(o.frame_lengths);
  return o;
}

nlohmann::json TrainResult::json() const {
  using trainer_detail::number_or_null;
  return {{"dir", dir},
          {"steps", steps},
          {"epochs", epochs},
          {"select", select},
          {"best_val", number_or_null(best_val)},
          {"best_epoch", best_epoch},
          {"first_val", number_or_null(first_val)},
          {"last_val", number_or_null(last_val)},
          {"last_train", number_or_null(last_train)},
          {"last_generated_lve", number_or_null(last_generated_lve)},
          {"interrupted", interrupted}};
}

void Trainer::request_stop() {
  trainer_detail::g_stop.store(true);
}

Trainer::Trainer(TrainStage& stage, CorpusDataset train, std::optional<CorpusDataset> val,
                 TrainerOptions options)
    : stage_(stage), train_(std::move(train)), val_(std::move(val)), opt_(std::move(options)) {
  using trainer_detail::nan;
  best_val_ = first_val_ = last_val_ = last_train_ = last_generated_lve_ = nan();
  if (train_.size().value() == 0)
    throw DataError(opt_.dir +
                    ": the training split has no samples (check data.root, data.subjects and the split)");
  if (val_ && val_->size().value() == 0) val_.reset();
  params_ = stage_.trainable_parameters();
  if (params_.empty()) throw DataError(stage_.name() + ": the model has no trainable parameters");
  const StageTrainConfig& c = opt_.train;
  const std::string key = "train." + stage_.name() + ".select";
  if (c.select != "loss" && c.select != "generated_lve")
    throw ConfigError(key + ": expected loss or generated_lve, got " + quote(c.select));
  if (trainer_detail::generated(c) && !stage_.can_generate())
    throw ConfigError(key +
                      ": 'generated_lve' needs a generation pass with the rig's lip vertices, which "
                      "stage '" +
                      stage_.name() + "' does not have (use loss)");
  optimizer_ = make_optimizer(c, params_);
  if (opt_.collectives) {
    rank_ = opt_.collectives->rank();
    world_ = opt_.collectives->world();
  }
  const int64_t n = static_cast<int64_t>(train_.size().value());
  const int64_t global_batch = static_cast<int64_t>(c.batch_size) * world_;
  steps_per_epoch_ = (n + global_batch - 1) / global_batch;
  total_steps_ = steps_per_epoch_ * c.epochs;
  if (c.max_steps > 0) total_steps_ = std::min(total_steps_, c.max_steps);
}

void Trainer::append_metrics(const nlohmann::json& line) {
  if (rank_ != 0) return;
  std::ofstream out(opt_.dir + "/metrics.jsonl", std::ios::app);
  out << line.dump() << "\n";
}

nlohmann::json Trainer::state_json(const nlohmann::json& stage_epoch_state) const {
  nlohmann::json sums = nlohmann::json::object();
  for (const auto& [k, v] : epoch_sums_) sums[k] = v;
  return {{"step", step_},
          {"epoch", epoch_},
          {"batch_in_epoch", batch_in_epoch_},
          {"epoch_sums", sums},
          {"epoch_batches", epoch_batches_},
          {"epoch_samples", epoch_samples_},
          {"select", opt_.train.select},  // what best_val / best_epoch measure
          {"best_val", trainer_detail::number_or_null(best_val_)},
          {"best_epoch", best_epoch_},
          {"first_val", trainer_detail::number_or_null(first_val_)},
          {"last_val", trainer_detail::number_or_null(last_val_)},
          {"last_train", trainer_detail::number_or_null(last_train_)},
          {"last_generated_lve", trainer_detail::number_or_null(last_generated_lve_)},
          {"stage_epoch_state", stage_epoch_state},
          {"world_size", world_},
          {"seed", opt_.seed}};
}

void Trainer::save(const std::string& path) {
  const nlohmann::json stage_state = global_stage_epoch_state();  // collective: every rank calls save
  if (rank_ != 0) return;
  CheckpointMeta meta;
  meta.stage = stage_.name();
  meta.config_yaml = opt_.config_yaml;
  meta.state = state_json(stage_state);
  meta.rng_cpu = get_rng_state(torch::kCPU);
  if (opt_.device.is_cuda()) meta.rng_cuda = get_rng_state(opt_.device);
  save_checkpoint(path, stage_.module(), optimizer_.get(), meta);
}

namespace trainer_detail {

/// Every config key at its default (the only key a config must set is data.root), for the keys a
/// checkpoint of an older version did not write.
std::string default_config_yaml() {
  ConfigSource source;
  source.root = YAML::Load("data: {root: .}");
  return experiment_from_source(source).resolved_yaml;
}

}  // namespace trainer_detail

void Trainer::resume_from_last() {
  const std::string path = trainer_detail::checkpoint_dir(opt_.dir) + "/last.pt";
  if (!std::filesystem::exists(path))
    throw DataError(path + ": --resume needs a checkpoint, but the run directory has none");
  const CheckpointMeta head = read_checkpoint_meta(path);
  if (head.stage != stage_.name())
    throw DataError(path + ": checkpoint of stage '" + head.stage + "', not '" + stage_.name() + "'");
  std::vector<std::string> unsafe;
  for (const std::string& k :
       config_differences(head.config_yaml, opt_.config_yaml, trainer_detail::default_config_yaml())) {
    const auto& safe = safe_resume_keys();
    if (std::find(safe.begin(), safe.end(), k) == safe.end()) unsafe.push_back(k);
  }
  if (!unsafe.empty())
    throw ConfigError(opt_.dir + ": --resume with a changed config; differing keys: " + join(unsafe, ", ") +
                      " (only these may change: " + join(safe_resume_keys(), ", ") + ")");
  const CheckpointMeta meta = load_checkpoint(path, stage_.module(), optimizer_.get());
  if (meta.state.at("seed").get<uint64_t>() != opt_.seed)
    throw DataError(path + ": checkpoint was written with another seed");
  apply_state(meta.state);
  const int64_t old_world = meta.state.value("world_size", int64_t{1});
  if (old_world != world_)
    spdlog::info("{}: resuming a run of {} process(es) with {}: the global batch is now {} samples",
                 stage_.name(), old_world, world_, static_cast<int64_t>(opt_.train.batch_size) * world_);
  if (meta.rng_cpu.defined()) set_rng_state(torch::kCPU, meta.rng_cpu);
  if (opt_.device.is_cuda() && meta.rng_cuda.defined()) set_rng_state(opt_.device, meta.rng_cuda);
  // Drop metrics lines written after the checkpoint (a killed run's tail).
  const std::string metrics = opt_.dir + "/metrics.jsonl";
  if (std::filesystem::exists(metrics)) {
    std::string kept;
    for (const std::string& line : split_lines(read_file_bytes(metrics))) {
      if (trim(line).empty()) continue;
      try {
        const auto j = nlohmann::json::parse(line);
        if (j.value("step", int64_t{0}) <= step_ && j.value("kind", std::string()) != "end")
          kept += line + "\n";
      } catch (const nlohmann::json::exception&) {  // a torn last line
      }
    }
    write_file_atomic(metrics, kept);
  }
  spdlog::info("{}: resumed at step {} (epoch {}, batch {} of {})", stage_.name(), step_, epoch_ + 1,
               batch_in_epoch_, steps_per_epoch_);
}

void Trainer::sync_start() {
  if (world_ == 1) return;
  learn_term_names();
  if (opt_.resume) {
    // Rank 0 alone read the checkpoint; the others take all of it (model, optimizer, position).
    std::string bytes;
    if (rank_ == 0) {
      CheckpointMeta meta;
      meta.stage = stage_.name();
      meta.config_yaml = opt_.config_yaml;
      meta.state = state_json(stage_.save_epoch_state());
      bytes = checkpoint_bytes(stage_.module(), optimizer_.get(), meta);
    }
    opt_.collectives->broadcast_bytes(bytes);
    if (rank_ != 0) {
      const CheckpointMeta meta =
          load_checkpoint_bytes(bytes, opt_.dir + " (rank 0's state)", stage_.module(), optimizer_.get());
      apply_state(meta.state);
      // Rank 0 holds the epoch's accumulators so far; the others start from zero.
      std::vector<double> acc = stage_.epoch_accumulators();
      std::fill(acc.begin(), acc.end(), 0.0);
      stage_.set_epoch_accumulators(acc);
    }
  } else {
    std::vector<torch::Tensor> tensors = stage_.module().parameters(true);
    for (const auto& b : stage_.module().buffers(true)) tensors.push_back(b);
    opt_.collectives->broadcast(tensors);
  }
  // Rank 0 keeps the single-process random stream; the others get their own, derived from the
  // seed, the rank and the step (dropout and sampling differ per shard).
  if (rank_ != 0)
    torch::manual_seed(
        derive_seed(opt_.seed, {0x64647030ull, static_cast<uint64_t>(rank_), static_cast<uint64_t>(step_)}));
}

void Trainer::learn_term_names() {
  // One forward without gradients in eval mode, random state restored: the loss terms' names,
  // so that ranks without samples in a step still send vectors of the same length.
  const torch::Tensor rng = get_rng_state(torch::kCPU);
  torch::Tensor rng_cuda;
  if (opt_.device.is_cuda()) rng_cuda = get_rng_state(opt_.device);
  stage_.set_training(false);
  {
    torch::NoGradGuard no_grad;
    const LossTerms l = stage_.loss(batch_to(train_.get_batch({0}), opt_.device));
    term_names_ = {"loss"};
    for (const auto& [k, v] : l.terms) term_names_.push_back(k);
  }
  set_rng_state(torch::kCPU, rng);
  if (rng_cuda.defined()) set_rng_state(opt_.device, rng_cuda);
}

nlohmann::json Trainer::global_stage_epoch_state() {
  if (world_ == 1) return stage_.save_epoch_state();
  const std::vector<double> local = stage_.epoch_accumulators();
  std::vector<double> global = local;
  opt_.collectives->sum(global);
  stage_.set_epoch_accumulators(global);
  nlohmann::json j = stage_.save_epoch_state();
  stage_.set_epoch_accumulators(local);
  return j;
}

nlohmann::json Trainer::global_epoch_statistics() {
  if (world_ == 1) return stage_.epoch_statistics();
  const std::vector<double> local = stage_.epoch_accumulators();
  std::vector<double> global = local;
  opt_.collectives->sum(global);
  stage_.set_epoch_accumulators(global);
  nlohmann::json j = stage_.epoch_statistics();
  stage_.set_epoch_accumulators(local);  // each rank keeps its own share (checkpoints sum them again)
  return j;
}

void Trainer::apply_state(const nlohmann::json& s) {
  auto num = [](const nlohmann::json& v) { return v.is_null() ? trainer_detail::nan() : v.get<double>(); };
  step_ = s.at("step");
  epoch_ = s.at("epoch");
  batch_in_epoch_ = s.at("batch_in_epoch");
  epoch_sums_.clear();
  for (const auto& [k, v] : s.at("epoch_sums").items()) epoch_sums_[k] = v.get<double>();
  epoch_batches_ = s.at("epoch_batches");
  epoch_samples_ = s.at("epoch_samples");
  // best_val is the best value of the criterion that chose best.pt; another criterion's value would
  // not compare (checkpoints from before the setting chose by the loss).
  const std::string select = s.value("select", std::string("loss"));
  if (select != opt_.train.select)
    throw DataError(opt_.dir + ": the checkpoint chose best.pt by " + quote(select) + ", but train." +
                    stage_.name() + ".select is " + quote(opt_.train.select) +
                    "; resume with the run's setting (--set train." + stage_.name() + ".select=" + select +
                    ") or start a new run");
  best_val_ = num(s.at("best_val"));
  best_epoch_ = s.at("best_epoch");
  first_val_ = num(s.at("first_val"));
  last_val_ = num(s.at("last_val"));
  last_train_ = num(s.at("last_train"));
  last_generated_lve_ = num(s.value("last_generated_lve", nlohmann::json()));
  stage_.load_epoch_state(s.at("stage_epoch_state"));
}

Trainer::Validation Trainer::validate() {
  Validation out;
  out.generated_lve = trainer_detail::nan();
  if (!val_) return out;
  // Validation must not move the training RNG streams.
  const torch::Tensor rng = get_rng_state(torch::kCPU);
  torch::Tensor rng_cuda;
  if (opt_.device.is_cuda()) rng_cuda = get_rng_state(opt_.device);
  stage_.set_training(false);
  std::map<std::string, double> sums;
  int64_t count = 0;
  {
    torch::NoGradGuard no_grad;
    const size_t n = val_->size().value();
    for (size_t i = static_cast<size_t>(rank_); i < n;
         i += static_cast<size_t>(world_)) {  // this rank's share
      const CorpusBatch b = batch_to(val_->get_batch({i}), opt_.device);
      const LossTerms l = stage_.loss(b);
      sums["loss"] += l.total.item<double>();
      for (const auto& [k, v] : l.terms) sums[k] += v.item<double>();
      ++count;
    }
  }
  // The generation pass (select: generated_lve): every sample seeded from (seed, its index), so each
  // validation draws the same latents whatever the rank layout.
  double lip_sum = 0, lip_frames = 0;
  if (trainer_detail::generated(opt_.train)) {
    const auto t0 = std::chrono::steady_clock::now();
    torch::NoGradGuard no_grad;
    const size_t n = val_->size().value();
    for (size_t i = static_cast<size_t>(rank_); i < n; i += static_cast<size_t>(world_)) {
      const CorpusBatch b = batch_to(val_->get_batch({i}), opt_.device);
      const GeneratedLipError e = stage_.generated_lip_error(
          b, derive_seed(opt_.seed, {0x67656e6c7665ull, static_cast<uint64_t>(i)}));
      lip_sum += e.sum;
      lip_frames += static_cast<double>(e.frames);
    }
    out.generated_s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
  }
  set_rng_state(torch::kCPU, rng);
  if (rng_cuda.defined()) set_rng_state(opt_.device, rng_cuda);
  if (world_ > 1) {
    std::vector<double> v{static_cast<double>(count)};
    for (const auto& k : term_names_) v.push_back(sums[k]);
    v.push_back(lip_sum);
    v.push_back(lip_frames);
    opt_.collectives->sum(v);
    count = static_cast<int64_t>(v[0]);
    sums.clear();
    for (size_t i = 0; i < term_names_.size(); ++i) sums[term_names_[i]] = v[i + 1];
    lip_sum = v[v.size() - 2];
    lip_frames = v.back();
  }
  for (const auto& [k, v] : sums) out.terms[k] = v / static_cast<double>(std::max<int64_t>(1, count));
  if (trainer_detail::generated(opt_.train) && lip_frames > 0) out.generated_lve = lip_sum / lip_frames;
  return out;
}

std::unique_ptr<RunDirLock> lock_run_dir(const std::string& dir, const std::string& what) {
  auto lock = std::make_unique<RunDirLock>(dir, what);
  if (!lock->held()) spdlog::warn("{}: {}; a second writer would not be stopped", dir, lock->why_not_held());
  return lock;
}

void Trainer::write_run_info() {
  if (rank_ == 0) write_file_atomic(opt_.dir + "/config.yaml", opt_.config_yaml);
  nlohmann::json info = opt_.run_info.is_object() ? opt_.run_info : nlohmann::json::object();
  info["stage"] = stage_.name();
  info["select"] = opt_.train.select;
  info["steps_per_epoch"] = steps_per_epoch_;
  info["train_samples"] = train_.size().value();
  info["val_samples"] = val_ ? val_->size().value() : 0;
  int64_t total = 0, trainable = 0;
  for (const auto& p : stage_.module().parameters()) total += p.numel();
  for (const auto& p : stage_.trainable_parameters()) trainable += p.numel();
  info["parameters"] = {{"total", total}, {"trainable", trainable}};
  if (world_ > 1) info["world_size"] = world_;
  if (rank_ == 0) write_file_atomic(opt_.dir + "/run.json", info.dump(2) + "\n");
}

Trainer::StepResult Trainer::train_step(const std::vector<size_t>& local, size_t global) {
  const StageTrainConfig& c = opt_.train;
  const std::string ckdir = trainer_detail::checkpoint_dir(opt_.dir);
  stage_.set_training(true);
  // A rank without samples in this (last, short) global batch skips the forward and sends zeros.
  LossTerms loss;
  if (!local.empty()) loss = stage_.loss(batch_to(train_.get_batch(local), opt_.device));
  StepResult r;
  r.total = local.empty() ? 0.0 : loss.total.item<double>();
  for (const auto& [k, v] : loss.terms) r.terms.emplace_back(k, v.item<double>());
  if (world_ > 1) {
    // Sample-weighted means over the ranks, and the stop flag: every rank decides alike.
    const double w = static_cast<double>(local.size());
    std::vector<double> v{w * r.total};
    for (size_t i = 1; i < term_names_.size(); ++i)
      v.push_back(local.empty() ? 0.0 : w * r.terms[i - 1].second);
    v.push_back(trainer_detail::g_stop.load() ? 1.0 : 0.0);
    opt_.collectives->sum(v);
    const double g = static_cast<double>(global);
    r.total = v[0] / g;
    r.terms.clear();
    for (size_t i = 1; i < term_names_.size(); ++i) r.terms.emplace_back(term_names_[i], v[i] / g);
    r.stop_all = v.back() > 0;
  }
  bool finite = std::isfinite(r.total);
  for (const auto& [k, v] : r.terms) finite = finite && std::isfinite(v);
  if (!finite) {
    std::string t = "loss " + std::to_string(r.total);
    for (const auto& [k, v] : r.terms) t += ", " + k + " " + std::to_string(v);
    throw DataError(opt_.dir + ": non-finite loss at step " + std::to_string(step_ + 1) + " (epoch " +
                    std::to_string(epoch_ + 1) + "): " + t +
                    "; samples: " + trainer_detail::sample_ids(train_, local) +
                    (std::filesystem::exists(ckdir + "/last.pt")
                         ? "; the last good checkpoint is " + ckdir + "/last.pt (left as it was)"
                         : "; no checkpoint was written yet (it stopped before the first one): "
                           "start the run again, e.g. with a lower learning rate"));
  }
  const std::vector<bool> had_grad = clear_grads(params_);
  if (!local.empty()) {
    // Data parallel: weight n_rank·world/n_global, so that averaging over the ranks gives the
    // sample-weighted mean (exactly 1 for every full global batch).
    const double weight =
        static_cast<double>(local.size() * static_cast<size_t>(world_)) / static_cast<double>(global);
    (weight == 1.0 ? loss.total : loss.total * weight).backward();
  }
  fill_missing_grads(params_, had_grad);
  if (gradient_hook) gradient_hook(params_);
  r.grad_norm = clip_grad_norm(params_, c.clip);
  r.lr = scheduled_lr(c, step_, steps_per_epoch_, total_steps_);
  trainer_detail::set_lr(*optimizer_, r.lr);
  optimizer_->step();
  ++step_;
  ++batch_in_epoch_;
  ++epoch_batches_;
  epoch_samples_ += static_cast<int64_t>(global);
  epoch_sums_["loss"] += r.total;
  for (const auto& [k, v] : r.terms) epoch_sums_[k] += v;
  return r;
}

void Trainer::end_epoch(double secs, int64_t samples_this_pass) {
  const StageTrainConfig& c = opt_.train;
  const std::string ckdir = trainer_detail::checkpoint_dir(opt_.dir);
  const std::string name = stage_.name();
  ++epoch_;
  batch_in_epoch_ = 0;
  nlohmann::json train_terms = nlohmann::json::object();
  for (const auto& [k, v] : epoch_sums_)
    train_terms[k] = v / static_cast<double>(std::max<int64_t>(1, epoch_batches_));
  last_train_ = train_terms.value("loss", trainer_detail::nan());
  nlohmann::json line = {
      {"kind", "epoch"},
      {"stage", name},
      {"step", step_},
      {"epoch", epoch_},
      {"lr", scheduled_lr(c, std::max<int64_t>(0, step_ - 1), steps_per_epoch_, total_steps_)},
      {"train", train_terms},
      {"samples_per_s", secs > 0 ? samples_this_pass / secs : 0.0}};
  const nlohmann::json stats = global_epoch_statistics();
  if (!stats.empty()) line["stats"] = stats;
  const bool last_epoch = epoch_ >= c.epochs || step_ >= total_steps_;
  bool improved = false;
  const bool generated = trainer_detail::generated(c);
  double generated_s = 0;
  if (val_ && (epoch_ % c.val_every == 0 || last_epoch)) {
    const Validation v = validate();
    line["val"] = v.terms;
    last_val_ = v.terms.value("loss", trainer_detail::nan());
    if (!std::isfinite(first_val_)) first_val_ = last_val_;
    if (generated) {
      last_generated_lve_ = v.generated_lve;
      generated_s = v.generated_s;
      line["val_generated_lve"] = trainer_detail::number_or_null(v.generated_lve);
      line["val_generated_s"] = v.generated_s;
    }
    const double score = generated ? last_generated_lve_ : last_val_;  // what picks best.pt
    if (std::isfinite(score) && (!std::isfinite(best_val_) || score < best_val_)) {
      best_val_ = score;
      best_epoch_ = epoch_;
      improved = true;
    }
  }
  append_metrics(line);
  std::string msg = name + " epoch " + std::to_string(epoch_) + "/" + std::to_string(c.epochs) + " train " +
                    std::to_string(last_train_);
  if (line.contains("val")) {
    msg += " val " + std::to_string(last_val_);
    if (generated) {
      char buf[96];
      std::snprintf(buf, sizeof(buf), " generated LVE %.6g (%.1f s generating)", last_generated_lve_,
                    generated_s);
      msg += buf;
    }
    msg += improved ? " (best)" : "";
  }
  if (stats.contains("perplexity")) msg += " perplexity " + std::to_string(stats["perplexity"].get<double>());
  spdlog::info("{}", msg);
  if (improved) save(ckdir + "/best.pt");
  if (c.checkpoint_every > 0 && epoch_ % c.checkpoint_every == 0) {
    char buf[32];
    std::snprintf(buf, sizeof(buf), "/epoch_%04lld.pt", static_cast<long long>(epoch_));
    save(ckdir + buf);
  }
  save(ckdir + "/last.pt");
}

std::unique_ptr<RunDirLock> Trainer::start_run() {
  namespace fs = std::filesystem;
  const StageTrainConfig& c = opt_.train;
  const std::string ckdir = trainer_detail::checkpoint_dir(opt_.dir);
  // One writer per run directory (rank 0 writes everything): a second train or --resume of a run
  // that is still training is refused, naming the holder, before anything is read or written.
  std::unique_ptr<RunDirLock> lock;
  if (rank_ == 0 && !opt_.dir_locked) lock = lock_run_dir(opt_.dir, "train --stage " + stage_.name());
  if (opt_.resume) {
    if (rank_ == 0) resume_from_last();
  } else if (rank_ == 0) {
    if (fs::exists(ckdir + "/last.pt"))
      throw DataError(opt_.dir +
                      ": the run directory already has checkpoints; pass --resume to continue it or choose "
                      "another run.dir (nothing was overwritten)");
    fs::create_directories(ckdir);
    write_file_atomic(opt_.dir + "/metrics.jsonl", "");
  }
  sync_start();
  write_run_info();
  const std::string name = stage_.name();
  spdlog::info(
      "{}: {} training / {} validation samples, {} steps per epoch, {} epochs ({} steps), {} on {}; best.pt "
      "by {}",
      name, train_.size().value(), val_ ? val_->size().value() : 0, steps_per_epoch_, c.epochs, total_steps_,
      c.optimizer, opt_.device.str(),
      trainer_detail::generated(c) ? "the generated validation LVE" : "the validation loss");
  if (world_ > 1)
    spdlog::info("{}: data parallel over {} processes, global batch {} ({} per process)", name, world_,
                 static_cast<int64_t>(c.batch_size) * world_, c.batch_size);
  return lock;
}

Trainer::EpochEnd Trainer::run_epoch() {
  using trainer_detail::number_or_null;
  const StageTrainConfig& c = opt_.train;
  const std::string ckdir = trainer_detail::checkpoint_dir(opt_.dir);
  const std::string name = stage_.name();
  if (batch_in_epoch_ == 0) {
    stage_.begin_epoch();
    epoch_sums_.clear();
    epoch_batches_ = 0;
    epoch_samples_ = 0;
  }
  // This rank's share of the rest of the epoch (world 1: epoch_batches from the current batch).
  const auto plan = shard_batches(train_.size().value(), static_cast<size_t>(c.batch_size), world_, rank_,
                                  opt_.seed, epoch_, c.shuffle, static_cast<size_t>(epoch_samples_));
  size_t next = 0;
  // The epoch's bar with the running loss (redrawn on a TTY, logged every 5 s otherwise).
  Progress bar(name + " epoch " + std::to_string(epoch_ + 1) + "/" + std::to_string(c.epochs),
               batch_in_epoch_ + static_cast<int64_t>(plan.size()));
  bar.start_at(batch_in_epoch_);
  const auto epoch_start = std::chrono::steady_clock::now();
  int64_t samples_this_pass = 0;
  auto window_start = std::chrono::steady_clock::now();
  int64_t window_samples = 0;
  while (next < plan.size() && step_ < total_steps_) {
    const size_t global = plan[next].global;
    const StepResult r = train_step(plan[next].local, global);
    ++next;
    samples_this_pass += static_cast<int64_t>(global);
    window_samples += static_cast<int64_t>(global);
    if (step_ % c.log_every == 0 || step_ == total_steps_) {
      const auto now = std::chrono::steady_clock::now();
      const double secs = std::chrono::duration<double>(now - window_start).count();
      nlohmann::json line = {{"kind", "step"},  {"stage", name},
                             {"step", step_},   {"epoch", epoch_ + 1},
                             {"lr", r.lr},      {"grad_norm", number_or_null(r.grad_norm)},
                             {"loss", r.total}, {"samples_per_s", secs > 0 ? window_samples / secs : 0.0}};
      for (const auto& [k, v] : r.terms) line[k] = v;
      append_metrics(line);
      window_start = now;
      window_samples = 0;
    }
    if (opt_.progress && rank_ == 0) {
      char note[64];
      std::snprintf(note, sizeof(note), "loss %.5g",
                    epoch_sums_["loss"] / static_cast<double>(epoch_batches_));
      bar.set_note(note);
      bar.update(batch_in_epoch_);
    }
    if (on_step) on_step(step_);
    const bool stop = world_ > 1 ? r.stop_all : trainer_detail::g_stop.load();
    if (c.checkpoint_steps > 0 && step_ % c.checkpoint_steps == 0 && !stop) save(ckdir + "/last.pt");
    if (stop) {
      bar.close();
      save(ckdir + "/last.pt");
      append_metrics({{"kind", "interrupted"}, {"stage", name}, {"step", step_}, {"epoch", epoch_ + 1}});
      spdlog::warn("{}: stopped at step {} (epoch {}); checkpoint {}/last.pt; continue with --resume", name,
                   step_, epoch_ + 1, ckdir);
      return EpochEnd::kStopped;
    }
  }
  bar.close();
  if (next < plan.size()) return EpochEnd::kMaxSteps;
  end_epoch(std::chrono::duration<double>(std::chrono::steady_clock::now() - epoch_start).count(),
            samples_this_pass);
  return EpochEnd::kComplete;
}

TrainResult Trainer::result(bool interrupted) const {
  TrainResult r;
  r.dir = opt_.dir;
  r.steps = step_;
  r.epochs = epoch_;
  r.select = opt_.train.select;
  r.best_val = best_val_;
  r.best_epoch = best_epoch_;
  r.first_val = first_val_;
  r.last_val = last_val_;
  r.last_train = last_train_;
  r.last_generated_lve = last_generated_lve_;
  r.interrupted = interrupted;
  return r;
}

TrainResult Trainer::run() {
  const std::unique_ptr<RunDirLock> lock = start_run();
  trainer_detail::g_stop.store(false);
  trainer_detail::SignalScope signals(opt_.handle_signals);
  while (epoch_ < opt_.train.epochs && step_ < total_steps_) {
    const EpochEnd end = run_epoch();
    if (end == EpochEnd::kStopped) return result(true);
    if (end == EpochEnd::kMaxSteps) break;
  }
  if (batch_in_epoch_ > 0) save(trainer_detail::checkpoint_dir(opt_.dir) + "/last.pt");
  append_metrics({{"kind", "end"},
                  {"stage", stage_.name()},
                  {"step", step_},
                  {"epoch", epoch_},
                  {"select", opt_.train.select},
                  {"best_val", trainer_detail::number_or_null(best_val_)},
                  {"best_epoch", best_epoch_}});
  return result(false);
}

}  // namespace phonemenet
