# Data files embedded into the library (paths relative to the repository root).
# Read them with phonemenet::resource("path"). One line per file; keep sorted by area.
set(PHONEMENET_RESOURCES
  phonemenet/core/resources.h  # self-test entry
)
