# Writes OUTPUT with the git describe of SOURCE_DIR; touches it only when it changes.
execute_process(COMMAND git describe --always --dirty --tags
                WORKING_DIRECTORY "${SOURCE_DIR}" OUTPUT_VARIABLE _describe
                OUTPUT_STRIP_TRAILING_WHITESPACE ERROR_QUIET RESULT_VARIABLE _rc)
if(NOT _rc EQUAL 0 OR _describe STREQUAL "")
  set(_describe "unknown")
endif()
set(_content "#pragma once\n#define PHONEMENET_VERSION \"${PROJECT_VERSION}\"\n#define PHONEMENET_GIT_DESCRIBE \"${_describe}\"\n")
if(EXISTS "${OUTPUT}")
  file(READ "${OUTPUT}" _old)
else()
  set(_old "")
endif()
if(NOT _old STREQUAL _content)
  file(WRITE "${OUTPUT}" "${_content}")
endif()
