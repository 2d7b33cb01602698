target_sources(phonemenet PRIVATE
  core/bytes.cpp
  core/errors.cpp
  core/config.cpp
  core/experiment.cpp
  core/runtime.cpp
  core/log.cpp
  core/resources.cpp)
