// BEAT facial JSON reader.
#include "phonemenet/formats/beat_json.h"

#include <nlohmann/json.hpp>

#include <algorithm>
#include <cmath>
#include <utility>

#include "phonemenet/core/bytes.h"
#include "phonemenet/core/errors.h"
#include "phonemenet/formats/arkit.h"

namespace phonemenet {
namespace beat_json_detail {

/// Weights may leave [0, 1] by this much (float noise) and are clamped; more is an error.
constexpr double kWeightTolerance = 1e-3;

/// A value checked as an ARKit weight: finite, within [0, 1] up to the tolerance, clamped.
float checked_weight(float v, bool& ok) {
  ok = std::isfinite(v) && v >= -kWeightTolerance && v <= 1.0 + kWeightTolerance;
  return std::min(1.0f, std::max(0.0f, v));
}

}  // namespace beat_json_detail

BeatTake parse_beat_json(const std::string& bytes, const std::string& name, double fps) {
  namespace d = beat_json_detail;
  using nlohmann::json;
  if (!(fps > 0) || !std::isfinite(fps))
    throw FormatError(name, 0, "fps must be positive, got " + std::to_string(fps));
  json doc;
  try {
    doc = json::parse(bytes);
  } catch (const json::parse_error& e) {
    throw FormatError::at_offset(name, static_cast<int64_t>(e.byte),
                                 std::string("invalid JSON: ") + e.what());
  } catch (const json::exception& e) {  // e.g. number overflow
    throw FormatError(name, 0, std::string("invalid JSON: ") + e.what());
  }
  if (!doc.is_object())
    throw FormatError(name, 0, "expected a JSON object with \"frames\", got " + quote(doc.dump()));
  auto fr = doc.find("frames");
  if (fr == doc.end() || !fr->is_array()) throw FormatError(name, 0, "missing \"frames\" array");
  const json& frames = *fr;

  std::vector<int> order;  // canonical index per weight position; empty until known
  auto nm = doc.find("names");
  if (nm != doc.end()) {
    if (!nm->is_array())
      throw FormatError(name, 0, "\"names\" must be an array of strings, got " + quote(nm->dump()));
    std::vector<bool> seen(kArkitCount, false);
    for (size_t k = 0; k < nm->size(); ++k) {
      const json& n = (*nm)[k];
      if (!n.is_string())
        throw FormatError(name, 0,
                          "names[" + std::to_string(k) + "]: expected a string, got " + quote(n.dump()));
      const int idx = arkit_index(n.get<std::string>());
      if (idx < 0)
        throw FormatError(
            name, 0, "names[" + std::to_string(k) + "]: unknown ARKit name " + quote(n.get<std::string>()));
      if (seen[static_cast<size_t>(idx)])
        throw FormatError(
            name, 0, "names[" + std::to_string(k) + "]: duplicate ARKit name " + quote(n.get<std::string>()));
      seen[static_cast<size_t>(idx)] = true;
      order.push_back(idx);
    }
    if (order.empty()) throw FormatError(name, 0, "\"names\" is empty");
  }

  const int64_t T = static_cast<int64_t>(frames.size());
  if (T == 0) throw FormatError(name, 0, "\"frames\" is empty");
  torch::Tensor weights = torch::zeros({T, kArkitCount}, torch::kFloat32);
  float* w = weights.data_ptr<float>();
  std::vector<double> times(static_cast<size_t>(T));
  bool have_time = false;
  for (int64_t t = 0; t < T; ++t) {
    const std::string where = "frames[" + std::to_string(t) + "]";
    const json& f = frames[static_cast<size_t>(t)];
    if (!f.is_object()) throw FormatError(name, 0, where + ": expected an object, got " + quote(f.dump()));
    auto wt = f.find("weights");
    if (wt == f.end() || !wt->is_array()) throw FormatError(name, 0, where + ": missing \"weights\" array");
    const size_t n = wt->size();
    if (order.empty()) {
      const auto* names = n == 51 ? &arkit_beat_order() : n == 52 ? &arkit_alphabetical_order() : nullptr;
      if (!names) throw FormatError(name, 0, where + ": expected 51 or 52 weights, got " + std::to_string(n));
      for (const auto& s : *names) order.push_back(arkit_index(s));
    }
    if (n != order.size())
      throw FormatError(
          name, 0,
          where + ": expected " + std::to_string(order.size()) + " weights, got " + std::to_string(n));
    for (size_t k = 0; k < n; ++k) {
      const json& v = (*wt)[k];
      if (!v.is_number())
        throw FormatError(
            name, 0,
            where + ".weights[" + std::to_string(k) + "]: expected a number, got " + quote(v.dump()));
      const double x = v.get<double>();
      bool ok = false;
      const float c = d::checked_weight(static_cast<float>(x), ok);
      if (!std::isfinite(x))
        throw FormatError(
            name, 0,
            where + ".weights[" + std::to_string(k) + "]: expected a finite number, got " + quote(v.dump()));
      if (!ok)
        throw FormatError(name, 0,
                          where + ".weights[" + std::to_string(k) + "] (" +
                              arkit_names()[static_cast<size_t>(order[k])] +
                              "): ARKit weight outside [0, 1], got " + quote(v.dump()));
      w[t * kArkitCount + order[k]] = c;
    }
    auto tm = f.find("time");
    if (tm != f.end()) {
      if (!tm->is_number() || !std::isfinite(tm->get<double>()))
        throw FormatError(name, 0, where + ".time: expected a finite number, got " + quote(tm->dump()));
      if (t > 0 && !have_time) throw FormatError(name, 0, where + ": has \"time\" but earlier frames do not");
      have_time = true;
      times[static_cast<size_t>(t)] = tm->get<double>();
      if (t > 0 && !(times[static_cast<size_t>(t)] > times[static_cast<size_t>(t - 1)]))
        throw FormatError(name, 0,
                          where + ".time: " + quote(tm->dump()) + " does not increase (previous " +
                              quote(frames[static_cast<size_t>(t - 1)]["time"].dump()) + ")");
    } else {
      if (have_time) throw FormatError(name, 0, where + ": missing \"time\" (earlier frames have it)");
      times[static_cast<size_t>(t)] = static_cast<double>(t) / fps;
    }
  }
  BeatTake take;
  take.weights = weights;
  take.present.assign(kArkitCount, false);
  for (int i : order) take.present[static_cast<size_t>(i)] = true;
  take.times = std::move(times);
  take.fps = fps;
  return take;
}

BeatTake read_beat_json(const std::string& path, double fps) {
  return parse_beat_json(read_file_bytes(path), path, fps);
}

}  // namespace phonemenet
