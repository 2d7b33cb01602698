#pragma once
/// The 52 ARKit blendshape names and the orders different tools store them in.
/// Orders are name lists, never bare indices: convert by name with arkit_index().
///
/// Canonical order (Apple documentation / Unreal EARFaceBlendShape 0..51), camelCase:
///   0..6 left eye, 7..13 right eye, 14..17 jaw, 18..40 mouth, 41..45 brows,
///   46..48 cheeks, 49..50 nose, 51 tongueOut.
#include <string>
#include <vector>

namespace phonemenet {

constexpr int kArkitCount = 52;

/// The 52 canonical names in Apple order ("eyeBlinkLeft", ..., "tongueOut").
const std::vector<std::string>& arkit_names();

/// Live Link Face CSV column order (PascalCase, 52 names): Apple order except that
/// JawRight precedes JawLeft and MouthRight precedes MouthLeft.
const std::vector<std::string>& arkit_llf_csv_order();

/// The 9 rotation columns that follow the shapes in a Live Link Face CSV.
const std::vector<std::string>& llf_rotation_names();

/// Alphabetical camelCase order of all 52 (Unity ARKitBlendShapeLocation).
const std::vector<std::string>& arkit_alphabetical_order();

/// BEAT JSON / FaceDiffuser order: the 51 alphabetical names without tongueOut.
const std::vector<std::string>& arkit_beat_order();

/// MediaPipe face blendshapes: "_neutral" followed by the 51 alphabetical names.
const std::vector<std::string>& arkit_mediapipe_order();

/// Normalised form used for matching: lower case, '_'/'-'/' ' removed, a trailing
/// "_l"/"_r" (or ".l"/".r") read as "left"/"right". "EyeBlink_L" -> "eyeblinkleft".
std::string normalize_arkit_name(const std::string& name);

/// Canonical index 0..51 of any spelling (camelCase, PascalCase, _L/_R), or -1.
int arkit_index(const std::string& name);

/// PascalCase spelling of canonical index i ("EyeBlinkLeft"), as in Live Link Face CSV.
std::string arkit_pascal_name(int index);

/// ICT-FaceKit / old ARKit dump spelling ("eyeBlink_L", "jawOpen").
std::string arkit_underscore_name(int index);

/// Canonical index permutation for a list of names: result[k] = arkit_index(names[k]).
/// Throws std::invalid_argument naming the first unknown or duplicated name.
std::vector<int> arkit_indices(const std::vector<std::string>& names);

}  // namespace phonemenet
