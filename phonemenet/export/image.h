#pragma once
/// RGB images for the renderer: a PNG writer (zlib deflate), a built-in 5x7 bitmap font for labels,
/// and the few compositing operations the video and the contact sheet need. No LibTorch here.
#include <cstdint>
#include <string>
#include <vector>

namespace phonemenet {

/// An 8-bit RGB image, rows top to bottom, pixel (x, y) at rgb[3 * (y * width + x)].
struct Image {
  int width = 0, height = 0;
  std::vector<uint8_t> rgb;

  Image() = default;
  /// A width x height image filled with one colour.
  Image(int width, int height, uint8_t r = 0, uint8_t g = 0, uint8_t b = 0);
  uint8_t* pixel(int x, int y) { return &rgb[3 * (static_cast<size_t>(y) * width + x)]; }
  const uint8_t* pixel(int x, int y) const { return &rgb[3 * (static_cast<size_t>(y) * width + x)]; }
};

/// PNG bytes of `image` (8-bit RGB, no interlace, zlib level 6, filter "Up" on every row).
std::string encode_png(const Image& image);
/// Writes encode_png() to `path` (DataError when it cannot be written).
void write_png(const std::string& path, const Image& image);
/// Decodes a PNG written by encode_png() (8-bit RGB, any filter): for tests and tools.
/// FormatError naming `name` for anything else.
Image decode_png(const std::string& bytes, const std::string& name);

/// Width in pixels of `text` drawn at `scale` with the built-in font (6 * scale per character,
/// minus the trailing gap).
int text_width(const std::string& text, int scale);
/// Height in pixels of one line at `scale` (7 * scale).
int text_height(int scale);
/// Draws `text` with its top-left corner at (x, y), clipped to the image. The font has the digits,
/// the letters (lower case is drawn as upper case) and  . , : ; - _ + / ( ) ! ? ' # = < > %;
/// other characters are drawn as a small box.
void draw_text(Image& image, int x, int y, const std::string& text, int scale, uint8_t r, uint8_t g,
               uint8_t b);
/// Copies `src` into `dst` with its top-left corner at (x, y), clipped.
void blit(Image& dst, const Image& src, int x, int y);
/// Nearest-neighbour / box-filter resize to width x height.
Image resize(const Image& src, int width, int height);

}  // namespace phonemenet
