#include "phonemenet/formats/arkit.h"

#include <algorithm>
#include <cctype>
#include <stdexcept>
#include <unordered_map>

#include "phonemenet/core/strings.h"

namespace phonemenet {

const std::vector<std::string>& arkit_names() {
  static const std::vector<std::string> names = {
      "eyeBlinkLeft",      "eyeLookDownLeft",    "eyeLookInLeft",
      "eyeLookOutLeft",    "eyeLookUpLeft",      "eyeSquintLeft",
      "eyeWideLeft",       "eyeBlinkRight",      "eyeLookDownRight",
      "eyeLookInRight",    "eyeLookOutRight",    "eyeLookUpRight",
      "eyeSquintRight",    "eyeWideRight",       "jawForward",
      "jawLeft",           "jawRight",           "jawOpen",
      "mouthClose",        "mouthFunnel",        "mouthPucker",
      "mouthLeft",         "mouthRight",         "mouthSmileLeft",
      "mouthSmileRight",   "mouthFrownLeft",     "mouthFrownRight",
      "mouthDimpleLeft",   "mouthDimpleRight",   "mouthStretchLeft",
      "mouthStretchRight", "mouthRollLower",     "mouthRollUpper",
      "mouthShrugLower",   "mouthShrugUpper",    "mouthPressLeft",
      "mouthPressRight",   "mouthLowerDownLeft", "mouthLowerDownRight",
      "mouthUpperUpLeft",  "mouthUpperUpRight",  "browDownLeft",
      "browDownRight",     "browInnerUp",        "browOuterUpLeft",
      "browOuterUpRight",  "cheekPuff",          "cheekSquintLeft",
      "cheekSquintRight",  "noseSneerLeft",      "noseSneerRight",
      "tongueOut"};
  return names;
}

std::string arkit_pascal_name(int index) {
  std::string n = arkit_names().at(static_cast<size_t>(index));
  n[0] = static_cast<char>(std::toupper(static_cast<unsigned char>(n[0])));
  return n;
}

std::string arkit_underscore_name(int index) {
  std::string n = arkit_names().at(static_cast<size_t>(index));
  auto ends_with = [&](const std::string& s) {
    return n.size() > s.size() && n.compare(n.size() - s.size(), s.size(), s) == 0;
  };
  if (ends_with("Left")) return n.substr(0, n.size() - 4) + "_L";
  if (ends_with("Right")) return n.substr(0, n.size() - 5) + "_R";
  return n;
}

const std::vector<std::string>& arkit_llf_csv_order() {
  static const std::vector<std::string> order = [] {
    std::vector<std::string> v;
    for (int i = 0; i < kArkitCount; ++i) v.push_back(arkit_pascal_name(i));
    auto swap_names = [&](const std::string& a, const std::string& b) {
      auto ia = std::find(v.begin(), v.end(), a), ib = std::find(v.begin(), v.end(), b);
      std::iter_swap(ia, ib);
    };
    swap_names("JawLeft", "JawRight");
    swap_names("MouthLeft", "MouthRight");
    return v;
  }();
  return order;
}

const std::vector<std::string>& llf_rotation_names() {
  static const std::vector<std::string> names = {"HeadYaw",     "HeadPitch",     "HeadRoll",
                                                 "LeftEyeYaw",  "LeftEyePitch",  "LeftEyeRoll",
                                                 "RightEyeYaw", "RightEyePitch", "RightEyeRoll"};
  return names;
}

const std::vector<std::string>& arkit_alphabetical_order() {
  static const std::vector<std::string> order = [] {
    std::vector<std::string> v = arkit_names();
    std::sort(v.begin(), v.end());
    return v;
  }();
  return order;
}

const std::vector<std::string>& arkit_beat_order() {
  static const std::vector<std::string> order = [] {
    std::vector<std::string> v = arkit_alphabetical_order();
    v.erase(std::remove(v.begin(), v.end(), std::string("tongueOut")), v.end());
    return v;
  }();
  return order;
}

const std::vector<std::string>& arkit_mediapipe_order() {
  static const std::vector<std::string> order = [] {
    std::vector<std::string> v{"_neutral"};
    for (const auto& n : arkit_beat_order()) v.push_back(n);
    return v;
  }();
  return order;
}

std::string normalize_arkit_name(const std::string& name) {
  std::string s = to_lower(name);
  auto strip_suffix = [&](const std::string& suf, const std::string& repl) {
    if (s.size() > suf.size() && s.compare(s.size() - suf.size(), suf.size(), suf) == 0) {
      s = s.substr(0, s.size() - suf.size()) + repl;
      return true;
    }
    return false;
  };
  if (!strip_suffix("_l", "left") && !strip_suffix("_r", "right") && !strip_suffix(".l", "left")) {
    strip_suffix(".r", "right");
  }
  std::string out;
  for (char c : s) {
    if (c != '_' && c != '-' && c != ' ' && c != '.') out += c;
  }
  return out;
}

int arkit_index(const std::string& name) {
  static const std::unordered_map<std::string, int> table = [] {
    std::unordered_map<std::string, int> t;
    for (int i = 0; i < kArkitCount; ++i) t[normalize_arkit_name(arkit_names()[static_cast<size_t>(i)])] = i;
    return t;
  }();
  auto it = table.find(normalize_arkit_name(name));
  return it == table.end() ? -1 : it->second;
}

std::vector<int> arkit_indices(const std::vector<std::string>& names) {
  std::vector<int> out;
  std::vector<bool> seen(kArkitCount, false);
  for (const auto& n : names) {
    int i = arkit_index(n);
    if (i < 0) throw std::invalid_argument("unknown ARKit blendshape name '" + n + "'");
    if (seen[static_cast<size_t>(i)])
      throw std::invalid_argument("duplicate ARKit blendshape name '" + n + "'");
    seen[static_cast<size_t>(i)] = true;
    out.push_back(i);
  }
  return out;
}

}  // namespace phonemenet
