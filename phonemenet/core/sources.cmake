target_sources(phonemenet PRIVATE
  core/errors.cpp
  core/config.cpp
  core/experiment.cpp
  core/runtime.cpp
  core/log.cpp
  core/resources.cpp)
