#pragma once
/// Versioned binary cache of a PreparedCorpus (one file, loads in one read).
///
/// Layout (little endian):
///   "PNCACHE\0" magic, u32 version, u32 reserved, u64 header length, header JSON (format,
///   motion_kind, fps, dim, subjects, phone symbol table, counts, skipped, phone-split words,
///   fingerprint, capture repairs, masked frame runs [sample, start, length]), then 8-byte aligned arrays,
///   each named in the header with offset and count: samples  [N, 12] int64 (subject, chunk, split, flags,
///   frame offset, frames, phone offset,
///            phones, word offset, words, utterance string, text string)
///   phones   [P] int32 symbol index, durations [P] int64
///   words    [W, 3] int64 (string, start, end)
///   strings  u64 offsets [S+1] + UTF-8 bytes
///   motion   [total frames, dim] float32 (weights for ARKit corpora, deltas for mesh corpora)
/// Samples loaded from a cache share one motion tensor (narrow views, no copies).
#include <string>

#include "datasets/corpus.h"

namespace phonemenet {

/// Bumped whenever the layout or the meaning of any field changes (old caches are rebuilt).
constexpr uint32_t kCorpusCacheVersion = 3;  // 3: content checksum

/// Hex fingerprint of everything the prepared corpus depends on: the cache version, the relevant
/// data: keys (root, format, fps, max_frames, splits, tolerance, source/timecode fps, swap, subjects,
/// the repair policy, rig for mesh corpora), and path + size + mtime of every source file, of the
/// resolved split file and, for mesh corpora, of every file of the rig folder (or manifest folder).
std::string corpus_fingerprint(const DataConfig& data, const CorpusIndex& index);

std::string encode_corpus_cache(const PreparedCorpus& corpus, const std::string& fingerprint);
/// Decodes a cache. Throws FormatError::at_offset naming `name` on bad magic, version or sizes.
PreparedCorpus parse_corpus_cache(const std::string& bytes, const std::string& name,
                                  std::string* fingerprint = nullptr);

/// Writes atomically (temp file + rename); creates the folder.
void write_corpus_cache(const std::string& path, const PreparedCorpus& corpus,
                        const std::string& fingerprint);
PreparedCorpus read_corpus_cache(const std::string& path, std::string* fingerprint = nullptr);
/// The fingerprint stored in a cache file's header, or "" when the file is missing, unreadable or of
/// another version (reads the header only).
std::string read_corpus_cache_fingerprint(const std::string& path);

/// The cache file of a config: <data.cache_dir or run_dir/cache>/corpus.pncache.
std::string corpus_cache_path(const DataConfig& data, const std::string& run_dir);

/// Result of prepare_corpus.
struct PrepareResult {
  PreparedCorpus corpus;
  std::string cache_path;
  bool from_cache = false;  ///< true when a valid cache was loaded instead of rebuilding
  /// Non-empty when a cache with the right fingerprint failed its content check (checksum,
  /// non-finite motion, truncation) and was rebuilt from the corpus: the reason, for the caller to
  /// report.
  std::string rebuilt_because;
};

/// Loads the cache at `cache_path` when its fingerprint matches, else build_corpus + write it.
PrepareResult prepare_corpus(const DataConfig& data, const std::string& cache_path,
                             const VertexLayout& layout = {});

}  // namespace phonemenet
