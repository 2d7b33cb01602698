#pragma once
/// Headless rendering of face mesh sequences: OSMesa (software OpenGL, loaded at run time from the
/// Debian package libosmesa6) draws a shaded mesh from a fixed camera, ffmpeg (Debian package ffmpeg)
/// turns the frames into H.264 MP4 with the speech WAV muxed in. Also a contact sheet: keyframes in a
/// grid with the phone spoken at each one written under it.
///
/// Camera: perspective (vertical field of view 18 degrees) looking down -z at the centre of the
/// framing points' bounding box (the rig's masked face area), y up, at a distance that fits the box
/// with a 12 % margin; the same camera for every frame and every panel. Lights: a key light from the
/// upper right front, a fill light from the left and a dim back light, two-sided, on a light grey
/// material (smooth shading with per-frame area-weighted vertex normals).
#include <torch/types.h>

#include <memory>
#include <string>
#include <vector>

#include "phonemenet/export/image.h"

namespace phonemenet {

struct RenderOptions {
  /// Panel size in pixels (even numbers: H.264 with yuv420p needs them).
  int width = 480, height = 480;
  /// Frames per second of the sequences and the video.
  double fps = 30;
  /// H.264 constant rate factor (lower = better; 18 is visually lossless).
  int crf = 20;
  /// Draw the panel label (top), the current phone and the time (bottom) into each video frame.
  bool overlay = true;
  /// The ffmpeg executable (a name looked up on PATH, or a path).
  std::string ffmpeg = "ffmpeg";
};

/// One phone interval for labels (seconds).
struct PhoneSpan {
  std::string phone;
  double start = 0, end = 0;
};

/// A mesh sequence to draw: vertices [T, V, 3] float (any float dtype), faces [F, k] int64 (-1
/// padding allowed; polygons are fanned), framing [N, 3]: the points the camera frames (e.g. the
/// masked neutral); undefined = the first frame.
struct RenderTrack {
  torch::Tensor vertices, faces, framing;
  std::string label;
};

/// faces [F, k] int64 with -1 padding -> triangles [Ft, 3] int64 (each polygon fanned from its first
/// vertex: (v0, vi, vi+1)); faces with fewer than 3 valid indices are dropped.
torch::Tensor triangulate_faces(const torch::Tensor& faces);

/// Throws DataError with the package to install when OSMesa cannot be loaded
/// ("OSMesa (libOSMesa.so.8) is not available: apt-get install -y libosmesa6").
void check_osmesa_available();
/// Path of the ffmpeg executable, or DataError "ffmpeg not found on PATH: apt-get install -y ffmpeg".
std::string find_ffmpeg(const std::string& name = "ffmpeg");

/// An OSMesa context with a fixed camera for one mesh topology.
class MeshRenderer {
 public:
  /// faces [F, k] int64, framing [N, 3] float. Throws DataError (see check_osmesa_available).
  MeshRenderer(const torch::Tensor& faces, const torch::Tensor& framing, int width, int height);
  ~MeshRenderer();
  MeshRenderer(const MeshRenderer&) = delete;
  MeshRenderer& operator=(const MeshRenderer&) = delete;
  /// Draws vertices [V, 3] and returns the width x height RGB image.
  Image render(const torch::Tensor& vertices);

 private:
  struct State;
  std::unique_ptr<State> state_;
};

/// Renders the tracks side by side (one panel each, labelled) at options.fps into `mp4_path`
/// through ffmpeg (libx264, yuv420p); `wav_path` ("" = none) is muxed in as AAC. The video has the
/// frames of the shortest track. `phones` (may be empty) labels the overlay. Returns the frame count.
/// DataError for missing ffmpeg/OSMesa, empty tracks or an ffmpeg failure (its exit code).
int64_t render_video(const std::vector<RenderTrack>& tracks, const std::string& mp4_path,
                     const std::string& wav_path, const std::vector<PhoneSpan>& phones,
                     const RenderOptions& options = {});

/// Contact sheet: up to `keyframes` frames (at the middle of spread-out non-silent phones when
/// `phones` is given, else evenly spaced), one row per track (labelled on the left), each tile with
/// its phone (or frame number) and time under it. Tiles are options.width/2 pixels square.
Image render_contact_sheet(const std::vector<RenderTrack>& tracks, const std::vector<PhoneSpan>& phones,
                           int keyframes, const RenderOptions& options = {});

}  // namespace phonemenet
