target_sources(phonemenet PRIVATE
  core/bytes.cpp
  core/output.cpp
  core/errors.cpp
  core/config.cpp
  core/runtime.cpp
  core/log.cpp
  core/process.cpp
  core/resources.cpp
  core/rng.cpp
  core/strings.cpp
  core/timing.cpp
  core/sound.cpp
  core/udp.cpp)
